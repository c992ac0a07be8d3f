"""`hddpg sweep`: an arm's runs queued with a concurrency limit, resumable, held out and
reported — real `hddpg up` children on the smoke config, real `hddpg eval`."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from test_overview import checkpoint, make_run

from hddpg.errors import ConfigError
from tools.sweep import arm_name, parse_seeds, run_state

REPO = Path(__file__).resolve().parents[2]


def test_seeds_are_ranges_and_lists_and_bad_ones_are_one_line():
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert parse_seeds("0,2,7") == [0, 2, 7]
    assert parse_seeds("0-2,9,1") == [0, 1, 2, 9]
    for bad in ("", "a", "3-1", "0-200", "1;2"):
        with pytest.raises(ConfigError, match="--seeds"):
            parse_seeds(bad)


def test_an_arm_is_named_for_its_config_and_overrides():
    config = Path("configs/hddpg_approach_target.toml")
    assert arm_name(config, []) == "hddpg_approach_target"
    assert (
        arm_name(config, ["agent.meta_double=true", "agent.meta_tau=0.01"])
        == "hddpg_approach_target-meta_double-true-meta_tau-0_01"
    )


def test_a_run_killed_before_it_counted_resumes_from_its_newest_checkpoints_count(tmp_path):
    folder = make_run(tmp_path, target=1300)  # no episodes_done: the session was killed
    assert run_state(folder) == ("stopped", 0, 1300)
    checkpoint(folder, 7, episodes=936, updates=28968)
    assert run_state(folder) == ("stopped", 936, 1300)
    make_run(tmp_path, target=1300, episodes_done=1300)  # what hddpg up counts wins
    assert run_state(folder) == ("finished", 1300, 1300)


def sweep(tmp_path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "tools.cli", "sweep", "configs/smoke.toml", "--runs-dir",
         str(tmp_path), "--episodes", "60", "--heldout", "4", *args],
        cwd=REPO, capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip


def starts(tmp_path: Path, run: str) -> list[dict]:
    return json.loads((tmp_path / run / "run.json").read_text())["starts"]


@pytest.mark.slow
def test_a_sweep_runs_each_seed_holds_out_its_final_policy_and_skips_what_is_done(
    tmp_path,
):
    first = sweep(tmp_path, "--seeds", "0-1", "--parallel", "2")
    assert first.returncode == 0, first.stdout + first.stderr
    for seed in (0, 1):
        run = f"smoke-seed{seed}"
        (start,) = starts(tmp_path, run)
        assert start["seed"] == seed and start["episodes"] == 60
        assert start["episodes_done"] >= 60
        final = json.loads((tmp_path / run / "heldout-final.json").read_text())
        assert final["episodes"] == 4
    saved = json.loads((tmp_path / "sweeps" / "smoke.json").read_text())
    assert saved["seeds"] == [0, 1] and saved["runs"] == ["smoke-seed0", "smoke-seed1"]
    table = (tmp_path / "sweeps" / "smoke-report" / "TABLE_5_2.md").read_text()
    assert "smoke-seed0" in table and "smoke-seed1" in table

    # a second call: the finished runs are neither trained nor held out again
    second = sweep(tmp_path, "--seeds", "0-1")
    assert second.returncode == 0, second.stdout + second.stderr
    assert "smoke-seed0 finished" in second.stdout and "smoke-seed1 finished" in second.stdout
    assert "started" not in second.stdout
    assert len(starts(tmp_path, "smoke-seed0")) == 1 and len(starts(tmp_path, "smoke-seed1")) == 1

    # the same arm with other overrides is refused, not mixed in
    other = sweep(tmp_path, "--seeds", "0", "--set", "agent.batch_size=8", "--name", "smoke")
    assert other.returncode == 2
    assert "pick another --name" in other.stderr and other.stderr.count("\n") == 1

    # --confirm holds each final policy of the arm out on the confirmation starts too
    confirmed = sweep(tmp_path, "--seeds", "0", "--confirm")
    assert confirmed.returncode == 0, confirmed.stdout + confirmed.stderr
    dev = json.loads((tmp_path / "smoke-seed0" / "heldout-final.json").read_text())
    conf = json.loads((tmp_path / "smoke-seed0" / "heldout-final-confirmation.json").read_text())
    assert (dev["starts"], conf["starts"]) == ("development", "confirmation")
    assert "'heldout'" in dev["seeds"] and "'confirmation'" in conf["seeds"]
    assert conf["policy"] == dev["policy"] and conf["episodes"] == 4
    table = (tmp_path / "sweeps" / "smoke-report" / "TABLE_5_2.md").read_text()
    assert "confirmation starts" in table
    assert (tmp_path / "smoke-seed1" / "heldout-final-confirmation.json").exists()  # every seed
    assert not (tmp_path / "smoke-seed1" / "heldout-best-confirmation.json").exists()
