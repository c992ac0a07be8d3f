"""``python -m deploy.netlab.observe``: the lab's tap, run inside the router's namespace
(an unshaped local connection, as a monitoring process on the router's machine would
be). It writes one JSON line per message it sees — every service's Metrics, the
learner's status, evaluation results, liveliness joins and leaves — with its arrival
time on the host's monotonic clock (one clock for every namespace), until SIGTERM or
``--duration``. Weights are not subscribed: a tap must not add a 4 MB copy per version.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import IO

import zenoh

from protocol.session import SessionConfig, open_session


class JsonLines:
    """One line per sample, written whole under a lock (Zenoh calls from its threads)."""

    def __init__(self, out: IO[str]) -> None:
        self.out = out
        self.lock = threading.Lock()

    def write(self, kind: str, key: str, data: object) -> None:
        line = json.dumps({"t": time.monotonic(), "kind": kind, "key": key, "data": data})
        with self.lock:
            self.out.write(line + "\n")
            self.out.flush()

    def json_sample(self, kind: str) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            try:
                data = json.loads(sample.payload.to_bytes())
            except ValueError:
                return
            self.write(kind, str(sample.key_expr), data)

        return on_sample

    def on_alive(self, sample: zenoh.Sample) -> None:
        kind = "join" if sample.kind == zenoh.SampleKind.PUT else "leave"
        self.write(kind, str(sample.key_expr), None)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m deploy.netlab.observe")
    parser.add_argument("--connect", required=True, help="the router's endpoint")
    parser.add_argument("--run", required=True, help="run id")
    parser.add_argument("--out", required=True, help="JSON-lines file to append to")
    parser.add_argument("--duration", type=float, default=3600.0, help="stop after S seconds")
    args = parser.parse_args(argv)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    prefix = f"hddpg/v1/{args.run}"
    cfg = SessionConfig(mode="client", connect=(args.connect,), multicast_scouting=False)
    with open(args.out, "a") as out:
        lines = JsonLines(out)
        session = open_session(cfg)
        subs = [
            session.declare_subscriber(f"{prefix}/metrics/**", lines.json_sample("metrics")),
            session.declare_subscriber(f"{prefix}/learner/status", lines.json_sample("status")),
            session.declare_subscriber(f"{prefix}/eval/*", lines.json_sample("eval")),
            session.liveliness().declare_subscriber(
                f"{prefix}/alive/**", lines.on_alive, history=True
            ),
        ]
        print("observer ready", flush=True)
        stop.wait(args.duration)
        for s in subs:
            s.undeclare()
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
