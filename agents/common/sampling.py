"""Balanced minibatches (§5.3.2, Algorithm 5.1): M/G transitions chosen by each actor.

Pure functions of actor ids so the learner service's replay can reuse them. When M is
not a multiple of G (e.g. M = 64 with an incompetent fifth actor) every actor gets
⌊M/G⌋ and the M mod G leftover slots go to distinct actors drawn at random, so no
actor is favoured on average. Within an actor's transitions sampling is uniform with
replacement, like uniform replay.
"""

from __future__ import annotations

import numpy as np

from hddpg.errors import HddpgError


class SamplingError(HddpgError, ValueError):
    """A balanced batch cannot be drawn (an actor has no transitions yet, bad sizes)."""


def balanced_counts(batch_size: int, n_actors: int, rng: np.random.Generator) -> np.ndarray:
    """How many transitions of each actor a balanced batch of ``batch_size`` holds: (G,) int64."""
    if n_actors < 1 or batch_size < n_actors:
        raise SamplingError(
            f"balanced batch: need batch_size >= n_actors >= 1, got {batch_size}, {n_actors}"
        )
    counts = np.full(n_actors, batch_size // n_actors, dtype=np.int64)
    leftover = batch_size % n_actors
    if leftover:
        counts[rng.choice(n_actors, size=leftover, replace=False)] += 1
    return counts


def balanced_sample(
    actor_ids: np.ndarray, batch_size: int, n_actors: int, rng: np.random.Generator
) -> np.ndarray:
    """Indices into ``actor_ids`` (the replay's actor column) forming a balanced batch.

    Raises ``SamplingError`` while some actor has no transition yet.
    """
    actor_ids = np.asarray(actor_ids)
    counts = balanced_counts(batch_size, n_actors, rng)
    picks = []
    for g, k in enumerate(counts):
        pool = np.flatnonzero(actor_ids == g)
        if pool.size == 0:
            raise SamplingError(f"balanced batch: actor {g} has no transitions yet")
        picks.append(pool[rng.integers(0, pool.size, size=k)])
    return np.concatenate(picks)
