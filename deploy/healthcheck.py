"""Docker healthcheck for hddpg containers: exit 0 when healthy, 1 when not.

    python deploy/healthcheck.py router             # a Zenoh client session opens
    python deploy/healthcheck.py learner [--run ID] # ...and alive/learner/* has a token

``router`` is healthy when a client session to it opens, i.e. it accepts Zenoh sessions.
A service (learner, evaluator, sim) is healthy when its liveliness token
``hddpg/v1/<run>/alive/<service>/*`` is visible through the router: it runs, its session
is up and it got past its start-up (the token is declared once the service is ready).

The session is built like every service's (protocol.session): ``HDDPG_ZENOH_*``
variables, then ``--zenoh-*`` options, else a client of ``tcp/127.0.0.1:7447``. The run
id is ``--run`` or ``HDDPG_RUN``. compose.yaml sets both for every hddpg container.
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import replace

import zenoh

from hddpg.errors import HddpgError
from protocol.keys import Keys
from protocol.session import (
    LOCAL_ROUTER,
    SessionConfig,
    add_session_arguments,
    open_session,
    session_config_from_args,
)

SERVICES = ("router", "learner", "evaluator", "sim")


def alive_instances(
    session: zenoh.Session, run_id: str, service: str, timeout_s: float
) -> list[str]:
    """Instance names of ``service``'s liveliness tokens in ``run_id``, as the router sees them."""
    key_expr = f"{Keys(run_id).prefix}/alive/{service}/*"
    replies = session.liveliness().get(key_expr, timeout=timeout_s)
    return sorted(str(r.ok.key_expr).rsplit("/", 1)[-1] for r in replies if r.ok is not None)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="healthcheck.py", description="Docker healthcheck of an hddpg container."
    )
    parser.add_argument("service", choices=SERVICES, help="what to check")
    parser.add_argument("--run", default=None, help="run id (default: $HDDPG_RUN)")
    parser.add_argument("--timeout-s", type=float, default=3.0, help="liveliness query timeout (3)")
    add_session_arguments(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    run_id = args.run or os.environ.get("HDDPG_RUN")
    if args.service != "router" and not run_id:
        print("unhealthy: no run id (--run or HDDPG_RUN)", file=sys.stderr)
        return 1
    cfg = session_config_from_args(args, SessionConfig(mode="client"))
    if not cfg.connect and not cfg.config_file:
        cfg = replace(cfg, connect=(LOCAL_ROUTER,))
    try:
        session = open_session(cfg)
    except HddpgError as e:
        print(f"unhealthy: {e}", file=sys.stderr)
        return 1
    try:
        if args.service == "router":
            print(f"healthy: router reached ({cfg.describe()})")
            return 0
        names = alive_instances(session, run_id, args.service, args.timeout_s)
    finally:
        session.close()
    if not names:
        print(f"unhealthy: no {args.service} of run {run_id} is alive", file=sys.stderr)
        return 1
    print(f"healthy: {args.service} {', '.join(names)} of run {run_id} alive")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
