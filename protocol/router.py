"""``hddpg protocol router``: a Zenoh router for hddpg, from the same session helper.

For a single machine or a small lab without ``zenohd``::

    hddpg protocol router                                   # listens on tcp/0.0.0.0:7447
    hddpg protocol router --zenoh-listen tcp/127.0.0.1:7447
    hddpg protocol router --zenoh-config protocol/configs/router_acl.json5

It prints one line once it listens (``router listening on ...``) and runs until
interrupted, or, with ``--until-stdin-closes``, until its standard input closes (how
tests and benchmarks tie its life to their own). Keep the router in its own process:
with Zenoh 1.10 a router and a separate, slow subscribing session in one process lost
BLOCK messages (PROTOCOL.md §Zenoh behaviour worth knowing).
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from dataclasses import replace

from hddpg.errors import ConfigError
from protocol.errors import SessionError
from protocol.session import (
    add_session_arguments,
    loopback_endpoint,
    open_session,
    session_config_from_args,
)

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"


@contextlib.contextmanager
def router_process(
    endpoint: str | None = None, config_file: str | None = None, timeout_s: float = 60.0
) -> Iterator[str]:
    """Run ``protocol.router`` in a child process listening on ``endpoint``; yield it.

    Returns once the router listens; stops it (by closing its stdin) on exit.
    """
    endpoint = endpoint or loopback_endpoint()
    cmd = [
        sys.executable,
        "-m",
        "protocol.router",
        "--until-stdin-closes",
        "--zenoh-listen",
        endpoint,
    ]
    if config_file:
        cmd += ["--zenoh-config", config_file]
    proc = subprocess.Popen(
        cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        ready = threading.Timer(timeout_s, proc.kill)  # a router that never says so is killed
        ready.start()
        line = proc.stdout.readline() if proc.stdout else ""
        ready.cancel()
        if not line.startswith("router listening"):
            err = proc.stderr.read() if proc.stderr else ""
            raise SessionError(f"the router on {endpoint} did not start: {err.strip()[-500:]}")
        yield endpoint
    finally:
        if proc.stdin:
            proc.stdin.close()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def build_parser() -> argparse.ArgumentParser:
    invoked = sys.argv[0] if sys.argv[0].startswith("hddpg ") else "hddpg protocol router"
    parser = argparse.ArgumentParser(
        prog=invoked,  # `hddpg router` or `hddpg protocol router`, as the user typed it
        description="Run a Zenoh router for hddpg services. It listens on "
        f"{DEFAULT_LISTEN} (every interface) unless --zenoh-listen or a --zenoh-config "
        "file says where.",
    )
    parser.add_argument(
        "--until-stdin-closes", action="store_true", help="exit when standard input closes"
    )
    add_session_arguments(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    cfg = session_config_from_args(args, connect_means_client=False)
    if cfg.mode not in (None, "router"):
        raise ConfigError(f"--zenoh-mode: a router runs in router mode, not {cfg.mode!r}")
    cfg = replace(cfg, mode="router")
    if not cfg.listen and not cfg.config_file:
        cfg = replace(cfg, listen=(DEFAULT_LISTEN,))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with open_session(cfg) as session:
        print(f"router listening on {', '.join(cfg.listen) or '(config file)'} "
              f"zid={session.zid()}", flush=True)  # fmt: skip
        if args.until_stdin_closes:

            def stop_when_stdin_closes() -> None:
                sys.stdin.read()
                stop.set()

            threading.Thread(target=stop_when_stdin_closes, daemon=True).start()
        try:
            while not stop.wait(0.5):
                pass
        except KeyboardInterrupt:
            pass
    return 0


if __name__ == "__main__":
    from hddpg.entry import run_entry

    raise SystemExit(run_entry(main))
