"""Network health: what the networks do, measured on a fixed probe set of replay states.

A loop that runs is not a loop that learns: h-DDPG's four skills reached 1.0 while its
shared conv and meta critic were dead (docs/REPRODUCTION.md). These measurements make
that visible in every run:

- ``alive``: the fraction of a ReLU layer's units (channels of a conv, neurons of an FC
  layer) positive for at least one probe state (at any position) — a unit that is never
  positive passes no gradient and is dead;
- ``active``: the mean fraction of unit activations that are positive;
- the spread of a critic's Q-values across probe states, and of its advantages
  Q(s, g) − mean_g' Q(s, g') (what decides the greedy choice);
- the histogram of greedy choices over the probe states.

``ReluProbe`` hooks the modules whose outputs go through a ReLU and reduces each output
inside the hook (the ReLU then runs in place on the same tensor: > 0 before and after
agree), so nothing large is kept.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import torch
from torch import nn

from agents.common.health_report import BLIND_BELOW, DEAD_BELOW, summary, warnings

__all__ = ["BLIND_BELOW", "DEAD_BELOW", "summary", "warnings"]


@dataclass
class LayerActivity:
    units: int
    alive: float
    active: float


def layer_activity(pre_activation: torch.Tensor) -> LayerActivity:
    """Activity of one ReLU layer from its input (B, C) or (B, C, H, W) over the probe set."""
    positive = pre_activation.detach() > 0
    per_unit = positive.transpose(0, 1).reshape(positive.shape[1], -1)
    return LayerActivity(
        units=int(per_unit.shape[0]),
        alive=float(per_unit.any(dim=1).float().mean()),
        active=float(positive.float().mean()),
    )


class ReluProbe:
    """Context manager: hooks ``modules`` (name → module whose output a ReLU follows) and
    collects each one's ``LayerActivity`` during the forward passes inside it."""

    def __init__(self, modules: Mapping[str, nn.Module]) -> None:
        self.modules = dict(modules)
        self.layers: dict[str, LayerActivity] = {}
        self._handles: list[torch.utils.hooks.RemovableHandle] = []

    def record(self, name: str, pre_activation: torch.Tensor) -> None:
        """Record a layer computed outside a module call (e.g. with split weights)."""
        self.layers[name] = layer_activity(pre_activation)

    def __enter__(self) -> ReluProbe:
        for name, module in self.modules.items():
            self._handles.append(module.register_forward_hook(self._hook(name)))
        return self

    def _hook(self, name: str) -> Callable[[nn.Module, object, torch.Tensor], None]:
        def hook(_module: nn.Module, _inputs: object, output: torch.Tensor) -> None:
            self.record(name, output)

        return hook

    def __exit__(self, *_exc: object) -> None:
        for h in self._handles:
            h.remove()
        self._handles.clear()


@dataclass
class QHealth:
    spread: float
    advantage_spread: float
    choices: list[float] = field(default_factory=list)


def q_health(q: torch.Tensor) -> QHealth:
    """Q-values (N probe states, G choices): their spread across states and greedy choices.

    ``spread`` is mean_g std_s Q(s, g); ``advantage_spread`` the same of Q(s, g) − mean_g'
    Q(s, g'), which is 0 when the state only shifts every Q alike (choices then depend on
    the output biases alone); ``choices`` the fraction of states whose greedy choice is g.
    """
    q = q.detach().float()
    adv = q - q.mean(dim=1, keepdim=True)
    counts = torch.bincount(q.argmax(dim=1), minlength=q.shape[1]).float()
    return QHealth(
        spread=float(q.std(dim=0).mean()) if q.shape[0] > 1 else 0.0,
        advantage_spread=float(adv.std(dim=0).mean()) if q.shape[0] > 1 else 0.0,
        choices=(counts / q.shape[0]).tolist(),
    )


def flat_health(
    layers: Mapping[str, LayerActivity],
    q: Mapping[str, QHealth],
    norms: Mapping[str, Mapping[str, float]],
) -> dict[str, float]:
    """One flat ``{name: value}`` dict (the learner's metrics gauges and health.jsonl rows)."""
    out: dict[str, float] = {}
    for name, a in layers.items():
        out[f"alive.{name}"] = a.alive
        out[f"active.{name}"] = a.active
    for name, h in q.items():
        out[f"{name}.q_spread"] = h.spread
        out[f"{name}.advantage_spread"] = h.advantage_spread
        for g, c in enumerate(h.choices):
            out[f"{name}.choice_{g}"] = c
    for owner, values in norms.items():
        for k, v in values.items():
            out[f"{owner}.{k}"] = v
    return out
