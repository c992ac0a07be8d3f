"""One acting step of a simulator, without transport: the policy acts on ``obs``, the env
steps, the recorder records the transition. The simulator service and the in-process
loop (``services.inprocess``) both step through here, so they cannot drift apart."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from protocol.recorder import ExperienceRecorder
from services.sim.units import thesis_to_env


@dataclass(frozen=True)
class Stepped:
    obs: Any
    reward: float
    terminated: bool
    truncated: bool
    info: dict[str, Any]

    @property
    def done(self) -> bool:
        return self.terminated or self.truncated


def act_and_record(
    env: Any, policy: Any, recorder: ExperienceRecorder, obs: Any, *, weights_version: int = 0
) -> Stepped:
    """Explore from ``obs`` (ε-greedy / OU noise), step ``env`` and record the transition."""
    decision = policy.act(obs, explore=True)
    obs_next, reward, terminated, truncated, info = env.step(thesis_to_env(decision.action))
    recorder.record(
        obs_next,
        action=decision.action,
        actor=decision.actor,
        rewards=info["rewards"],
        meta_reward=info["meta_reward"],
        terminated=terminated,
        truncated=truncated,
        event=info["event"],
        weights_version=weights_version,
    )
    return Stepped(obs_next, float(reward), bool(terminated), bool(truncated), info)
