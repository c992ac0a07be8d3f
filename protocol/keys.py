"""Key expressions of one run: ``hddpg/v1/<run_id>/...`` (PROTOCOL.md §Keys).

The protocol version is a plain chunk (``v1``) and the run id the next one, so two runs
sharing a Zenoh network never see each other's data and a v2 process never matches a v1
one. Every name that becomes a key chunk (run id, simulator id, service, instance) obeys
``NAME_PATTERN``: it can hold no ``/`` and none of Zenoh's wildcard or verbatim
characters, so a name can never widen a subscription by accident.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import TypeGuard

from hddpg.errors import ConfigError
from protocol.errors import ProtocolError

ROOT = "hddpg"
PROTOCOL_VERSION = 1
VERSION_CHUNK = f"v{PROTOCOL_VERSION}"

NAME_PATTERN = r"[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}"
"""One key chunk: a letter or digit, then up to 63 letters, digits, ``_``, ``.``, ``-``."""
_NAME = re.compile(NAME_PATTERN)

# stream name -> key suffix under the run prefix; "{}" marks one name chunk
STREAM_SUFFIXES: dict[str, str] = {
    "experience": "experience/{sim}",
    "weights": "weights",
    "weights_latest": "weights/latest",
    "status": "learner/status",
    "control": "control/exploration",
    "control_latest": "control/exploration/latest",
    "eval": "eval/{evaluator}",
    "metrics": "metrics/{service}/{instance}",
    "alive": "alive/{service}/{instance}",
}


def is_valid_name(name: object) -> TypeGuard[str]:
    """Whether ``name`` may be used as a run id, simulator id, service or instance name."""
    return isinstance(name, str) and _NAME.fullmatch(name) is not None


def validate_name(name: object, what: str = "run_id") -> str:
    """Return ``name`` if it is a valid key chunk, else raise ``ConfigError`` naming ``what``.

    Names come from configuration and command lines, hence ``ConfigError``; a bad name
    *arriving in a message* is a ``ProtocolError`` raised by the decoder instead.
    """
    if not is_valid_name(name):
        raise ConfigError(
            f"{what}: expected 1-64 characters of letters, digits, '_', '.', '-' starting "
            f"with a letter or digit, got {name!r}"
        )
    return str(name)


def check_key_expr(key_expr: str, what: str = "KEY_EXPR") -> str:
    """Return ``key_expr`` if Zenoh accepts it as a key expression, else ``ConfigError``
    saying why (``a//b``: empty chunks), instead of a ``zenoh.ZError`` traceback."""
    import zenoh

    try:
        zenoh.KeyExpr(key_expr)
    except zenoh.ZError as e:
        reason = str(e).split(" at /", 1)[0]  # drop the Rust source location
        raise ConfigError(f"{what} {key_expr!r}: not a Zenoh key expression ({reason})") from None
    return key_expr


@dataclass(frozen=True)
class Keys:
    """All key expressions of run ``run_id``.

    >>> Keys("exp1").experience("sim-0")
    'hddpg/v1/exp1/experience/sim-0'
    """

    run_id: str

    def __post_init__(self) -> None:
        validate_name(self.run_id, "run_id")

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{VERSION_CHUNK}/{self.run_id}"

    @property
    def everything(self) -> str:
        """Matches every key of this run (what ``protocol check`` subscribes to)."""
        return f"{self.prefix}/**"

    def experience(self, sim: str) -> str:
        return f"{self.prefix}/experience/{validate_name(sim, 'sim')}"

    @property
    def all_experience(self) -> str:
        return f"{self.prefix}/experience/*"

    @property
    def weights(self) -> str:
        return f"{self.prefix}/weights"

    @property
    def weights_latest(self) -> str:
        """Served by the learner's queryable: ``get`` it to receive the newest Weights."""
        return f"{self.prefix}/weights/latest"

    @property
    def status(self) -> str:
        return f"{self.prefix}/learner/status"

    @property
    def control(self) -> str:
        return f"{self.prefix}/control/exploration"

    @property
    def control_latest(self) -> str:
        """Served by the control publisher's queryable: the newest ExplorationControl."""
        return f"{self.prefix}/control/exploration/latest"

    def eval(self, evaluator: str) -> str:
        return f"{self.prefix}/eval/{validate_name(evaluator, 'evaluator')}"

    @property
    def all_eval(self) -> str:
        return f"{self.prefix}/eval/*"

    def metrics(self, service: str, instance: str) -> str:
        service = validate_name(service, "service")
        return f"{self.prefix}/metrics/{service}/{validate_name(instance, 'instance')}"

    @property
    def all_metrics(self) -> str:
        return f"{self.prefix}/metrics/**"

    def alive(self, service: str, instance: str) -> str:
        """Liveliness token key of one running service instance."""
        service = validate_name(service, "service")
        return f"{self.prefix}/alive/{service}/{validate_name(instance, 'instance')}"

    @property
    def all_alive(self) -> str:
        return f"{self.prefix}/alive/**"


@dataclass(frozen=True)
class ParsedKey:
    """What a concrete key names: its run, its stream and the name chunks in it."""

    run_id: str
    stream: str
    names: dict[str, str]


def parse_key(key: str) -> ParsedKey:
    """Classify a concrete key of any run, or raise ``ProtocolError`` naming ``key``.

    >>> parse_key("hddpg/v1/exp1/metrics/sim/3").names
    {'service': 'sim', 'instance': '3'}
    """
    chunks = str(key).split("/")
    if len(chunks) < 4 or chunks[0] != ROOT:
        raise ProtocolError("key", f"'{ROOT}/{VERSION_CHUNK}/<run_id>/<stream>...'", repr(key))
    if chunks[1] != VERSION_CHUNK:
        raise ProtocolError("key", f"protocol version chunk {VERSION_CHUNK!r}", repr(chunks[1]))
    if not is_valid_name(chunks[2]):
        raise ProtocolError("key.run_id", f"a name matching {NAME_PATTERN}", repr(chunks[2]))
    rest = chunks[3:]
    for stream, suffix in STREAM_SUFFIXES.items():
        pattern = suffix.split("/")
        if len(pattern) != len(rest):
            continue
        names: dict[str, str] = {}
        for want, got in zip(pattern, rest, strict=True):
            if want.startswith("{"):
                if not is_valid_name(got):
                    break
                names[want[1:-1]] = got
            elif want != got:
                break
        else:
            return ParsedKey(chunks[2], stream, names)
    raise ProtocolError("key", "one of the streams in PROTOCOL.md §Keys", repr("/".join(rest)))
