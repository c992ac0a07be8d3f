"""``python -m services.learner --config FILE [--run ID] [--zenoh-connect ...]``
(also ``hddpg learner``): the learner service of one run (services/README.md)."""

from __future__ import annotations

import argparse

from services.runtime import StopSignal, add_service_arguments, service_context


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="hddpg learner",
        description="The learner: replay, rate limiter, all networks, weights, checkpoints. "
        "Resumes from the newest checkpoint of the run folder.",
    )
    add_service_arguments(parser, default_instance="0")
    args = parser.parse_args(argv)
    stop = StopSignal().install()
    ctx = service_context("learner", args)
    ctx.folder.create(ctx.experiment.source)

    from services.learner.service import LearnerService

    return LearnerService(ctx, stop).run()


if __name__ == "__main__":
    from hddpg.cli import run_entry

    raise SystemExit(run_entry(main))
