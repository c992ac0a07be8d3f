"""Learner checkpoints: everything a learner owns round-trips through torch.save and
torch.load(weights_only=True), and the restored learner continues identically."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from agents.common.spec import ObsSpec
from agents.common.weights import WeightsError
from agents.registry import ALGORITHMS

IMAGE = ObsSpec(frame_stack=3, image=True)


@pytest.mark.parametrize("scored", [True, False], ids=["scored", "unscored"])
@pytest.mark.parametrize("name", sorted(ALGORITHMS))
def test_state_dict_round_trip_continues_bit_for_bit(name, scored, make_batch):
    algo = ALGORITHMS[name]
    config = algo.config_cls(batch_size=4)
    n = config.n_actors
    rng = np.random.default_rng(0)
    batches = [make_batch(IMAGE, n, 4, rng) for _ in range(4)]
    original = algo.learner_cls(config, IMAGE, device="cpu")
    for b in batches[:2]:
        original.update(b)
    if scored:
        original.set_test_performance([0.5] * n)

    buffer = io.BytesIO()
    torch.save(original.state_dict(), buffer)
    buffer.seek(0)
    state = torch.load(buffer, weights_only=True)
    other_seed = algo.config_cls(batch_size=4, seed=7)
    restored = algo.learner_cls(other_seed, IMAGE, device="cpu")
    restored.load_state_dict(state)
    assert restored.update_count == 2
    assert restored.test_performance == ([0.5] if scored else [0.0]) * n

    for b in batches[2:]:
        assert original.update(b) == restored.update(b)
    for (na, a), (_, b) in zip(
        original.networks.state_dict().items(), restored.networks.state_dict().items(), strict=True
    ):
        assert torch.equal(a, b), na
    for a, b in zip(original.targets.parameters(), restored.targets.parameters(), strict=True):
        assert torch.equal(a, b)


def test_checkpoint_of_another_algorithm_is_rejected():
    ddpg = ALGORITHMS["ddpg"]
    dqn = ALGORITHMS["dqn"]
    state = ddpg.learner_cls(ddpg.config_cls(), IMAGE, device="cpu").state_dict()
    with pytest.raises(WeightsError, match="ddpg"):
        dqn.learner_cls(dqn.config_cls(), IMAGE, device="cpu").load_state_dict(state)


def test_checkpoint_of_a_differently_sized_network_is_rejected():
    algo = ALGORITHMS["multi_ddpg"]
    state = algo.learner_cls(algo.config_cls(n_actors=3), IMAGE, device="cpu").state_dict()
    with pytest.raises(WeightsError, match="does not fit"):
        algo.learner_cls(algo.config_cls(n_actors=4), IMAGE, device="cpu").load_state_dict(state)
