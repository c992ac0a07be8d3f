"""Device selection: CUDA when present, CPU otherwise; everything works on CPU."""

from __future__ import annotations

import os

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


def configure_cpu(threads: int | None = None) -> None:
    """Set torch's intra-op threads (``None`` or 0: leave torch's) and flush subnormal
    floats to zero.

    Why the flush: on x86 a multiply that meets a subnormal (|x| < 1.2e-38) takes a slow
    microcode path. Trained on camera frames whose large flat regions give tiny
    gradients, DDPG's conv backward filled with them: its learner fell from 33 to 2.4
    updates/s within 300 updates on flat images (and to 5/s in `hddpg up`), while the
    same learner with flush-to-zero stayed at 20-33/s (`bench/denormals.py`). Values that
    small change no result.
    """
    if threads:
        torch.set_num_threads(threads)
    torch.set_flush_denormal(True)


def flushes_subnormals() -> bool:
    """Whether this thread flushes subnormal floats to zero now — measured (a float32
    product of 1e-40 comes out 0), not remembered, so a process that skipped
    ``configure_cpu`` says so."""
    tiny = torch.full((1,), 1e-30, dtype=torch.float32) * 1e-10
    return bool(tiny.item() == 0.0)


def cpu_settings() -> str:
    """The line every service logs at its start: its torch threads and the flush."""
    flush = (
        "subnormals flushed to zero"
        if flushes_subnormals()
        else "subnormals NOT flushed to zero (configure_cpu was not called)"
    )
    return f"torch threads {torch.get_num_threads()}, {flush}"


def overlaps_branches(setting: bool | None = None) -> bool:
    """Whether a learner runs its update's branches side by side (``Branches``): the
    ``[learner] overlap_branches`` setting, or by default when torch runs one intra-op
    thread on a machine of two or more cores (a second busy torch pool would fight it)."""
    if setting is not None:
        return setting
    return torch.get_num_threads() == 1 and (os.cpu_count() or 1) >= 2
