"""Same seed, same actions -> bit-identical episodes (observations, rewards, events)."""

from __future__ import annotations

import numpy as np

from services.sim import make_env

ACTIONS = np.random.default_rng(0).uniform(-1, 1, (25, 2)).astype(np.float32)


def _record(env, seed, actions=ACTIONS) -> list[bytes]:
    obs, info = env.reset(seed=seed)
    out = [obs["image"].tobytes(), obs["sensors"].tobytes(), info["pose"].tobytes()]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out += [
            obs["image"].tobytes(),
            obs["sensors"].tobytes(),
            np.float64(reward).tobytes(),
            info["rewards"].tobytes(),
            repr((info["event"], info["contact"], terminated, truncated)).encode(),
        ]
        if terminated or truncated:
            break
    return out


def test_same_seed_gives_a_bit_identical_episode_in_the_same_and_in_a_new_env():
    env = make_env("ApproachTarget", incompetent_actor=True)
    other = make_env("ApproachTarget", incompetent_actor=True)
    try:
        first = _record(env, 7)
        _record(env, 8, ACTIONS[::-1])  # something else in between
        again = _record(env, 7)
        fresh = _record(other, 7)
    finally:
        env.close()
        other.close()
    assert len(first) > 20
    assert first == again
    assert first == fresh


def test_different_seeds_start_differently():
    env = make_env("DoorwayEscape", image=False)
    try:
        starts = {tuple(env.reset(seed=s)[1]["pose"]) for s in range(5)}
    finally:
        env.close()
    assert len(starts) == 5


def test_the_config_seed_seeds_the_first_unseeded_reset():
    a = make_env("Basic6", image=False, seed=11)
    b = make_env("Basic6", image=False)
    try:
        pose_a = a.reset()[1]["pose"]
        pose_b = b.reset(seed=11)[1]["pose"]
        later = a.reset()[1]["pose"]  # the seed is used once, then the stream goes on
    finally:
        a.close()
        b.close()
    assert pose_a.tolist() == pose_b.tolist()
    assert later.tolist() != pose_a.tolist()
