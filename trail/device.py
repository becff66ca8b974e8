"""Choosing the torch device from config."""

from __future__ import annotations

import torch


def resolve_device(name: str) -> torch.device:
    """``auto`` -> CUDA when available, else CPU; any other name is a torch device string."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError:
        raise ValueError(f"device {name!r}: expected 'auto', 'cpu', 'cuda' or 'cuda:N'") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {name!r}: CUDA is not available on this machine (use 'auto' or 'cpu')")
    return device


def precision_dtype(name: str, device: torch.device) -> torch.dtype | None:
    """The autocast dtype `learner.precision` names on ``device``; None: float32 throughout."""
    if name == "float32":
        return None
    if name == "bfloat16":
        return torch.bfloat16
    if device.type == "cuda" and torch.cuda.is_bf16_supported():  # auto
        return torch.bfloat16
    return None


def autocast(device: torch.device, dtype: torch.dtype | None) -> torch.autocast:
    """Mixed precision for network passes in ``dtype`` on ``device`` (a no-op context for None)."""
    return torch.autocast(device.type, dtype=dtype or torch.float32, enabled=dtype is not None)
