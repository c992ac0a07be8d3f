"""Import every module an installed hddpg holds: exit 0 when all import, 1 naming each that fails.

    python deploy/check_install.py

Run by the Dockerfile right after ``pip install /src`` and by tests/deploy/test_image_install.py
against a non-editable install of exactly what the Dockerfile copies. Importing only the
top-level packages is not enough: a package the Dockerfile forgot (``scenarios/`` once)
is imported lazily by the services, so the image built and every container then failed at
start with ``ModuleNotFoundError``. The list of modules comes from the installed
distribution's own file record, so it is what pip put in place, not what the source tree
has.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import sys
import traceback
from pathlib import PurePosixPath

DISTRIBUTION = "hddpg"


def installed_modules(distribution: str = DISTRIBUTION) -> list[str]:
    """Dotted names of every Python module the distribution installed, packages first."""
    files = importlib.metadata.distribution(distribution).files or []
    names = set()
    for file in files:
        path = PurePosixPath(str(file))
        if path.suffix != ".py" or any(p.endswith((".dist-info", ".egg-info")) for p in path.parts):
            continue
        parts = path.with_suffix("").parts
        names.add(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return sorted(names, key=lambda n: (n.count("."), n))


def main() -> int:
    modules = installed_modules()
    if not modules:
        print(f"check_install: distribution {DISTRIBUTION!r} lists no Python modules")
        return 1
    failed = []
    for name in modules:
        try:
            importlib.import_module(name)
        except Exception as exc:  # every failure is reported, then the exit code says it
            failed.append(name)
            print(f"check_install: cannot import {name}: {type(exc).__name__}: {exc}")
            traceback.print_exc(limit=2, file=sys.stdout)
    print(f"check_install: {len(modules) - len(failed)} of {len(modules)} modules import")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
