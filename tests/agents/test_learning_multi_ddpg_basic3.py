"""multi-DDPG learns the three basic tasks of §3.6 at once (image-free Basic3 env).

Within the budget every actor reaches >= 0.8 average reward per action on its own task.
The straight actor learns to drive straight at full speed ([5, 5], 0.55 m per step) until
the wall; it does not learn to slow down (eq 4.2 bootstraps every head with one target
actor chosen in turn, so 2/3 of the straight head's targets continue with a turning
actor: its Q is mostly the immediate reward). How far it gets before the crash is the
arena's size: 0.75 per action in a 6 m arena, 0.87 in the 12 m one read off the thesis's
Fig 3.4 (services/sim/world.py). See agents/README.md ("Learning tests").

Table 4-1's hyper-parameters (critic lr 1e-3, γ 0.9, actors lr 1e-4, l2 0.01, M 64,
OU σ 0.12, φ 0.001, S_max 100, crash punishment −0.5) on the image-free variant
(sensors only: four ranges and two wheel speeds), one update per environment step after
500 steps, actors taking turns one episode each, every step scored by all three tasks.
OU σ 0.12 is read in normalised units here (``noise_units="normalized"``, 0.6 thesis
units): seeds 0-4 then all pass at the first test (~1 000 steps, [0.87, 1, 1]); with
the default thesis-unit σ seeds 0-2 pass at 1 003, 1 005 and 3 028 steps.
Tests: each actor drives two 40-step episodes without noise from fixed random poses.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from agent_loops import Replay, Step, run_episode

from agents.common.spec import ObsSpec
from agents.multi_ddpg.acting import MultiDDPGPolicy
from agents.multi_ddpg.config import MultiDDPGConfig
from agents.multi_ddpg.learning import MultiDDPGLearner

BUDGET_STEPS = 4000
THRESHOLDS = np.array([0.8, 0.8, 0.8])  # straight, left, right
SPEC = ObsSpec(frame_stack=3, image=False)


def basic3_config(seed: int, **overrides) -> MultiDDPGConfig:
    settings = {"n_actors": 3, "noise_units": "normalized", "seed": seed} | overrides
    return MultiDDPGConfig(**settings)


def actor_scores(policy, test_env, n_actors: int, episodes: int = 2) -> np.ndarray:
    """Average reward per action of each actor on its own task, without noise."""
    from services.sim.units import thesis_to_env

    scores = []
    for g in range(n_actors):
        rewards = []
        for e in range(episodes):
            ep = run_episode(
                test_env,
                policy,
                explore=False,
                actor=g,
                to_env=thesis_to_env,
                wrap_obs=lambda o: o,
                reward_vector=lambda r, info: info["rewards"],
                seed=10_000 + e,
            )
            rewards.extend(ep.rewards[:, g])
        scores.append(float(np.mean(rewards)))
    return np.array(scores)


def train_basic3(
    seed: int, budget: int = BUDGET_STEPS, eval_every: int = 1000, **overrides
) -> tuple[int | None, np.ndarray]:
    from services.sim import EnvConfig, make_env
    from services.sim.units import thesis_to_env

    torch.manual_seed(seed)
    config = basic3_config(seed, **overrides)
    learner = MultiDDPGLearner(config, SPEC, device="cpu")
    policy = MultiDDPGPolicy(config, SPEC)
    policy.seed(seed)
    env = make_env("Basic3", EnvConfig(image=False, seed=seed))
    test_env = make_env("Basic3", EnvConfig(image=False, max_steps=40, seed=seed + 1))
    replay = Replay(budget, SPEC, 3, 2)
    rng = np.random.default_rng(seed)
    steps, scores = 0, np.zeros(3)

    def learn(step: Step) -> None:
        nonlocal steps
        replay.add(step)
        steps += 1
        if replay.size >= 500:
            learner.update(replay.sample(config.batch_size, rng))
            policy.load_weights(learner.export_weights())

    episode, next_eval = 0, eval_every
    while steps < budget:
        run_episode(
            env,
            policy,
            explore=True,
            actor=None,
            to_env=thesis_to_env,
            wrap_obs=lambda o: o,
            reward_vector=lambda r, info: info["rewards"],
            seed=seed * 100_000 + episode,
            on_step=learn,
        )
        episode += 1
        if steps >= next_eval:
            next_eval += eval_every
            scores = actor_scores(policy, test_env, 3)
            if np.all(scores >= THRESHOLDS):
                return steps, scores
    return None, scores


@pytest.mark.slow
def test_multi_ddpg_learns_the_three_basic_tasks_within_the_budget():
    steps, scores = train_basic3(seed=1)
    assert steps is not None, f"average reward per action {scores} after {BUDGET_STEPS} steps"
