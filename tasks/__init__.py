"""MuJoCo manipulation workspaces, tasks and scripted experts (installed as ``trail.tasks``)."""
