"""Human teleoperation: drive a task's robot from a browser page and record the episodes as Minari datasets."""
