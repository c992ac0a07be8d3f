"""The experiment file: one TOML file per experiment, one frozen dataclass per table.

```toml
[run]        # id, seed, episodes to stop after, runs folder
[agent]      # algorithm = a name in agents.registry.ALGORITHMS ("hddpg", "ddpg", ...),
             # then that algorithm's config fields (agents/<algo>/config.py)
[env]        # scenario = "ApproachObject" ..., then services.sim.EnvConfig fields;
             # or gym_id = "Pendulum-v1" (a Gymnasium env of your own, scenarios/gym_env.py)
[learner]    # replay, rate limiter, weights publication, checkpoints
[sim]        # simulator processes: how many, transitions per message
[evaluator]  # the 10-episode tests
[zenoh]      # protocol.session.SessionConfig, for services started by themselves
[limits]     # protocol.limits.Limits
```

Every table is read strictly (``hddpg.config.from_mapping``): an unknown key or a wrong
type is a ``ConfigError`` naming ``table.key``. ``load_experiment`` also checks that the
parts fit together (the agent has one actor per task of the scenario, the frame stack
matches) by asking the environment itself, so a bad file fails before any process starts.
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.common.acting import check_sensor_scale
from agents.common.evaluation import TaskSet
from agents.common.spec import ObsSpec
from agents.core import AgentConfig, Learner, Policy
from agents.registry import ALGORITHMS, AnyAlgorithm, algorithm, load_config
from hddpg.config import did_you_mean, dump_toml, from_mapping, load_toml
from hddpg.errors import ConfigError
from protocol.keys import validate_name
from protocol.limits import Limits
from protocol.session import SessionConfig
from scenarios.catalogue import COMPOUND_SCENARIOS, EnvSpec, env_spec, scenario_name
from scenarios.config import EnvConfig
from scenarios.gym_env import check_settings, gym_env_spec

TABLES = ("run", "agent", "env", "learner", "sim", "evaluator", "zenoh", "limits")


@dataclass(frozen=True)
class RunSettings:
    """[run]: which run, its seed, and when it is done.

    ``id``: the run id (a key chunk, PROTOCOL.md §Keys); ``hddpg up`` appends a time
    stamp to it for a new run unless ``--run`` names one. ``episodes``: global training
    episodes (all simulators) after which ``hddpg up`` stops; None = the agent's
    ``max_episodes`` (E_max, 5000 in Tables 4-1 and 5-1), or 5000. ``dir``: the folder
    that holds run folders. ``tensorboard``: every process writes TensorBoard event
    files into ``<dir>/<run>/tb/`` (services/board.py).
    """

    id: str = "run"
    seed: int = 0
    episodes: int | None = None
    dir: str = "runs"
    tensorboard: bool = True

    def __post_init__(self) -> None:
        validate_name(self.id, "run.id")
        if self.seed < 0:
            raise ConfigError(f"run.seed: expected an integer >= 0, got {self.seed}")
        if self.episodes is not None and self.episodes < 1:
            raise ConfigError(f"run.episodes: expected a positive integer, got {self.episodes}")


@dataclass(frozen=True)
class LearnerSettings:
    """[learner]: the one learner process.

    ``None`` takes the agent config's value (its ``replay_capacity``, ``learning_starts``,
    ``updates_per_step``), so the thesis's settings apply unless overridden here.

    updates_per_insert: U, updates per inserted transition (thesis: 1, one update per
        environment step); the rate limiter keeps it within a few percent.
    min_replay: transitions in replay before the first update (at least a batch).
    credit_slack: transitions granted beyond what U needs, so simulators keep stepping
        while the learner updates; it bounds how far achieved U can sit below U.
    frames_per_transition: camera frames kept per replay slot (each transition brings
        one new frame, each episode one reset frame more: 1 + 1/episode length). Replay
        memory is ``capacity × (transition + frames_per_transition × 4 KiB)``; with very
        short episodes the frame ring fills first and replay holds fewer transitions.
    publish_every_updates: K, weights are published every K updates.
    weights_dtype: ``"float32"`` (exactly the learner's) or ``"float16"``: the published
        acting weights rounded to half precision where they fit (half the bytes on every
        simulator's link; docs/NETWORK.md). The learner and its checkpoints keep float32.
    status_period_s: the longest gap between two LearnerStatus messages; they also go
        out whenever the credit limit grew by ``status_credit_step`` transitions (None:
        ``[sim].batch_size``), at most every ``min_status_gap_s``.
    checkpoint_every_s: T; also on shutdown. checkpoint_replay: also save replay (npz).
    keep_checkpoints: complete checkpoints kept in the run folder (oldest deleted).
    health_every_s: network health measured on the probe set (published as ``health.*``
        gauges, appended to the run's ``health.jsonl``) at most this often; 0: never.
    torch_threads: intra-op threads of the learner's torch (None: all cores but one).
    overlap_branches: run the update's independent branches on a second thread
        (``agents/common/branches.py``; bit-identical results). None: on when torch
        runs one thread on a machine of two or more cores.
    device: torch device (None: cuda if available, else cpu).
    queue_size: ExperienceBatch messages buffered between Zenoh and the learner thread.
    """

    replay_capacity: int | None = None
    min_replay: int | None = None
    updates_per_insert: float | None = None
    credit_slack: int = 64
    frames_per_transition: float = 1.1
    publish_every_updates: int = 10
    weights_dtype: str = "float32"
    status_period_s: float = 0.5
    status_credit_step: int | None = None
    min_status_gap_s: float = 0.01
    metrics_period_s: float = 1.0
    health_every_s: float = 10.0
    checkpoint_every_s: float = 300.0
    checkpoint_replay: bool = False
    keep_checkpoints: int = 2
    torch_threads: int | None = None
    overlap_branches: bool | None = None
    device: str | None = None
    queue_size: int = 1024

    def __post_init__(self) -> None:
        _positive(self, "learner", "replay_capacity", "min_replay", "updates_per_insert")
        _positive(self, "learner", "publish_every_updates", "status_period_s", "metrics_period_s")
        _positive(self, "learner", "checkpoint_every_s", "keep_checkpoints", "torch_threads")
        _positive(self, "learner", "queue_size", "frames_per_transition", "status_credit_step")
        if self.health_every_s < 0:
            raise ConfigError(f"learner.health_every_s: expected >= 0, got {self.health_every_s}")
        if self.credit_slack < 0 or self.min_status_gap_s < 0:
            raise ConfigError("learner.credit_slack, learner.min_status_gap_s: expected >= 0")
        if self.weights_dtype not in ("float32", "float16"):
            raise ConfigError(
                f'learner.weights_dtype: expected "float32" or "float16", '
                f"got {self.weights_dtype!r}"
            )


@dataclass(frozen=True)
class SimSettings:
    """[sim]: the simulator processes.

    count: simulators ``hddpg up`` starts (more can join at any time).
    batch_size: transitions per ExperienceBatch message (also sent at each episode end).
    weights_timeout_s: how long a simulator waits for the first weights before it
        gives up (it asks ``weights/latest`` again every few seconds meanwhile).
    """

    count: int = 2
    batch_size: int = 16
    weights_timeout_s: float = 120.0
    metrics_period_s: float = 1.0
    health_every_s: float = 10.0
    torch_threads: int = 1

    def __post_init__(self) -> None:
        _positive(self, "sim", "count", "batch_size", "weights_timeout_s", "metrics_period_s")
        _positive(self, "sim", "torch_threads")


@dataclass(frozen=True)
class EvaluatorSettings:
    """[evaluator]: the periodic tests of §3.6, §4.5, §5.5.

    every_episodes: N, test after every N global training episodes.
    at_start: also test the initial weights (global episode 0), the first point of
        every learning curve.
    episodes: independent test episodes per test (10 in the thesis), from random poses
        seeded by the run seed and the test's global episode, without exploration noise.
    basic: test each actor on its own basic task (average reward per action; the p_g of
        eq 5.3). None: for every algorithm with actors of basic tasks (multi-DDPG,
        h-DDPG, task DDPG).
    compound: test the whole agent on the compound scenario (success rate, mean reward
        ± std, mean steps). None: on compound scenarios for h-DDPG, DQN, meta DDPG.
    """

    every_episodes: int = 100
    at_start: bool = True
    episodes: int = 10
    basic: bool | None = None
    compound: bool | None = None
    plots: bool = True
    weights_timeout_s: float = 120.0
    metrics_period_s: float = 1.0
    health_every_s: float = 10.0
    torch_threads: int = 1

    def __post_init__(self) -> None:
        _positive(self, "evaluator", "every_episodes", "episodes", "weights_timeout_s")
        _positive(self, "evaluator", "metrics_period_s", "torch_threads")


@dataclass(frozen=True)
class EnvSettings:
    """[env]: the scenario and its ``EnvConfig``, or a Gymnasium env of the user's own:
    ``gym_id`` (``scenarios.gym_env``), which is then also the ``scenario`` results and
    logs name."""

    scenario: str
    config: EnvConfig
    gym_id: str | None = None

    @property
    def compound(self) -> bool:
        return self.gym_id is None and self.scenario in COMPOUND_SCENARIOS


@dataclass(frozen=True)
class AgentSettings:
    """[agent]: the algorithm's name and its config dataclass. Services build its parts
    through the algorithm's spec (``agents.registry``), which checks the config's type."""

    algorithm: str
    config: AgentConfig

    @property
    def spec(self) -> AnyAlgorithm:
        """What the algorithm is, tests and needs: the only place that knows it."""
        return algorithm(self.algorithm)

    def make_policy(self, obs: ObsSpec, device: str | None = "cpu") -> Policy:
        """The policy a simulator acts with."""
        return self.spec.make_policy(self.config, obs, device)

    def make_eval_policy(self, obs: ObsSpec, device: str | None = "cpu") -> Policy:
        """The policy the evaluator, held-out tests and ``hddpg play`` act with."""
        return self.spec.make_eval_policy(self.config, obs, device)

    def make_learner(self, obs: ObsSpec, device: str | None = None) -> Learner:
        """The learner (all networks) the learner service updates."""
        return self.spec.make_learner(self.config, obs, device)


@dataclass(frozen=True)
class Experiment:
    """One experiment file, parsed and checked."""

    run: RunSettings
    agent: AgentSettings
    env: EnvSettings
    learner: LearnerSettings
    sim: SimSettings
    evaluator: EvaluatorSettings
    zenoh: SessionConfig
    limits: Limits
    source: str = ""
    """The file's text (copied into the run folder)."""
    env_spec: EnvSpec | None = None

    # -- resolved values ---------------------------------------------------------------
    @property
    def episodes(self) -> int:
        if self.run.episodes is not None:
            return self.run.episodes
        return int(getattr(self.agent.config, "max_episodes", 5000))

    @property
    def replay_capacity(self) -> int:
        return self.learner.replay_capacity or int(self.agent.config.replay_capacity)

    @property
    def min_replay(self) -> int:
        start = self.learner.min_replay
        if start is None:
            start = int(self.agent.config.learning_starts)
        return max(start, int(self.agent.config.batch_size))

    @property
    def updates_per_insert(self) -> float:
        u = self.learner.updates_per_insert
        return float(u if u is not None else self.agent.config.updates_per_step)

    @property
    def n_actors(self) -> int:
        return int(self.agent.config.n_actors)

    @property
    def balanced(self) -> bool:
        return bool(getattr(self.agent.config, "balanced", False))

    @property
    def n_step(self) -> int:
        """Steps replay chains for each minibatch (h-DDPG's ``meta_n_step``; 1: none)."""
        return int(getattr(self.agent.config, "meta_n_step", 1))

    @property
    def spec(self) -> EnvSpec:
        if self.env_spec is None:
            raise ConfigError("experiment: the environment spec was not resolved")
        return self.env_spec

    @property
    def tasks(self) -> TaskSet:
        """What the algorithm's tests need of the environment."""
        return TaskSet(
            self.env.scenario,
            self.spec.task_names,
            self.env.compound,
            own_reward=self.env.gym_id is not None,
        )

    @property
    def test_return(self) -> bool:
        """Whether the evaluator scores whole episodes by their return: a Gymnasium env
        of the user's own, which has neither basic tasks nor a success to count."""
        return self.env.gym_id is not None

    @property
    def test_basic(self) -> bool:
        """Whether the evaluator tests each actor on its own basic task: [evaluator].basic,
        else what the algorithm says (never on a user's env: it has no basic tasks)."""
        if self.test_return:
            return False
        if self.evaluator.basic is not None:
            return self.evaluator.basic
        return self.agent.spec.tests_basic(self.agent.config)

    @property
    def test_compound(self) -> bool:
        """Whether the evaluator tests the compound task (where the scenario has one):
        [evaluator].compound, else what the algorithm says."""
        if self.test_return:
            return False
        if self.evaluator.compound is not None:
            return self.evaluator.compound and self.env.compound
        return self.env.compound and self.agent.spec.tests_compound(self.agent.config)

    def basic_tasks(self) -> tuple[str, ...]:
        """The task each tested actor is scored on, in actor order."""
        return self.agent.spec.actor_tasks(self.agent.config, self.tasks)

    def actor_names(self) -> tuple[str, ...]:
        """What each actor is called in films: its basic task where those are tested."""
        if self.test_basic:
            return self.basic_tasks()
        return self.agent.spec.actor_names(self.agent.config, self.tasks)


def _positive(obj: object, table: str, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if value is not None and not value > 0:
            raise ConfigError(f"{table}.{name}: expected a positive number, got {value!r}")


def _table(data: Mapping[str, Any], name: str) -> dict[str, Any]:
    value = data.get(name, {})
    if not isinstance(value, Mapping):
        raise ConfigError(f"{name}: expected a table, got {type(value).__name__}")
    return dict(value)


def experiment_from_mapping(
    data: Mapping[str, Any], *, source: str = "", resolve_env: bool = True
) -> Experiment:
    """Build and check an ``Experiment`` from a parsed TOML document."""
    unknown = sorted(set(data) - set(TABLES))
    if unknown:
        hint = did_you_mean(unknown[0], TABLES)
        raise ConfigError(f"{unknown[0]}: unknown table{hint} (known tables: {', '.join(TABLES)})")
    agent_table = _table(data, "agent")
    name = agent_table.pop("algorithm", None)
    if not isinstance(name, str):
        raise ConfigError(f"agent.algorithm: expected one of {', '.join(sorted(ALGORITHMS))}")
    algorithm(name)  # a clear error for an unknown name
    agent = AgentSettings(name, load_config(name, agent_table, where="agent"))
    env = _env_settings(_table(data, "env"))
    exp = Experiment(
        run=from_mapping(RunSettings, data.get("run"), where="run"),
        agent=agent,
        env=env,
        learner=from_mapping(LearnerSettings, data.get("learner"), where="learner"),
        sim=from_mapping(SimSettings, data.get("sim"), where="sim"),
        evaluator=from_mapping(EvaluatorSettings, data.get("evaluator"), where="evaluator"),
        zenoh=from_mapping(SessionConfig, data.get("zenoh"), where="zenoh"),
        limits=from_mapping(Limits, data.get("limits"), where="limits"),
        source=source,
    )
    if resolve_env:
        exp = dataclasses.replace(exp, env_spec=resolve_spec(exp.env, exp.agent.config))
        check_fits(exp)
    return exp


def _env_settings(table: dict[str, Any]) -> EnvSettings:
    """[env]: a scenario or a Gymnasium id (one of them), then the EnvConfig fields."""
    scenario, gym_id = table.pop("scenario", None), table.pop("gym_id", None)
    if scenario is not None and gym_id is not None:
        raise ConfigError("env.gym_id: give env.scenario or env.gym_id, not both")
    if gym_id is not None:
        if not isinstance(gym_id, str) or not gym_id.strip():
            raise ConfigError(
                f"env.gym_id: expected a Gymnasium id or 'module:Class', got {gym_id!r}"
            )
        check_settings(table)
        return EnvSettings(gym_id, from_mapping(EnvConfig, table, where="env"), gym_id)
    if not isinstance(scenario, str):
        raise ConfigError(
            "env.scenario: expected a scenario name such as 'ApproachObject' "
            "(or env.gym_id: a Gymnasium env of your own)"
        )
    return EnvSettings(scenario_name(scenario), from_mapping(EnvConfig, table, where="env"))


def resolve_spec(env: EnvSettings, agent: AgentConfig) -> EnvSpec:
    """The env's spec: the catalogue's for a scenario; for a Gymnasium env, read from its
    spaces (one construction, ``scenarios.gym_env``), the agent acting in its own
    [-action_max, action_max]."""
    if env.gym_id is None:
        return env_spec(env.scenario, env.config)
    return gym_env_spec(env.gym_id, env.config, action_max=float(getattr(agent, "action_max", 1.0)))


def load_experiment(
    path: str | Path, *, resolve_env: bool = True, overrides: Sequence[str] = ()
) -> Experiment:
    """Read, parse and check an experiment file (``ConfigError`` with one line if bad),
    then apply ``overrides`` (``table.key=value``, the value in TOML syntax)."""
    path = Path(path)
    data = apply_overrides(load_toml(path), overrides)
    source = path.read_text()
    if overrides:  # the effective experiment, which a run folder must hold
        head = f"# {path} with overrides: {' '.join(overrides)} (its comments are in {path})\n"
        source = head + dump_toml(data)
    return experiment_from_mapping(data, source=source, resolve_env=resolve_env)


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """``["agent.meta_l2=0", 'agent.l2_style="decoupled"']`` set into the parsed TOML."""
    for item in overrides:
        key, sep, value = item.partition("=")
        table, dot, name = key.strip().partition(".")
        if not sep or not dot or not name:
            raise ConfigError(f"override {item!r}: expected table.key=value")
        try:
            parsed = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            parsed = value.strip()  # a bare word: a string
        data.setdefault(table, {})[name] = parsed
    return data


def check_fits(exp: Experiment) -> None:
    """The agent, the environment and the protocol limits agree (else ``ConfigError``)."""
    spec = exp.spec
    exp.agent.spec.check_fits(exp.agent.config, exp.tasks)  # what the algorithm needs
    if spec.gym_id is not None:
        check_fits_gym(exp)
    if exp.run.episodes is None and exp.episodes < 1:
        raise ConfigError("run.episodes: expected a positive integer")
    if spec.image and spec.frame_stack > exp.limits.max_frame_stack:
        raise ConfigError(f"env.frame_stack: at most limits.max_frame_stack = {spec.frame_stack}")
    if exp.min_replay > exp.replay_capacity:
        raise ConfigError(
            f"learner.min_replay: {exp.min_replay} exceeds the replay capacity "
            f"{exp.replay_capacity}"
        )
    if exp.balanced and exp.agent.config.batch_size < exp.n_actors:
        raise ConfigError("agent.batch_size: a balanced batch needs at least one per actor")


def check_fits_gym(exp: Experiment) -> None:
    """A user's env fits the agent (its action width and sensor scales) and the limits
    every message is held to (its sizes come from the env, so they are bounded too)."""
    spec, config, limits = exp.spec, exp.agent.config, exp.limits
    name = spec.gym_id
    for kind in ("basic", "compound"):
        if getattr(exp.evaluator, kind):
            raise ConfigError(
                f"evaluator.{kind}: {name} has no {kind} task; its tests score episode returns"
            )
    action_dim = getattr(config, "action_dim", None)
    if action_dim != spec.action.dim:
        raise ConfigError(
            f"agent.action_dim: expected {spec.action.dim} ({name}'s action width), "
            f"got {action_dim}"
        )
    if spec.action.dim > limits.max_action_dim:
        raise ConfigError(
            f"env.gym_id: {name}'s {spec.action.dim} action values exceed "
            f"limits.max_action_dim = {limits.max_action_dim}"
        )
    if spec.sensor_dim > limits.max_sensor_dim:
        raise ConfigError(
            f"env.gym_id: {name}'s {spec.sensor_dim} observation values exceed "
            f"limits.max_sensor_dim = {limits.max_sensor_dim}"
        )
    try:
        check_sensor_scale(config, spec.obs_spec)
    except ConfigError as e:
        raise ConfigError(f"{e} ({name}'s observation)") from None
