"""Annealing schedules shared by the algorithms."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def linear_anneal(t: float, start: float, end: float, duration: float) -> float:
    """``start`` at t = 0, linearly to ``end`` at t = ``duration``, then held at ``end``."""
    if duration <= 0:
        return float(end)
    frac = min(max(t / duration, 0.0), 1.0)
    return float(start + (end - start) * frac)


def performance_annealed(
    performance: Sequence[float] | np.ndarray, initial: float, minimum: float
) -> np.ndarray:
    """max{minimum, (1 − p_g)·initial} per actor — the form of thesis eq 5.3.

    ``p_g`` is actor g's latest test score, clipped to [0, 1] (an average reward per
    action can dip below 0 through punishments; that must not raise the value above
    ``initial``).
    """
    p = np.clip(np.asarray(performance, dtype=np.float64), 0.0, 1.0)
    return np.maximum(minimum, (1.0 - p) * initial)
