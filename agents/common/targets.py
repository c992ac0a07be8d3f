"""Target networks: the soft update of eq 4.4 and the bootstrapped target of eq 2.18/4.2/5.2."""

from __future__ import annotations

from collections.abc import Sequence

import torch


@torch.no_grad()
def soft_update(target: Sequence[torch.Tensor], online: Sequence[torch.Tensor], phi: float) -> None:
    """θ_target ← (1 − φ)·θ_target + φ·θ (thesis eq 4.4; φ is Lillicrap's τ)."""
    torch._foreach_lerp_(list(target), list(online), phi)


@torch.no_grad()
def hard_update(target: Sequence[torch.Tensor], online: Sequence[torch.Tensor]) -> None:
    """θ_target ← θ (DQN's periodic target copy)."""
    torch._foreach_copy_(list(target), list(online))


def bootstrapped_target(
    reward: torch.Tensor,
    terminated: torch.Tensor,
    gamma: float | torch.Tensor,
    next_value: torch.Tensor,
) -> torch.Tensor:
    """y = r + γ·(1 − terminated)·V'(s') — the one place the bootstrap is cut.

    Only a true terminal (crash, tip-over, success) cuts it; a truncated transition
    (time limit, stuck) bootstraps γ·Q' like any other, because the state it ends in is
    not terminal, only unobserved further. ``reward`` and ``next_value`` are (B,) or
    (B, G); ``terminated`` is bool (B,); ``gamma`` a float or, for an n-step target
    whose transitions span different step counts, γ^n' per transition (B,).
    """
    alive = (~terminated).to(next_value.dtype)
    if next_value.dim() == 2:
        alive = alive.unsqueeze(1)
    return reward + gamma * alive * next_value
