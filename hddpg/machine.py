"""A short description of the machine a figure was measured on (benchmarks, results)."""

from __future__ import annotations

import contextlib
import os
import platform
from collections.abc import Sequence
from importlib import metadata

PACKAGES = ("torch", "pybullet", "eclipse-zenoh", "numpy")


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else what ``platform`` knows."""
    cpu = platform.processor() or "unknown cpu"
    with contextlib.suppress(OSError, StopIteration), open("/proc/cpuinfo") as f:
        cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    return cpu


def describe_host() -> str:
    """``"<cpu model>, <n> cores, Linux 6.1.0 x86_64"``: the machine without its packages
    (``hddpg.provenance`` records those one by one)."""
    system = " ".join(p for p in (platform.system(), platform.release(), platform.machine()) if p)
    return f"{cpu_model()}, {os.cpu_count()} cores, {system or 'unknown OS'}"


def describe_machine(packages: Sequence[str] = PACKAGES, extra: Sequence[str] = ()) -> str:
    """``"<cpu model>, <n> cores, python 3.11.x, torch 2.13.0, ..."``."""
    cpu = cpu_model()
    versions = list(extra)
    for pkg in packages:
        with contextlib.suppress(metadata.PackageNotFoundError):
            versions.append(f"{pkg} {metadata.version(pkg)}")
    return f"{cpu}, {os.cpu_count()} cores, python {platform.python_version()}, " + ", ".join(
        versions
    )
