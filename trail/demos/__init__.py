"""Demonstrations: recording episodes, the Minari store, loading, merging, replays and the episode checks."""
