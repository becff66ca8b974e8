"""CI runs the README's own set-up commands, byte for byte, and the suite stands on the extras those install."""

from __future__ import annotations

import ast
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.extras import INSTALL

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
_SPEC = importlib.util.spec_from_file_location("readme_commands", ROOT / ".ci" / "readme_commands.py")
readme_commands = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(readme_commands)


def setup_blocks() -> list[str]:
    """The bodies of the bash code blocks of the README's "Set up" section, as a reader sees them."""
    section = README.split("\n## Set up\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^```bash\n(.*?)\n```$", section, re.M | re.S)


def test_the_marked_commands_are_the_set_up_sections_two_code_blocks():
    found = readme_commands.commands(README)
    assert list(found) == ["main", "test"]
    assert list(found.values()) == setup_blocks()
    assert found["main"].endswith("&& trail-launch") and found["test"].endswith("&& python -m pytest")


def test_ci_runs_the_readme_commands_byte_for_byte_before_anything_else():
    # The same function of .ci/run that runs them prints them instead, and stops before CI's own steps.
    printed = subprocess.run(["bash", str(ROOT / ".ci" / "run")], capture_output=True, text=True, timeout=60,
                             env={**os.environ, "CI_PRINT_README_COMMANDS": "1"}, check=True)  # fmt: skip
    assert printed.stdout == "".join(f"{block}\n" for block in setup_blocks())
    assert printed.stderr == ""
    script = (ROOT / ".ci" / "run").read_text()
    # Nothing is installed before them: their calls come before the first install of CI's own.
    first_own = min(script.index(word) for word in ("pip install", "apt-get install", "python3 -m venv"))
    assert script.index("readme_command main\n") < script.index("readme_command test\n") < first_own
    assert 'bash -c "$command"' in script


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("<!-- readme-command: main -->\n```bash\necho a && echo b\n```\n", {"main": "echo a && echo b"}),
        ("intro\n<!-- readme-command: x -->\n```\nline 1\nline 2\n```\n```bash\nnot marked\n```\n",
         {"x": "line 1\nline 2"}),
        ("```bash\nunmarked\n```\n", {}),
    ],
)  # fmt: skip
def test_a_marker_takes_exactly_the_code_block_below_it(text, expected):
    assert readme_commands.commands(text) == expected


def test_a_command_marked_twice_is_an_error():
    with pytest.raises(ValueError, match="'main' twice"):
        readme_commands.commands("<!-- readme-command: main -->\n```\na\n```\n" * 2)


def test_an_unknown_command_name_exits_2_naming_those_there_are():
    result = subprocess.run([sys.executable, str(ROOT / ".ci" / "readme_commands.py"), "deploy"],
                            capture_output=True, text=True, timeout=30)  # fmt: skip
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr == "readme_commands: no command 'deploy' in README.md: expected one of main, test\n"


def _imported_modules(path: Path, root: Path = ROOT) -> list[str]:
    """The dotted names a test file imports from, relative imports resolved against its package under `root`."""
    package = ".".join(path.relative_to(root).with_suffix("").parts[:-1])
    names = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = package.rsplit(".", node.level - 1)[0] if node.level else ""
            names.append(".".join(part for part in (base, node.module or "") if part))
        elif isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
    return names


def test_no_test_module_imports_from_another_test_module():
    # A test module can skip at import (a missing extra), and so would every module importing from it: shared
    # helpers live in modules without tests (tests/extras.py, tests/launch/runs.py, ...).
    offending = [
        f"{path.relative_to(ROOT)} imports {name}"
        for path in sorted((ROOT / "tests").rglob("*.py"))
        for name in _imported_modules(path)
        if name.startswith("tests.") and name.rsplit(".", 1)[-1].startswith("test_")
    ]
    assert offending == []


def test_the_import_check_resolves_relative_imports(tmp_path):
    sample = tmp_path / "tests" / "replay" / "test_sample.py"
    sample.parent.mkdir(parents=True)
    sample.write_text("from .test_sampler import episode\nfrom ..learner import setups\nimport tests.extras\n")
    assert _imported_modules(sample, tmp_path) == ["tests.replay.test_sampler", "tests.learner", "tests.extras"]


def test_without_the_optional_extras_the_suite_collects_and_each_skip_names_its_install_command():
    # As the README's test command leaves things: no ray, no pyspacemouse (whatever this environment has).
    probe = (
        "import sys\n"
        "for name in ('ray', 'pyspacemouse', 'easyhid'):\n"
        "    sys.modules[name] = None\n"
        "import pytest\n"
        "sys.exit(pytest.main(['--collect-only', '-q', '-rs', '-p', 'no:cacheprovider']))\n"
    )
    result = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "error" not in result.stdout.splitlines()[-1]
    skips = [line for line in result.stdout.splitlines() if line.startswith("SKIPPED")]
    assert skips, "the Ray tests skip without ray"
    for line in skips:
        assert any(command in line for command in INSTALL.values()), line


def test_ci_runs_the_slow_fault_tests_and_ends_by_checking_no_tracked_file_changed():
    script = (ROOT / ".ci" / "run").read_text()
    assert "tests/launch/test_faults.py tests/launch/test_ray_two_nodes.py" in script
    steps = [line for line in script.splitlines() if line and not line.startswith((" ", "#", "fi", "if"))]
    assert steps[-1] == "changed=$(git status --porcelain --untracked-files=no)", steps[-3:]
    assert "TRAIL_WRITE_DOCS" not in script  # CI never refreshes the committed screenshot
