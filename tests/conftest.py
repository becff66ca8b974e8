"""Suite-wide settings: torch.compile off (a cold inductor compile costs ~50 s a learner on 2 cores).

Learners built here, and the `trail-launch` processes the tests start (they inherit the environment), run
eagerly; the tests of the compiled path (tests/learner/test_compiled.py, the plain `trail-launch` run)
turn it back on for themselves.
"""

from __future__ import annotations

import os

os.environ["TORCH_COMPILE_DISABLE"] = "1"

import torch._dynamo.config

torch._dynamo.config.disable = True  # in case dynamo's config was imported before the variable was set
