"""``python -m services.sim --config FILE [--instance ID] [--zenoh-connect ...]`` (also
``hddpg sim``): one simulator of a run; any number may join or leave (services/README.md).

(``hddpg sim show`` — the pictures — is ``python -m services.sim.show``.)
"""

from __future__ import annotations

import os
import re
import socket

from services.runtime import service_main


def default_sim_id() -> str:
    """``<host>-<pid>``: unique among simulators started by hand on several machines."""
    host = re.sub(r"[^A-Za-z0-9_.\-]", "-", socket.gethostname())[:40].strip("-.") or "sim"
    return f"{host}-{os.getpid()}"


def main(argv: list[str] | None = None) -> int:
    def build(ctx, stop):
        from services.sim.service import SimService

        return SimService(ctx, stop)

    return service_main(
        "sim",
        "A simulator: steps one environment with the latest weights and streams experience "
        "to the learner. --instance is the simulator id (a key chunk).",
        argv,
        build,
        default_instance=default_sim_id(),
        create_folder=False,
    )


if __name__ == "__main__":
    from hddpg.cli import run_entry

    raise SystemExit(run_entry(main))
