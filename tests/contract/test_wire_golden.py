"""Golden vectors: the v1 bytes of one example per message type are frozen.

If a test here fails, the codec changed what v1 puts on the wire, which breaks every
other implementation of the protocol. Either undo the change or make it a v2.
"""

import pytest
from make_golden import golden_messages, golden_path
from wire_testing import assert_same_message

from protocol import codec

GOLDEN = golden_messages()


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_golden_bytes_decode_to_the_example_field_by_field(name):
    msg = GOLDEN[name]
    decoded = codec.decode(type(msg), golden_path(name, msg).read_bytes())
    assert_same_message(decoded, msg)


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_encoding_the_example_reproduces_the_golden_bytes_exactly(name):
    msg = GOLDEN[name]
    assert codec.encode(msg) == golden_path(name, msg).read_bytes()


def test_every_message_type_has_a_golden_vector():
    from protocol.messages import MESSAGE_TYPES

    assert {type(m) for m in GOLDEN.values()} == set(MESSAGE_TYPES)
    for name, msg in GOLDEN.items():
        assert golden_path(name, msg).is_file(), name


def test_golden_json_messages_are_plain_json_readable_without_our_code():
    import json

    for name, msg in GOLDEN.items():
        if codec.encoding_of(msg).startswith("application/json"):
            obj = json.loads(golden_path(name, msg).read_text())
            assert obj["schema"] == f"hddpg.v1.{name}"
