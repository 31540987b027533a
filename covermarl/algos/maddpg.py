"""Discrete MADDPG with action masks (paper section 4.1), read top to bottom like CleanRL.

One update (:meth:`MADDPG.update`) on a replayed batch:

1. rewards: ``r_i`` (+ ``alpha_curiosity * R_curiosity`` of the replayed transition when
   curiosity is on; the curiosity module is trained afterwards on the same batch, step 5);
2. target: ``a'_j = onehot_argmax(pi'_j(o'_j), mask'_j)`` from the target actors on the next
   observations and next masks, ``y_i = r_i + gamma (1 - terminated_i) Q'_i(s', a')``
   (truncation bootstraps: ``terminated_i`` is the agent's own termination, never the
   time-limit);
3. critics: ``L = mean_b w_b (Q_i(s, a) - y_i)^2`` with ``w`` the PER importance weights (1
   for uniform replay); gradient clipped per network;
4. actors: ``L = -mean_b Q_i(s, a_1..a~_i..a_k) + logit_reg * mean(logits_i^2)`` where
   ``a~_i = gumbel_softmax_st(pi_i(o_i), mask_i)`` is a straight-through sample (hard one-hot
   forward, soft gradient) and the other agents keep their replayed actions;
5. curiosity module (own Adam) on the batch;
6. soft target updates ``theta' <- theta' + tau (theta - theta')``.

Per-agent networks (``share_parameters=False``, the paper) are looped over; shared networks
(``True``) run all agents as one batch of ``B * k`` rows with an agent-id one-hot input.
Per-agent losses are summed (each network gets exactly its own gradient); with shared
networks they are averaged over agents (same learning-rate scale as one agent).

Recurrent actors (``cnn_lstm``) train on windows ``(T, B)`` of ``burn_in + seq_len``
consecutive steps of one env (R2D2): the burn-in steps run the LSTM without gradient and
without loss, the hidden state is zeroed where ``first`` is set; critics are feed-forward on
the global state of each step. The target actors unroll over
``[o_0 .. o_burn, o'_burn .. o'_{T-1}]``: outside episode ends ``o'_t = o_{t+1}``, so this is
the exact next-step hidden state, except right after an in-window episode start where the
new episode's first observation is skipped (one approximate target per episode start).

Every loss is checked for NaN/inf before its optimizer step: :class:`NonFiniteLossError`
names the loss, so the parameters stay those of the last good update.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from covermarl.algos.base import IntrinsicFn, LearnedPolicy, NonFiniteLossError, Priorities
from covermarl.algos.gumbel import gumbel_softmax_st, masked_entropy, onehot_argmax
from covermarl.buffers import (
    PrioritizedSampler,
    SequenceSampler,
    Storage,
    UniformSampler,
    combine_td_errors,
)
from covermarl.buffers.config import ReplayConfig
from covermarl.buffers.schema import ObsDims as Dims
from covermarl.buffers.schema import obs_dims
from covermarl.config_io import check as _check
from covermarl.env.types import Observation
from covermarl.exploration.curiosity import CuriosityConfig, CuriosityModule
from covermarl.models import ActorNet, CriticNet, build_actor, build_critic
from covermarl.models.config import ModelConfig
from covermarl.models.mlp import Hidden
from covermarl.policy import random_allowed_actions

__all__ = [
    "MADDPG",
    "Batch",
    "Dims",
    "LearnedPolicy",
    "MADDPGConfig",
    "NonFiniteLossError",
]

# (h, c), each (N, k, hidden); None for stateless actors.
AgentHidden = tuple[torch.Tensor, torch.Tensor] | None


@dataclass(frozen=True)
class MADDPGConfig:
    """Discrete MADDPG (paper section 4.1, values of section 5.2); YAML section `algo`."""

    name: Literal["maddpg"] = "maddpg"
    """Registry key of the learner (`covermarl.algos.LEARNERS`); a missing name = maddpg."""

    gamma: float = 0.95
    """Discount factor gamma."""
    tau: float = 0.01
    """Soft target update factor: theta' <- tau theta + (1 - tau) theta'."""
    actor_lr: float = 5e-4
    """Adam learning rate of the actors."""
    critic_lr: float = 1e-3
    """Adam learning rate of the critics."""
    grad_clip: float | None = 0.5
    """Max gradient norm per network (None = no clipping); 0.5 as in Lowe et al.'s code."""
    gumbel_tau: float = 1.0
    """Temperature of the straight-through Gumbel-softmax (acting and actor loss)."""
    logit_reg: float = 1.0
    """Weight of the mean squared logits added to the actor loss (Lowe et al.'s p_reg). Their
    1e-3 lets the straight-through actor saturate within a few hundred updates (entropy ~0,
    greedy coverage below random on 5x5); 1.0 keeps it learning (docs/training.md)."""
    share_parameters: bool = False
    """False: one actor and one critic per agent (paper). True: one shared actor and one
    shared critic with an agent-id one-hot input (much faster on CPU)."""

    def __post_init__(self) -> None:
        _check(0.0 <= self.gamma <= 1.0, f"algo.gamma must be in [0, 1], got {self.gamma}")
        _check(0.0 < self.tau <= 1.0, f"algo.tau must be in (0, 1], got {self.tau}")
        _check(self.actor_lr > 0 and self.critic_lr > 0, "algo learning rates must be > 0")
        _check(
            self.grad_clip is None or self.grad_clip > 0,
            f"algo.grad_clip must be > 0 or null, got {self.grad_clip}",
        )
        _check(self.gumbel_tau > 0, f"algo.gumbel_tau must be > 0, got {self.gumbel_tau}")
        _check(self.logit_reg >= 0, f"algo.logit_reg must be >= 0, got {self.logit_reg}")


