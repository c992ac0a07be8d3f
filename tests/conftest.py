"""Shared fixtures: real Zenoh sessions on loopback for every test that talks over Zenoh.

Every session here has multicast scouting off and uses free TCP ports on 127.0.0.1, so
tests never reach the network, never collide with each other, and never find a stray
router on the machine. Build on these rather than opening sessions by hand.

Fixtures
--------
``zenoh_router`` -> str
    The endpoint (``"tcp/127.0.0.1:<port>"``) of one router shared by the whole test
    session, running in its own process (``protocol.router.router_process``) as in a
    deployment. Tests stay apart by run id (``run_keys``). It is a separate process on
    purpose: with Zenoh 1.10 a router and a slow subscribing session in the same process
    lost BLOCK messages. A test that needs a router of its own (other config, to stop it)
    uses ``with router_process(...) as endpoint:`` or ``open_session(loopback_router_config())``.
``zenoh_session_factory`` -> ``open(mode="client", *, endpoint=None) -> zenoh.Session``
    Opens client (default) or peer sessions connected to ``zenoh_router`` (or to
    ``endpoint``); every session it opened is closed at teardown, before the router.
``zenoh_session`` -> zenoh.Session
    One client session connected to ``zenoh_router`` (the common case).
``run_keys`` -> protocol.keys.Keys
    Keys of a run id unique to this test, so two tests can never see each other's data.
``wait_until`` -> ``wait(predicate, timeout_s=10.0, what="condition")``
    Polls ``predicate()`` until it is truthy and returns its value, or fails the test
    naming ``what`` after ``timeout_s``. Use it instead of ``time.sleep``: e.g.
    ``wait_until(lambda: has_subscribers(publisher), what="subscriber declared")``
    (``protocol.streams.has_subscribers``) before the first put, since a put made before
    the subscription has propagated is not seen.

Helpers importable from the package: ``protocol.session.free_tcp_port()``,
``protocol.session.loopback_endpoint()``, ``loopback_router_config()``,
``loopback_client_config(endpoint, mode)``, ``protocol.router.router_process()``,
``protocol.streams.has_subscribers(publisher)``.
"""

from __future__ import annotations

import sys
import time
import uuid
from collections.abc import Callable, Iterator
from typing import Any, Literal

import pytest
import zenoh

from protocol.keys import Keys
from protocol.router import router_process
from protocol.session import loopback_client_config, open_session


@pytest.fixture(autouse=True)
def _torch_flushes_no_subnormals_after_a_test() -> Iterator[None]:
    """A service built in this process (learner, simulator, evaluator, ``inprocess``)
    sets torch's process-wide flush-to-zero (``configure_cpu``); undo it after each
    test so the next starts from torch's default (hypothesis refuses to draw subnormal
    floats while it is on)."""
    yield
    if (torch := sys.modules.get("torch")) is not None:
        torch.set_flush_denormal(False)


@pytest.fixture(scope="session")
def zenoh_router() -> Iterator[str]:
    with router_process() as endpoint:
        yield endpoint


@pytest.fixture
def zenoh_session_factory(
    zenoh_router: str,
) -> Iterator[Callable[..., zenoh.Session]]:
    opened: list[zenoh.Session] = []

    def open_one(
        mode: Literal["client", "peer"] = "client", *, endpoint: str | None = None
    ) -> zenoh.Session:
        session = open_session(loopback_client_config(endpoint or zenoh_router, mode))
        opened.append(session)
        return session

    try:
        yield open_one
    finally:
        for session in reversed(opened):
            session.close()


@pytest.fixture
def zenoh_session(zenoh_session_factory: Callable[..., zenoh.Session]) -> zenoh.Session:
    return zenoh_session_factory()


@pytest.fixture
def run_keys(request: pytest.FixtureRequest) -> Keys:
    name = "".join(c if c.isalnum() else "-" for c in request.node.name)[:40].strip("-")
    return Keys(f"t-{name or 'test'}-{uuid.uuid4().hex[:8]}")


def _wait_until(
    predicate: Callable[[], Any], timeout_s: float = 10.0, what: str = "condition"
) -> Any:
    deadline = time.monotonic() + timeout_s
    delay = 0.001
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(delay)
        delay = min(delay * 2, 0.05)


@pytest.fixture
def wait_until() -> Callable[..., Any]:
    return _wait_until
