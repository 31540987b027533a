"""Stacked layers: G independent copies of a layer evaluated in one call.

Every parameter has a leading group axis ``G`` (one slice per network), so the k per-agent
networks of MADDPG run as batched matmuls (``bmm``/``baddbmm``) and grouped convolutions
instead of a Python loop over agents. Parameter names match the torch layer they stack
(``weight``, ``bias``, ``weight_ih``, ...), so ``torch.stack`` of k single-layer state dicts
is a stacked state dict (see :func:`stack_state`).

Layouts: linear and LSTM layers are group-major, ``x (G, M, F)``; convolutions are
``(M, G*C, H, W)`` (torch's grouped-conv layout, channels of group g at ``g*C .. g*C+C-1``),
preferably in ``torch.channels_last`` memory, which oneDNN runs about twice as fast on CPU.

``frozen=True`` uses detached parameters: the pass still carries gradients to its *input*
(e.g. a critic scoring an actor's action) but computes no parameter gradients.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

__all__ = [
    "SplitStackedLinear",
    "StackedConv2d",
    "StackedLSTMCell",
    "StackedLinear",
    "StackedMLP",
    "clip_grad_norm_stacked",
    "stack_state",
]


def _p(t: torch.Tensor, frozen: bool) -> torch.Tensor:
    return t.detach() if frozen else t


def stack_state(states: Sequence[Mapping[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Stack G single-network state dicts (same keys) into one stacked state dict."""
    keys = list(states[0])
    for s in states[1:]:
        if list(s) != keys:
            raise ValueError("stack_state: the state dicts have different keys")
    return {k: torch.stack([s[k] for s in states]) for k in keys}


