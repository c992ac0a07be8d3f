"""Shared fixtures of the agents tests: random batches of the right shapes."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import torch

from agents.common.batch import Batch
from agents.common.spec import ObsSpec


def random_batch(
    spec: ObsSpec,
    n_rewards: int,
    batch_size: int,
    rng: np.random.Generator,
    *,
    n_actors: int | None = None,
    action_dim: int = 2,
    terminated: np.ndarray | None = None,
    truncated: np.ndarray | None = None,
) -> Batch:
    """A batch of plausible random transitions (sensors in the robot's ranges)."""
    b, k = batch_size, spec.frame_stack

    def image() -> np.ndarray | None:
        return rng.integers(0, 256, (b, k, 64, 64), dtype=np.uint8) if spec.image else None

    def sensors() -> np.ndarray:
        return rng.uniform([0, 0, 0, 0, -5, -5], [10, 10, 10, 10, 5, 5], (b, 6)).astype(np.float32)[
            :, : spec.sensor_dim
        ]

    return Batch(
        image=image(),
        sensors=sensors(),
        action=rng.uniform(-5, 5, (b, action_dim)).astype(np.float32),
        actor=rng.integers(0, n_actors or n_rewards, b).astype(np.int64),
        rewards=rng.integers(0, 2, (b, n_rewards)).astype(np.float32),
        meta_reward=rng.normal(0, 3, b).astype(np.float32),
        next_image=image(),
        next_sensors=sensors(),
        terminated=rng.random(b) < 0.3 if terminated is None else terminated,
        truncated=rng.random(b) < 0.3 if truncated is None else truncated,
    )


@pytest.fixture
def make_batch() -> Callable[..., Batch]:
    return random_batch


@pytest.fixture(autouse=True)
def _deterministic_single_threaded_torch():
    """Every test starts from the same global torch RNG state and runs torch on one
    thread: the tests' tensors are small, and two OpenMP threads on a CI machine whose
    other core is busy wait for each other at every op (10x slower, not 2x faster)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    yield
    torch.set_num_threads(threads)
