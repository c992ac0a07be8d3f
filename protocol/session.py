"""The one way every hddpg service builds its Zenoh session (PROTOCOL.md §Sessions).

Settings come, from lowest to highest precedence, from a ``SessionConfig`` (an
experiment file's table), the environment (``HDDPG_ZENOH_MODE``, ``HDDPG_ZENOH_CONNECT``,
``HDDPG_ZENOH_LISTEN``, ``HDDPG_ZENOH_CONFIG``, ``HDDPG_ZENOH_MULTICAST``) and the command
line (``--zenoh-mode`` ...). A full Zenoh JSON5 file (``config_file``) is loaded first and
passed through untouched except for what is set explicitly, so TLS, user/password
authentication and access control need no code (see ``protocol/configs/``).

Multicast scouting is off unless asked for: on a shared network a run must not join
strangers by accident, and CI machines often have no multicast at all.
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import socket
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Literal

import zenoh

from hddpg.errors import ConfigError
from protocol.errors import EndpointInUseError, SessionError

Mode = Literal["peer", "client", "router"]
MODES: tuple[str, ...] = ("peer", "client", "router")

ENV_MODE = "HDDPG_ZENOH_MODE"
ENV_CONNECT = "HDDPG_ZENOH_CONNECT"
ENV_LISTEN = "HDDPG_ZENOH_LISTEN"
ENV_CONFIG = "HDDPG_ZENOH_CONFIG"
ENV_MULTICAST = "HDDPG_ZENOH_MULTICAST"

CLIENT_RECONNECT = {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2}
"""``connect/retry`` of a client session unless its config file sets one: how often it
tries to reach its router again after losing it (Zenoh 1.10 clients reconnect, and
re-declare their subscribers, queryables and liveliness tokens, by themselves)."""


@dataclass(frozen=True)
class SessionConfig:
    """How to open a Zenoh session; loadable with ``hddpg.config.from_mapping``.

    ``None`` and empty tuples mean "not set here": the Zenoh config file's value (or
    Zenoh's default) applies. Endpoints are Zenoh locators such as
    ``tcp/127.0.0.1:7447`` or ``tls/router.lab:7447``.
    """

    mode: Mode | None = None
    """peer (default when unset everywhere), client or router."""
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast_scouting: bool | None = None
    """None: off, unless the config file turns it on."""
    config_file: str | None = None
    """A full Zenoh JSON5 config file, loaded first."""

    def __post_init__(self) -> None:
        if self.mode is not None and self.mode not in MODES:
            raise ConfigError(
                f"session.mode: expected one of {', '.join(MODES)}, got {self.mode!r}"
            )
        for name in ("connect", "listen"):
            for i, ep in enumerate(getattr(self, name)):
                if not isinstance(ep, str) or "/" not in ep:
                    raise ConfigError(
                        f"session.{name}[{i}]: expected an endpoint like tcp/127.0.0.1:7447, "
                        f"got {ep!r}"
                    )

    def describe(self) -> str:
        """One line for logs: mode and endpoints (never the config file's content)."""
        parts = [f"mode={self.mode or ('(from config file)' if self.config_file else 'peer')}"]
        if self.connect:
            parts.append("connect=" + ",".join(self.connect))
        if self.listen:
            parts.append("listen=" + ",".join(self.listen))
        if self.config_file:
            parts.append(f"config={self.config_file}")
        return " ".join(parts)


def build_zenoh_config(cfg: SessionConfig) -> zenoh.Config:
    """The ``zenoh.Config`` for ``cfg`` (raises ``ConfigError`` naming what is wrong)."""
    if cfg.config_file:
        try:
            conf = zenoh.Config.from_file(cfg.config_file)
        except zenoh.ZError as e:
            raise ConfigError(
                f"session.config_file: cannot load {cfg.config_file!r}: {e}"
            ) from None
    else:
        conf = zenoh.Config()

    def insert(key: str, value: object, what: str) -> None:
        try:
            conf.insert_json5(key, json.dumps(value))
        except zenoh.ZError as e:
            raise ConfigError(f"session.{what}: Zenoh rejects {value!r}: {e}") from None

    if cfg.mode is not None:
        insert("mode", cfg.mode, "mode")
    if cfg.connect:
        insert("connect/endpoints", list(cfg.connect), "connect")
    if cfg.listen:
        insert("listen/endpoints", list(cfg.listen), "listen")
    multicast = cfg.multicast_scouting
    if multicast is None and _unset(conf, "scouting/multicast/enabled"):
        multicast = False
    if multicast is not None:
        insert("scouting/multicast/enabled", multicast, "multicast_scouting")
    # A router without multicast has nothing to scout for, yet waits scouting/delay
    # (500 ms by default) in zenoh.open; skip that wait unless the file asks for it.
    mode = json.loads(conf.get_json("mode")) or "peer"
    multicast_on = json.loads(conf.get_json("scouting/multicast/enabled"))
    if mode == "router" and not multicast_on and _unset(conf, "scouting/delay"):
        insert("scouting/delay", 0, "scouting_delay")
    # A client whose router went away retries with Zenoh's back-off, up to 4 s between
    # tries (measured: back 2.9 s after a router that was gone 12 s returned); retrying
    # at least every second bounds that, unless the file sets its own connect/retry.
    if mode == "client" and _unset(conf, "connect/retry"):
        insert("connect/retry", CLIENT_RECONNECT, "connect_retry")
    return conf


def open_session(cfg: SessionConfig) -> zenoh.Session:
    """Open the session (close it explicitly, or use it as a context manager).

    Raises ``SessionError`` when Zenoh cannot open it (an endpoint in use, no router to
    connect to in client mode) and ``ConfigError`` for an invalid configuration.
    """
    conf = build_zenoh_config(cfg)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as e:
        if "Address already in use" in str(e):  # one line, not Zenoh's Rust source paths
            busy = [ep for ep in cfg.listen if port_in_use(ep)] or list(cfg.listen[:1])
            if busy:
                raise EndpointInUseError(busy[0]) from None
        raise SessionError(f"cannot open a Zenoh session ({cfg.describe()}): {e}") from None


def _tcp_address(endpoint: str) -> tuple[int, str, int] | None:
    """(address family, host, port) of a ``tcp/`` or ``tls/`` endpoint, else None."""
    proto, _, rest = endpoint.partition("/")
    host, _, port = rest.split("#", 1)[0].split("?", 1)[0].rpartition(":")
    if proto not in ("tcp", "tls") or not port.isdigit() or not host:
        return None
    if host.startswith("[") and host.endswith("]"):
        return socket.AF_INET6, host[1:-1], int(port)
    return socket.AF_INET, host, int(port)


def port_in_use(endpoint: str) -> bool:
    """Whether a listener on ``endpoint`` would fail because its port is taken (a bind
    tried and undone at once; False for what is not TCP or cannot be resolved here)."""
    address = _tcp_address(endpoint)
    if address is None or address[2] == 0:
        return False
    family, host, port = address
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as Zenoh's listener does
        try:
            s.bind((host, port))
        except OSError as e:
            return e.errno == errno.EADDRINUSE
    return False


def with_free_port(endpoint: str) -> str:
    """``endpoint`` on a port free right now, same protocol and host (a loopback TCP
    endpoint for what is not TCP)."""
    address = _tcp_address(endpoint)
    if address is None:
        return loopback_endpoint()
    family, host, _ = address
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        port = s.getsockname()[1]
    proto, _, rest = endpoint.partition("/")
    return f"{proto}/{rest.split('#', 1)[0].split('?', 1)[0].rpartition(':')[0]}:{port}"


def _unset(conf: zenoh.Config, key: str) -> bool:
    return json.loads(conf.get_json(key)) is None


# ---------------------------------------------------------------- environment and CLI


def _split(value: str) -> tuple[str, ...]:
    return tuple(part.strip() for part in value.split(",") if part.strip())


def _parse_bool(value: str, where: str) -> bool:
    low = value.strip().lower()
    if low in ("1", "true", "yes", "on"):
        return True
    if low in ("0", "false", "no", "off"):
        return False
    raise ConfigError(f"{where}: expected true or false, got {value!r}")


def session_config_from_env(
    base: SessionConfig | None = None, env: Mapping[str, str] | None = None
) -> SessionConfig:
    """``base`` (default: all unset) overridden by the ``HDDPG_ZENOH_*`` variables that are set."""
    env = os.environ if env is None else env
    cfg = base or SessionConfig()
    changes: dict[str, object] = {}
    if env.get(ENV_MODE):
        mode = env[ENV_MODE].strip()
        if mode not in MODES:
            raise ConfigError(f"{ENV_MODE}: expected one of {', '.join(MODES)}, got {mode!r}")
        changes["mode"] = mode
    if env.get(ENV_CONNECT):
        changes["connect"] = _split(env[ENV_CONNECT])
    if env.get(ENV_LISTEN):
        changes["listen"] = _split(env[ENV_LISTEN])
    if env.get(ENV_CONFIG):
        changes["config_file"] = env[ENV_CONFIG]
    if env.get(ENV_MULTICAST):
        changes["multicast_scouting"] = _parse_bool(env[ENV_MULTICAST], ENV_MULTICAST)
    return replace(cfg, **changes)  # type: ignore[arg-type]


def add_session_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``--zenoh-*`` options (they override ``HDDPG_ZENOH_*`` and config files)."""
    g = parser.add_argument_group("zenoh session")
    g.add_argument(
        "--zenoh-mode",
        choices=MODES,
        default=None,
        help=f"(env {ENV_MODE}; client when only --zenoh-connect is given)",
    )
    g.add_argument(
        "--zenoh-connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help=f"endpoint to connect to, e.g. tcp/127.0.0.1:7447; repeatable or comma-separated "
        f"(env {ENV_CONNECT})",
    )
    g.add_argument(
        "--zenoh-listen",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help=f"endpoint to listen on; repeatable or comma-separated (env {ENV_LISTEN})",
    )
    g.add_argument(
        "--zenoh-config",
        default=None,
        metavar="FILE",
        help=f"full Zenoh JSON5 config file, e.g. for TLS or auth (env {ENV_CONFIG})",
    )
    g.add_argument(
        "--zenoh-multicast",
        action=argparse.BooleanOptionalAction,
        default=None,
        help=f"multicast scouting (default off; env {ENV_MULTICAST})",
    )


def session_config_from_args(
    args: argparse.Namespace,
    base: SessionConfig | None = None,
    env: Mapping[str, str] | None = None,
    *,
    connect_means_client: bool = True,
) -> SessionConfig:
    """``base`` < environment < command line, as parsed by ``add_session_arguments``.

    Endpoints to connect to with no mode set anywhere (and no Zenoh config file, which
    may set one) make a client: a peer would also wait for multicast peers and, with
    multicast off, can sit connected to nothing useful and print nothing. A router
    (``connect_means_client=False``) connects to other routers as a router."""
    cfg = session_config_from_env(base, env)
    changes: dict[str, object] = {}
    if args.zenoh_mode is not None:
        changes["mode"] = args.zenoh_mode
    if args.zenoh_connect:
        changes["connect"] = tuple(ep for arg in args.zenoh_connect for ep in _split(arg))
    if args.zenoh_listen:
        changes["listen"] = tuple(ep for arg in args.zenoh_listen for ep in _split(arg))
    if args.zenoh_config is not None:
        changes["config_file"] = args.zenoh_config
    if args.zenoh_multicast is not None:
        changes["multicast_scouting"] = args.zenoh_multicast
    cfg = replace(cfg, **changes)  # type: ignore[arg-type]
    if connect_means_client and cfg.mode is None and cfg.connect and not cfg.config_file:
        cfg = replace(cfg, mode="client")
    return cfg


# ---------------------------------------------------------------- loopback helpers

LOCAL_ROUTER = "tcp/127.0.0.1:7447"
"""The endpoint ``hddpg up`` listens on by default; every service and tool is a client of
it when nothing (arguments, environment, experiment file) says how to connect."""


def or_local_router(cfg: SessionConfig) -> SessionConfig:
    """``cfg``, or a client of ``LOCAL_ROUTER`` when it sets no mode, endpoint or file."""
    if cfg.mode is None and not cfg.connect and not cfg.config_file:
        return replace(cfg, mode="client", connect=(LOCAL_ROUTER,))
    return cfg


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` right now (the OS picks it; tests listen on it next)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def loopback_endpoint(port: int | None = None) -> str:
    """``tcp/127.0.0.1:<port>``, on a free port when none is given."""
    return f"tcp/127.0.0.1:{free_tcp_port() if port is None else port}"


def loopback_router_config(endpoint: str | None = None) -> SessionConfig:
    """A router listening on loopback only, multicast off (tests, benchmarks, single host)."""
    return SessionConfig(mode="router", listen=(endpoint or loopback_endpoint(),))


def loopback_client_config(
    router_endpoint: str, mode: Literal["client", "peer"] = "client"
) -> SessionConfig:
    """A client (or peer) connected to a loopback router; a peer listens on loopback only."""
    listen = ("tcp/127.0.0.1:0",) if mode == "peer" else ()
    return SessionConfig(mode=mode, connect=(router_endpoint,), listen=listen)
