"""Where a number came from: the code, the packages, the machine, the config and the
seed, in one dict that every file holding a result carries under ``"provenance"``.

Months later a figure must be defensible from its file alone, not from a note written
by hand: ``run.json``'s start records, checkpoint manifests, ``eval.jsonl`` lines and
``hddpg eval``'s held-out JSON all hold ``provenance(config_text, seed)``:

``commit``         ``git rev-parse HEAD`` of the source tree this ``hddpg`` was imported
                   from (None when that is not a git checkout, or git is missing)
``dirty``          whether that tree differs from the commit (tracked files changed, or
                   untracked files outside ignored folders such as ``runs/``); None
                   without a commit
``hddpg``, ``python``, ``torch``, ``pybullet``, ``zenoh``, ``numpy``   versions (None
                   when a package is not installed)
``machine``        CPU model, cores, OS (``hddpg.machine.describe_host``)
``config_sha256``  SHA-256 of the experiment text as the run folder's ``config.toml``
                   holds it (UTF-8), so ``sha256sum config.toml`` checks it
``seed``           the run seed

Git is asked once per process (cached) and never makes a caller fail.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import platform
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

import hddpg
from hddpg.machine import describe_host

SOURCE_ROOT = Path(hddpg.__file__).resolve().parent.parent
"""The folder holding the ``hddpg`` package that is running (a checkout's root, or
site-packages for an installed copy)."""

VERSIONS = {"torch": "torch", "pybullet": "pybullet", "zenoh": "eclipse-zenoh", "numpy": "numpy"}
"""Provenance field -> the distribution whose version it records."""


def _git(*args: str) -> str | None:
    """``git -C SOURCE_ROOT ARGS`` stdout, or None (no git, not a checkout, an error)."""
    try:
        done = subprocess.run(
            ["git", "-C", str(SOURCE_ROOT), *args],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout if done.returncode == 0 else None


@functools.cache
def git_state() -> tuple[str | None, bool | None]:
    """(commit, dirty) of the checkout the running code was imported from.

    (None, None) unless ``SOURCE_ROOT`` is itself the top of a git work tree: an
    installed copy inside some other repository (a venv in a checkout) is not that
    repository's code."""
    top = _git("rev-parse", "--show-toplevel")
    if top is None:
        return None, None
    with contextlib.suppress(OSError):
        if not Path(top.strip()).samefile(SOURCE_ROOT):
            return None, None
    commit = (_git("rev-parse", "HEAD") or "").strip() or None
    if commit is None:
        return None, None
    status = _git("status", "--porcelain")
    return commit, None if status is None else bool(status.strip())


def describe_commit() -> str:
    """``<commit>`` or ``<commit>-dirty``; ``unknown, not a git checkout`` without one."""
    commit, dirty = git_state()
    if commit is None:
        return "unknown, not a git checkout"
    return commit + ("-dirty" if dirty else "")


@functools.cache
def _static() -> dict[str, Any]:
    """What does not change within a process: code, versions, machine."""
    commit, dirty = git_state()
    versions: dict[str, str | None] = {}
    for field, dist in VERSIONS.items():
        try:
            versions[field] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[field] = None
    return {
        "commit": commit,
        "dirty": dirty,
        "hddpg": hddpg.__version__,
        "python": platform.python_version(),
        **versions,
        "machine": describe_host(),
    }


def provenance(config_text: str | None, seed: int | None) -> dict[str, Any]:
    """The provenance record of a result computed from ``config_text`` with ``seed``
    (see the module docstring); a new dict each call."""
    digest = None if config_text is None else hashlib.sha256(config_text.encode()).hexdigest()
    return {**_static(), "config_sha256": digest, "seed": seed}
