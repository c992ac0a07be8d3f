"""DQN learner (Mnih et al. 2015), line by line.

1. target  y = r + γ·(1 − terminated)·max_a' Q'(s', a')   (the target network)
2. loss    Huber(Q(s, a_t) − y) (the paper's error clipping to [−1, 1]) + optional L2
3. RMSProp step; every ``target_update_period`` updates θ' ← θ (hard copy)
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from agents.common import health
from agents.common.batch import Batch, BatchError, TensorBatch
from agents.common.learning import Exploration, LearnerBase, metrics, named
from agents.common.optim import Owner
from agents.common.schedules import linear_anneal
from agents.common.spec import ObsSpec
from agents.common.targets import bootstrapped_target, hard_update
from agents.dqn.config import DQNConfig
from agents.dqn.networks import DQNNetworks
from hddpg.errors import ConfigError
from hddpg.metrics import Figures


def parameter_owners(net: DQNNetworks, config: DQNConfig) -> dict[str, Owner]:
    """One optimiser owns the whole Q-network (centred RMSProp as in the paper)."""

    def rmsprop(params: list[torch.nn.Parameter]) -> torch.optim.Optimizer:
        return torch.optim.RMSprop(
            params,
            lr=config.lr,
            alpha=config.rmsprop_decay,
            eps=config.rmsprop_eps,
            centered=True,
        )

    q = named(net.acting, "acting")
    return {"q": Owner("q", q, config.lr, optimizer=rmsprop, l2=config.l2)}


class DQNLearner(LearnerBase[DQNConfig, DQNNetworks]):
    algorithm = "dqn"

    def __init__(
        self, config: DQNConfig, spec: ObsSpec, device: str | torch.device | None = None
    ) -> None:
        super().__init__(config, spec, device, lambda: DQNNetworks(config, spec), config.n_actors)
        self.owners = parameter_owners(self.networks, config)

    def reward(self, tb: TensorBatch) -> torch.Tensor:
        return (
            tb.meta_reward
            if self.config.reward == "meta"
            else tb.rewards[:, self.config.task_index]
        )

    @torch.no_grad()
    def td_target(self, tb: TensorBatch) -> torch.Tensor:
        q_next = self.targets.acting(tb.next_image, tb.next_sensors).max(dim=1).values
        return bootstrapped_target(self.reward(tb), tb.terminated, self.config.gamma, q_next)

    def loss(self, tb: TensorBatch, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        q = self.networks.acting(tb.image, tb.sensors).gather(1, tb.actor.unsqueeze(1)).squeeze(1)
        # the paper's error clipping: the TD error's gradient clipped to [-1, 1] = Huber δ=1
        huber = self.config.loss == "huber"
        loss = F.smooth_l1_loss(q, y, beta=1.0) if huber else F.mse_loss(q, y)
        return loss, q

    def update(self, batch: Batch) -> Figures:
        tb = self._tensors(batch, None, self.config.action_dim)
        if bool((tb.actor < 0).any()) or bool((tb.actor >= self.n_actors).any()):
            raise BatchError(f"batch.actor: expected skill indices in 0..{self.n_actors - 1}")
        if self.config.reward == "task" and tb.rewards.shape[1] <= self.config.task_index:
            raise ConfigError(
                f"agent.task_index: outside the batch's {tb.rewards.shape[1]} rewards"
            )
        y = self.td_target(tb)
        loss, q = self.loss(tb, y)
        self.owners["q"].step(loss)
        self.update_count += 1
        if self.update_count % self.config.target_update_period == 0:
            hard_update(list(self.targets.parameters()), list(self.networks.parameters()))
        return metrics(loss={"loss": loss}, q={"q_mean": q.mean()})

    @torch.no_grad()
    def health(self, probe: Batch) -> dict[str, float]:
        """What the Q-network does on ``probe`` (fixed replay states): every conv and FC
        layer's alive/active fractions, the Q spread, advantage spread and greedy choices
        over the fixed skills, and the norms of the latest measured update
        (``agents/common/health.py``)."""
        tb = self._tensors(probe, None, self.config.action_dim)
        a = self.networks.acting
        modules = health.conv_relus(a.trunk.convs)
        modules.update({f"q_fc{i + 1}": layer for i, layer in enumerate(a.q.layers[:-1])})
        with health.ReluProbe(modules) as relus:
            q = a(tb.image, tb.sensors)
        return health.flat_health(
            relus.layers, {"q": self._choice_health("q", q)}, self._measured_norms()
        )

    def exploration(self, env_steps: int) -> Exploration:
        c = self.config
        eps = linear_anneal(env_steps, c.epsilon_start, c.epsilon_end, c.epsilon_anneal_steps)
        return Exploration(sigma=None, epsilon=eps)
