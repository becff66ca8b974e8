"""A 3Dconnexion SpaceMouse as a command source, read on its own thread (the optional `pyspacemouse` package).

Its x, y and z push move the tool, its twist turns the hand, and either button toggles the grip. Written
against pyspacemouse 2.1's `open()`/`read()` API; it has not been run with a device here.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from trail.teleop.commands import Command

DEADZONE = 0.1  # a resting SpaceMouse reads a few percent off zero
POLL_SECONDS = 0.005


class SpaceMouse:
    """The latest command from a SpaceMouse; `open` raises ValueError (a one-line reason) if there is none."""

    def __init__(self, device: Any):
        self.device = device
        self._command = Command()
        self._grip = 0.0
        self._buttons: list[int] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, name="spacemouse", daemon=True)
        self._thread.start()

    @classmethod
    def open(cls) -> SpaceMouse:
        try:
            import pyspacemouse
        except ImportError:
            message = "--spacemouse: needs pyspacemouse (pip install -e '.[spacemouse]') and libhidapi"
            raise ValueError(message) from None
        try:  # x right, y forward, z up, as the commands are
            device = pyspacemouse.open(axis_convention=pyspacemouse.AxisConvention.HID_Z_UP)
        except Exception as error:  # no hidapi, no device, no permission: the package raises plain errors
            raise ValueError(f"--spacemouse: cannot open a SpaceMouse: {error}") from None
        if not device:
            raise ValueError("--spacemouse: no SpaceMouse found (is it plugged in, and is /dev/hidraw* readable?)")
        return cls(device)

    def command(self) -> Command:
        return self._command

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        close = getattr(self.device, "close", None)
        if close is not None:
            close()

    def _read(self) -> None:
        while not self._stop.is_set():
            state = self.device.read()
            if state is not None:
                self._command = self.to_command(state)
            time.sleep(POLL_SECONDS)

    def to_command(self, state: Any) -> Command:
        """A device state (x, y, z, yaw in [-1, 1], buttons) as a command; a button press toggles the grip."""
        buttons = list(getattr(state, "buttons", None) or getattr(state, "button", None) or [])
        if any(now and not before for now, before in zip(buttons, self._buttons + [0] * len(buttons), strict=False)):
            self._grip = 0.0 if self._grip > 0.5 else 1.0
        self._buttons = buttons
        dead = lambda v: 0.0 if abs(v) < DEADZONE else float(v)  # noqa: E731
        return Command(dead(state.x), dead(state.y), dead(state.z), dead(state.yaw), self._grip)
