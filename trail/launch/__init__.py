"""Backends that run a TRAIL job: `local` (processes + shared memory on one machine) and `ray` (a cluster)."""

import os

# The environment of a private local Ray (`trail-launch --backend ray` without --address). Ray reads these when
# it is imported, so they are set before the first `import ray` (`use_local_ray_environment`):
# token authentication (ray.init generates the run's token), and one-machine mode, in which Ray binds every
# server to 127.0.0.1 instead of resolving "localhost" to the machine's routable address
# (tests/launch/test_ray.py checks the listening sockets).
LOCAL_RAY_ENV = {"RAY_AUTH_MODE": "token", "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}


def use_local_ray_environment() -> None:
    """Set `LOCAL_RAY_ENV` in this process (and so in the Ray processes it starts); call before importing ray."""
    os.environ.update(LOCAL_RAY_ENV)
