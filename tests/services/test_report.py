"""`hddpg report`: Table 5-2 and its figures from published run folders.

Built from a committed run (docs/results/cam3-seed0) copied into a temporary results
folder, so the figures the table prints can be checked against the files they come from.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from hddpg.cli import run_entry
from hddpg.errors import ConfigError
from services.evaluator import report

REPO = Path(__file__).resolve().parents[2]
RUN = REPO / "docs" / "results" / "cam3-seed0"


@pytest.fixture()
def results(tmp_path: Path) -> Path:
    folder = tmp_path / "results"
    shutil.copytree(RUN, folder / "r0")
    (folder / "cells.toml").write_text('[hddpg]\nApproachObject = ["r0"]\n')
    return folder


def test_table_reports_the_files_figures(results: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert run_entry(report.main, [str(results), "--out", str(out)]) == 0
    table = (out / "TABLE_5_2.md").read_text()
    held = json.loads((results / "r0" / "heldout-best.json").read_text())
    compound = [
        json.loads(line)
        for line in (results / "r0" / "eval.jsonl").read_text().splitlines()
        if '"compound"' in line
    ]
    best = max(compound, key=lambda r: (r["success_rate"], r["reward_mean"]))
    first = next(r["global_episode"] for r in compound if r["success_rate"] >= 0.8)
    row = next(line for line in table.splitlines() if "| r0 (" in line)
    assert f"{100 * held['success_rate']:.0f} %" in row
    low, high = held["success_wilson95"]
    assert f"[{100 * low:.0f}, {100 * high:.0f}]" in row
    assert f"{best['reward_mean']:.2f} ± {best['reward_std']:.2f}" in row
    assert f"ep. {first} |" in row
    assert row.endswith("| — | within |")  # no training.json: no training column figures
    assert "9.88 ± 0.74, 100 %" in row  # the thesis's cell beside ours
    # the eight cells without runs are listed as such, not dropped
    assert table.count("not run yet") == 8
    assert (out / "img" / "report_ApproachObject.png").stat().st_size > 10_000
    # cam3-seed0's run.json predates the stop record: its wall-clock is a lower bound
    assert f"≥ {compound[-1]['global_episode']} of 5000 (no stop record); ≥ " in row


def test_episodes_reached_and_compute_come_from_run_json(results: Path, tmp_path: Path) -> None:
    path = results / "r0" / "run.json"
    record = json.loads(path.read_text())
    began = record["starts"][0]["time"]
    record["starts"][0].update(stopped=began + 1800.0, why="SIGINT", episodes_done=812)
    record["starts"].append(
        {"time": began + 3600.0, "episodes": 2500, "stopped": began + 5400.0,
         "why": "2500 episodes done", "episodes_done": 2500}
    )  # fmt: skip
    path.write_text(json.dumps(record))
    parts = [{"global_episodes": [0, 99], "success": 0.045, "crash": 0.752},
             {"global_episodes": [100, 199], "success": 0.605, "crash": 0.178},
             {"global_episodes": [200, 299], "success": 0.205, "crash": 0.199}]  # fmt: skip
    (results / "r0" / "training.json").write_text(json.dumps({"parts": parts}))
    out = tmp_path / "out"
    assert run_entry(report.main, [str(results), "--out", str(out)]) == 0
    table = (out / "TABLE_5_2.md").read_text()
    row = next(line for line in table.splitlines() if "| r0 (" in line)
    assert "| 2500 of 2500 (2500 episodes done); 60 min |" in row  # 30 + 30 min, not the gap
    assert "| 4 → 60 (best) → 20 %; crash 75 → 20 % |" in row  # training.json's eighths
    assert "Compute: 1 runs, 1.0 h of wall-clock in all" in table


def test_the_incompetent_actor_comparison_is_drawn_and_tabled(
    results: Path, tmp_path: Path
) -> None:
    shutil.copytree(REPO / "docs" / "results" / "hddpg-incompetent-seed0", results / "inc")
    with (results / "cells.toml").open("a") as f:
        f.write('[incompetent]\nrun = "inc"\nagainst = "r0"\n')
    out = tmp_path / "out"
    assert run_entry(report.main, [str(results), "--out", str(out)]) == 0
    table = (out / "TABLE_5_2.md").read_text()
    section = table.split("§5.7, the incompetent actor")[1]
    held = json.loads((results / "inc" / "heldout-best.json").read_text())
    row = next(line for line in section.splitlines() if line.startswith("| inc ("))
    assert f"**{100 * held['success_rate']:.0f} %**" in row
    assert "| 5 |" in row  # four skills and the incompetent actor
    assert "| r0 (0) | 4 |" in section
    assert table.count("| inc (") == 1  # the comparison is not a Table 5-2 cell
    assert (out / "img" / "report_incompetent.png").stat().st_size > 10_000


def test_verdict_uses_both_intervals() -> None:
    # the thesis's 10/10 carries a Wilson interval of 72-100 %
    assert report.verdict((0.93, 0.99), 1.0) == "within"
    assert report.verdict((0.15, 0.31), 1.0) == "below"
    assert report.verdict((0.80, 0.95), 0.3) == "above"
    assert report.verdict((0.20, 0.40), 0.3) == "within"


def test_a_cell_listing_the_wrong_run_is_refused(results: Path, tmp_path: Path) -> None:
    (results / "cells.toml").write_text('[dqn]\nApproachObject = ["r0"]\n')
    with pytest.raises(ConfigError, match="r0 is hddpg on ApproachObject"):
        report.build(results, results / "cells.toml", tmp_path / "out")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[ppo]\nApproachObject = ["r0"]\n', r"\[ppo\] is not one of"),
        ('[hddpg]\nMaze = ["r0"]\n', "hddpg.Maze is not a Table 5-2 scenario"),
        ('[hddpg]\nApproachObject = "r0"\n', "must be a list of run ids"),
        ('[hddpg]\nApproachObject = ["missing"]\n', "missing/config.toml does not exist"),
        ('[incompetent]\nrun = "r0"\n', r'\[incompetent\] must be run = "<run>", against'),
    ],
)
def test_bad_cell_lists_fail_with_one_line(
    results: Path, tmp_path: Path, text: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    (results / "cells.toml").write_text(text)
    assert run_entry(report.main, [str(results), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert re.search(message, err), err


def test_a_start_without_a_stop_record_counts_only_to_its_own_last_test() -> None:
    # two unrecorded starts: the first's tests end at 300 s, the second begins at 1 000 s
    tests = [{"time_s": t} for t in (100.0, 300.0, 1100.0, 1400.0)]
    s = report.RunSummary(
        run="r", algorithm="hddpg", scenario="ApproachObject", seed=0, episodes=0,
        best=None, first_80=None, heldout=None,
        starts=[{"time": 0.0}, {"time": 1000.0}], compound=tests,
    )  # fmt: skip
    assert report.wall_clock_s(s) == (300.0 + 400.0, False)  # not 1 400 + 400
