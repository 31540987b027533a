"""Actor and critic ensembles: the k per-agent networks (or one shared network) in one pass.

An ensemble is built from single networks (`covermarl.models.build_actor` /
`build_critic`, which define the architectures and their initialisation) by stacking their
parameters (`covermarl.models.stacked`); it computes exactly what the single networks
compute, one network per agent, without a Python loop over agents. With one shared network
(parameter sharing) the agents are rows of one batch with an agent-id one-hot input.

Every method takes and returns agent-second tensors, ``(N, k, ...)`` (or ``(T, N, k, ...)``).
Inside, per-agent ensembles run group-major ``(G=k, N, F)`` linear layers and grouped
convolutions over ``(N, k*C, z, z)`` in `torch.channels_last` memory; shared ones run
``(G=1, N*k, F)``.

The critic's first FC layer is split into the state part (computed once per state by
:meth:`CriticEnsemble.encode`: convolutions + ``W_state s + b``, shared by every joint action
scored on that state) and the action part (:meth:`CriticEnsemble.score`). A shared critic
encodes each state once instead of once per agent.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from covermarl.models.cnn_critic import CNNCritic
from covermarl.models.cnn_lstm_actor import CNNLSTMActor
from covermarl.models.mlp import (
    ActorNet,
    CriticNet,
    MLPActor,
    MLPCritic,
    normalise_obs_grid,
    normalise_state_grid,
)
from covermarl.models.stacked import (
    SplitStackedLinear,
    StackedConv2d,
    StackedLinear,
    StackedLSTMCell,
    StackedMLP,
    stack_state,
)

__all__ = ["ActorEnsemble", "CriticEnsemble", "EnsembleHidden", "param_sources"]

#: LSTM state of all agents: ``(h, c)`` each ``(N, k, H)``, or None for stateless actors.
EnsembleHidden = tuple[torch.Tensor, torch.Tensor] | None

_CL = torch.channels_last


def _fc_widths(mlp: nn.Sequential) -> list[int]:
    return [m.out_features for m in mlp if isinstance(m, nn.Linear)]


def _lin(m: object) -> nn.Linear:
    assert isinstance(m, nn.Linear)
    return m


class _Layout:
    """Agent-second ``(N, k, ...)`` <-> group-major ``(G, M, ...)`` for G = k or G = 1."""

    def __init__(self, n_agents: int, shared: bool) -> None:
        self.k, self.shared = n_agents, shared
        self.g = 1 if shared else n_agents

    def to_groups(self, x: torch.Tensor) -> torch.Tensor:
        """``(N, k, ...)`` -> ``(G, M, ...)`` (M = N per agent, N*k shared)."""
        if self.shared:
            return x.reshape(1, x.shape[0] * self.k, *x.shape[2:])
        return x.transpose(0, 1)

    def from_groups(self, y: torch.Tensor, n: int) -> torch.Tensor:
        """``(G, M, ...)`` -> ``(N, k, ...)``."""
        if self.shared:
            return y.reshape(n, self.k, *y.shape[2:])
        return y.transpose(0, 1)

    def ids(self, n: int, device: torch.device) -> torch.Tensor | None:
        """Agent one-hot ``(1, N*k, k)`` for shared networks, else None."""
        if not self.shared:
            return None
        eye = torch.eye(self.k, device=device)
        return eye.unsqueeze(0).expand(n, self.k, self.k).reshape(1, n * self.k, self.k)


def _conv_stack(single: nn.Sequential, groups: int, shared_input: bool) -> nn.Sequential:
    """Stacked twin of ``Sequential(Conv2d, ReLU, Conv2d, ReLU, ...)`` (indices kept)."""
    layers: list[nn.Module] = []
    first = True
    for m in single:
        if isinstance(m, nn.Conv2d):
            layers.append(
                StackedConv2d(
                    groups,
                    m.in_channels,
                    m.out_channels,
                    kernel_size=int(m.kernel_size[0]),
                    stride=int(m.stride[0]),
                    padding=int(m.padding[0]),
                    shared_input=shared_input and first,
                )
            )
            first = False
        elif isinstance(m, nn.AdaptiveAvgPool2d):
            layers.append(nn.AdaptiveAvgPool2d(m.output_size))
        elif isinstance(m, nn.ReLU):
            layers.append(nn.ReLU())
        # the flatten is done by the ensemble (group-major)
    return nn.Sequential(*layers)


def _flat_width(convs: nn.Sequential, grid_shape: tuple[int, int, int]) -> int:
    """Width of the flattened output of a single network's conv stack on one grid."""
    with torch.no_grad():
        return int(convs(torch.zeros(1, *grid_shape)).shape[1])


