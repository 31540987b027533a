"""Checkpoints of the per-network layout, read into stacked ensembles.

Learners before the ensembles saved an `nn.ModuleList` of k networks (keys
``"0.conv.0.weight"``, ``"1.conv.0.weight"``, ...) and an Adam over their parameters, net by
net. :func:`stacked_state` stacks such a network state dict; :func:`load_optimizer_state`
stacks the Adam moments the same way (split layers take their column blocks) and loads
them, keeping the optimizer's own kernel choice (fused / foreach).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

from covermarl.models.ensemble import param_sources
from covermarl.models.stacked import stack_state

__all__ = ["load_optimizer_state", "stacked_state"]


def per_net_state(state: Mapping[str, torch.Tensor]) -> list[dict[str, torch.Tensor]] | None:
    """Split an old `nn.ModuleList` state dict (``"0.conv.0.weight"``, ...) into one dict per
    network, in index order; None when `state` is already a stacked ensemble's."""
    keys = list(state)
    if not keys or not all(k.split(".", 1)[0].isdigit() for k in keys):
        return None
    nets: dict[int, dict[str, torch.Tensor]] = {}
    for key in keys:
        i, rest = key.split(".", 1)
        nets.setdefault(int(i), {})[rest] = state[key]
    return [nets[i] for i in sorted(nets)]


def _convert_optimizer(
    opt_state: Mapping[str, Any],
    per_net_keys: list[str],
    n_nets: int,
    sources: dict[str, tuple[str, slice | None]],
) -> dict[str, Any]:
    """An old per-network Adam state dict (parameters ordered net by net) as the state dict of
    an Adam over the stacked ensemble parameters (`param_sources` order; moments stacked per
    net, split layers take their column blocks)."""
    old = opt_state["state"]
    n_per = len(per_net_keys)
    new_state: dict[int, dict[str, Any]] = {}
    for j, (key, cols) in enumerate(sources.values()):
        pos = per_net_keys.index(key)
        idx = [i * n_per + pos for i in range(n_nets)]
        if not all(i in old for i in idx):
            continue  # never stepped
        entry = {"step": torch.as_tensor(old[idx[0]]["step"]).clone()}  # own counter each
        for moment in ("exp_avg", "exp_avg_sq"):
            m = torch.stack([old[i][moment] for i in idx])
            entry[moment] = m if cols is None else m[..., cols].contiguous()
        new_state[j] = entry
    groups = opt_state["param_groups"]
    if len(groups) != 1:
        raise ValueError(f"old optimizer state has {len(groups)} parameter groups, expected 1")
    group = dict(groups[0], params=list(range(len(sources))))
    return {"state": new_state, "param_groups": [group]}


def stacked_state(
    state: Mapping[str, torch.Tensor], n_nets: int, what: str, kind: str
) -> Mapping[str, torch.Tensor]:
    """A network state dict in the stacked layout; old per-network dicts are converted.

    Raises:
        ValueError: an old dict with another network count than `n_nets` (`kind` names
            this learner's layout, e.g. "per-agent").
    """
    nets = per_net_state(state)
    if nets is None:
        return state
    if len(nets) != n_nets:
        raise ValueError(
            f"{what} hold {len(nets)} networks, this learner has {n_nets} ({kind} parameters)"
        )
    return stack_state(nets)


def load_optimizer_state(
    opt: torch.optim.Optimizer,
    saved: Mapping[str, Any],
    nets_state: Mapping[str, torch.Tensor] | None = None,
    ensemble: nn.Module | None = None,
) -> None:
    """Load `saved` into `opt`; when `nets_state` (the saved networks) has the old
    per-network layout, the Adam state is first converted for `ensemble`'s parameters."""
    per_net = per_net_state(nets_state) if nets_state is not None else None
    if per_net is not None:
        assert ensemble is not None
        saved = _convert_optimizer(saved, list(per_net[0]), len(per_net), param_sources(ensemble))
    flags = {key: opt.param_groups[0][key] for key in ("fused", "foreach")}
    opt.load_state_dict(dict(saved))
    for group in opt.param_groups:
        group.update(flags)  # keep this optimizer's kernel choice
