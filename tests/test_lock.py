"""The dependency lock: it agrees with pyproject's ranges, the drift check catches drift, the refresh's arithmetic."""

from __future__ import annotations

import importlib.util
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "requirements" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # refresh.py imports check by name, as it does when run from requirements/
    spec.loader.exec_module(module)
    return module


check, refresh = _script("check"), _script("refresh")
PINS = check.locked((ROOT / "requirements" / "constraints.txt").read_text())


@pytest.mark.parametrize("text", refresh.requirements(PROJECT))
def test_every_requirement_is_locked_inside_its_capped_range(text: str) -> None:
    requirement = Requirement(text)
    if requirement.name == "torch":  # installed first by its own pin, the one .ci/run uses
        assert requirement.specifier.contains(refresh.torch_pin())
        return
    assert any(s.operator in ("<", "==") for s in requirement.specifier), f"{text}: no upper bound"
    assert requirement.specifier.contains(PINS[check.canonical(requirement.name)]), (text, PINS.get(requirement.name))


def test_the_lock_pins_exact_versions_and_leaves_torch_to_its_own_install() -> None:
    assert len(PINS) > 50 and "torch" not in PINS and "trail" not in PINS
    assert PINS["mujoco"] == PINS["mujoco-core"]  # MuJoCo's split packages move together
    assert not [line for line in (ROOT / "requirements" / "constraints.txt").read_text().splitlines()
                if line and not line.startswith((" ", "#")) and "==" not in line]  # fmt: skip


def test_the_drift_check_names_every_package_off_the_lock() -> None:
    pins = {"numpy": "2.4.6", "mujoco": "4.1.0"}
    have = {"numpy": "2.4.6", "mujoco": "4.1.1", "six": "1.17.0", "pip": "26.3.1", "trail": "0.1.0",
            "torch": "2.13.0+cpu"}  # fmt: skip
    assert check.mismatches(have, pins) == [
        "mujoco==4.1.1 is installed, constraints.txt pins 4.1.0",
        "six==1.17.0 is installed but not in constraints.txt",
    ]
    assert check.mismatches({"numpy": "2.4.6"}, pins) == []
    assert check.locked("Jinja2==3.1.6\n    # via torch\ntyping_extensions==4.16.0 ; python_version < '4'\n") == {
        "jinja2": "3.1.6", "typing-extensions": "4.16.0"}  # fmt: skip


@pytest.mark.parametrize(
    ("text", "expected"),
    [("mujoco>=3.1,<4.2", "mujoco>=3.1"), ("pillow<13.1", "pillow"), ("ray[default]==2.60.0", "ray[default]==2.60.0"),
     ("minari[hdf5]>=0.5,<0.6", "minari[hdf5]>=0.5"), ("torch>=2.3,<2.14", "torch==2.13.0")],
)  # fmt: skip
def test_refresh_lifts_upper_bounds_keeps_pins_and_holds_torch(text: str, expected: str) -> None:
    assert refresh.unbounded(text, "2.13.0") == expected


def test_refresh_caps_each_range_just_above_the_newest_locked_minor() -> None:
    assert [refresh.next_minor(v) for v in ("4.1.0", "1.0.53", "0.46.1", "5.1.0.95", "2")] == [
        "4.2", "1.1", "0.47", "5.2", "2.1"]  # fmt: skip
    text = 'deps = ["mujoco>=3.1,<4.2", "pillow<13.1", "ray[default]==2.60.0"]'
    wanted = ["mujoco>=3.1,<4.2", "pillow<13.1", "ray[default]==2.60.0"]
    raised = refresh.raise_bounds(text, {"mujoco": "4.3.0", "pillow": "13.0.2", "ray": "2.61.0"}, wanted)
    assert raised == 'deps = ["mujoco>=3.1,<4.4", "pillow<13.1", "ray[default]==2.60.0"]'
