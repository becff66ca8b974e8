"""TRAIL: Task-Relevant Adversarial Imitation Learning from pixels (Zołna, Reed et al.)."""

__version__ = "0.1.0"
