"""Device selection: CUDA when present, CPU otherwise; everything works on CPU."""

from __future__ import annotations

import torch

from hddpg.errors import ConfigError


def select_device(device: str | torch.device | None = None) -> torch.device:
    """``None`` picks ``cuda`` when available, else ``cpu``; a named device must exist."""
    if device is None:
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as e:
        raise ConfigError(f"device: {device!r} is not a torch device ({e})") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device: {device!r} requested but CUDA is not available")
    return dev
