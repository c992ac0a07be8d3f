"""The run folder: everything one run leaves on disk, in one layout.

```
runs/<run>/
  config.toml          the experiment file the run started from (verbatim)
  run.json             run id, Zenoh endpoint, start times, command lines and provenance
                       of each start of `hddpg up`
  locks/               one writer per role: learner.lock, evaluator.lock (runstore.lock)
  logs/<service>-<instance>.log
  eval.jsonl           one EvalResult (its JSON wire form) per line
  checkpoints/         learner checkpoints: ckpt-<n>.pt (+ .replay.npz), each completed by
                       its ckpt-<n>.manifest.json (sizes and SHA-256, written last)
  checkpoints/reserved.json    the weights/control versions reserved before use
  plots/learning_curves.png
```
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hddpg.errors import ConfigError
from protocol.keys import validate_name


@dataclass(frozen=True)
class RunFolder:
    root: Path
    run_id: str

    def __post_init__(self) -> None:
        validate_name(self.run_id, "run")

    @property
    def path(self) -> Path:
        return Path(self.root) / self.run_id

    @property
    def config(self) -> Path:
        return self.path / "config.toml"

    @property
    def info(self) -> Path:
        return self.path / "run.json"

    @property
    def logs(self) -> Path:
        return self.path / "logs"

    @property
    def eval_log(self) -> Path:
        return self.path / "eval.jsonl"

    @property
    def policies(self) -> Path:
        return self.path / "policies"

    @property
    def health_log(self) -> Path:
        return self.path / "health.jsonl"

    @property
    def checkpoints(self) -> Path:
        return self.path / "checkpoints"

    @property
    def plots(self) -> Path:
        return self.path / "plots"

    def heldout_file(self, which: str, starts: str = "development") -> Path:
        """``hddpg eval``'s JSON for the policy ``which`` on the start set ``starts``:
        ``heldout-<which>.json`` on the development starts, ``heldout-<which>-<starts>.json``
        on another set (``tools.heldout.STARTS``)."""
        suffix = "" if starts == "development" else f"-{starts}"
        return self.path / f"heldout-{which}{suffix}.json"

    def log_file(self, service: str, instance: str) -> Path:
        return self.logs / f"{service}-{instance}.log"

    def exists(self) -> bool:
        return self.config.is_file()

    def require(self, command: str) -> RunFolder:
        """This folder, when it holds a run; else ``ConfigError`` in the one line every
        command over a saved run gives (``command`` names the command)."""
        if not self.exists():
            raise ConfigError(
                f"{command}: no run {self.run_id!r} in {self.root} (no {self.config})"
            )
        return self

    def create(self, source: str) -> None:
        """Make the folders and write the config (kept as it is if already there).

        ``ConfigError`` (one line) when the runs folder cannot hold it: a file, not a
        folder, or not writable."""
        try:
            for d in (self.path, self.logs, self.checkpoints, self.plots):
                d.mkdir(parents=True, exist_ok=True)
            if not self.config.exists():
                atomic_write_text(self.config, source)
        except OSError as e:
            raise unusable(self.root, e) from None

    def read_info(self) -> dict[str, Any]:
        try:
            info: dict[str, Any] = json.loads(self.info.read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return {}
        return info

    def write_info(self, info: dict[str, Any]) -> None:
        try:
            atomic_write_text(self.info, json.dumps(info, indent=2) + "\n")
        except OSError as e:
            raise unusable(self.root, e) from None


def unusable(root: Path, error: OSError) -> ConfigError:
    """The one line for a runs folder the run cannot be written into."""
    where = f" ({error.filename})" if error.filename else ""
    return ConfigError(
        f"runs folder {str(root)!r} cannot hold the run: {error.strerror or error}{where}"
    )


def atomic_write_text(path: Path, text: str) -> None:
    """Write a small file so that readers see the old or the new content, never half."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with tmp.open("w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