@dataclass
class Batch:
    """A replayed batch as tensors, time first: ``T`` steps of ``B`` windows (T = 1 for
    feed-forward actors). Only the last ``T - burn_in`` steps carry loss.

    grid, next_grid (T,B,k,C,z,z) uint8; vector, next_vector (T,B,k,V) float32;
    mask, next_mask (T,B,k,A) bool; state_grid, next_state_grid (T,B,5,H,W) uint8;
    state_vector, next_state_vector (T,B,S) float32; action (T,B,k) int64;
    reward (T,B,k) float32; terminated (T,B,k) bool (agent terminated after the step);
    first (T,B) bool (o_t starts an episode); weights (B,) float32 IS weights.
    """

    grid: torch.Tensor
    vector: torch.Tensor
    mask: torch.Tensor
    state_grid: torch.Tensor
    state_vector: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    terminated: torch.Tensor
    next_grid: torch.Tensor
    next_vector: torch.Tensor
    next_mask: torch.Tensor
    next_state_grid: torch.Tensor
    next_state_vector: torch.Tensor
    first: torch.Tensor
    weights: torch.Tensor
    burn_in: int = 0
    sample: Any = None
    """The sampler's `SampleBatch` / `SequenceBatch` (indices, for the new priorities)."""


_BATCH_KEYS = tuple(
    k for k in Batch.__dataclass_fields__ if k not in ("weights", "burn_in", "sample")
)
"""Batch fields read from storage (the transition schema's keys)."""


def _flat2(x: torch.Tensor) -> torch.Tensor:
    """(T, B, ...) -> (T * B, ...)."""
    return x.reshape(x.shape[0] * x.shape[1], *x.shape[2:])


def _agent_hidden(hidden: AgentHidden, i: int) -> Hidden:
    """Agent i's (h, c) rows (N,H) of a per-agent hidden state (N,k,H), or None."""
    return None if hidden is None else (hidden[0][:, i], hidden[1][:, i])


def _stack_agents(
    results: list[tuple[torch.Tensor, Hidden]], dim: int
) -> tuple[torch.Tensor, AgentHidden]:
    """Per-agent (logits, hidden) -> logits stacked on `dim`, hidden stacked on axis 1."""
    logits = torch.stack([r[0] for r in results], dim)
    hs = [r[1] for r in results if r[1] is not None]
    if not hs:
        return logits, None
    return logits, (torch.stack([h[0] for h in hs], 1), torch.stack([h[1] for h in hs], 1))


def _actor(nets: nn.ModuleList, i: int) -> ActorNet:
    net = nets[i]
    assert isinstance(net, ActorNet)
    return net


