"""Key expressions: one run's keys, name validation and classification of any key."""

import pytest
import zenoh

from hddpg.errors import ConfigError
from protocol.errors import ProtocolError
from protocol.keys import STREAM_SUFFIXES, Keys, parse_key, validate_name


def every_key(keys):
    return {
        "experience": keys.experience("sim-0"),
        "weights": keys.weights,
        "weights_latest": keys.weights_latest,
        "status": keys.status,
        "control": keys.control,
        "control_latest": keys.control_latest,
        "eval": keys.eval("eval-0"),
        "metrics": keys.metrics("learner", "0"),
        "alive": keys.alive("sim", "sim-0"),
    }


def test_keys_carry_the_version_and_the_run_as_plain_chunks():
    keys = Keys("exp1")
    assert keys.prefix == "hddpg/v1/exp1"
    assert keys.experience("sim-3") == "hddpg/v1/exp1/experience/sim-3"
    assert keys.weights_latest == "hddpg/v1/exp1/weights/latest"
    assert keys.metrics("sim", "3") == "hddpg/v1/exp1/metrics/sim/3"
    assert keys.alive("learner", "0") == "hddpg/v1/exp1/alive/learner/0"


def test_every_stream_has_a_key_that_parses_back_to_it():
    keys = Keys("exp1")
    table = every_key(keys)
    assert set(table) == set(STREAM_SUFFIXES)
    for stream, key in table.items():
        parsed = parse_key(key)
        assert (parsed.run_id, parsed.stream) == ("exp1", stream)
    assert parse_key(table["metrics"]).names == {"service": "learner", "instance": "0"}


def test_the_wildcard_keys_match_exactly_their_streams():
    keys = Keys("exp1")
    table = every_key(keys)
    wildcards = {
        keys.all_experience: {"experience"},
        keys.all_eval: {"eval"},
        keys.all_metrics: {"metrics"},
        keys.all_alive: {"alive"},
        keys.everything: set(table),
    }
    for expr, streams in wildcards.items():
        matched = {s for s, k in table.items() if zenoh.KeyExpr(expr).intersects(zenoh.KeyExpr(k))}
        assert matched == streams, expr
    assert not zenoh.KeyExpr(keys.weights).intersects(zenoh.KeyExpr(keys.weights_latest))


def test_two_runs_never_share_a_key():
    a, b = every_key(Keys("run-a")), every_key(Keys("run-b"))
    for ka in a.values():
        assert not zenoh.KeyExpr(Keys("run-b").everything).intersects(zenoh.KeyExpr(ka))
    assert not set(a.values()) & set(b.values())


@pytest.mark.parametrize(
    "name", ["", "a/b", "*", "a*", "**", "$x", "a?b", "a#b", "-lead", "@admin", "é", "x" * 65, 5]
)
def test_names_that_could_widen_a_key_are_refused(name):
    with pytest.raises(ConfigError, match="run_id: expected"):
        validate_name(name)
    with pytest.raises(ConfigError):
        Keys(name)


def test_names_of_64_safe_characters_are_accepted():
    assert validate_name("A" + "b.-_9" * 12 + "zz") and Keys("0")


@pytest.mark.parametrize(
    ("key", "field"),
    [
        ("other/v1/r/weights", "key"),
        ("hddpg/v2/r/weights", "key"),
        ("hddpg/v1/r*/weights", "key.run_id"),
        ("hddpg/v1/r/unknown", "key"),
        ("hddpg/v1/r/experience", "key"),
        ("hddpg/v1/r/experience/a/b", "key"),
        ("hddpg/v1/r/metrics/sim", "key"),
    ],
)
def test_keys_outside_the_spec_are_protocol_errors(key, field):
    with pytest.raises(ProtocolError) as info:
        parse_key(key)
    assert info.value.field == field