class StackedLinear(nn.Module):
    """G linear layers: ``x (G, M, in) -> (G, M, out)``; weight ``(G, out, in)``.

    A 2-D input ``(M, in)`` is shared by all groups.
    """

    def __init__(self, groups: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.groups, self.in_features, self.out_features = groups, in_features, out_features
        self.weight = nn.Parameter(torch.empty(groups, out_features, in_features))
        self.bias = nn.Parameter(torch.empty(groups, out_features))

    def forward(self, x: torch.Tensor, frozen: bool = False) -> torch.Tensor:
        """``(G, M, in)`` or ``(M, in)`` -> ``(G, M, out)``."""
        w, b = _p(self.weight, frozen), _p(self.bias, frozen)
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(self.groups, *x.shape)
        return torch.baddbmm(b.unsqueeze(1), x, w.transpose(1, 2))


class SplitStackedLinear(nn.Module):
    """A `StackedLinear` whose input arrives in parts ``x_j (G, M, in_j)``: one weight block
    per part (``weight_0``, ``weight_1``, ...), so the wide concatenation of the parts (and
    of its gradient) is never built, and each part can be applied on its own (a state part
    shared by several joint actions, say).

    State dicts hold the single ``weight (G, out, sum in_j)`` of the unsplit layer (split on
    load, joined on save), so they line up with `StackedLinear` and `torch.nn.Linear`.
    """

    def __init__(self, groups: int, in_parts: Sequence[int], out_features: int) -> None:
        super().__init__()
        self.groups, self.in_parts, self.out_features = groups, tuple(in_parts), out_features
        self.in_features = sum(self.in_parts)
        for j, n in enumerate(self.in_parts):
            self.register_parameter(
                f"weight_{j}", nn.Parameter(torch.empty(groups, out_features, n))
            )
        self.bias = nn.Parameter(torch.empty(groups, out_features))
        self._register_state_dict_hook(SplitStackedLinear._join)
        self._register_load_state_dict_pre_hook(self._split)

    def block(self, j: int, frozen: bool = False) -> torch.Tensor:
        """Weight block of part j, ``(G, out, in_j)``."""
        w: torch.Tensor = getattr(self, f"weight_{j}")
        return _p(w, frozen)

    def part(
        self, j: int, x: torch.Tensor, frozen: bool = False, bias: bool = False
    ) -> torch.Tensor:
        """``x_j W_j^T`` (+ bias): ``(G, M, in_j)`` (or ``(M, in_j)`` shared) -> ``(G, M, out)``."""
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(self.groups, *x.shape)
        w = self.block(j, frozen).transpose(1, 2)
        if bias:
            return torch.baddbmm(_p(self.bias, frozen).unsqueeze(1), x, w)
        return torch.bmm(x, w)

    def forward(self, parts: Sequence[torch.Tensor], frozen: bool = False) -> torch.Tensor:
        """``sum_j x_j W_j^T + b`` over parts ``x_j (G, M, in_j)`` -> ``(G, M, out)``."""
        if [x.shape[-1] for x in parts] != list(self.in_parts):
            raise ValueError(
                f"parts {[tuple(x.shape) for x in parts]}, expected widths {self.in_parts}"
            )
        out = self.part(0, parts[0], frozen, bias=True)
        for j in range(1, len(parts)):
            out = torch.baddbmm(out, parts[j], self.block(j, frozen).transpose(1, 2))
        return out

    @staticmethod
    def _join(module: nn.Module, state: dict[str, Any], prefix: str, local: Any) -> None:
        assert isinstance(module, SplitStackedLinear)
        blocks = [state.pop(f"{prefix}weight_{j}") for j in range(len(module.in_parts))]
        bias = state.pop(f"{prefix}bias")
        state[f"{prefix}weight"] = torch.cat(blocks, dim=2)
        state[f"{prefix}bias"] = bias

    def _split(self, state: dict[str, Any], prefix: str, *args: Any) -> None:
        key = f"{prefix}weight"
        if key in state:
            w = state.pop(key)
            if w.dim() != 3 or w.shape[2] != self.in_features:
                raise ValueError(
                    f"{key} has shape {tuple(w.shape)}, expected (G, out, {self.in_features})"
                )
            for j, block in enumerate(w.split(list(self.in_parts), dim=2)):
                state[f"{prefix}weight_{j}"] = block

    def sources(self, prefix: str) -> dict[str, tuple[str, slice]]:
        """Parameter name -> (unsplit state-dict key, its columns), for converting old
        optimizer states."""
        out: dict[str, tuple[str, slice]] = {}
        col = 0
        for j, n in enumerate(self.in_parts):
            out[f"{prefix}weight_{j}"] = (f"{prefix}weight", slice(col, col + n))
            col += n
        return out


class StackedMLP(nn.Sequential):
    """G copies of `covermarl.models.mlp.make_mlp`: Linear + ReLU layers, linear output.

    A `nn.Sequential`, so module indices (``0``, ``2``, ... the linear layers) and state-dict
    keys are those of `make_mlp`.
    """

    def __init__(self, groups: int, in_dim: int, hidden: Sequence[int], out_dim: int) -> None:
        layers: list[nn.Module] = []
        d = in_dim
        for h in hidden:
            layers += [StackedLinear(groups, d, h), nn.ReLU()]
            d = h
        layers.append(StackedLinear(groups, d, out_dim))
        super().__init__(*layers)

    def forward(self, x: torch.Tensor, frozen: bool = False, start: int = 0) -> torch.Tensor:
        """``(G, M, in) -> (G, M, out)``; `start` skips the first modules (a split layer)."""
        for layer in list(self)[start:]:
            x = layer(x, frozen) if isinstance(layer, StackedLinear) else layer(x)
        return x


class StackedConv2d(nn.Module):
    """G 2-D convolutions as one grouped convolution; weight ``(G, out, in, kh, kw)``.

    Input ``(M, G*in, H, W)``, or ``(M, in, H, W)`` with ``shared_input`` (every group reads
    the same channels: one plain convolution with ``G*out`` filters). Output
    ``(M, G*out, H', W')``.
    """

    def __init__(
        self,
        groups: int,
        in_channels: int,
        out_channels: int,
        kernel_size: int = 3,
        stride: int = 1,
        padding: int = 1,
        shared_input: bool = False,
    ) -> None:
        super().__init__()
        self.groups, self.in_channels, self.out_channels = groups, in_channels, out_channels
        self.stride, self.padding, self.shared_input = stride, padding, shared_input
        k = kernel_size
        self.weight = nn.Parameter(torch.empty(groups, out_channels, in_channels, k, k))
        self.bias = nn.Parameter(torch.empty(groups, out_channels))

    def forward(self, x: torch.Tensor, frozen: bool = False) -> torch.Tensor:
        """``(M, G*in, H, W)`` (or ``(M, in, H, W)`` shared) -> ``(M, G*out, H', W')``."""
        w = _p(self.weight, frozen).flatten(0, 1)
        b = _p(self.bias, frozen).flatten()
        g = 1 if self.shared_input else self.groups
        return F.conv2d(x, w, b, stride=self.stride, padding=self.padding, groups=g)


class StackedLSTMCell(nn.Module):
    """G LSTM cells (the gate order and formula of `torch.nn.LSTMCell`).

    Parameters ``weight_ih (G, 4H, in)``, ``weight_hh (G, 4H, H)``, ``bias_ih``, ``bias_hh``
    ``(G, 4H)``. The input projection of a whole sequence is one batched matmul
    (:meth:`input_gates`); only the recurrent part is stepped.
    """

    def __init__(self, groups: int, input_size: int, hidden_size: int) -> None:
        super().__init__()
        self.groups, self.input_size, self.hidden_size = groups, input_size, hidden_size
        h4 = 4 * hidden_size
        self.weight_ih = nn.Parameter(torch.empty(groups, h4, input_size))
        self.weight_hh = nn.Parameter(torch.empty(groups, h4, hidden_size))
        self.bias_ih = nn.Parameter(torch.empty(groups, h4))
        self.bias_hh = nn.Parameter(torch.empty(groups, h4))

    def input_gates(self, x: torch.Tensor, frozen: bool = False) -> torch.Tensor:
        """``x (G, M, in)`` -> ``x W_ih^T + b_ih + b_hh`` ``(G, M, 4H)``."""
        b = _p(self.bias_ih, frozen) + _p(self.bias_hh, frozen)
        return torch.baddbmm(b.unsqueeze(1), x, _p(self.weight_ih, frozen).transpose(1, 2))

    def step(
        self,
        gates_x: torch.Tensor,
        hidden: tuple[torch.Tensor, torch.Tensor],
        frozen: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One step from precomputed input gates ``(G, M, 4H)`` and ``(h, c)`` ``(G, M, H)``."""
        h, c = hidden
        gates = torch.baddbmm(gates_x, h, _p(self.weight_hh, frozen).transpose(1, 2))
        i, f, g, o = gates.chunk(4, dim=-1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        return h, c


def clip_grad_norm_stacked(params: Iterable[torch.Tensor], max_norm: float, groups: int) -> None:
    """`torch.nn.utils.clip_grad_norm_` applied to each group's slice separately.

    Every parameter has the group axis first; group g's norm is taken over its slices of all
    parameters, exactly as clipping each of the G networks on its own.
    """
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return
    sq = torch.stack([g.detach().reshape(groups, -1).pow(2).sum(1) for g in grads]).sum(0)
    coef = (max_norm / (sq.sqrt() + 1e-6)).clamp(max=1.0)  # (G,)
    for g in grads:
        g.mul_(coef.view(groups, *([1] * (g.dim() - 1))).to(g.dtype))
