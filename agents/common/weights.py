"""Acting weights as named float32 arrays: what the protocol's weights message carries.

``export_weights`` turns a module's parameters into ``{name: float32 ndarray}``;
``load_weights`` is its inverse and checks everything before copying anything, so a bad
message never leaves a policy half-updated. ``weights_misfit`` is the fit part of that
check (names and shapes) on its own: the weights inbox judges a received message by it
on arrival, and then loads it with ``checked=True`` (its values are float32 and finite
by the codec's check), so a message is held to the network once.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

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


def network_shapes(module: nn.Module) -> dict[str, tuple[int, ...]]:
    """The name and shape of every array ``load_weights`` takes for ``module``."""
    return {name: tuple(t.shape) for name, t in module.state_dict().items()}


def weights_misfit(shapes: Mapping[str, tuple[int, ...]], arrays: Mapping[str, Any]) -> str:
    """What keeps ``arrays`` from fitting a network of ``shapes`` ('' when they fit): names
    missing or unexpected, else the first array of another shape."""
    missing = sorted(set(shapes) - set(arrays))
    extra = sorted(set(arrays) - set(shapes))
    if missing or extra:
        parts = []
        if missing:
            parts.append(f"missing {missing[:5]}")
        if extra:
            parts.append(f"unexpected {extra[:5]}")
        return "weights: " + "; ".join(parts)
    for name, shape in shapes.items():
        got = tuple(np.shape(arrays[name]))
        if got != tuple(shape):
            return f"weights.{name}: expected shape {tuple(shape)}, got {got}"
    return ""


def load_weights(
    module: nn.Module, arrays: Mapping[str, np.ndarray], *, checked: bool = False
) -> None:
    """Copy ``arrays`` into ``module``; raise ``WeightsError`` (module untouched) unless the
    names are exactly the module's, each array float32 of the right shape and finite.

    ``checked``: the caller has held them to all of that already (the weights inbox: the
    fit by ``weights_misfit`` on arrival, the values by the codec), so they are copied
    without a second look."""
    if not isinstance(arrays, Mapping):
        raise WeightsError(f"weights: expected a mapping of arrays, got {type(arrays).__name__}")
    state = module.state_dict()
    if not checked:
        misfit = weights_misfit({name: tuple(t.shape) for name, t in state.items()}, arrays)
        if misfit:
            raise WeightsError(misfit)
        for name in state:
            arr = arrays[name]
            if not isinstance(arr, np.ndarray):
                got = type(arr).__name__
                raise WeightsError(f"weights.{name}: expected a numpy array, got {got}")
            if arr.dtype != np.float32:
                raise WeightsError(f"weights.{name}: expected float32, got {arr.dtype}")
            if not np.all(np.isfinite(arr)):
                raise WeightsError(f"weights.{name}: contains NaN or infinity")
    with torch.no_grad():
        for name, target in state.items():
            target.copy_(torch.from_numpy(arrays[name]))
