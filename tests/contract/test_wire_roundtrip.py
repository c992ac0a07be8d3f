"""Round-trip properties: decode(encode(m)) == m for every message type, shape and value.

Hypothesis draws empty batches, image-free batches (k = 0), extreme float32 values,
the largest integers each field allows, unicode names and optional fields left out.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from wire_testing import STRATEGIES, assert_same_message

from protocol import codec
from protocol.messages import ExperienceBatch, Metrics, Weights

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.parametrize("cls", list(STRATEGIES), ids=lambda c: c.__name__)
def test_decode_of_encode_is_the_same_message(cls):
    @SETTINGS
    @given(STRATEGIES[cls])
    def roundtrip(msg):
        data = codec.encode(msg)
        assert_same_message(codec.decode(cls, data), msg)
        assert codec.decode_any(data, codec.encoding_of(cls)).SCHEMA == cls.SCHEMA

    roundtrip()


def test_encoding_is_deterministic():
    @SETTINGS
    @given(STRATEGIES[ExperienceBatch])
    def same_bytes(msg):
        data = codec.encode(msg)
        assert data == codec.encode(codec.decode(ExperienceBatch, data))

    same_bytes()


def test_weights_checksum_covers_names_shapes_and_values():
    base = Weights(1, 0, {"a": np.arange(6.0).reshape(2, 3), "b": np.ones(3)})
    renamed = Weights(1, 0, {"x": np.arange(6.0).reshape(2, 3), "b": np.ones(3)})
    reshaped = Weights(1, 0, {"a": np.arange(6.0).reshape(3, 2), "b": np.ones(3)})
    changed = Weights(1, 0, {"a": np.arange(6.0).reshape(2, 3), "b": np.full(3, 1.0000001)})
    sums = {w.checksum for w in (base, renamed, reshaped, changed)}
    assert len(sums) == 4


def test_decoded_arrays_are_zero_copy_read_only_views():
    w = Weights(1, 0, {"a": np.ones((100, 100))})
    got = codec.decode(Weights, codec.encode(w))
    assert not got.arrays["a"].flags.writeable
    assert np.array(got.arrays["a"]).flags.writeable


def test_non_finite_gauges_travel_as_null():
    m = Metrics("learner", "0", "run", 1.0, {}, {"loss": float("nan"), "q": float("inf"), "x": 2})
    assert codec.decode(Metrics, codec.encode(m)).gauges == {"loss": None, "q": None, "x": 2}


def test_float64_inputs_are_narrowed_to_the_wire_float32():
    w = Weights(1, 0, {"a": np.array([0.1], dtype=np.float64)})
    assert w.arrays["a"].dtype == np.float32
    assert codec.decode(Weights, codec.encode(w)).arrays["a"][0] == np.float32(0.1)
