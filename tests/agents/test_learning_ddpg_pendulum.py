"""DDPG learns Gymnasium's Pendulum-v1: mean test return >= -200 within 15 000 steps.

The DDPG learner and policy are the ones the thesis's experiments use, image-free
(sensors = the pendulum's [cos θ, sin θ, θ̇]) with Lillicrap's learning rates (actor 1e-4,
critic 1e-3), OU noise θ 0.15 σ 0.2 (of the normalised [-1, 1] range, i.e. 0.4 N·m, as
Lillicrap's [-1, 1] tasks read it) and batch 64. Four settings differ from §3.5's
defaults, for a 1-D torque task at this budget: hidden layers 128-128 instead of 400-300
(3x fewer FLOPs per update), τ 0.005 instead of 0.001, γ 0.98 instead of 0.99 and no L2
on the critic (Pendulum's returns of −1000s make 1e-2 L2 drag Q towards zero; with it,
learning takes ~18 000 steps). One update per environment step, after 1000 steps; the
policy reloads the learner's exported weights after every update.

Measured (5 seeds, steps until the 10-episode test mean first reached -200): see
agents/README.md ("Learning tests").
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from agent_loops import Replay, Step, run_episode

from agents.common.spec import ObsSpec
from agents.ddpg.acting import DDPGPolicy
from agents.ddpg.config import DDPGConfig
from agents.ddpg.learning import DDPGLearner

BUDGET_STEPS = 15_000
THRESHOLD = -200.0
SPEC = ObsSpec(frame_stack=1, image=False, sensor_dim=3)


def pendulum_config(seed: int) -> DDPGConfig:
    return DDPGConfig(
        action_dim=1,
        action_max=2.0,  # Pendulum's torque limit: the policy acts in env units here
        sensor_scale=(1.0, 1.0, 8.0),
        actor_hidden=(128, 128),
        critic_hidden=(128, 128),
        tau=0.005,
        gamma=0.98,
        critic_l2=0.0,
        noise_units="normalized",  # σ 0.2 of the [-1, 1] range, as on Lillicrap's tasks
        seed=seed,
    )


def train_pendulum(seed: int, budget: int = BUDGET_STEPS) -> tuple[int | None, float]:
    """Train until the test mean reaches the threshold: (steps taken or None, last mean)."""
    torch.manual_seed(seed)
    config = pendulum_config(seed)
    learner = DDPGLearner(config, SPEC, device="cpu")
    policy = DDPGPolicy(config, SPEC)
    policy.seed(seed)
    env, test_env = gym.make("Pendulum-v1"), gym.make("Pendulum-v1")
    replay = Replay(budget, SPEC, 1, 1)
    rng = np.random.default_rng(seed)
    steps = 0

    def learn(step: Step) -> None:
        nonlocal steps
        replay.add(step)
        steps += 1
        if replay.size >= 1000:
            learner.update(replay.sample(config.batch_size, rng))
            policy.load_weights(learner.export_weights())

    common = {
        "actor": None,
        "to_env": lambda a: a,
        "wrap_obs": lambda o: {"sensors": np.asarray(o, np.float32)},
        "reward_vector": lambda r, info: np.array([r], np.float32),
    }
    episode, mean = 0, -np.inf
    while steps < budget:
        run_episode(
            env, policy, explore=True, seed=seed * 10_000 + episode, on_step=learn, **common
        )
        episode += 1
        if steps >= 3000 and episode % 5 == 0:
            returns = [
                run_episode(test_env, policy, explore=False, seed=10**6 + i, **common).total_reward
                for i in range(10)
            ]
            mean = float(np.mean(returns))
            if mean >= THRESHOLD:
                return steps, mean
    return None, mean


@pytest.mark.slow
def test_ddpg_reaches_minus_200_on_pendulum_within_the_step_budget():
    steps, mean = train_pendulum(seed=1)
    assert steps is not None, (
        f"test mean return {mean:.0f} < {THRESHOLD} after {BUDGET_STEPS} steps"
    )
    assert steps <= BUDGET_STEPS
