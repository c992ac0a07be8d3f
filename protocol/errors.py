"""Typed errors of the wire protocol.

Every way a message can be wrong ends in one ``ProtocolError`` that names the field
path (``ExperienceBatch.rewards``, ``Weights.arrays[3].shape``) and says what was
expected and what arrived, so a person writing their own simulator can fix it from one
line. Services catch it per message, count it and carry on: bad bytes never crash them.
"""

from __future__ import annotations

from hddpg.errors import HddpgError


class ProtocolError(HddpgError, ValueError):
    """A message (or a key) does not follow PROTOCOL.md.

    ``field`` is the dotted path of the offending field, ``expected`` what the spec
    requires and ``got`` a short description of what arrived.
    """

    def __init__(self, field: str, expected: str, got: str = "") -> None:
        self.field = field
        self.expected = expected
        self.got = got
        text = f"{field}: expected {expected}"
        if got:
            text += f", got {got}"
        super().__init__(text)

    def __reduce__(self) -> tuple[type[ProtocolError], tuple[str, str, str]]:
        # keep the three parts when sent through multiprocessing
        return (type(self), (self.field, self.expected, self.got))


class SessionError(HddpgError):
    """A Zenoh session could not be built or opened (bad config file, endpoint in use)."""


class EndpointInUseError(SessionError):
    """A session could not listen on ``endpoint``: something else listens there already."""

    def __init__(self, endpoint: str) -> None:
        self.endpoint = endpoint
        super().__init__(
            f"cannot listen on {endpoint}: {port_of(endpoint)} is in use (another run?)"
        )


def port_of(endpoint: str) -> str:
    """``port 7447`` of ``tcp/127.0.0.1:7447`` (the endpoint itself if it has none)."""
    port = endpoint.split("#", 1)[0].split("?", 1)[0].rpartition(":")[2]
    return f"port {port}" if port.isdigit() else endpoint
