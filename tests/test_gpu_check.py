"""bench/gpu_check.py, the prepared GPU proof: on a machine without CUDA it refuses in one
line (so a lent device that lost its GPU cannot pass off CPU figures as GPU ones)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA: the check runs")
def test_gpu_check_without_cuda_fails_in_one_line_and_writes_nothing(tmp_path):
    results = REPO / "bench" / "results" / "gpu_check.json"
    before = results.read_bytes() if results.exists() else None
    done = subprocess.run(
        [sys.executable, str(REPO / "bench" / "gpu_check.py"), "--quick"],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 2
    lines = [ln for ln in (done.stdout + done.stderr).splitlines() if ln.strip()]
    assert lines == [
        "gpu_check: CUDA is not available on this machine (pass --cpu-only to run the CPU half)"
    ]
    assert (results.read_bytes() if results.exists() else None) == before
