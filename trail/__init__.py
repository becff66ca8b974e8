"""TRAIL: Task-Relevant Adversarial Imitation Learning from pixels (Zołna, Reed et al.)."""

import os as _os

# Headless machines (clusters, CI) have no display for GLFW: render MuJoCo offscreen with EGL unless the user
# chose a backend. MuJoCo reads this when it is first imported, so it is set before anything imports it.
if "DISPLAY" not in _os.environ:
    _os.environ.setdefault("MUJOCO_GL", "egl")
    _os.environ.setdefault("PYOPENGL_PLATFORM", _os.environ["MUJOCO_GL"])

from trail.cpython import serialize_ast_parse as _serialize_ast_parse

_serialize_ast_parse()  # before any role starts a thread that parses

__version__ = "0.1.0"
