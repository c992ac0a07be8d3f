"""``python -m services.learner --config FILE [--run ID] [--zenoh-connect ...]``
(also ``hddpg learner``): the learner service of one run (services/README.md)."""

from __future__ import annotations

import argparse

from hddpg.entry import run_entry
from services.runtime import Service, ServiceContext, StopSignal, service_main


def build(ctx: ServiceContext, stop: StopSignal) -> Service:
    from services.learner.service import LearnerService  # torch: only when it runs

    return LearnerService(ctx, stop)


def check(ctx: ServiceContext) -> None:
    """The learner's device exists (``learner.device``), before the run folder is made."""
    from agents.common.device import select_device

    select_device(ctx.experiment.learner.device)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--no-replay",
        action="store_true",
        help="resume from the newest checkpoint without its replay file (replay refills "
        "from the simulators): for a run whose replay files are damaged",
    )


def main(argv: list[str] | None = None) -> int:
    return service_main(
        "learner",
        "The learner: replay, rate limiter, all networks, weights, checkpoints. "
        "Resumes from the newest checkpoint of the run folder that verifies.",
        argv,
        build,
        lock_role="learner",
        check=check,
        add_arguments=add_arguments,
    )


if __name__ == "__main__":
    raise SystemExit(run_entry(main))
