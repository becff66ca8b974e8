"""pyproject's package list: a wheel (the Docker image's `pip install ./`) holds every package in the tree."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _listed() -> tuple[set[str], dict[str, str]]:
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    return set(setuptools["packages"]), setuptools["package-dir"]


def _folder(package: str, package_dir: dict[str, str]) -> Path:
    """Where setuptools looks for `package`: its longest mapped prefix's folder, then the rest as folders."""
    parts = package.split(".")
    for cut in range(len(parts), 0, -1):
        prefix = ".".join(parts[:cut])
        if prefix in package_dir:
            return ROOT / package_dir[prefix] / Path(*parts[cut:])
    return ROOT / Path(*parts)


def test_every_package_folder_is_listed_and_every_listed_package_exists() -> None:
    listed, package_dir = _listed()
    found = set()
    for name, folder in package_dir.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            relative = init.parent.relative_to(ROOT / folder)
            found.add(".".join([name, *relative.parts]))
    assert found - listed == set(), "packages in the tree that a wheel would leave out"
    for package in listed:
        assert (_folder(package, package_dir) / "__init__.py").is_file(), f"{package} has no __init__.py"


def test_a_python_folder_under_a_package_is_a_package() -> None:
    """A folder of modules without __init__.py would import in a checkout (a namespace package) but ship in
    no wheel, whatever the list says."""
    _, package_dir = _listed()
    for folder in {ROOT / f for f in package_dir.values()}:
        for module in folder.rglob("*.py"):
            if "__pycache__" not in module.parts:
                assert (module.parent / "__init__.py").is_file(), f"{module.parent} holds modules but no __init__.py"
