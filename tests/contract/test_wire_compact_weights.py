"""Compact weights (``[learner] weights_dtype = "float16"``): half the bytes on every
simulator's link, checked as strictly as float32 ones, loaded by acting processes as
float32; and the DROP control stream's repair by republishing its latest value."""

import logging

import msgpack
import numpy as np
import pytest

from protocol import codec
from protocol.errors import ProtocolError
from protocol.messages import ExplorationControl, Weights, compact_weights
from protocol.streams import LatchedPublisher, has_subscribers
from services.inbox import WeightsInbox


def _arrays() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {"conv.weight": rng.normal(0, 0.1, (8, 4, 3, 3)).astype(np.float32),
            "fc.bias": np.linspace(-2, 2, 300, dtype=np.float32),
            "huge": np.array([1e6, -3.0], np.float32)}  # fmt: skip


def test_compact_weights_halve_the_bytes_and_round_within_float16_precision():
    arrays = _arrays()
    full = codec.encode(Weights(3, 30, arrays))
    half = codec.encode(Weights(3, 30, compact_weights(arrays)))
    decoded = codec.decode(Weights, half)
    assert decoded.arrays["conv.weight"].dtype == np.float16
    assert decoded.arrays["huge"].dtype == np.float32  # 1e6 does not fit: kept float32
    np.testing.assert_array_equal(decoded.arrays["huge"], arrays["huge"])
    for name in ("conv.weight", "fc.bias"):
        a = arrays[name]
        err = np.abs(decoded.arrays[name].astype(np.float32) - a)
        assert (err <= np.abs(a) * 2**-11 + 2**-24).all(), name
    payload = sum(a.nbytes for a in arrays.values())
    assert len(full) - len(half) == (arrays["conv.weight"].nbytes + arrays["fc.bias"].nbytes) // 2
    assert len(half) < payload


def test_a_compact_weights_message_is_checked_like_a_full_one():
    msg = Weights(3, 30, compact_weights(_arrays()))
    obj = msgpack.unpackb(codec.encode(msg), raw=False)
    obj["arrays"][0]["data"] = obj["arrays"][0]["data"][:-2]  # one float16 short
    with pytest.raises(ProtocolError, match=r"arrays\[0\]\.data"):
        codec.decode(Weights, msgpack.packb(obj))
    obj = msgpack.unpackb(codec.encode(msg), raw=False)
    obj["arrays"][1]["data"] = b"\x00\x7c" + obj["arrays"][1]["data"][2:]  # +inf in float16
    with pytest.raises(ProtocolError, match="finite"):
        codec.decode(Weights, msgpack.packb(obj))
    obj = msgpack.unpackb(codec.encode(msg), raw=False)
    obj["checksum"] ^= 1
    with pytest.raises(ProtocolError, match="checksum"):
        codec.decode(Weights, msgpack.packb(obj))
    obj = msgpack.unpackb(codec.encode(msg), raw=False)
    obj["arrays"][0]["dtype"] = "float64"
    with pytest.raises(ProtocolError, match=r"dtype"):
        codec.decode(Weights, msgpack.packb(obj))


def test_an_acting_process_loads_compact_weights_as_float32():
    arrays = _arrays()
    shapes = {k: a.shape for k, a in arrays.items()}
    inbox = WeightsInbox(logging.getLogger("test"), None, shapes)
    inbox.offer(codec.decode(Weights, codec.encode(Weights(4, 40, compact_weights(arrays)))))
    loaded = {}

    class Policy:
        def load_weights(self, got, checked):
            loaded.update(got)

    assert inbox.load_into(Policy()) is not None
    assert {a.dtype for a in loaded.values()} == {np.dtype(np.float32)}
    assert all(a.flags.writeable for a in loaded.values())
    np.testing.assert_allclose(loaded["fc.bias"], arrays["fc.bias"], rtol=2**-11)
    assert inbox.version == 4 and inbox.delivery.total == 1


def test_the_control_stream_repairs_a_lost_put_by_republishing_the_same_version(
    zenoh_session_factory, run_keys, wait_until
):
    learner, sim = zenoh_session_factory(), zenoh_session_factory()
    pub = LatchedPublisher(learner, run_keys, "control")
    assert pub.republish() is False  # nothing to repeat yet
    got = []
    sub = sim.declare_subscriber(run_keys.control, lambda s: got.append(s.payload.to_bytes()))
    wait_until(lambda: pub.has_subscribers, what="the control subscription")
    sent = pub.put(ExplorationControl(version=7, sigma=(0.2, 0.1), epsilon=0.5))
    assert pub.republish() is True
    wait_until(lambda: len(got) >= 2, what="the put and its repeat")
    assert got[0] == got[1] == sent
    assert codec.decode(ExplorationControl, got[1]).version == 7
    assert has_subscribers(pub._publisher)
    sub.undeclare()
    pub.undeclare()


def test_a_simulator_takes_a_republished_control_once_and_counts_nothing_refused():
    from protocol.limits import DEFAULT_LIMITS
    from services.runtime import Rejects
    from services.sim.service import ControlInbox

    rejects = Rejects(logging.getLogger("test"), "message")
    inbox = ControlInbox(2, DEFAULT_LIMITS, rejects)
    msg = ExplorationControl(version=7, sigma=(0.2, 0.1), epsilon=0.5)
    inbox.offer(msg)
    assert inbox.take(0) is not None
    inbox.offer(msg)  # the repeat
    assert inbox.take(0) is None
    assert rejects.total() == 0
