"""Actor processes, exploration and actor early stopping (installed as ``trail.actors``)."""