def _params(modules: Iterable[nn.Module]) -> list[nn.Parameter]:
    return [p for m in modules for p in m.parameters()]


class MADDPG:
    """Actors, centralised critics, their targets and optimizers, and the update; an
    off-policy `covermarl.algos.base.Learner` registered as `maddpg`.

    Args:
        dims: network input shapes.
        algo: MADDPG hyper-parameters.
        model: network kinds and widths.
        curiosity: curiosity settings (module built only when enabled).
        device: torch device.
        seed: seeds network initialisation (under a forked RNG, so the global torch RNG is
            untouched) and the Gumbel noise generator. The curiosity module is initialised
            from its own derived seed, so switching it on leaves every other network and
            random stream unchanged.
        replay: replay settings (sampler kind, batch size, windows); default `ReplayConfig()`.
        warmup_steps: transitions collected with uniformly random allowed actions first.
    """

    name: ClassVar[str] = "maddpg"
    on_policy: ClassVar[bool] = False
    config_class: ClassVar[type] = MADDPGConfig

    def __init__(
        self,
        dims: Dims,
        algo: MADDPGConfig,
        model: ModelConfig,
        curiosity: CuriosityConfig | None = None,
        device: str | torch.device = "cpu",
        seed: int = 0,
        replay: ReplayConfig | None = None,
        warmup_steps: int = 0,
    ) -> None:
        self.dims, self.algo, self.model = dims, algo, model
        self.replay = replay if replay is not None else ReplayConfig()
        self.warmup_steps = warmup_steps
        self._last_td: np.ndarray | None = None
        self.curiosity_cfg = curiosity if curiosity is not None else CuriosityConfig()
        self.device = torch.device(device)
        self.k = dims.n_agents
        self.shared = algo.share_parameters
        n_nets = 1 if self.shared else self.k
        ids = self.k if self.shared else 0
        actor_kw: dict[str, Any] = {"hidden": model.actor_hidden} if model.actor == "mlp" else {}
        critic_kw: dict[str, Any] = {"hidden": model.critic_hidden} if model.critic == "mlp" else {}
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.actors = nn.ModuleList(
                build_actor(model.actor, dims.grid_shape, dims.vector_dim, ids, **actor_kw)
                for _ in range(n_nets)
            ).to(self.device)
            self.critics = nn.ModuleList(
                build_critic(
                    model.critic,
                    dims.state_shape,
                    dims.state_vector_dim,
                    dims.n_agents,
                    ids,
                    **critic_kw,
                )
                for _ in range(n_nets)
            ).to(self.device)
        self.target_actors = copy.deepcopy(self.actors)
        self.target_critics = copy.deepcopy(self.critics)
        for p in _params([self.target_actors, self.target_critics]):
            p.requires_grad_(False)
        self.actor_optim = torch.optim.Adam(self.actors.parameters(), lr=algo.actor_lr)
        self.critic_optim = torch.optim.Adam(self.critics.parameters(), lr=algo.critic_lr)
        self.recurrent = model.recurrent
        self.curiosity: CuriosityModule | None = None
        self.curiosity_optim: torch.optim.Optimizer | None = None
        if self.curiosity_cfg.enabled:
            c = self.curiosity_cfg
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed + 7919)  # own stream: see the class docstring
                self.curiosity = CuriosityModule(
                    dims.grid_shape[0],
                    dims.grid_shape[1],
                    dims.vector_dim,
                    n_actions=dims.n_actions,
                    embed_dim=c.embed_dim,
                    inverse_weight=c.inverse_weight,
                    normalise_features=c.normalise_features,
                    normalise_reward=c.normalise_reward,
                ).to(self.device)
            self.curiosity_optim = torch.optim.Adam(self.curiosity.parameters(), lr=c.lr)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)
        self.updates = 0

    # ------------------------------------------------------------------ network passes
    def _agent_ids(self, n: int) -> torch.Tensor:
        """(n * k,) agent ids for rows laid out (n, k) row-major."""
        return torch.arange(self.k, device=self.device).repeat(n)

    def actor_forward(
        self,
        grid: torch.Tensor,
        vector: torch.Tensor,
        hidden: AgentHidden = None,
        target: bool = False,
    ) -> tuple[torch.Tensor, AgentHidden]:
        """One step of every agent's actor.

        grid (N,k,C,z,z), vector (N,k,V), hidden (h, c) each (N,k,H) or None ->
        logits (N,k,A), new hidden (N,k,H) or None.
        """
        nets = self.target_actors if target else self.actors
        n, k = grid.shape[:2]
        if self.shared:
            h = None if hidden is None else (_flat2(hidden[0]), _flat2(hidden[1]))
            logits, h_new = nets[0](_flat2(grid), _flat2(vector), h, self._agent_ids(n))
            out_h = None if h_new is None else (h_new[0].view(n, k, -1), h_new[1].view(n, k, -1))
            return logits.view(n, k, -1), out_h
        steps = [nets[i](grid[:, i], vector[:, i], _agent_hidden(hidden, i)) for i in range(k)]
        return _stack_agents(steps, dim=1)

    def actor_sequence(
        self,
        grid: torch.Tensor,
        vector: torch.Tensor,
        first: torch.Tensor,
        hidden0: AgentHidden = None,
        target: bool = False,
    ) -> tuple[torch.Tensor, AgentHidden]:
        """Unroll every agent's actor over a sequence, resetting the state at `first`.

        grid (T,N,k,C,z,z), vector (T,N,k,V), first (T,N) bool, hidden0 (N,k,H) pairs ->
        logits (T,N,k,A), hidden after the last step.
        """
        nets = self.target_actors if target else self.actors
        t, n, k = grid.shape[:3]
        if self.shared:
            g = grid.reshape(t, n * k, *grid.shape[3:])
            v = vector.reshape(t, n * k, vector.shape[-1])
            f = first[:, :, None].expand(t, n, k).reshape(t, n * k)
            h0 = None if hidden0 is None else (_flat2(hidden0[0]), _flat2(hidden0[1]))
            logits, h = _actor(nets, 0).forward_sequence(g, v, f, h0, self._agent_ids(n))
            out_h = None if h is None else (h[0].view(n, k, -1), h[1].view(n, k, -1))
            return logits.view(t, n, k, -1), out_h
        runs = [
            _actor(nets, i).forward_sequence(
                grid[:, :, i], vector[:, :, i], first, _agent_hidden(hidden0, i)
            )
            for i in range(k)
        ]
        return _stack_agents(runs, dim=2)

    def critic_forward(
        self,
        state_grid: torch.Tensor,
        state_vector: torch.Tensor,
        joints: torch.Tensor,
        target: bool = False,
    ) -> torch.Tensor:
        """Q of every agent's critic.

        state_grid (N,5,H,W), state_vector (N,S), joints (N,k,k*A) (critic i scores
        joints[:, i]) -> Q (N,k).
        """
        nets = self.target_critics if target else self.critics
        n = state_grid.shape[0]
        if self.shared:
            sg = state_grid.unsqueeze(1).expand(n, self.k, *state_grid.shape[1:])
            sv = state_vector.unsqueeze(1).expand(n, self.k, state_vector.shape[-1])
            q = nets[0](_flat2(sg), _flat2(sv), _flat2(joints), self._agent_ids(n))
            return q.view(n, self.k)
        return torch.cat(
            [nets[i](state_grid, state_vector, joints[:, i]) for i in range(self.k)], 1
        )

    def initial_hidden(self, n: int) -> AgentHidden:
        """Zero LSTM state (h, c) each (n, k, H), or None for stateless actors."""
        h = _actor(self.actors, 0).initial_hidden(n, self.device)
        if h is None:
            return None
        zeros = torch.zeros(n, self.k, h[0].shape[-1], device=self.device)
        return zeros, zeros.clone()

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def act(
        self,
        obs: Observation,
        hidden: AgentHidden,
        explore: bool = True,
    ) -> tuple[np.ndarray, AgentHidden, dict[str, np.ndarray]]:
        """Actions (E,k) int64 inside `obs.mask`, the next hidden state, no extras.

        Exploration samples the masked straight-through Gumbel-softmax (temperature
        `algo.gumbel_tau`, the learner's generator); `explore=False` is the masked argmax.
        The hidden rows of envs whose `obs.first` is set are zeroed first.
        """
        dev = self.device
        if hidden is not None:
            keep = torch.from_numpy(~obs.first).to(dev, torch.float32)[:, None, None]
            hidden = (hidden[0] * keep, hidden[1] * keep)
        grid = torch.from_numpy(obs.grid).to(dev)
        vector = torch.from_numpy(obs.vector).to(dev)
        mask = torch.from_numpy(obs.mask).to(dev)
        logits, hidden = self.actor_forward(grid, vector, hidden)
        if explore:
            onehot = gumbel_softmax_st(logits, mask, self.algo.gumbel_tau, self.generator)
        else:
            onehot = onehot_argmax(logits, mask)
        return onehot.argmax(-1).cpu().numpy().astype(np.int64), hidden, {}

    # ------------------------------------------------------------------ the update
    def update(self, batch: Batch) -> dict[str, float]:
        """`train_step(batch)`'s metrics; its TD errors are kept for `priorities(batch)`."""
        metrics, self._last_td = self.train_step(batch)
        return metrics

    def train_step(self, b: Batch) -> tuple[dict[str, float], np.ndarray]:
        """One MADDPG update on batch `b` (see the module docstring for the steps).

        Returns:
            metrics (floats: critic_loss, actor_loss, q_mean, q_target_mean, entropy,
            td_abs, reward_mean, and with curiosity intrinsic_reward, curiosity_loss,
            curiosity_forward, curiosity_inverse) and ``|td|`` per transition
            ``(T - burn_in, B)`` float64: the mean over agents of ``|y_i - Q_i|`` (what the
            prioritized sampler receives).

        Raises:
            NonFiniteLossError: a loss is NaN/inf (no optimizer step was taken for it).
        """
        algo, k, s = self.algo, self.k, b.burn_in
        a_dim = self.dims.n_actions
        t_len, bsz = b.first.shape
        tl = t_len - s  # steps with loss
        n = tl * bsz
        grid, vector, mask = (_flat2(x[s:]) for x in (b.grid, b.vector, b.mask))
        nxt_grid, nxt_vector, nxt_mask = (
            _flat2(x[s:]) for x in (b.next_grid, b.next_vector, b.next_mask)
        )
        state_grid, state_vector = _flat2(b.state_grid[s:]), _flat2(b.state_vector[s:])
        nxt_sg, nxt_sv = _flat2(b.next_state_grid[s:]), _flat2(b.next_state_vector[s:])
        action = _flat2(b.action[s:])  # (N,k)
        terminated = _flat2(b.terminated[s:]).to(torch.float32)  # (N,k)
        weights = b.weights[None, :].expand(tl, bsz).reshape(n, 1)  # (N,1)
        metrics: dict[str, float] = {}

        # 1. rewards (+ curiosity on the replayed transitions)
        reward = _flat2(b.reward[s:])  # (N,k)
        if self.curiosity is not None:
            r_int = self.curiosity.intrinsic_reward(
                _flat2(grid), _flat2(vector), action.reshape(-1),
                _flat2(nxt_grid), _flat2(nxt_vector),
            ).view(n, k)  # fmt: skip
            reward = reward + self.curiosity_cfg.alpha_curiosity * r_int
            metrics["intrinsic_reward"] = float(r_int.mean())

        # 2. TD target from the target actors (argmax on next obs and next masks)
        with torch.no_grad():
            if self.recurrent:
                seq_grid = torch.cat([b.grid[: s + 1], b.next_grid[s:]], 0)
                seq_vec = torch.cat([b.vector[: s + 1], b.next_vector[s:]], 0)
                seq_first = torch.cat([b.first[: s + 1], b.first[s:]], 0)
                nxt_logits, _ = self.actor_sequence(seq_grid, seq_vec, seq_first, target=True)
                nxt_logits = _flat2(nxt_logits[s + 1 :])
            else:
                nxt_logits, _ = self.actor_forward(nxt_grid, nxt_vector, target=True)
            nxt_a = onehot_argmax(nxt_logits, nxt_mask).reshape(n, 1, k * a_dim)
            q_next = self.critic_forward(nxt_sg, nxt_sv, nxt_a.expand(n, k, k * a_dim), True)
            y = reward + algo.gamma * (1.0 - terminated) * q_next  # (N,k)

        # 3. critic loss, IS-weighted
        a_onehot = F.one_hot(action, a_dim).to(torch.float32)  # (N,k,A)
        joint = a_onehot.reshape(n, 1, k * a_dim).expand(n, k, k * a_dim)
        q = self.critic_forward(state_grid, state_vector, joint)  # (N,k)
        td = y - q
        per_agent_critic = (weights * td.pow(2)).mean(0)  # (k,)
        critic_loss = per_agent_critic.mean() if self.shared else per_agent_critic.sum()
        self._check_finite("critic_loss", critic_loss)
        self.critic_optim.zero_grad(set_to_none=True)
        critic_loss.backward()
        self._clip(self.critics)
        self.critic_optim.step()

        # 4. actor loss: own action from pi_i (straight-through), others replayed
        if self.recurrent:
            h0 = None
            if s > 0:
                with torch.no_grad():  # burn-in: warm up the LSTM, no gradient, no loss
                    _, h0 = self.actor_sequence(b.grid[:s], b.vector[:s], b.first[:s])
            logits, _ = self.actor_sequence(b.grid[s:], b.vector[s:], b.first[s:], h0)
            logits = _flat2(logits)
        else:
            logits, _ = self.actor_forward(grid, vector)
        a_pi = gumbel_softmax_st(logits, mask, algo.gumbel_tau, self.generator)  # (N,k,A)
        eye = torch.eye(k, dtype=torch.bool, device=self.device)[None, :, :, None]  # (1,i,j,1)
        joints = torch.where(eye, a_pi[:, None], a_onehot[:, None])  # (N,i,j,A)
        q_pi = self.critic_forward(state_grid, state_vector, joints.reshape(n, k, k * a_dim))
        per_agent_actor = -q_pi.mean(0) + algo.logit_reg * logits.pow(2).mean((0, 2))  # (k,)
        actor_loss = per_agent_actor.mean() if self.shared else per_agent_actor.sum()
        self._check_finite("actor_loss", actor_loss)
        self.actor_optim.zero_grad(set_to_none=True)
        actor_loss.backward()
        self._clip(self.actors)
        self.actor_optim.step()

        # 5. curiosity module on the same batch, own optimizer
        if self.curiosity is not None and self.curiosity_optim is not None:
            closs = self.curiosity.loss(
                _flat2(grid), _flat2(vector), action.reshape(-1),
                _flat2(nxt_grid), _flat2(nxt_vector),
            )  # fmt: skip
            self._check_finite("curiosity_loss", closs.total)
            self.curiosity_optim.zero_grad(set_to_none=True)
            closs.total.backward()
            self.curiosity_optim.step()
            metrics["curiosity_loss"] = float(closs.total.detach())
            metrics["curiosity_forward"] = float(closs.forward.detach())
            metrics["curiosity_inverse"] = float(closs.inverse.detach())

        # 6. soft target updates
        with torch.no_grad():
            pairs = ((self.actors, self.target_actors), (self.critics, self.target_critics))
            for online, tgt in pairs:
                torch._foreach_lerp_(list(tgt.parameters()), list(online.parameters()), algo.tau)
        self.updates += 1

        td_abs = td.detach().abs().mean(1).view(tl, bsz)  # (T',B) mean over agents
        with torch.no_grad():
            entropy = masked_entropy(logits, mask).mean()
        metrics.update(
            critic_loss=float(per_agent_critic.detach().mean()),
            actor_loss=float(per_agent_actor.detach().mean()),
            q_mean=float(q.detach().mean()),
            q_target_mean=float(y.mean()),
            entropy=float(entropy),
            td_abs=float(td_abs.mean()),
            reward_mean=float(reward.mean()),
        )
        return metrics, td_abs.cpu().numpy().astype(np.float64)

    def _check_finite(self, name: str, value: torch.Tensor) -> None:
        if not bool(torch.isfinite(value)):
            raise NonFiniteLossError(
                f"{name} is {float(value.detach())} at update {self.updates + 1}; training stopped "
                f"before the optimizer step (the last checkpoint is the last good state)"
            )

    def _clip(self, nets: nn.ModuleList) -> None:
        if self.algo.grad_clip is None:
            return
        for net in nets:
            torch.nn.utils.clip_grad_norm_(net.parameters(), self.algo.grad_clip)

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        """Networks, targets, optimizers, curiosity, Gumbel generator and update count."""
        state: dict[str, Any] = {
            "actors": self.actors.state_dict(),
            "critics": self.critics.state_dict(),
            "target_actors": self.target_actors.state_dict(),
            "target_critics": self.target_critics.state_dict(),
            "actor_optim": self.actor_optim.state_dict(),
            "critic_optim": self.critic_optim.state_dict(),
            "generator": self.generator.get_state(),
            "updates": self.updates,
        }
        if self.curiosity is not None and self.curiosity_optim is not None:
            state["curiosity"] = self.curiosity.state_dict()
            state["curiosity_optim"] = self.curiosity_optim.state_dict()
        return state

    def load_state_dict(self, state: Mapping[str, Any], actors_only: bool = False) -> None:
        """Restore `state_dict()` (strict). `actors_only` loads just the actors (policies).

        Raises:
            KeyError / RuntimeError / ValueError: missing entries or mismatched shapes.
        """
        self.actors.load_state_dict(state["actors"])
        if actors_only:  # an evaluation policy: no critics, targets or optimizers needed
            self.actors.eval()
            return
        # optimizers keep the given tensors as their state: copy so nothing is shared
        state = copy.deepcopy(dict(state))
        self.critics.load_state_dict(state["critics"])
        self.target_actors.load_state_dict(state["target_actors"])
        self.target_critics.load_state_dict(state["target_critics"])
        self.actor_optim.load_state_dict(state["actor_optim"])
        self.critic_optim.load_state_dict(state["critic_optim"])
        self.generator.set_state(state["generator"])
        self.updates = int(state["updates"])
        if (self.curiosity is None) != ("curiosity" not in state):
            raise ValueError("checkpoint and config disagree on curiosity.enabled")
        if self.curiosity is not None and self.curiosity_optim is not None:
            self.curiosity.load_state_dict(state["curiosity"])
            self.curiosity_optim.load_state_dict(state["curiosity_optim"])

    # ------------------------------------------------------------------ building
    @classmethod
    def from_config(cls, config: Any, device: str = "cpu") -> MADDPG:
        """A fresh learner for an `ExperimentConfig` (shapes from its `env`, no core built),
        seeded with `train.seed`."""
        return cls(
            obs_dims(config.env),
            config.algo,
            config.model,
            config.curiosity,
            device=device,
            seed=config.train.seed,
            replay=config.replay,
            warmup_steps=config.train.warmup_steps,
        )

    def describe(self) -> str:
        """The run-log line naming the components."""
        return (
            f"actor={self.model.actor}, critic={self.model.critic}, shared={self.shared}, "
            f"PER={self.replay.prioritized}, curiosity={self.curiosity is not None}"
        )

    # ------------------------------------------------------------------ replay side
    def make_sampler(self, storage: Storage, beta_steps: int) -> Any:
        """Sequence windows for recurrent actors, else PER or uniform transitions."""
        rc = self.replay
        if self.recurrent:
            return SequenceSampler(
                storage,
                rc.seq_len,
                rc.burn_in,
                rc.prioritized,
                alpha=rc.alpha,
                beta_start=rc.beta_start,
                beta_steps=beta_steps,
                eps=rc.eps,
            )
        if rc.prioritized:
            return PrioritizedSampler(storage, rc.alpha, rc.beta_start, beta_steps, rc.eps)
        return UniformSampler(storage)

    @property
    def batch_items(self) -> int:
        """Items drawn per update: `batch_size` transitions, or for recurrent actors
        `ceil(batch_size / seq_len)` windows, so one update trains on about `batch_size`
        loss-carrying steps either way (see docs/training.md)."""
        rc = self.replay
        return -(-rc.batch_size // rc.seq_len) if self.recurrent else rc.batch_size

    def replay_ready(self, storage: Storage, sampler: Any) -> bool:
        """Enough stored transitions to learn (after a resume without replay: refilled)."""
        need = max(self.replay.batch_size, min(self.warmup_steps, storage.capacity))
        if len(storage) < need:
            return False
        return not (self.recurrent and sampler.num_valid_starts == 0)

    def sample(self, sampler: Any, rng: np.random.Generator) -> Batch:
        """Draw `batch_items` from `sampler` and turn them into tensors (time first)."""
        sb = sampler.sample(self.batch_items, rng)
        data = sampler.storage.gather(sb.t_idx, sb.e_idx)
        dev, seq = self.device, self.recurrent

        def t(x: np.ndarray) -> torch.Tensor:
            a = torch.from_numpy(x)
            a = a.transpose(0, 1) if seq else a.unsqueeze(0)  # (T, B, ...)
            return a.to(dev)

        burn = sampler.burn_in if seq else 0
        if seq:
            assert not sb.loss_mask[:, :burn].any() and sb.loss_mask[:, burn:].all()
        fields = {k: t(data[k]) for k in _BATCH_KEYS}
        fields["action"] = fields["action"].to(torch.int64)
        return Batch(
            **fields, weights=torch.from_numpy(sb.weights).to(dev), burn_in=burn, sample=sb
        )

    def priorities(self, batch: Batch) -> Priorities | None:
        """PER priorities from the last update's |TD|: per transition the mean over agents,
        per window eta max + (1 - eta) mean over its steps (R2D2). None without PER."""
        if not self.replay.prioritized or self._last_td is None:
            return None
        td = self._last_td  # (T', B)
        prio = combine_td_errors(td.T, eta=self.replay.eta) if self.recurrent else td[0]
        return batch.sample.t_idx, batch.sample.e_idx, prio

    def explore(
        self, obs: Observation, hidden: AgentHidden, env_steps: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, AgentHidden]:
        """Training actions: Gumbel samples, or uniformly random allowed actions for the first
        `warmup_steps` transitions (an LSTM actor still runs, so its state stays current)."""
        warm = env_steps < self.warmup_steps
        if self.recurrent or not warm:
            actions, hidden, _ = self.act(obs, hidden, explore=True)
            if not warm:
                return actions, hidden
        return random_allowed_actions(obs.mask, rng), hidden

    def intrinsic_fn(self) -> IntrinsicFn | None:
        """The curiosity reward of a collected step (E,k), for the episode statistics."""
        cur = self.curiosity
        if cur is None:
            return None
        dev = self.device

        def fn(obs: Observation, actions: np.ndarray, nxt: Observation) -> np.ndarray:
            e, k = actions.shape

            def flat(x: np.ndarray) -> torch.Tensor:
                return torch.from_numpy(x.reshape(e * k, *x.shape[2:])).to(dev)

            r = cur.intrinsic_reward(
                flat(obs.grid),
                flat(obs.vector),
                torch.from_numpy(actions.reshape(-1)).to(dev),
                flat(nxt.grid),
                flat(nxt.vector),
                update_stats=False,
            )
            out: np.ndarray = r.view(e, k).cpu().numpy()
            return out

        return fn

    def networks(self) -> dict[str, nn.Module]:
        """Every module with parameters, by name (for checks and tests)."""
        nets: dict[str, nn.Module] = {
            "actors": self.actors,
            "critics": self.critics,
            "target_actors": self.target_actors,
            "target_critics": self.target_critics,
        }
        if self.curiosity is not None:
            nets["curiosity"] = self.curiosity
        return nets

    def policy(self, greedy: bool = True, name: str = "maddpg") -> LearnedPolicy:
        """A `Policy` over this learner's actors (greedy argmax by default)."""
        return LearnedPolicy(self, greedy=greedy, name=name)


def actor_networks(learner: MADDPG) -> list[ActorNet]:
    """The online actors (1 when shared, else k)."""
    return [a for a in learner.actors if isinstance(a, ActorNet)]


def critic_networks(learner: MADDPG) -> list[CriticNet]:
    """The online critics (1 when shared, else k)."""
    return [c for c in learner.critics if isinstance(c, CriticNet)]
