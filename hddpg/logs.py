"""Logging set-up shared by every service: one format naming the service and the run."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from hddpg.errors import ConfigError

LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")


def check_log_level(value: str) -> str:
    """``value`` as a logging level name (any case), or ``ConfigError`` naming the choices:
    checked before a command starts anything, so a typo never reaches a child process."""
    level = str(value).strip().upper()
    if level not in LEVELS:
        raise ConfigError(f"--log-level: expected one of {', '.join(LEVELS)}, got {value!r}")
    return level


def setup_logging(
    service: str, run_id: str = "-", *, level: str | int = "INFO", file: str | Path | None = None
) -> logging.Logger:
    """Configure the root logger once per process and return the service's logger.

    Every line carries ``service`` and ``run_id`` so the logs of many processes can be
    merged and still read. With ``file`` the same lines also go to that file.
    """
    fmt = logging.Formatter(
        f"%(asctime)s %(levelname)s {service}[{run_id}] %(name)s: %(message)s",
        datefmt="%H:%M:%S",
    )
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if file is not None:
        Path(file).parent.mkdir(parents=True, exist_ok=True)
        handlers.append(logging.FileHandler(file))
    for h in handlers:
        h.setFormatter(fmt)
        root.addHandler(h)
    root.setLevel(level)
    return logging.getLogger(service)
