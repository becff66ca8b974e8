"""Console entry points (trail-launch, trail-demos, ...)."""
