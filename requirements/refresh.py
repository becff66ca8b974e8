"""Move the lock forward on purpose: re-resolve requirements/constraints.txt to the newest releases, raise
pyproject's upper bounds to them, and run the checks CI runs against them in a fresh virtual environment.

    python3 requirements/refresh.py            # from the repository root, with network access to the registry

pyproject's ranges are resolved without their upper bounds (`==` pins such as ray's stay: a cluster's nodes must
agree on Ray, so moving it is its own change); torch stays at the version .ci/run installs first. If the suite
passes, commit pyproject.toml and requirements/constraints.txt together. If it fails, fix the code against the
new releases, or undo with `git checkout pyproject.toml requirements/`.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

from check import canonical, locked

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements" / "constraints.txt"
PIP_TOOLS = "pip-tools==7.7.0"
LOCK_VENV, TEST_VENV = ROOT / ".venv-lock", ROOT / ".venv-refresh"
COMMAND = "python3 requirements/refresh.py"


def torch_pin() -> str:
    """The torch version .ci/run installs before everything else (the CPU build)."""
    match = re.search(r"pip install (?:-q )?torch==(\S+)", (ROOT / ".ci" / "run").read_text())
    if not match:
        sys.exit("refresh: .ci/run installs no torch==VERSION: expected its CPU-build torch line")
    return match[1]


def requirements(project: dict) -> list[str]:
    """Every requirement string of the default install and of each extra, as pyproject spells it."""
    extras = project.get("optional-dependencies", {}).values()
    return [*project["dependencies"], *(text for extra in extras for text in extra)]


def name_of(requirement: str) -> str:
    return canonical(re.match(r"[A-Za-z0-9._-]+", requirement)[0])


def unbounded(requirement: str, torch: str) -> str:
    """`mujoco>=3.1,<4.2` -> `mujoco>=3.1`; torch -> `torch==<the .ci/run pin>`."""
    if name_of(requirement) == "torch":
        return f"torch=={torch}"
    name, specifiers = re.match(r"([A-Za-z0-9._\-\[\]]+)(.*)", requirement).groups()
    kept = [s.strip() for s in specifiers.split(",") if s.strip() and not s.strip().startswith("<")]
    return name + ",".join(kept)


def next_minor(version: str) -> str:
    """`4.1.0` -> `4.2`, `1.0.53` -> `1.1`, `0.46.1` -> `0.47`: the bound above the newest minor tested."""
    major, minor = ([int(re.match(r"\d+", part)[0]) for part in version.split(".")[:2]] + [0])[:2]
    return f"{major}.{minor + 1}"


def raise_bounds(text: str, pins: dict[str, str], wanted: list[str]) -> str:
    """pyproject.toml with each requirement's `<X` bound moved to just above its locked minor."""
    for requirement in wanted:
        version = pins.get(name_of(requirement))
        if version and re.search(r"<[\d.]+", requirement):
            moved = re.sub(r"<[\d.]+", f"<{next_minor(version)}", requirement, count=1)
            text = text.replace(f'"{requirement}"', f'"{moved}"')
    return text


def venv(path: Path) -> Path:
    shutil.rmtree(path, ignore_errors=True)
    subprocess.run([sys.executable, "-m", "venv", str(path)], check=True)
    return path / "bin"


def run(*command: str | Path, **kwargs) -> None:
    print("+", " ".join(map(str, command)), flush=True)
    subprocess.run([str(part) for part in command], check=True, cwd=ROOT, **kwargs)


def main() -> int:
    pyproject = ROOT / "pyproject.toml"
    project = tomllib.loads(pyproject.read_text())["project"]
    wanted, extras = requirements(project), list(project.get("optional-dependencies", {}))
    torch = torch_pin()
    before = locked(LOCK.read_text()) if LOCK.is_file() else {}

    tools = venv(LOCK_VENV)
    run(tools / "pip", "install", "-q", PIP_TOOLS)
    compile_ = [tools / "pip-compile", "-q", "--upgrade", "--strip-extras", "--no-emit-index-url",
                "--no-emit-find-links", "--unsafe-package", "torch"]  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        # First the newest releases, bounds lifted; then the lock itself from pyproject with its caps raised to
        # them, so the lock's annotations name pyproject.toml and its header this command.
        newest, torch_file = Path(tmp) / "newest.txt", Path(tmp) / "torch.txt"
        (Path(tmp) / "unbounded.in").write_text("".join(f"{unbounded(r, torch)}\n" for r in wanted))
        run(*compile_, "--output-file", newest, Path(tmp) / "unbounded.in")
        pyproject.write_text(raise_bounds(pyproject.read_text(), locked(newest.read_text()), wanted))
        torch_file.write_text(f"torch=={torch}\n")
        run(*compile_, *(f"--extra={name}" for name in extras), "--constraint", torch_file,
            "--output-file", LOCK.relative_to(ROOT), pyproject.relative_to(ROOT),
            env={**os.environ, "CUSTOM_COMPILE_COMMAND": COMMAND})  # fmt: skip
    after = locked(LOCK.read_text())
    for name in sorted(before.keys() | after.keys()):
        if before.get(name) != after.get(name):
            print(f"refresh: {name} {before.get(name, '-')} -> {after.get(name, '-')}")

    bin_ = venv(TEST_VENV)
    environment = {**os.environ, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl", "PATH": f"{bin_}:{os.environ['PATH']}"}
    try:
        run(bin_ / "pip", "install", "-q", f"torch=={torch}", env=environment)
        run(bin_ / "pip", "install", "-q", "-c", LOCK, "-e", f".[{','.join(extras)}]", env=environment)
        run(bin_ / "python", "requirements/check.py", env=environment, stdout=subprocess.DEVNULL)
        run(bin_ / "ruff", "check", ".", env=environment)
        run(bin_ / "ruff", "format", "--check", ".", env=environment)
        run(bin_ / "python", "-m", "pytest", env=environment)
    except subprocess.CalledProcessError as error:
        undo = "git checkout pyproject.toml requirements/"
        print(f"refresh: the checks failed on the refreshed set (exit {error.returncode}): fix the code against "
              f"the new releases, or undo with `{undo}`", file=sys.stderr)  # fmt: skip
        return 1
    print("refresh: the suite passed on the refreshed set: commit pyproject.toml and requirements/constraints.txt")
    return 0


if __name__ == "__main__":
    sys.exit(main())
