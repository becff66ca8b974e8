"""Shared prioritized replay with demonstrations and constraining sets (installed as ``trail.replay``)."""
