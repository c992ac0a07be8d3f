"""The weights inbox of simulators and the evaluator: what it refuses, by reason, and that
a refused message never stands in the way of the genuine weights after it."""

from __future__ import annotations

import logging

import numpy as np

from agents.common.weights import export_weights
from agents.registry import algorithm
from protocol.messages import Weights
from services.inbox import WeightsInbox, weights_shapes


def test_refused_weights_are_counted_and_never_block_the_genuine_ones(smoke):
    policy = algorithm("hddpg").policy_cls(smoke.agent.config, smoke.spec.obs_spec)
    arrays = export_weights(policy.network)
    inbox = WeightsInbox(logging.getLogger("test"), smoke.limits, weights_shapes(policy))
    name = next(iter(arrays))

    inbox.offer(Weights(2, 10, arrays))
    assert inbox.load_into(policy).version == 2
    inbox.offer(Weights(1, 5, arrays))  # older than what is loaded
    inbox.offer(Weights(10**9, 0, {**arrays, name: np.zeros((3, 3), np.float32)}))
    inbox.offer(Weights(10**9, 0, {k: a for k, a in arrays.items() if k != name}))
    assert inbox.rejects.counts == {"stale": 1, "arrays": 2}
    assert inbox.load_into(policy) is None and inbox.version == 2
    genuine = Weights(3, 20, {k: a * 0.5 for k, a in arrays.items()})
    inbox.offer(genuine)  # not "stale": the refused 10**9 never counted as known
    assert inbox.load_into(policy).version == 3
    assert inbox.checksum == genuine.checksum and inbox.update_count == 20
    assert inbox.rejects.counts == {"stale": 1, "arrays": 2}
    inbox.offer(Weights(3, 20, arrays))  # the same version again (a latest reply): not refused
    assert inbox.rejects.total() == 3
