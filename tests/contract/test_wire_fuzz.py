"""Fuzzed bytes: decoders raise ProtocolError and nothing else, and never hang.

Three sources of bad bytes per message type: uniformly random bytes, golden messages
with random bytes flipped, cut or spliced in, and msgpack/JSON documents of random
structure (valid syntax, nonsense content), which reach the deeper checks.
"""

import contextlib
import json
import random

import msgpack
import pytest
from make_golden import golden_messages
from wire_testing import mutations

from protocol import codec
from protocol.errors import ProtocolError
from protocol.messages import MESSAGE_TYPES

GOLDEN = {type(m): codec.encode(m) for m in golden_messages().values()}
N = 1500  # per source and type: 3 sources x 6 types x 1500 = 27 000 inputs


def decode_or_protocol_error(cls, data):
    with contextlib.suppress(ProtocolError):  # anything else propagates and fails the test
        codec.decode(cls, data)


def random_value(rng, depth=0):
    kinds = ["int", "float", "str", "bytes", "none", "bool"] + (
        ["list", "map"] if depth < 4 else []
    )
    kind = rng.choice(kinds)
    if kind == "int":
        return rng.choice([0, -1, 1, 2**63, -(2**63), 2**64 - 1, rng.randint(-1000, 1000)])
    if kind == "float":
        return rng.choice([0.0, -0.0, 1e308, float("nan"), float("inf"), rng.random()])
    if kind == "str":
        return rng.choice(["", "float32", "int64", "bool", "uint8", "hddpg.v1.Weights", "x" * 300])
    if kind == "bytes":
        return rng.randbytes(rng.randint(0, 64))
    if kind == "none":
        return None
    if kind == "bool":
        return rng.random() < 0.5
    if kind == "list":
        return [random_value(rng, depth + 1) for _ in range(rng.randint(0, 5))]
    return {rng.choice(["dtype", "shape", "data", "name", "x"]): random_value(rng, depth + 1)
            for _ in range(rng.randint(0, 4))}  # fmt: skip


def structured(rng, cls, good):
    """The golden message with one field replaced by a random value."""
    bulk = codec.encoding_of(cls).startswith("application/msgpack")
    obj = msgpack.unpackb(good, raw=False) if bulk else json.loads(good)
    key = rng.choice(list(obj))
    value = random_value(rng)
    target = obj
    if isinstance(obj[key], dict) and rng.random() < 0.5 and obj[key]:
        target, key = obj[key], rng.choice(list(obj[key]))
    elif isinstance(obj[key], list) and obj[key] and rng.random() < 0.5:
        target, key = obj[key], rng.randrange(len(obj[key]))
    target[key] = value
    if bulk:
        return msgpack.packb(obj, use_bin_type=True)
    return json.dumps(obj, allow_nan=True, default=lambda b: b.hex()).encode()


@pytest.mark.timeout(60)
@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=lambda c: c.__name__)
def test_random_bytes_raise_only_protocol_errors(cls):
    rng = random.Random(f"random-{cls.__name__}")
    for _ in range(N):
        decode_or_protocol_error(cls, rng.randbytes(rng.randint(0, 300)))


@pytest.mark.timeout(60)
@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=lambda c: c.__name__)
def test_mutated_golden_messages_raise_only_protocol_errors(cls):
    rng = random.Random(f"mutate-{cls.__name__}")
    for _ in range(N):
        decode_or_protocol_error(cls, mutations(rng, GOLDEN[cls]))


@pytest.mark.timeout(60)
@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=lambda c: c.__name__)
def test_well_formed_documents_with_nonsense_fields_raise_only_protocol_errors(cls):
    rng = random.Random(f"structured-{cls.__name__}")
    rejected = 0
    for _ in range(N):
        try:
            codec.decode(cls, structured(rng, cls, GOLDEN[cls]))
        except ProtocolError:
            rejected += 1
    assert rejected > N // 2  # most replacements must be caught, not waved through
