"""``python -m services.sim --config FILE [--instance ID] [--zenoh-connect ...]`` (also
``hddpg sim``): one simulator of a run; any number may join or leave (services/README.md).

(``hddpg sim show`` — the pictures — is ``python -m services.sim.show``.)
"""

from __future__ import annotations

import argparse
import os
import re
import socket

from services.runtime import StopSignal, add_service_arguments, service_context


def default_sim_id() -> str:
    """``<host>-<pid>``: unique among simulators started by hand on several machines."""
    host = re.sub(r"[^A-Za-z0-9_.\-]", "-", socket.gethostname())[:40].strip("-.") or "sim"
    return f"{host}-{os.getpid()}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="hddpg sim",
        description="A simulator: steps one environment with the latest weights and streams "
        "experience to the learner. --instance is the simulator id (a key chunk).",
    )
    add_service_arguments(parser, default_instance=default_sim_id())
    args = parser.parse_args(argv)
    stop = StopSignal().install()
    ctx = service_context("sim", args)

    from services.sim.service import SimService

    return SimService(ctx, stop).run()


if __name__ == "__main__":
    from hddpg.cli import run_entry

    raise SystemExit(run_entry(main))
