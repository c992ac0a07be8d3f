"""Learner checkpoints in the run folder: atomic, newest-complete-wins, torch-safe.

``checkpoints/ckpt-<n>.pt`` is ``torch.save`` of a dict of tensors and plain Python
values only (the learner's ``state_dict``, counters, RNG states, versions), read back
with ``torch.load(..., weights_only=True)`` — nothing is unpickled. With replay saving
on, ``ckpt-<n>.replay.npz`` holds replay as plain arrays (``np.load(allow_pickle=False)``).

Atomicity: each file is written to a temporary name in the same folder, flushed and
fsynced, then renamed over its final name (``os.replace`` is atomic on POSIX); the
``.pt`` is renamed last, so a ``.pt`` present means its checkpoint is complete. A
process killed mid-write leaves at most a stray temporary file, ignored and cleaned up
later; ``load_newest`` falls back to an older checkpoint if the newest cannot be read.

Versions: weights and exploration-control versions must rise strictly across learner
restarts, even after a crash that lost what was published since the last checkpoint.
``VersionReservation`` writes ``reserved.json`` *before* a version beyond the reserved
block is used (blocks of 1000), so a restarted learner resumes above anything it may
have published.
"""

from __future__ import annotations

import json
import logging
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

FORMAT = 1
_NAME = re.compile(r"ckpt-(\d{12})\.pt")
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Checkpoint:
    path: Path
    sequence: int
    state: dict[str, Any]
    replay: dict[str, np.ndarray] | None


def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _atomic(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with tmp.open("wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def list_checkpoints(folder: Path) -> list[tuple[int, Path]]:
    """Complete checkpoints, newest first, as (sequence, path of the .pt)."""
    if not folder.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _NAME.fullmatch(p.name))]
    return sorted(found, reverse=True)


def save_checkpoint(
    folder: Path,
    state: Mapping[str, Any],
    *,
    replay: Mapping[str, np.ndarray] | None = None,
    keep: int = 2,
) -> Path:
    """Write the next checkpoint atomically and delete all but the newest ``keep``."""
    folder.mkdir(parents=True, exist_ok=True)
    existing = list_checkpoints(folder)
    sequence = existing[0][0] + 1 if existing else 1
    stem = f"ckpt-{sequence:012d}"
    body = {"format": FORMAT, **state, "replay_file": None}
    if replay is not None:
        name = f"{stem}.replay.npz"
        _atomic(folder / name, lambda f: np.savez(f, **replay))
        body["replay_file"] = name
    path = folder / f"{stem}.pt"
    _atomic(path, lambda f: torch.save(body, f))
    _fsync_dir(folder)
    for _, old in list_checkpoints(folder)[keep:]:
        old.unlink(missing_ok=True)
        old.with_name(old.name[: -len(".pt")] + ".replay.npz").unlink(missing_ok=True)
    for stray in folder.glob(".ckpt-*.tmp"):  # left by a process killed mid-write
        if not _pid_alive(stray):
            stray.unlink(missing_ok=True)
    return path


def _pid_alive(tmp: Path) -> bool:
    try:
        pid = int(tmp.name.rsplit(".", 2)[-2])
        os.kill(pid, 0)
    except (ValueError, ProcessLookupError):
        return False
    except PermissionError:
        return True
    return pid != os.getpid()


def read_checkpoint(path: Path) -> Checkpoint:
    """Load one checkpoint (``ValueError`` if it is not a readable one of this format)."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # a truncated or foreign file: pickle, zip or torch errors
        raise ValueError(f"{path.name}: not a readable checkpoint ({e})") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise ValueError(f"{path.name}: expected checkpoint format {FORMAT}")
    replay = None
    if state.get("replay_file"):
        try:
            with np.load(path.parent / state["replay_file"], allow_pickle=False) as npz:
                replay = {k: npz[k] for k in npz.files}
        except (OSError, ValueError) as e:
            log.warning("%s: replay file unreadable, resuming without replay (%s)", path.name, e)
    m = _NAME.fullmatch(path.name)
    return Checkpoint(path, int(m.group(1)) if m else 0, state, replay)


def load_newest(folder: Path) -> Checkpoint | None:
    """The newest checkpoint that loads, trying older ones if newer ones are damaged."""
    for _, path in list_checkpoints(folder):
        try:
            return read_checkpoint(path)
        except ValueError as e:
            log.warning("skipping checkpoint: %s", e)
    return None


class VersionReservation:
    """Blocks of versions reserved on disk before use, so restarts never reuse one."""

    BLOCK = 1000

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self.reserved: dict[str, int] = {
                k: int(v) for k, v in json.loads(path.read_text()).items()
            }
        except (FileNotFoundError, ValueError, AttributeError):
            self.reserved = {}

    def highest(self, name: str) -> int:
        """The highest version of ``name`` that may have been used before."""
        return self.reserved.get(name, 0)

    def bump(self, name: str) -> None:
        """Reserve a fresh block above everything reserved so far (once per start-up), so
        versions this process uses are told apart from those of any earlier process."""
        self._write(name, self.highest(name) + self.BLOCK)

    def use(self, name: str, version: int) -> None:
        """Call before publishing ``version``; writes the next block when needed."""
        if version > self.reserved.get(name, 0):
            self._write(name, version + self.BLOCK - 1)

    def _write(self, name: str, reserved: int) -> None:
        self.reserved[name] = reserved
        self.path.parent.mkdir(parents=True, exist_ok=True)
        text = json.dumps(self.reserved).encode()
        _atomic(self.path, lambda f: f.write(text))