def _run_convs(convs: nn.Sequential, x: torch.Tensor, frozen: bool) -> torch.Tensor:
    for m in convs:
        x = m(x, frozen) if isinstance(m, StackedConv2d) else m(x)
    return x


def _flat_groups(x: torch.Tensor, g: int) -> torch.Tensor:
    """Conv output ``(M, G*C, H, W)`` -> ``(G, M, C*H*W)`` (the single nets' flatten order)."""
    m = x.shape[0]
    return x.reshape(m, g, -1, *x.shape[2:]).transpose(0, 1).reshape(g, m, -1)


def param_sources(module: nn.Module) -> dict[str, tuple[str, slice | None]]:
    """Every parameter name of an ensemble -> (its state-dict key, columns or None): where
    its values sit in a (stacked) state dict; split layers read column blocks."""
    out: dict[str, tuple[str, slice | None]] = {}
    for name, _ in module.named_parameters():
        out[name] = (name, None)
    for prefix, sub in module.named_modules():
        if isinstance(sub, SplitStackedLinear):
            out.update(sub.sources(f"{prefix}." if prefix else ""))
    return out


class ActorEnsemble(nn.Module):
    """The actors of all agents (per-agent: k networks; shared: 1 with agent ids).

    Args:
        nets: k single actors (per agent, built without agent ids) or 1 (shared, built with
            ``n_agent_ids = n_agents``), all of the same kind and size.
        n_agents: k.
    """

    def __init__(self, nets: Sequence[ActorNet], n_agents: int) -> None:
        super().__init__()
        first = nets[0]
        self.shared = len(nets) == 1 and n_agents > 1
        if not self.shared and len(nets) != n_agents:
            raise ValueError(f"need 1 shared or {n_agents} per-agent actors, got {len(nets)}")
        self.layout = _Layout(n_agents, self.shared)
        g = len(nets)
        self.n_agents, self.n_actions = n_agents, first.n_actions
        self.kind: str
        self.is_recurrent = bool(first.is_recurrent)
        self.lstm: StackedLSTMCell | None = None
        self.core: nn.Sequential | None = None
        if isinstance(first, MLPActor):
            self.kind = "mlp"
            widths = _fc_widths(first.net)
            self.net = StackedMLP(g, _lin(first.net[0]).in_features, widths[:-1], widths[-1])
        elif isinstance(first, CNNLSTMActor):
            self.kind = "cnn"
            self.grid_shape = first.grid_shape
            self.conv = _conv_stack(first.conv, g, shared_input=False)
            pre = _lin(first.pre[0])
            n_conv = _flat_width(first.conv, self.grid_shape)
            self.pre = nn.Sequential(
                SplitStackedLinear(g, (n_conv, pre.in_features - n_conv), pre.out_features),
                nn.ReLU(),
            )
            if first.lstm is not None:
                self.lstm = StackedLSTMCell(g, first.lstm.input_size, first.lstm.hidden_size)
            else:
                assert first.core is not None
                lin = _lin(first.core[0])
                self.core = nn.Sequential(
                    StackedLinear(g, lin.in_features, lin.out_features), nn.ReLU()
                )
            self.lstm_hidden = first.lstm_hidden
            widths = _fc_widths(first.head)
            self.head = StackedMLP(g, first.lstm_hidden, widths[:-1], widths[-1])
        else:
            raise TypeError(f"no ensemble for actor type {type(first).__name__}")
        self.load_state_dict(stack_state([n.state_dict() for n in nets]))

    # ------------------------------------------------------------------ helpers
    def initial_hidden(self, n: int, device: torch.device) -> EnsembleHidden:
        """Zero ``(h, c)`` each ``(n, k, H)``, or None without LSTM."""
        if self.lstm is None:
            return None
        z = torch.zeros(n, self.n_agents, self.lstm.hidden_size, device=device)
        return z, z.clone()

    def _encode(self, grid: torch.Tensor, vector: torch.Tensor, frozen: bool) -> torch.Tensor:
        """``grid (M0, k, C, z, z)``, ``vector (M0, k, V)`` -> ``(G, M, F)`` before the core."""
        lay, m0 = self.layout, grid.shape[0]
        g = lay.g
        ids = lay.ids(m0, grid.device)
        vec = lay.to_groups(vector.to(torch.float32))
        if self.kind == "mlp":
            flat = lay.to_groups(normalise_obs_grid(grid).reshape(m0, self.n_agents, -1))
            parts = [flat, vec] + ([ids] if ids is not None else [])
            return torch.cat(parts, dim=2)
        c, z, _ = self.grid_shape
        x = normalise_obs_grid(grid).reshape(m0 * self.n_agents // g, g * c, z, z)
        x = _run_convs(self.conv, x.contiguous(memory_format=_CL), frozen)
        small = torch.cat([vec, ids], dim=2) if ids is not None else vec
        out: torch.Tensor = self.pre[1](self.pre[0]([_flat_groups(x, g), small], frozen))
        return out

    def _head(self, x: torch.Tensor, frozen: bool) -> torch.Tensor:
        if self.kind == "mlp":
            return self.net(x, frozen)
        return self.head(x, frozen)

    def _check(self, grid: torch.Tensor, vector: torch.Tensor, lead: int) -> None:
        if grid.dim() != lead + 4 or grid.shape[lead] != self.n_agents:
            raise ValueError(
                f"grid must be ({'T, ' if lead == 2 else ''}N, k={self.n_agents}, C, z, z), "
                f"got shape {tuple(grid.shape)}"
            )
        if vector.shape[: lead + 1] != grid.shape[: lead + 1]:
            raise ValueError(
                f"vector {tuple(vector.shape)} does not match grid {tuple(grid.shape)}"
            )

    def _hidden_groups(
        self, hidden: EnsembleHidden, n: int, device: torch.device
    ) -> tuple[torch.Tensor, torch.Tensor]:
        if hidden is None:
            hidden = self.initial_hidden(n, device)
            assert hidden is not None
        want = (n, self.n_agents, self.lstm_hidden)
        if tuple(hidden[0].shape) != want or tuple(hidden[1].shape) != want:
            raise ValueError(f"hidden must be (h, c) of shape {want} each")
        lay = self.layout
        return lay.to_groups(hidden[0]).contiguous(), lay.to_groups(hidden[1]).contiguous()

    # ------------------------------------------------------------------ forward
    def forward(
        self,
        grid: torch.Tensor,
        vector: torch.Tensor,
        hidden: EnsembleHidden = None,
        frozen: bool = False,
    ) -> tuple[torch.Tensor, EnsembleHidden]:
        """One step of every agent's actor.

        grid (N,k,C,z,z) raw codes, vector (N,k,V), hidden (h, c) each (N,k,H) or None
        (zeros) -> logits (N,k,A), new hidden (None without LSTM).
        """
        self._check(grid, vector, 1)
        n = grid.shape[0]
        x = self._encode(grid, vector, frozen)
        lay = self.layout
        if self.lstm is None:
            if self.core is not None:
                x = self.core[1](self.core[0](x, frozen))
            return lay.from_groups(self._head(x, frozen), n), None
        h, c = self.lstm.step(self.lstm.input_gates(x, frozen),
                              self._hidden_groups(hidden, n, grid.device), frozen)  # fmt: skip
        logits = lay.from_groups(self._head(h, frozen), n)
        return logits, (lay.from_groups(h, n), lay.from_groups(c, n))

    def forward_sequence(
        self,
        grid: torch.Tensor,
        vector: torch.Tensor,
        first: torch.Tensor,
        hidden0: EnsembleHidden = None,
        frozen: bool = False,
    ) -> tuple[torch.Tensor, EnsembleHidden]:
        """Unroll over a sequence, zeroing the LSTM state before steps where `first` is set.

        grid (T,N,k,C,z,z), vector (T,N,k,V), first (T,N) bool, hidden0 (N,k,H) pairs ->
        logits (T,N,k,A), hidden after the last step. The encoder, the LSTM input projection
        and the head run once over all T*N rows; only the recurrence is stepped.
        """
        self._check(grid, vector, 2)
        t, n = grid.shape[:2]
        if first.shape != (t, n) or first.dtype != torch.bool:
            raise ValueError(f"first must be a bool tensor ({t}, {n}), got {tuple(first.shape)}")
        x = self._encode(grid.flatten(0, 1), vector.flatten(0, 1), frozen)  # (G, T*M, F)
        lay, g = self.layout, self.layout.g

        def unflat(y: torch.Tensor) -> torch.Tensor:  # (G, T*M, X) -> (T, N, k, X)
            y = y.reshape(g, t, -1, y.shape[-1])
            if self.shared:
                return y.reshape(t, n, self.n_agents, -1)
            return y.permute(1, 2, 0, 3)

        if self.lstm is None:
            if self.core is not None:
                x = self.core[1](self.core[0](x, frozen))
            return unflat(self._head(x, frozen)), None
        h, c = self._hidden_groups(hidden0, n, grid.device)
        gx = self.lstm.input_gates(x, frozen).reshape(g, t, -1, 4 * self.lstm_hidden)
        keep = (~first).to(h.dtype)  # (T, N)
        if self.shared:
            keep = keep.repeat_interleave(self.n_agents, dim=1)  # rows (n, i)
        outs = []
        for step in range(t):
            kp = keep[step].view(1, -1, 1)
            h, c = self.lstm.step(gx[:, step], (h * kp, c * kp), frozen)
            outs.append(h)
        h_all = torch.stack(outs, dim=1).reshape(g, -1, self.lstm_hidden)  # (G, T*M, H)
        logits = unflat(self._head(h_all, frozen))
        return logits, (lay.from_groups(h, n), lay.from_groups(c, n))


class CriticEnsemble(nn.Module):
    """The centralised critics of all agents: ``Q_i(s, joint_i)`` for i = 1..k in one pass.

    Args:
        nets: k single critics (per agent) or 1 shared critic (built with agent ids).
        n_agents: k.
    """

    def __init__(self, nets: Sequence[CriticNet], n_agents: int) -> None:
        super().__init__()
        first = nets[0]
        self.shared = len(nets) == 1 and n_agents > 1
        if not self.shared and len(nets) != n_agents:
            raise ValueError(f"need 1 shared or {n_agents} per-agent critics, got {len(nets)}")
        self.layout = _Layout(n_agents, self.shared)
        g = len(nets)
        self.n_agents, self.n_actions = n_agents, first.n_actions
        if isinstance(first, CNNCritic):
            self.kind = "cnn"
            self.state_shape = first.state_shape
            self.conv = _conv_stack(first.conv, g, shared_input=True)
            conv2, pool = first.conv[2], first.conv[4]
            assert isinstance(conv2, nn.Conv2d) and isinstance(pool, nn.AdaptiveAvgPool2d)
            ph, pw = first.pooled_shape
            self.state_features = conv2.out_channels * ph * pw
        elif isinstance(first, MLPCritic):
            self.kind = "mlp"
            self.state_features = first.state_dim  # flat grid + state vector
        else:
            raise TypeError(f"no ensemble for critic type {type(first).__name__}")
        widths = _fc_widths(first.net)
        in_dim = _lin(first.net[0]).in_features
        self.net = StackedMLP(g, in_dim, widths[:-1], widths[-1])
        # the first FC layer in two blocks: state (encode) and vector/action/id (score)
        self.n_state_cols = self.state_features
        self.net[0] = SplitStackedLinear(g, (self.n_state_cols, in_dim - self.n_state_cols),
                                         widths[0])  # fmt: skip
        self.load_state_dict(stack_state([n.state_dict() for n in nets]))

    def encode(
        self, state_grid: torch.Tensor, state_vector: torch.Tensor, frozen: bool = False
    ) -> torch.Tensor:
        """The state part of the first FC layer, ``W_s [features(s)] + b``: ``(G, N, H1)``.

        CNN critics: features = the conv stack; the state vector enters in :meth:`score`
        (per joint action). MLP critics: the flattened state grid and the state vector.
        """
        if state_grid.dim() != 4 or state_vector.dim() != 2:
            raise ValueError(
                f"state_grid must be (N, 5, H, W) and state_vector (N, S), got "
                f"{tuple(state_grid.shape)}, {tuple(state_vector.shape)}"
            )
        n, g = state_grid.shape[0], self.layout.g
        fc1 = self.net[0]
        assert isinstance(fc1, SplitStackedLinear)
        if self.kind == "cnn":
            x = normalise_state_grid(state_grid, self.n_agents).contiguous(memory_format=_CL)
            feats = _flat_groups(_run_convs(self.conv, x, frozen), g)  # (G, N, F)
        else:
            flat = normalise_state_grid(state_grid, self.n_agents).reshape(n, -1)
            feats = torch.cat([flat, state_vector.to(torch.float32)], 1)  # shared by groups
        return fc1.part(0, feats, frozen, bias=True)

    def score(
        self,
        encoded: torch.Tensor,
        state_vector: torch.Tensor,
        joints: torch.Tensor,
        frozen: bool = False,
    ) -> torch.Tensor:
        """Q of every agent's critic from :meth:`encode`'s output.

        encoded (G,N,H1), state_vector (N,S), joints (N,k,k*A) float (critic i scores
        ``joints[:, i]``; a straight-through sample carries gradient) -> Q (N,k).
        """
        n, k, lay = state_vector.shape[0], self.n_agents, self.layout
        g = lay.g
        if joints.shape != (n, k, k * self.n_actions):
            raise ValueError(
                f"joints must be ({n}, {k}, {k * self.n_actions}), got {tuple(joints.shape)}"
            )
        q_per = k // g  # joint actions scored per network: 1 per agent, k shared
        parts = [joints.to(torch.float32)]
        if self.kind == "cnn":
            parts.insert(0, state_vector.to(torch.float32).unsqueeze(1).expand(n, k, -1))
        ids = lay.ids(n, joints.device)
        rest = lay.to_groups(torch.cat(parts, 2))  # (G, N*q_per, R)
        if ids is not None:
            rest = torch.cat([rest, ids], 2)
        fc1 = self.net[0]
        assert isinstance(fc1, SplitStackedLinear)
        h = fc1.part(1, rest, frozen).reshape(g, n, q_per, -1)
        h = (h + encoded.unsqueeze(2)).reshape(g, n * q_per, -1)
        q = self.net(self.net[1](h), frozen, start=2)  # (G, N*q_per, 1)
        return lay.from_groups(q.reshape(g, n * q_per), n) if not self.shared else q.reshape(n, k)

    def forward(
        self,
        state_grid: torch.Tensor,
        state_vector: torch.Tensor,
        joints: torch.Tensor,
        frozen: bool = False,
    ) -> torch.Tensor:
        """state_grid (N,5,H,W), state_vector (N,S), joints (N,k,k*A) -> Q (N,k)."""
        return self.score(self.encode(state_grid, state_vector, frozen), state_vector, joints,
                          frozen)  # fmt: skip
