"""The README's plain-Zenoh snippet, run exactly as printed (only the endpoint changed):
it must print the metrics a service publishes."""

from __future__ import annotations

import re
import selectors
import subprocess
import sys
import time
from pathlib import Path

from protocol.codec import encode
from protocol.messages import Metrics

README = Path(__file__).resolve().parents[2] / "README.md"


def readme_snippet() -> str:
    section = README.read_text().split("## Watching a run: the metrics keys", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_readme_snippet_prints_the_metrics_of_a_run(zenoh_session, zenoh_router, run_keys):
    code = readme_snippet()
    assert '"tcp/127.0.0.1:7447"' in code
    code = code.replace('"tcp/127.0.0.1:7447"', f'"{zenoh_router}"')
    child = subprocess.Popen(
        [sys.executable, "-u", "-c", code],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        msg = Metrics(
            service="learner", instance="0", run=run_keys.run_id, time_s=time.time(),
            counters={"updates": 1234}, gauges={"updates_per_s": 10.0},
        )  # fmt: skip
        key = run_keys.metrics("learner", "0")
        deadline = time.monotonic() + 20
        line = ""
        sel = selectors.DefaultSelector()
        sel.register(child.stdout, selectors.EVENT_READ)
        while time.monotonic() < deadline and not line:
            zenoh_session.put(key, encode(msg))
            if sel.select(timeout=0.5):
                line = child.stdout.readline()
        assert line.startswith("learner 0 1234"), line
    finally:
        child.kill()
        child.wait(timeout=10)
