"""Config validation shared by the algorithm configs: one-line ``ConfigError`` naming the key."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from hddpg.errors import ConfigError


def require(ok: bool, key: str, expected: str, got: Any) -> None:
    if not ok:
        raise ConfigError(f"{key}: expected {expected}, got {got!r}")


def positive(cfg: Any, *names: str) -> None:
    for n in names:
        v = getattr(cfg, n)
        require(isinstance(v, int | float) and math.isfinite(v) and v > 0, _key(cfg, n), "> 0", v)


def non_negative(cfg: Any, *names: str) -> None:
    for n in names:
        v = getattr(cfg, n)
        require(isinstance(v, int | float) and math.isfinite(v) and v >= 0, _key(cfg, n), ">= 0", v)


def unit_interval(cfg: Any, *names: str) -> None:
    for n in names:
        v = getattr(cfg, n)
        require(0.0 <= v <= 1.0, _key(cfg, n), "a value in [0, 1]", v)


def layer_sizes(cfg: Any, *names: str) -> None:
    for n in names:
        v: Sequence[int] = getattr(cfg, n)
        require(len(v) >= 1 and all(x >= 1 for x in v), _key(cfg, n), "positive layer sizes", v)


def action_layer(cfg: Any, layer: str, hidden: str) -> None:
    """``layer`` indexes a hidden layer of ``hidden`` (where the critic's action enters)."""
    n = len(getattr(cfg, hidden))
    v = getattr(cfg, layer)
    require(0 <= v < n, _key(cfg, layer), f"an index into {hidden} (0..{n - 1})", v)


def _key(cfg: Any, name: str) -> str:
    return f"{type(cfg).__name__}.{name}"
