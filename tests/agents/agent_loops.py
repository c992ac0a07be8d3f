"""A minimal single-process actor-learner loop for the learning tests: a policy acts in
an env, transitions go to a numpy replay, the learner updates once per env step and the
policy reloads the learner's exported weights — the same calls the distributed services
make, without Zenoh."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.common.batch import Batch
from agents.common.sampling import balanced_sample
from agents.common.spec import ObsSpec


@dataclass(frozen=True)
class Step:
    """One environment step as the loop saw it."""

    obs: dict
    decision: Any
    reward_vector: np.ndarray
    info: dict
    next_obs: dict
    terminated: bool
    truncated: bool


class Replay:
    """Uniform (or balanced, §5.3.2) replay of image-free transitions."""

    def __init__(self, capacity: int, spec: ObsSpec, n_rewards: int, action_dim: int) -> None:
        d = spec.sensor_dim
        self.sensors = np.zeros((capacity, d), np.float32)
        self.next_sensors = np.zeros((capacity, d), np.float32)
        self.action = np.zeros((capacity, action_dim), np.float32)
        self.actor = np.zeros(capacity, np.int64)
        self.rewards = np.zeros((capacity, n_rewards), np.float32)
        self.meta_reward = np.zeros(capacity, np.float32)
        self.terminated = np.zeros(capacity, bool)
        self.truncated = np.zeros(capacity, bool)
        self.capacity, self.size, self.next = capacity, 0, 0

    def add(self, step: Step, *, meta_reward: float = 0.0) -> None:
        i = self.next
        self.sensors[i], self.next_sensors[i] = step.obs["sensors"], step.next_obs["sensors"]
        self.action[i], self.actor[i] = step.decision.action, step.decision.actor
        self.rewards[i], self.meta_reward[i] = step.reward_vector, meta_reward
        self.terminated[i], self.truncated[i] = step.terminated, step.truncated
        self.next = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator, balanced_actors: int = 0) -> Batch:
        if balanced_actors:
            idx = balanced_sample(self.actor[: self.size], batch_size, balanced_actors, rng)
        else:
            idx = rng.integers(0, self.size, batch_size)
        return Batch(
            image=None,
            sensors=self.sensors[idx],
            action=self.action[idx],
            actor=self.actor[idx],
            rewards=self.rewards[idx],
            meta_reward=self.meta_reward[idx],
            next_image=None,
            next_sensors=self.next_sensors[idx],
            terminated=self.terminated[idx],
            truncated=self.truncated[idx],
        )


@dataclass
class Episode:
    total_reward: float
    steps: int
    rewards: np.ndarray  # (steps, G) reward vectors


def run_episode(
    env: Any,
    policy: Any,
    *,
    explore: bool,
    actor: int | None,
    to_env: Callable[[np.ndarray], np.ndarray],
    wrap_obs: Callable[[Any], dict],
    reward_vector: Callable[[float, dict], np.ndarray],
    seed: int | None = None,
    on_step: Callable[[Step], None] | None = None,
) -> Episode:
    obs, _ = env.reset(seed=seed)
    obs = wrap_obs(obs)
    policy.begin_episode()
    total, vectors, steps = 0.0, [], 0
    while True:
        d = policy.act(obs, explore=explore, actor=actor)
        next_obs, r, terminated, truncated, info = env.step(to_env(d.action))
        next_obs = wrap_obs(next_obs)
        vec = reward_vector(r, info)
        if on_step is not None:
            on_step(Step(obs, d, vec, info, next_obs, terminated, truncated))
        total += float(r)
        vectors.append(vec)
        steps += 1
        obs = next_obs
        if terminated or truncated:
            return Episode(total, steps, np.asarray(vectors))


PENDULUM_SPEC = ObsSpec(frame_stack=1, image=False, sensor_dim=3)  # [cos θ, sin θ, θ̇]
PENDULUM_SETTINGS: dict[str, Any] = {
    "action_dim": 1,
    "action_max": 2.0,  # Pendulum's torque limit: the policy acts in env units here
    "sensor_scale": (1.0, 1.0, 8.0),
    "actor_hidden": (128, 128),
    "critic_hidden": (128, 128),
    "gamma": 0.98,
}
"""What the Pendulum learning tests share (their docstrings say why each differs)."""


def train_on_pendulum(
    algorithm: Any, config: Any, *, seed: int, budget: int, threshold: float
) -> tuple[int | None, float]:
    """``algorithm`` (a registry spec) with ``config`` on Gymnasium's Pendulum-v1: one
    update per step after 1000 steps, the policy reloading the learner's weights after
    each; from 3000 steps on, every 5 episodes, 10 noise-free test episodes. Returns the
    steps taken when the test mean first reached ``threshold`` (None: not within
    ``budget``) and the last test mean."""
    import gymnasium as gym
    import torch

    torch.manual_seed(seed)
    learner = algorithm.make_learner(config, PENDULUM_SPEC, device="cpu")
    policy = algorithm.make_policy(config, PENDULUM_SPEC)
    policy.seed(seed)
    env, test_env = gym.make("Pendulum-v1"), gym.make("Pendulum-v1")
    replay = Replay(budget, PENDULUM_SPEC, 1, 1)
    rng = np.random.default_rng(seed)
    steps = 0

    def learn(step: Step) -> None:
        nonlocal steps
        replay.add(step)
        steps += 1
        if replay.size >= 1000:
            learner.update(replay.sample(learner.batch_size, rng))
            policy.load_weights(learner.export_weights())

    common: dict[str, Any] = {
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
            if mean >= threshold:
                return steps, mean
    return None, mean
