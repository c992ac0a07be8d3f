"""Who updates what: each optimiser owns an explicit list of parameters.

Every learner builds its ``Owner`` objects in one function (``parameter_owners`` in its
``learning.py``) — that table *is* the decision of §3.6.1 / §5.2 about which loss trains
which layer. ``Owner.step(loss)`` differentiates the loss with respect to exactly the
owned parameters (``torch.autograd.grad``), so a loss can never leak into layers its
optimiser does not own, and no ``detach()`` is needed to enforce ownership.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import nn


def l2_penalty(params: Sequence[torch.Tensor], coef: float) -> torch.Tensor | float:
    """coef · ½ Σ‖W‖² over the weight matrices/kernels (dim ≥ 2) of ``params``.

    The thesis's "l2 penalty 0.01" (Tables 4-1, 5-1) and Lillicrap's "L2 weight decay
    of 1e-2 for Q", as TensorFlow's ``l2_regularizer`` adds it to a loss: over weights,
    not biases. ``Owner.step`` applies exactly this term's gradient, coef·W, without
    building it into the autograd graph (2.5 ms less per DDPG update on this CPU); this
    function is the reference definition (tests, logging).
    """
    if coef == 0.0:
        return 0.0
    weights = [p for p in params if p.dim() >= 2]
    return coef * 0.5 * sum(w.pow(2).sum() for w in weights)


class Owner:
    """One optimiser (Adam unless ``optimizer`` builds another), the parameters it owns and
    its L2 coefficient ``l2`` (the gradient of ``l2_penalty(params, l2)`` is added to the
    loss's gradient: coef·W on every owned weight matrix/kernel, nothing on biases).

    ``grouped`` names the parameters whose leading dimension is the actor index g; a
    per-actor learning-rate ``scale`` (shape (G,)) multiplies their step slice by slice.
    Adam's step is linear in the learning rate (L2 is part of the gradient, not decoupled
    weight decay), so scaling the step after ``optimizer.step()`` is exactly a per-actor
    learning rate. Ungrouped parameters of the same optimiser get the mean scale.
    """

    def __init__(
        self,
        name: str,
        named_params: Sequence[tuple[str, nn.Parameter]],
        lr: float,
        *,
        grouped: Sequence[str] = (),
        optimizer: Callable[[list[nn.Parameter]], torch.optim.Optimizer] | None = None,
        l2: float = 0.0,
    ) -> None:
        if not named_params:
            raise ValueError(f"optimiser {name!r} owns no parameters")
        self.name = name
        self.names = [n for n, _ in named_params]
        self.params = [p for _, p in named_params]
        self.grouped = [n in set(grouped) for n in self.names]
        self.l2 = float(l2)
        self.weights = [i for i, p in enumerate(self.params) if p.dim() >= 2]
        if optimizer is None:
            # fused: one kernel for all owned tensors, 3x faster than the per-tensor loop on CPU
            self.optimizer = torch.optim.Adam(self.params, lr=lr, fused=True)
        else:
            self.optimizer = optimizer(self.params)

    def step(self, loss: torch.Tensor, scale: torch.Tensor | None = None) -> None:
        """Differentiate ``loss`` (+ the L2 term) w.r.t. the owned parameters only, then step."""
        grads = list(torch.autograd.grad(loss, self.params))
        if self.l2:
            with torch.no_grad():  # out of place: autograd may hand back views
                decayed = torch._foreach_add(
                    [grads[i] for i in self.weights],
                    [self.params[i] for i in self.weights],
                    alpha=self.l2,
                )
            for i, g in zip(self.weights, decayed, strict=True):
                grads[i] = g
        for p, g in zip(self.params, grads, strict=True):
            p.grad = g
        if scale is None:
            self.optimizer.step()
            return
        before = [p.detach().clone() for p in self.params]
        self.optimizer.step()
        mean_scale = scale.mean()
        with torch.no_grad():
            for p, b, grouped in zip(self.params, before, self.grouped, strict=True):
                s = scale.view(-1, *([1] * (p.dim() - 1))) if grouped else mean_scale
                p.copy_(b + s * (p - b))

    def state_dict(self) -> dict:
        return self.optimizer.state_dict()

    def load_state_dict(self, state: dict) -> None:
        self.optimizer.load_state_dict(state)
