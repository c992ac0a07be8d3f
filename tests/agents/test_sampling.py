"""Balanced minibatches (§5.3.2): exactly M/G transitions chosen by each actor."""

from __future__ import annotations

import numpy as np
import pytest

from agents.common.sampling import SamplingError, balanced_counts, balanced_sample


def test_balanced_batch_has_exactly_m_over_g_transitions_of_each_actor():
    rng = np.random.default_rng(0)
    # a replay dominated by actor 0, with few transitions of actor 3
    actor_ids = np.concatenate([np.zeros(5000), np.ones(300), np.full(200, 2), np.full(7, 3)])
    actor_ids = rng.permutation(actor_ids).astype(np.int64)
    for _ in range(20):
        idx = balanced_sample(actor_ids, 64, 4, rng)
        assert idx.shape == (64,)
        np.testing.assert_array_equal(np.bincount(actor_ids[idx], minlength=4), [16, 16, 16, 16])


def test_leftover_slots_go_to_distinct_actors_at_random():
    rng = np.random.default_rng(0)
    seen = np.zeros(5)
    for _ in range(500):
        counts = balanced_counts(64, 5, rng)  # 64 = 5·12 + 4
        assert counts.sum() == 64 and set(counts) <= {12, 13} and (counts == 13).sum() == 4
        seen += counts == 13
    assert np.all(np.abs(seen / 500 - 0.8) < 0.08)


def test_balanced_batch_cannot_be_drawn_before_every_actor_has_acted():
    rng = np.random.default_rng(0)
    with pytest.raises(SamplingError, match="actor 2 has no transitions"):
        balanced_sample(np.array([0, 1, 1, 0, 3]), 8, 4, rng)
    with pytest.raises(SamplingError):
        balanced_counts(3, 4, rng)
