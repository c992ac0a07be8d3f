"""Fixtures for the simulator tests: real PyBullet envs, one per module where reuse is safe.

Every env here is built by ``services.sim.make_env`` exactly as users build it; episodes
start from explicit poses (``reset(options={"pose": ...})``) when a test drives a
scripted motion, so a reused env cannot leak state between tests (each reset restores
the built world's saved physics state).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from services.sim import make_env
from services.sim.units import thesis_to_env


@pytest.fixture(scope="module")
def basic12_env() -> Iterator:
    """Image-free Basic12 env (12 x 12 m obstacle-free arena)."""
    env = make_env("Basic12", image=False)
    yield env
    env.close()


def _drive(env, thesis_action, steps: int) -> list[dict]:
    infos = []
    action = thesis_to_env(np.asarray(thesis_action, dtype=np.float64))
    for _ in range(steps):
        _, reward, terminated, truncated, info = env.step(action)
        infos.append({**info, "reward": reward, "terminated": terminated, "truncated": truncated})
        if terminated or truncated:
            break
    return infos


@pytest.fixture
def drive():
    """``drive(env, thesis_action, steps)``: step with one fixed action (thesis units);
    returns each step's info (+ reward, terminated, truncated), stopping at an episode end."""
    return _drive
