"""The settings every algorithm config shares, written once with their checks.

As in Stable-Baselines3's ``OffPolicyAlgorithm``, the off-policy loop's settings (replay,
learning start, updates per step, seed) and the observation's sensor scales live in one
base, ``OffPolicyConfig``; the continuous-action algorithms (DDPG, multi-DDPG, h-DDPG)
add the action range and the OU process in ``ContinuousActionConfig``. Each algorithm's
``config.py`` adds only its own settings, and re-declares a shared one only where its
default differs (DQN's replay start and update rate, h-DDPG's noise units) — so every
value an algorithm uses is either here, with its source, or in its own file, with its
source. Checks run in the same order as before: these first, then the algorithm's own.
Errors name the concrete config (``HDDPGConfig.batch_size``), which ``from_mapping``
turns into ``agent.batch_size``. (``agents.core.AgentConfig`` and
``agents.common.acting.ContinuousConfig`` are the read-only protocols the services and
policies type against; these dataclasses are what the four configs inherit.)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from agents.common import checks
from agents.common.optim import L2Style
from agents.common.spec import THESIS_ACTION_MAX

NoiseUnits = Literal["thesis", "normalized"]

SENSOR_SCALE = (10.0, 10.0, 10.0, 10.0, 5.0, 5.0)
"""What each of the six sensor readings is divided by before the networks see it (the
four range readings in m, then the two wheel speeds): all of them of order one."""


@dataclass(frozen=True)
class OffPolicyConfig:
    """The loop every algorithm runs: sensor scales, minibatch, replay and update rate.

    ``batch_size`` 64 is M of Tables 4-1 and 5-1 (and Lillicrap's); ``replay_capacity``
    1 000 000 is Lillicrap's (and Mnih's); ``learning_starts`` 1 000 transitions before
    the first update; ``updates_per_step`` 1 is the thesis's one update per environment
    step. ``seed`` seeds the networks' initialisation and the exploration RNGs.
    """

    sensor_scale: tuple[float, ...] = SENSOR_SCALE
    batch_size: int = 64
    replay_capacity: int = 1_000_000
    learning_starts: int = 1_000
    updates_per_step: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        scale = self.sensor_scale
        key = f"{type(self).__name__}.sensor_scale"
        checks.require(all(x > 0 for x in scale), key, "positive scales", scale)
        checks.positive(self, "updates_per_step", "replay_capacity", "batch_size")
        checks.non_negative(self, "learning_starts")


@dataclass(frozen=True)
class ContinuousActionConfig(OffPolicyConfig):
    """Actions in [−``action_max``, ``action_max``] thesis units (§3.5: ±5), two wheel
    speeds, explored by an Ornstein-Uhlenbeck process with Lillicrap's θ 0.15, μ 0, dt 1
    (the thesis gives no θ). σ is each algorithm's own (``ou_sigma`` or, in h-DDPG, eq
    5.3's ``ou_sigma_init`` / ``ou_sigma_min``); ``noise_units`` says whether σ is in
    thesis units or of the tanh's [−1, 1] range.

    Two settings h-DDPG's camera A/B found to kill a conv (docs/REPRODUCTION.md §1), here
    so that every actor-critic can run either way; the thesis-literal values are the
    defaults and h-DDPG re-declares the fixed ones: ``l2_style`` ("gradient": l2·W added
    to the gradient Adam normalises; "decoupled": W ← W·(1 − lr·l2) beside Adam) and
    ``pixel_offset`` (pixels in [0, 1] minus it; 0.5 centres them).
    """

    ou_theta: float = 0.15
    ou_mu: float = 0.0
    ou_dt: float = 1.0
    noise_units: NoiseUnits = "thesis"
    action_dim: int = 2
    action_max: float = THESIS_ACTION_MAX
    l2_style: L2Style = "gradient"
    pixel_offset: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.positive(self, "action_dim", "action_max")
        checks.non_negative(self, "ou_theta", "ou_dt")
        checks.require(
            self.l2_style in ("gradient", "decoupled"),
            f"{type(self).__name__}.l2_style",
            "'gradient' or 'decoupled'",
            self.l2_style,
        )
        checks.unit_interval(self, "pixel_offset")
