"""h-DDPG settings; defaults are Table 5-1 and the networks of §5.5."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from agents.common import checks
from agents.common.config import ContinuousActionConfig, NoiseUnits
from agents.common.optim import L2Style

MAX_N_STEP = 20
"""The longest n-step meta target (S_max is 50 steps; replay walks n links a sample)."""


@dataclass(frozen=True)
class HDDPGConfig(ContinuousActionConfig):
    """Table 5-1: meta lr 0.0025 (ours 0.001, below), γ_m 0.99, basic lr 0.001, γ_b 0.9,
    actors lr 0.0001, l2 0.01, M 64, σ_init 0.12, σ_min 0.021, ε 1 → 0.1, S_max 50,
    E_max 5000, φ 0.001.

    The reward values of Table 5-1 (r_b = 1, meta reward 10) belong to the environment,
    which writes them into ``rewards`` and ``meta_reward``; they are not learner settings.
    The replay, update-rate, sensor-scale, action and OU θ/μ/dt settings are
    ``agents.common.config``'s (M 64 among them); ``noise_units`` is re-declared below.

    Departures from Table 5-1, each shown by a same-seed A/B (docs/REPRODUCTION.md; the
    thesis-literal settings run as ``configs/hddpg_approach_object_table51.toml``):

    - ``l2_style = "decoupled"``: the L2 coefficients 0.01 shrink W ← W·(1 − lr·l2)
      beside Adam instead of adding l2·W to the gradient Adam normalises ("gradient").
      With "gradient" the meta critic's FC layer and shared conv die within ~300
      updates and its Q stops depending on the state.
    - ``pixel_offset = 0.5``: pixels in [−0.5, 0.5], not [0, 1]. With non-negative
      inputs every weight of a conv1 channel gets a gradient of the same sign, and
      Adam at the meta lr 0.0025 pushes whole channels dead within ~10 updates.
    - ``meta_lr = 0.001`` (Table 5-1: 0.0025): with decoupled L2 and centred pixels the
      meta critic still lost its second FC layer on one seed of four at 0.0025 (all 256
      units dead by update 700, Q blind) and kept ~5 % of it on another; Adam moves each
      weight by about one learning rate per step, and 0.001 kept 26–56 % alive on every
      seed tried, learning as fast.
    - ``epsilon_anneal_steps = 20 000`` (our schedule; the thesis gives only 1 → 0.1):
      40 % of a 5 000-episode run's ~50 000 steps, where 100 000 assumed 50-step
      episodes and left ε at ~0.55 when the run ended.
    - ``noise_units = "normalized"`` (the thesis gives σ without units; the project first
      read it in thesis units): σ_init 0.12 of the tanh's [−1, 1] range, ≈ 1.1 thesis
      units of stationary spread instead of ≈ 0.2. With the §5.8 skill bands an actor
      whose output wandered out of its band is found again only by exploration; in thesis
      units one actor of four was lost on seeds 0 and 1 through ``hddpg up`` (seed 1
      then stayed at 22 % held out), in normalised units all four were found by episode
      200–300 on every seed tried.

    ``meta_explore_hold`` (default 1 = Algorithm 5.1, a fresh ε draw every step) keeps an
    exploratory actor choice for that many steps. Scenario 3's config departs with 10:
    per-step choices almost never escape through the doorway, and with them the meta
    critic saw no success after episode 310; held 10 steps, 70 % at episode 900, same
    seed (docs/REPRODUCTION.md). Scenarios 1 and 2 keep 1 (not A/B-tested with 10).

    Arms of the meta-level A/B study (issue 20; each off by default = Algorithm 5.1):

    - ``meta_double``: Double-DQN targets (van Hasselt et al. 2016) — the online meta
      critic picks g* = argmax_g Q_m(s', g), the target one values it — against the
      max's overestimation (costs one more online shared-conv pass per update);
    - ``meta_grad_clip``: the meta critic's TD gradient clipped to this global norm
      before Adam (with ``meta_loss = "huber"``, DQN's recipe);
    - ``meta_tau``: the target meta critic's FC layers follow at this φ instead of
      ``tau`` (the target shared conv, which every target reads, keeps ``tau``);
    - ``meta_explore_zeta``: εz-greedy (Dabney et al. 2021) — an exploratory pick is
      held for n ~ zeta(μ) steps (μ = 2 in the paper) instead of ``meta_explore_hold``;
    - ``meta_switch_margin``: a switching cost — the greedy choice keeps the skill in use
      unless another's Q_m exceeds it by more than this (in meta-reward units; the issue's
      "small switching cost"), in training and in tests alike;
    - ``meta_advantage_alpha``: advantage learning (Bellemare et al. 2016), a
      gap-increasing target y_m − α·(max_g Q'_m(s, g) − Q'_m(s, g_t)) (α = 0.9 in the
      paper; costs one more target conv pass per update);
    - ``meta_n_step``: n-step meta targets (the issue's n = 3; Rainbow's multi-step
      returns) — y_m = Σ_{i<n'} γ_m^i r_m,t+i + γ_m^n'·(1 − terminated)·max_g Q'_m(s_t+n', g)
      over the n' ≤ n steps of the same episode replay holds (the chain stops at the
      episode's end), uncorrected for the exploratory choices among them, as Rainbow
      and Ape-X do. One bootstrap per n realised rewards: the max's overestimation
      compounds over a third of the steps. Costs one more target conv pass per update.
    """

    n_actors: int = 4
    conv_channels: tuple[int, int, int] = (32, 64, 64)
    mlpconv_perceptrons: int = 2
    basic_mlpconv_input: Literal["conv3", "conv2"] = "conv3"
    basic_mlpconv_kernel: int = 3
    pooling: Literal["avg", "max"] = "avg"
    meta_hidden: tuple[int, ...] = (512, 256)
    basic_critic_hidden: tuple[int, ...] = (300, 300)
    basic_action_layer: int = 1
    actor_hidden: tuple[int, ...] = (200, 150)
    meta_lr: float = 0.001
    meta_gamma: float = 0.99
    basic_lr: float = 0.001
    basic_gamma: float = 0.9
    actor_lr: float = 0.0001
    actor_lr_annealing: bool = True
    actor_lr_min: float = 0.00001
    meta_l2: float = 0.01
    basic_l2: float = 0.01
    actor_l2: float = 0.0
    l2_style: L2Style = "decoupled"
    shared_conv_lr: float | None = None
    meta_loss: Literal["mse", "huber"] = "mse"
    pixel_offset: float = 0.5
    meta_init: Literal["lillicrap", "he"] = "lillicrap"
    tau: float = 0.001
    balanced: bool = True
    ou_sigma_init: float = 0.12
    ou_sigma_min: float = 0.021
    noise_units: NoiseUnits = "normalized"
    epsilon_start: float = 1.0
    epsilon_end: float = 0.1
    epsilon_anneal_steps: int = 20_000
    meta_explore_hold: int = 1
    meta_explore_zeta: float | None = None
    meta_switch_margin: float | None = None
    meta_advantage_alpha: float | None = None
    meta_n_step: int = 1
    meta_double: bool = False
    meta_grad_clip: float | None = None
    meta_tau: float | None = None
    max_episodes: int = 5000
    max_episode_steps: int = 50

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.positive(self, "n_actors", "meta_lr", "basic_lr", "actor_lr", "actor_lr_min")
        checks.positive(self, "tau", "max_episodes", "max_episode_steps", "basic_mlpconv_kernel")
        checks.non_negative(self, "meta_l2", "basic_l2", "actor_l2", "mlpconv_perceptrons")
        checks.require(
            isinstance(self.meta_explore_hold, int) and self.meta_explore_hold >= 1,
            "HDDPGConfig.meta_explore_hold",
            "an integer >= 1",
            self.meta_explore_hold,
        )
        checks.require(
            isinstance(self.meta_n_step, int) and 1 <= self.meta_n_step <= MAX_N_STEP,
            "HDDPGConfig.meta_n_step",
            f"an integer in 1..{MAX_N_STEP}",
            self.meta_n_step,
        )
        checks.require(
            self.meta_loss in ("mse", "huber"),
            "HDDPGConfig.meta_loss",
            "'mse' or 'huber'",
            self.meta_loss,
        )
        if self.shared_conv_lr is not None:
            checks.positive(self, "shared_conv_lr")
        if self.meta_grad_clip is not None:
            checks.positive(self, "meta_grad_clip")
        if self.meta_switch_margin is not None:
            checks.non_negative(self, "meta_switch_margin")
        if self.meta_advantage_alpha is not None:
            checks.unit_interval(self, "meta_advantage_alpha")
        if self.meta_tau is not None:
            checks.positive(self, "meta_tau")
            checks.unit_interval(self, "meta_tau")
        if self.meta_explore_zeta is not None:
            checks.require(
                self.meta_explore_zeta > 1.0 and self.meta_explore_hold == 1,
                "HDDPGConfig.meta_explore_zeta",
                "a zeta exponent > 1, with meta_explore_hold = 1 (one way to hold)",
                self.meta_explore_zeta,
            )
        checks.require(
            self.meta_init in ("lillicrap", "he"),
            "HDDPGConfig.meta_init",
            "'lillicrap' or 'he'",
            self.meta_init,
        )
        checks.non_negative(self, "ou_sigma_init", "ou_sigma_min", "epsilon_anneal_steps")
        checks.unit_interval(self, "meta_gamma", "basic_gamma", "tau")
        checks.unit_interval(self, "epsilon_start", "epsilon_end")
        checks.layer_sizes(self, "meta_hidden", "basic_critic_hidden", "actor_hidden")
        checks.layer_sizes(self, "conv_channels")
        checks.action_layer(self, "basic_action_layer", "basic_critic_hidden")
        size = 4 if self.basic_mlpconv_input == "conv3" else 6
        checks.require(
            self.basic_mlpconv_kernel <= size,
            "HDDPGConfig.basic_mlpconv_kernel",
            f"<= {size} (the {self.basic_mlpconv_input} maps are {size}×{size})",
            self.basic_mlpconv_kernel,
        )
