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
- the histogram of greedy choices over the probe states;
- the fraction of an actor's tanh outputs pinned at the action bound.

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
from agents.common.layers import ActionCritic, ConvStack, MlpConv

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
    advantage_spread: float | None
    choices: list[float] = field(default_factory=list)
    q_abs_mean: float = 0.0
    action_gap: float | None = None
    churn: float | None = None
    greedy: torch.Tensor | None = None


def q_health(
    q: torch.Tensor, *, alternatives: bool, previous_greedy: torch.Tensor | None = None
) -> QHealth:
    """Q-values (N probe states, G columns): their spread across states and greedy choices.

    ``spread`` is mean_g std_s Q(s, g); ``q_abs_mean`` mean |Q| (against the reward scale:
    a meta Q far above the success reward is overestimated). Where the columns are
    alternatives one of which is chosen (the meta critic's actors, DQN's skills),
    ``advantage_spread`` is the same of Q(s, g) − mean_g' Q(s, g'), which is 0 when the
    state only shifts every Q alike (choices then depend on the output biases alone),
    ``choices`` the fraction of states whose greedy choice is g, ``action_gap`` the mean
    over states of the top Q minus the second (near 0: the greedy choice turns on noise),
    ``greedy`` each state's greedy choice and ``churn`` the fraction of states whose greedy
    choice differs from ``previous_greedy`` (the same probe states at the previous
    measurement; None without one). Per-task heads (multi-DDPG's critic, h-DDPG's basic
    critic, DDPG's one Q) have none of these: each caller says which its columns are.
    """
    q = q.detach().float()
    many = q.shape[0] > 1
    spread = float(q.std(dim=0).mean()) if many else 0.0
    q_abs = float(q.abs().mean())
    if not alternatives:
        return QHealth(spread=spread, advantage_spread=None, q_abs_mean=q_abs)
    adv = q - q.mean(dim=1, keepdim=True)
    greedy = q.argmax(dim=1)
    counts = torch.bincount(greedy, minlength=q.shape[1]).float()
    top2 = q.topk(2, dim=1).values if q.shape[1] > 1 else None
    churn = None
    if previous_greedy is not None and previous_greedy.shape == greedy.shape:
        churn = float((previous_greedy != greedy).float().mean())
    return QHealth(
        spread=spread,
        advantage_spread=float(adv.std(dim=0).mean()) if many else 0.0,
        choices=(counts / q.shape[0]).tolist(),
        q_abs_mean=q_abs,
        action_gap=float((top2[:, 0] - top2[:, 1]).mean()) if top2 is not None else None,
        churn=churn,
        greedy=greedy,
    )


def conv_relus(stack: ConvStack | None, prefix: str = "") -> dict[str, nn.Module]:
    """The modules of a conv stack that a ReLU follows, by name: ``{prefix}conv{i}``, and an
    mlpconv's 1×1 perceptrons ``{prefix}conv{i}_p{j}``; {} without a camera."""
    out: dict[str, nn.Module] = {}
    for i, layer in enumerate(stack.layers if stack is not None else [], 1):
        if isinstance(layer, MlpConv):
            out[f"{prefix}conv{i}"] = layer.conv
            out.update({f"{prefix}conv{i}_p{j}": p for j, p in enumerate(layer.perceptrons, 1)})
        else:
            out[f"{prefix}conv{i}"] = layer
    return out


def critic_q(
    probe: ReluProbe, name: str, critic: ActionCritic, features: torch.Tensor, action: torch.Tensor
) -> torch.Tensor:
    """``critic``'s Q at ``action`` (tanh units), recording its hidden layers in ``probe``
    as ``{name}_fc1`` … (they are computed with split weights, outside a module call)."""
    hidden = critic.hidden_layers(features, action)
    for i, h in enumerate(hidden):
        probe.record(f"{name}_fc{i + 1}", h)
    q: torch.Tensor = critic.out(hidden[-1])
    return q


SATURATED_ABOVE = 0.99
"""A tanh action component beyond ±this is at the action bound."""


def saturation(actions: torch.Tensor) -> float:
    """The fraction of an actor's tanh outputs beyond ±``SATURATED_ABOVE``: an actor pinned
    at the bound drives at full speed whatever it sees (DDPG on the compound reward,
    docs/REPRODUCTION.md §2) and its gradient through the tanh is nearly zero."""
    return float((actions.detach().abs() > SATURATED_ABOVE).float().mean())


def actors_saturation(actions: torch.Tensor) -> dict[str, float]:
    """``actor_<g>.saturated`` for each actor of stacked actions (G, B, A)."""
    return {f"actor_{g}.saturated": saturation(a) for g, a in enumerate(actions)}


def flat_health(
    layers: Mapping[str, LayerActivity],
    q: Mapping[str, QHealth],
    norms: Mapping[str, Mapping[str, float]],
    extra: Mapping[str, float] | None = None,
) -> dict[str, float]:
    """One flat ``{name: value}`` dict (the learner's metrics gauges and health.jsonl rows)."""
    out: dict[str, float] = {}
    for name, a in layers.items():
        out[f"alive.{name}"] = a.alive
        out[f"active.{name}"] = a.active
    for name, h in q.items():
        out[f"{name}.q_spread"] = h.spread
        out[f"{name}.q_abs_mean"] = h.q_abs_mean
        if h.advantage_spread is not None:
            out[f"{name}.advantage_spread"] = h.advantage_spread
        if h.action_gap is not None:
            out[f"{name}.action_gap"] = h.action_gap
        if h.churn is not None:
            out[f"{name}.churn"] = h.churn
        for g, c in enumerate(h.choices):
            out[f"{name}.choice_{g}"] = c
    for owner, values in norms.items():
        for k, v in values.items():
            out[f"{owner}.{k}"] = v
    out.update(extra or {})
    return out
