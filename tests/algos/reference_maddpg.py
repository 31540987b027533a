"""TEST REFERENCE ONLY: the per-agent-loop MADDPG update as it was before the stacked ensembles
(covermarl.algos.maddpg at f2585d3). tests/algos/test_vectorized.py checks that the package's
vectorized update computes the same losses and parameter updates; this file is not used by the
package.

Discrete MADDPG with action masks (paper section 4.1), read top to bottom like CleanRL.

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
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from covermarl.algos.gumbel import gumbel_softmax_st, masked_entropy, onehot_argmax
from covermarl.algos.maddpg import Batch, Dims, NonFiniteLossError
from covermarl.algos.maddpg import MADDPGConfig as AlgoConfig
from covermarl.env.types import Observation
from covermarl.exploration.curiosity import CuriosityConfig, CuriosityModule
from covermarl.models import ActorNet, build_actor, build_critic
from covermarl.models.config import ModelConfig
from covermarl.models.mlp import Hidden

__all__ = ["MADDPG"]

# (h, c), each (N, k, hidden); None for stateless actors.
AgentHidden = tuple[torch.Tensor, torch.Tensor] | None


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
    """Actors, centralised critics, their targets and optimizers, and the update.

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
    """

    def __init__(
        self,
        dims: Dims,
        algo: AlgoConfig,
        model: ModelConfig,
        curiosity: CuriosityConfig | None = None,
        device: str | torch.device = "cpu",
        seed: int = 0,
    ) -> None:
        self.dims, self.algo, self.model = dims, algo, model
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
        self.recurrent = bool(self.actors[0].is_recurrent)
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
    ) -> tuple[np.ndarray, AgentHidden]:
        """Actions (E,k) int64 inside `obs.mask` and the next hidden state.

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
        return onehot.argmax(-1).cpu().numpy().astype(np.int64), hidden

    # ------------------------------------------------------------------ the update
    def update(self, b: Batch) -> tuple[dict[str, float], np.ndarray]:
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
        if actors_only:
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
