"""Acting weights as named float32 arrays: what the protocol's weights message carries.

``export_weights`` turns a module's parameters into ``{name: float32 ndarray}``;
``load_weights`` is its inverse and checks everything before copying anything, so a bad
message never leaves a policy half-updated.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch
from torch import nn

from hddpg.errors import HddpgError


class WeightsError(HddpgError, ValueError):
    """Named arrays do not match a network: missing/extra names, wrong shape/dtype, NaN."""


def export_weights(module: nn.Module) -> dict[str, np.ndarray]:
    """Every entry of ``module.state_dict()`` as a C-contiguous float32 numpy array."""
    return {
        name: np.ascontiguousarray(t.detach().to("cpu", torch.float32).numpy())
        for name, t in module.state_dict().items()
    }


def load_weights(module: nn.Module, arrays: Mapping[str, np.ndarray]) -> None:
    """Copy ``arrays`` into ``module``; raise ``WeightsError`` (module untouched) unless the
    names are exactly the module's, each array float32 of the right shape and finite."""
    if not isinstance(arrays, Mapping):
        raise WeightsError(f"weights: expected a mapping of arrays, got {type(arrays).__name__}")
    state = module.state_dict()
    missing = sorted(set(state) - set(arrays))
    extra = sorted(set(arrays) - set(state))
    if missing or extra:
        parts = []
        if missing:
            parts.append(f"missing {missing[:5]}")
        if extra:
            parts.append(f"unexpected {extra[:5]}")
        raise WeightsError("weights: " + "; ".join(parts))
    checked: dict[str, np.ndarray] = {}
    for name, target in state.items():
        arr = arrays[name]
        if not isinstance(arr, np.ndarray):
            raise WeightsError(f"weights.{name}: expected a numpy array, got {type(arr).__name__}")
        if arr.dtype != np.float32:
            raise WeightsError(f"weights.{name}: expected float32, got {arr.dtype}")
        if tuple(arr.shape) != tuple(target.shape):
            raise WeightsError(
                f"weights.{name}: expected shape {tuple(target.shape)}, got {tuple(arr.shape)}"
            )
        if not np.all(np.isfinite(arr)):
            raise WeightsError(f"weights.{name}: contains NaN or infinity")
        checked[name] = arr
    with torch.no_grad():
        for name, target in state.items():
            target.copy_(torch.from_numpy(checked[name]))
