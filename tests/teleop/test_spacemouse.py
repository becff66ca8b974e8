"""The SpaceMouse command source: device states become commands; no package or device is a one-line error."""

from __future__ import annotations

import sys
import time
from types import SimpleNamespace

from trail.cli.teleop import main
from trail.teleop.commands import Command
from trail.teleop.spacemouse import SpaceMouse


class RecordedDevice:
    """Plays back device states as pyspacemouse's `read()` returns them, then repeats the last one."""

    def __init__(self, states: list[SimpleNamespace]):
        self.states, self.closed = list(states), False

    def read(self) -> SimpleNamespace:
        return self.states.pop(0) if len(self.states) > 1 else self.states[0]

    def close(self) -> None:
        self.closed = True


def _state(x=0.0, y=0.0, z=0.0, yaw=0.0, buttons=(0, 0)) -> SimpleNamespace:
    return SimpleNamespace(x=x, y=y, z=z, roll=0.3, pitch=-0.3, yaw=yaw, buttons=list(buttons))


def test_states_become_commands_with_a_dead_zone_and_a_grip_toggled_by_a_press():
    mouse = SpaceMouse.__new__(SpaceMouse)  # the mapping alone, without the reading thread
    mouse._grip, mouse._buttons = 0.0, []
    assert mouse.to_command(_state(x=0.05, y=-0.5, z=0.9, yaw=-0.08)) == Command(y=-0.5, z=0.9)
    assert mouse.to_command(_state(buttons=(1, 0))).grip == 1.0  # pressed: closes
    assert mouse.to_command(_state(buttons=(1, 0))).grip == 1.0  # still held: no new toggle
    assert mouse.to_command(_state(buttons=(0, 0))).grip == 1.0
    assert mouse.to_command(_state(x=-1.0, buttons=(0, 1))) == Command(x=-1.0, grip=0.0)  # the other button opens


def test_the_reading_thread_keeps_the_latest_command_and_closes_the_device():
    device = RecordedDevice([_state(), _state(z=0.7, yaw=0.4)])
    mouse = SpaceMouse(device)
    deadline = time.monotonic() + 120  # a hang guard
    while mouse.command() != Command(z=0.7, yaw=0.4):
        assert time.monotonic() < deadline
        time.sleep(0.01)
    mouse.close()
    assert device.closed and not mouse._thread.is_alive()


def test_without_the_package_spacemouse_is_a_one_line_usage_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "pyspacemouse", None)  # import fails, as where it is not installed
    assert main(["--task", "jaco/lift", "--out", str(tmp_path), "--spacemouse"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("trail-teleop: error: --spacemouse: needs pyspacemouse") and not any(tmp_path.iterdir())
