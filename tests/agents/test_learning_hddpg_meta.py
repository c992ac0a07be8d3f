"""The h-DDPG meta critic learns to pick the right actor on a tiny synthetic problem.

Two-step compound task over G = 4 actors. The state shows a context c (one-hot) and a
stage flag. At stage 0 actor c is the right choice: it moves on (meta penalty −0.01) to
stage 1 with context c+1; at stage 1 actor c+1 succeeds (meta reward 10). Any wrong
choice crashes (meta punishment −5, terminal). So the meta critic must learn eq 5.1/5.2
with a bootstrapped target: Q_m(stage 0, c) = −0.01 + 0.99·10 = 9.89.

The full h-DDPG update runs (basic critic and actors too, on a zero basic reward); the
policy explores ε-greedily with ε from the learner's schedule and reloads the learner's
weights every step; batches are balanced (§5.3.2).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from agent_loops import Replay, Step

from agents.common.spec import ObsSpec
from agents.hddpg.acting import HDDPGPolicy
from agents.hddpg.config import HDDPGConfig
from agents.hddpg.learning import HDDPGLearner

G = 4
SPEC = ObsSpec(frame_stack=1, image=False, sensor_dim=6)
STEPS = 2500  # environment steps = learner updates (one update per step)


class TwoStepChoice:
    """The synthetic compound task; observation {"sensors": [one-hot c (4), stage, 1]}."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def obs(self) -> dict[str, np.ndarray]:
        s = np.zeros(6, np.float32)
        s[self.context], s[4], s[5] = 1.0, float(self.stage), 1.0
        return {"sensors": s}

    def reset(self) -> dict[str, np.ndarray]:
        self.context, self.stage = int(self.rng.integers(G)), 0
        return self.obs()

    def step(self, actor: int) -> tuple[dict, float, bool]:
        if actor != self.context:
            return self.obs(), -5.0, True
        if self.stage == 1:
            return self.obs(), 10.0, True
        self.context, self.stage = (self.context + 1) % G, 1
        return self.obs(), -0.01, False


def all_states() -> list[dict[str, np.ndarray]]:
    states = []
    for stage in (0, 1):
        for c in range(G):
            s = np.zeros(6, np.float32)
            s[c], s[4], s[5] = 1.0, float(stage), 1.0
            states.append({"sensors": s})
    return states


def train(seed: int) -> tuple[HDDPGPolicy, HDDPGLearner]:
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    config = HDDPGConfig(
        n_actors=G,
        sensor_scale=(1.0,) * 6,
        meta_hidden=(64, 64),
        basic_critic_hidden=(32, 32),
        actor_hidden=(32, 32),
        tau=0.01,  # faster than Table 5-1's 0.001 so the bootstrap propagates in 2500 updates
        epsilon_anneal_steps=1500,
        batch_size=64,
        seed=seed,
    )
    learner = HDDPGLearner(config, SPEC, device="cpu")
    policy = HDDPGPolicy(config, SPEC)
    policy.seed(seed)
    replay = Replay(10_000, SPEC, G, 2)
    env = TwoStepChoice(rng)
    obs, steps = env.reset(), 0
    policy.begin_episode()
    while steps < STEPS:
        policy.set_exploration(**learner.exploration(steps).__dict__)
        d = policy.act(obs, explore=True)
        next_obs, meta_reward, done = env.step(d.actor)
        step = Step(obs, d, np.zeros(G, np.float32), {}, next_obs, done, False)
        replay.add(step, meta_reward=meta_reward)
        steps += 1
        obs = next_obs
        if done:
            obs = env.reset()
            policy.begin_episode()
        if replay.size >= 256:
            learner.update(replay.sample(config.batch_size, rng, balanced_actors=G))
            policy.load_weights(learner.export_weights())
    return policy, learner


@pytest.mark.parametrize("seed", [0])
def test_meta_critic_learns_to_pick_the_right_actor_with_a_bootstrapped_target(seed):
    policy, _ = train(seed)
    states = all_states()
    for i, obs in enumerate(states):
        stage, context = divmod(i, G)
        assert policy.act(obs, explore=False).actor == context, f"stage {stage} context {context}"
    q_stage0 = np.array([policy.meta_q(obs)[i] for i, obs in enumerate(states[:G])])
    q_stage1 = np.array([policy.meta_q(obs)[i] for i, obs in enumerate(states[G:])])
    # eq 5.2: stage 0's right choice is worth −0.01 + 0.99·10 through the bootstrap
    np.testing.assert_allclose(q_stage1, 10.0, atol=1.5)
    np.testing.assert_allclose(q_stage0, 9.89, atol=2.0)
