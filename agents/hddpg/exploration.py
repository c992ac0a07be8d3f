"""h-DDPG's exploration and annealing schedules (§5.2, §5.3.3) — each in one place.

- OU intensity per actor from its latest test score, eq 5.3:
  σ_g ← max{σ_min, (1 − p_g)·σ_init}.
- ε of the meta critic's ε-greedy choice, annealed 1 → 0.1 (Table 5-1). The thesis
  gives no schedule; we anneal linearly in environment steps over
  ``epsilon_anneal_steps`` (20 000 by default ≈ 40 % of the ~50 000 steps a 5000-episode
  run takes — episodes last ~10 steps, not S_max = 50 — in the style of DQN's linear
  schedule) and hold 0.1 afterwards.
- The actor learning rate "decreased as the performance of the actors improves" (§5.2)
  follows the same form, μ_g ← max{μ_min, (1 − p_g)·μ_π}: ``LearnerBase`` applies it
  to every learner whose config sets ``actor_lr_annealing``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from agents.common.schedules import linear_anneal, performance_annealed


def ou_sigma(p: Sequence[float] | np.ndarray, sigma_init: float, sigma_min: float) -> np.ndarray:
    """Eq 5.3: σ_g = max{σ_min, (1 − p_g)·σ_init} for each actor's latest test score p_g."""
    return performance_annealed(p, sigma_init, sigma_min)


def epsilon(env_steps: int, start: float, end: float, anneal_steps: int) -> float:
    """ε after ``env_steps`` environment steps: linear from ``start`` to ``end``, then flat."""
    return linear_anneal(env_steps, start, end, anneal_steps)
