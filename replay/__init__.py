"""Shared prioritized replay with demonstrations and constraining sets (installed as ``trail.replay``).

Episode-structured storage in shared memory (`storage`), the sampler's per-table index with priorities
(`index`, `sum_tree`), mixed batches with N-step targets and constraining sets (`sampler`), the
`ReplayClient` Protocol with its local backend (`client`) and atomic checkpoints (`checkpoint`).
"""

from trail.replay.checkpoint import ReplayCheckpointError, load_replay, save_replay
from trail.replay.client import LocalReplay, ReplayClient, ReplayHandle, episode_chunks
from trail.replay.sampler import ReplayError, ReplaySampler, SampledBatch, SampleKeys
from trail.replay.storage import Chunk, EpisodeStorage
from trail.replay.sum_tree import SumTree

__all__ = [
    "Chunk", "EpisodeStorage", "LocalReplay", "ReplayCheckpointError", "ReplayClient", "ReplayError",
    "ReplayHandle", "ReplaySampler", "SampleKeys", "SampledBatch", "SumTree", "episode_chunks", "load_replay",
    "save_replay",
]  # fmt: skip
