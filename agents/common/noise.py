"""Ornstein-Uhlenbeck exploration noise (§2.3.2, Lillicrap et al. 2016), numpy, per simulator.

x ← x + θ·(μ − x)·dt + σ·√dt·N(0, I). With dt = 1 (Lillicrap's setting) and θ = 0.15 the
stationary standard deviation is σ/√(2θ − θ²) ≈ 1.9·σ. σ is passed to each ``sample``
because h-DDPG anneals it per actor (eq 5.3) and the acting actor can change every step.
"""

from __future__ import annotations

import numpy as np


class OUNoise:
    """One OU process over ``dim`` action dimensions; ``reset`` at each episode start."""

    def __init__(
        self, dim: int, *, theta: float, mu: float, dt: float, rng: np.random.Generator
    ) -> None:
        self.dim, self.theta, self.mu, self.dt = dim, theta, mu, dt
        self.rng = rng
        self.state = np.full(dim, mu, dtype=np.float64)

    def reset(self) -> None:
        self.state = np.full(self.dim, self.mu, dtype=np.float64)

    def sample(self, sigma: float) -> np.ndarray:
        """Advance one step with intensity ``sigma`` and return the new state (float32)."""
        drift = self.theta * (self.mu - self.state) * self.dt
        diffusion = sigma * np.sqrt(self.dt) * self.rng.standard_normal(self.dim)
        self.state = np.asarray(self.state + drift + diffusion, dtype=np.float64)
        out: np.ndarray = self.state.astype(np.float32)
        return out
