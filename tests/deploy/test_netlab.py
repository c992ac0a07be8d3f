"""The network lab on the image-free smoke config: two simulators in their own network
namespaces behind shaped, lossy links, one partitioned and healed, the real services
over real Zenoh sessions (docs/NETWORK.md). Where namespaces cannot be made the test
fails with one line saying why: the lab is part of what this project promises."""

from __future__ import annotations

from pathlib import Path

import pytest

from deploy.netlab.__main__ import main
from deploy.netlab.faults import parse_fault
from deploy.netlab.lab import Lab, LabRunError, Plan
from deploy.netlab.links import LabError, Shape, check_can_build, lab_namespaces
from deploy.netlab.report import summarise

SMOKE = "configs/smoke.toml"


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_two_sims_behind_lossy_links_keep_training_through_a_partition(tmp_path):
    try:
        check_can_build()
    except LabError as e:
        pytest.fail(f"cannot build the network lab here: {e}", pytrace=False)
    plan = Plan(
        config=Path(SMOKE),
        out=tmp_path,
        sims=2,
        sim_shape=Shape(rate_bps=100_000_000, loss_pct=2.0),
        warmup_s=3.0,
        window_s=30.0,
        faults=(parse_fault("partition:sim0@6+10", ["sim0", "sim1"]),),
        evaluator=False,
    )
    lab = Lab(plan)
    try:
        obs = lab.run()
    except (LabError, LabRunError) as e:
        pytest.fail(f"the network lab failed: {e}", pytrace=False)
    finally:
        left = lab_namespaces(lab.lab_id)
    assert left == [], f"namespaces left behind: {left}"
    assert not [c.name for c in lab.children.values() if c.alive()], "processes left behind"
    r = summarise(obs)
    print(r["learner"], r["faults"], r["accounting"], r["memory"], sep="\n")

    # the links drop packets as asked, and TCP under Zenoh repairs all of it
    lost_packets = sum(r["links"][s]["down_lost_packets"] + r["links"][s]["up_lost_packets"]
                       for s in ("sim0", "sim1"))  # fmt: skip
    assert lost_packets > 0
    # training went on while sim0 was cut off, and sim1 kept sending
    (fault,) = r["faults"]
    assert fault["learner_updates_per_s_during"] > 0
    assert r["sims"]["sim1"]["transitions_sent_per_s"] > 0
    # sim0 came back after the heal: its metrics and its experience flow again
    assert fault["metrics_back_after_heal_s"] is not None
    assert fault["experience_back_after_heal_s"] is not None
    # every batch the simulators sent was received or counted lost by sequence gaps
    acc = r["accounting"]
    assert acc["sims_without_metrics"] == []
    assert acc["batches_sent"] > 0
    assert acc["batches_received"] + acc["lost_messages"] == acc["batches_sent"], acc
    assert acc["duplicate_messages"] == 0 and acc["rejected_experience"] == 0
    # the partitioned simulator waited within its credit: memory bounded
    assert r["memory"]["sim0"]["growth_kib"] < 64 * 1024
    assert obs["exit_codes"]["sim0"] == 0 and obs["exit_codes"]["sim1"] == 0
    assert obs["exit_codes"]["learner"] == 0


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["run", "--fault", "partition:sim7@1+2"], "target 'sim7' is not one of sim0, sim1"),
        (["run", "--fault", "flap:sim0@1+20"], "needs /PERIOD"),
        (["run", "--fault", "cut everything"], "expected KIND"),
        (["run", "--fault", "unplug:sim0@1+2"], "is not one of partition, flap"),
        (["run", "--rate", "fast"], "expected a number with kbit"),
        (["run", "--loss", "120"], "expected 0 to 100"),
        (["run", "--window", "10", "--fault", "partition:sim0@5+10"], "ends after the 10 s"),
    ],
)
def test_bad_lab_input_fails_fast_with_one_line(argv, says, capsys, tmp_path):
    assert main([*argv, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert says in err and len(err.splitlines()) == 1, err
