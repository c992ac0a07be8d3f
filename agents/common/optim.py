"""Who updates what: each optimiser owns an explicit list of parameters.

Every learner builds its ``Owner`` objects in one function (``parameter_owners`` in its
``learning.py``) — that table *is* the decision of §3.6.1 / §5.2 about which loss trains
which layer. ``Owner.step(loss)`` differentiates the loss with respect to exactly the
owned parameters (``torch.autograd.grad``), so a loss can never leak into layers its
optimiser does not own, and no ``detach()`` is needed to enforce ownership.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Literal

import torch
from torch import nn
from torch.optim.optimizer import StateDict

L2Style = Literal["gradient", "decoupled"]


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
    its L2 coefficient ``l2`` on every owned weight matrix/kernel (nothing on biases).

    ``l2_style`` says how the L2 term enters:

    - ``"gradient"`` (TensorFlow's ``l2_regularizer`` in the loss, the thesis's reading):
      coef·W is added to the loss's gradient before Adam. Adam divides by the gradient's
      running RMS, so where coef·W outweighs the TD gradient every weight moves towards
      zero by about one learning rate per step, whatever its size — at the meta critic's
      lr 0.0025 a 1 030-input layer initialised at |W| ≈ 0.03 is gone in ~15 updates
      (docs/REPRODUCTION.md).
    - ``"decoupled"`` (Loshchilov & Hutter's AdamW): W ← W·(1 − lr·coef) beside the Adam
      step on the TD gradient alone — the same coefficient as a shrink proportional to W.

    ``clip_norm`` clips the loss's gradient (before the L2 term) to that global norm, as
    ``torch.nn.utils.clip_grad_norm_`` does (the factor min(1, clip / (‖g‖ + 1e-6))).

    ``lrs`` overrides the learning rate of named parameters (an Adam parameter group each):
    h-DDPG's shared conv can learn slower than the meta critic's FC layers.

    With ``measure`` set, the next ``step`` records ``norms``: the owned weights' norm,
    the TD gradient's and the L2 term's (coef·W), total and per layer.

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
        l2_style: L2Style = "gradient",
        lrs: Mapping[str, float] | None = None,
        clip_norm: float | None = None,
    ) -> None:
        if not named_params:
            raise ValueError(f"optimiser {name!r} owns no parameters")
        if l2_style not in ("gradient", "decoupled"):
            raise ValueError(f"optimiser {name!r}: l2_style must be gradient or decoupled")
        self.name = name
        self.names = [n for n, _ in named_params]
        self.params = [p for _, p in named_params]
        self.grouped = [n in set(grouped) for n in self.names]
        self.l2, self.l2_style = float(l2), l2_style
        self.weights = [i for i, p in enumerate(self.params) if p.dim() >= 2]
        self.lrs = [float((lrs or {}).get(n, lr)) for n in self.names]
        self.clip_norm = clip_norm
        self.measure = False
        self.norms: dict[str, float] = {}
        self.optimizer: torch.optim.Optimizer
        if optimizer is None:
            # fused: one kernel for all owned tensors, 3x faster than the per-tensor loop on CPU
            groups = [
                {
                    "params": [p for p, r in zip(self.params, self.lrs, strict=True) if r == rate],
                    "lr": rate,
                }
                for rate in dict.fromkeys(self.lrs)
            ]
            self.optimizer = torch.optim.Adam(groups, lr=lr, fused=True)
        else:
            self.optimizer = optimizer(self.params)

    def step(self, loss: torch.Tensor, scale: torch.Tensor | None = None) -> None:
        """Differentiate ``loss`` (+ the L2 term) w.r.t. the owned parameters only, then step."""
        grads = list(torch.autograd.grad(loss, self.params))
        if self.measure:
            self.norms = self._norms(grads)
            self.measure = False
        if self.clip_norm is not None:
            total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads)))
            factor = torch.clamp(self.clip_norm / (total + 1e-6), max=1.0)
            grads = list(torch._foreach_mul(grads, factor))
        if self.l2 and self.l2_style == "decoupled":
            with torch.no_grad():
                for i in self.weights:
                    self.params[i].mul_(1.0 - self.lrs[i] * self.l2)
        elif self.l2:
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

    @torch.no_grad()
    def _norms(self, grads: Sequence[torch.Tensor]) -> dict[str, float]:
        """‖W‖, ‖∇ TD‖ and ‖coef·W‖ over the owned weights, and each layer's L2/TD ratio."""
        w: list[torch.Tensor] = [self.params[i] for i in self.weights]
        g = [grads[i] for i in self.weights]
        w_norm = torch.stack(torch._foreach_norm(w)).tolist()
        g_norm = torch.stack(torch._foreach_norm(g)).tolist()
        out = {
            "weight_norm": sum(x * x for x in w_norm) ** 0.5,
            "grad_td_norm": sum(x * x for x in g_norm) ** 0.5,
            "grad_l2_norm": self.l2 * sum(x * x for x in w_norm) ** 0.5,
        }
        for i, wn, gn in zip(self.weights, w_norm, g_norm, strict=True):
            layer = self.names[i].removesuffix(".weight")
            out[f"l2_over_td.{layer}"] = self.l2 * wn / max(gn, 1e-12)
        return out

    def state_dict(self) -> StateDict:
        return self.optimizer.state_dict()

    def load_state_dict(self, state: StateDict) -> None:
        self.optimizer.load_state_dict(state)
