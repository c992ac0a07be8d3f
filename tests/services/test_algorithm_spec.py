"""The algorithm's spec is the only place that knows it: an algorithm registered under
``agents/`` alone is checked against its environment, built and tested by the services
through its spec, and no service compares an algorithm's name."""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

from agents import registry
from agents.common.evaluation import TaskSet
from agents.ddpg.acting import DDPGPolicy
from agents.ddpg.config import DDPGConfig
from agents.ddpg.learning import DDPGLearner
from agents.registry import ALGORITHMS, AlgorithmSpec
from hddpg.errors import ConfigError
from services.config import experiment_from_mapping
from services.inprocess import InProcessLoop


@dataclass(frozen=True)
class ProbeConfig(DDPGConfig):
    """A test-only algorithm's config: DDPG's settings under another algorithm's name."""


class AskedTests:
    """The probe's tests: answers no built-in family gives, and a record of each question."""

    def __init__(self) -> None:
        self.asked: list[tuple[str, object]] = []
        self.refuse = False

    def basic(self, config: ProbeConfig) -> bool:
        self.asked.append(("basic", config))
        return True

    def compound(self, config: ProbeConfig) -> bool:
        self.asked.append(("compound", config))
        return False

    def actor_tasks(self, config: ProbeConfig, env: TaskSet) -> tuple[str, ...]:
        self.asked.append(("actor_tasks", env))
        return (env.task_names[-1],)  # its one actor is scored on the last task

    def actor_names(self, config: ProbeConfig, env: TaskSet) -> tuple[str, ...]:
        return ("probe",)

    def check_fits(self, config: ProbeConfig, env: TaskSet) -> None:
        self.asked.append(("check_fits", env))
        if self.refuse:
            raise ConfigError(f"agent: the probe does not fit {env.name}")


@pytest.fixture
def probe(monkeypatch):
    """``probe`` registered in ``agents.registry.ALGORITHMS`` for this test, built through
    factories that count what they build."""
    built: list[str] = []

    def policy(config, spec, device="cpu"):
        built.append("policy")
        return DDPGPolicy(config, spec, device)

    def learner(config, spec, device=None):
        built.append("learner")
        return DDPGLearner(config, spec, device)

    tests = AskedTests()
    spec = AlgorithmSpec("probe", ProbeConfig, policy, learner, tests, "Probe")
    monkeypatch.setitem(registry.ALGORITHMS, "probe", spec)
    return tests, built


def probe_experiment(**agent):
    small = {"critic_hidden": [8, 8], "actor_hidden": [8], "batch_size": 8, "learning_starts": 8}
    return experiment_from_mapping(
        {
            "run": {"id": "probe"},
            "agent": {"algorithm": "probe", **small, **agent},
            "env": {"scenario": "Basic3", "image": False, "max_steps": 10},
            "learner": {"replay_capacity": 500},
            "evaluator": {"episodes": 1},
        }
    )


def test_an_algorithm_registered_in_agents_alone_is_checked_and_tested_as_its_spec_says(probe):
    tests, _ = probe
    exp = probe_experiment()
    basic3 = TaskSet("Basic3", ("straight", "left", "right"), compound=False)
    assert ("check_fits", basic3) in tests.asked
    assert exp.test_basic and not exp.test_compound
    assert exp.basic_tasks() == ("right",)
    assert exp.actor_names() == ("right",)  # films name a tested actor by its task
    # (whether it acts for a compound task is not asked: Basic3 has none)
    assert {q for q, _ in tests.asked} == {"check_fits", "basic", "actor_tasks"}
    tests.refuse = True
    with pytest.raises(ConfigError, match=r"^agent: the probe does not fit Basic3$"):
        probe_experiment()


def test_the_services_build_and_test_a_registered_algorithm_through_its_spec(probe):
    """The learner core and the simulator's policy come from the spec's factories, and
    the evaluator's basic test scores the probe's one actor on the task it names."""
    _, built = probe
    loop = InProcessLoop(probe_experiment())
    try:
        assert built == ["learner", "policy"]
        assert loop.tasks == [2]  # "right"
        row = loop.test(episodes=1)
    finally:
        loop.close()
    assert len(row["p"]) == 1 and 0.0 <= row["p"][0] <= 1.0
    assert "success" not in row  # no compound test: the probe said so


def test_a_spec_refuses_another_algorithms_config_even_a_subclass_of_its_own():
    """TD3's config is DDPG's plus three settings: DDPG's spec must not take it and
    silently drop them."""
    with pytest.raises(ConfigError, match=r"^agent: ddpg takes a DDPGConfig, got a ProbeConfig$"):
        ALGORITHMS["ddpg"].tests_basic(ProbeConfig())


def _algorithm_names_compared(tree: ast.AST, names: set[str]) -> list[int]:
    """Lines where a comparison (==, !=, in, not in, startswith) involves an algorithm's
    name as a string literal, alone or inside a tuple, list or set literal."""

    def named(node: ast.AST) -> bool:
        if isinstance(node, ast.Constant):
            return node.value in names
        if isinstance(node, ast.Tuple | ast.List | ast.Set):
            return any(named(e) for e in node.elts)
        return False

    def compares(node: ast.AST) -> bool:
        if isinstance(node, ast.Compare):
            return any(named(n) for n in (node.left, *node.comparators))
        if isinstance(node, ast.MatchValue):
            return named(node.value)
        return (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr in ("startswith", "endswith")
            and any(named(a) for a in node.args)
        )

    lines = [node.lineno for node in ast.walk(tree) if compares(node)]
    return lines


def test_no_service_compares_an_algorithms_name():
    names = set(ALGORITHMS)
    found = {
        str(path): lines
        for path in sorted(Path("services").rglob("*.py"))
        if (lines := _algorithm_names_compared(ast.parse(path.read_text()), names))
    }
    assert found == {}, f"services switch on an algorithm's name (ask its spec): {found}"


def test_the_name_check_finds_a_comparison_written_any_of_these_ways():
    code = 'a == "ddpg"\nb in ("hddpg", "dqn")\nc != "td3"\nd.startswith("multi_ddpg")\n'
    assert _algorithm_names_compared(
        ast.parse(code), {"ddpg", "hddpg", "dqn", "td3", "multi_ddpg"}
    ) == [1, 2, 3, 4]


def test_the_spec_says_which_discount_the_chooser_of_actors_uses():
    from agents.dqn.config import DQNConfig
    from agents.hddpg.config import HDDPGConfig

    assert ALGORITHMS["hddpg"].chooser_gamma(HDDPGConfig(meta_gamma=0.95)) == 0.95
    assert ALGORITHMS["dqn"].chooser_gamma(DQNConfig(gamma=0.9)) == 0.9
    assert ALGORITHMS["ddpg"].chooser_gamma(DDPGConfig()) is None  # one actor: no choice
    with pytest.raises(ConfigError, match="hddpg takes"):
        ALGORITHMS["hddpg"].chooser_gamma(DQNConfig())
