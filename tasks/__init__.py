"""Manipulation tasks from pixels: workspaces (Jaco), task definitions and variants, scripted experts.

`make("jaco/lift", seed=0, distractors=2)` returns a gymnasium env; `names()` lists the tasks; every task
is also a gymnasium id (`gymnasium.make("trail/JacoLift-v0")`) once `register()` below has run.
"""

from trail.tasks.experts import scripted_expert
from trail.tasks.registry import TaskError, gym_id, make, names, register

register()

__all__ = ["TaskError", "gym_id", "make", "names", "register", "scripted_expert"]
