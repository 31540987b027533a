"""Stacked layers and ensembles compute what their single torch layers / networks compute."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from covermarl.models import build_actor, build_critic
from covermarl.models.ensemble import ActorEnsemble, CriticEnsemble, param_sources
from covermarl.models.stacked import (
    SplitStackedLinear,
    StackedConv2d,
    StackedLinear,
    StackedLSTMCell,
    clip_grad_norm_stacked,
    stack_state,
)

torch.set_num_threads(1)
G = 3


def test_stacked_linear_conv_lstm_equal_torch_layers() -> None:
    torch.manual_seed(0)
    lins = [nn.Linear(6, 4) for _ in range(G)]
    sl = StackedLinear(G, 6, 4)
    sl.load_state_dict(stack_state([m.state_dict() for m in lins]))
    x = torch.randn(G, 5, 6)
    torch.testing.assert_close(sl(x), torch.stack([m(x[i]) for i, m in enumerate(lins)]))
    shared_x = torch.randn(5, 6)
    torch.testing.assert_close(sl(shared_x), torch.stack([m(shared_x) for m in lins]))

    convs = [nn.Conv2d(2, 4, 3, stride=2, padding=1) for _ in range(G)]
    sc = StackedConv2d(G, 2, 4, stride=2)
    sc.load_state_dict(stack_state([m.state_dict() for m in convs]))
    img = torch.randn(7, G * 2, 9, 8)
    want = torch.cat([m(img[:, 2 * i : 2 * i + 2]) for i, m in enumerate(convs)], 1)
    torch.testing.assert_close(sc(img), want)
    shared = StackedConv2d(G, 2, 4, stride=2, shared_input=True)
    shared.load_state_dict(sc.state_dict())
    one = torch.randn(7, 2, 9, 8)
    torch.testing.assert_close(shared(one), torch.cat([m(one) for m in convs], 1))

    cells = [nn.LSTMCell(6, 5) for _ in range(G)]
    sc2 = StackedLSTMCell(G, 6, 5)
    sc2.load_state_dict(stack_state([m.state_dict() for m in cells]))
    h, c = torch.randn(G, 4, 5), torch.randn(G, 4, 5)
    x = torch.randn(G, 4, 6)
    h2, c2 = sc2.step(sc2.input_gates(x), (h, c))
    for i, m in enumerate(cells):
        hi, ci = m(x[i], (h[i], c[i]))
        torch.testing.assert_close(h2[i], hi)
        torch.testing.assert_close(c2[i], ci)


def test_split_linear_is_the_linear_on_the_concatenation() -> None:
    torch.manual_seed(1)
    full = StackedLinear(G, 7, 3)
    nn.init.normal_(full.weight)
    nn.init.normal_(full.bias)
    split = SplitStackedLinear(G, (5, 2), 3)
    split.load_state_dict(full.state_dict())
    assert set(split.state_dict()) == {"weight", "bias"}  # saved joined
    torch.testing.assert_close(split.state_dict()["weight"], full.weight.detach())
    a, b = torch.randn(G, 4, 5), torch.randn(G, 4, 2)
    torch.testing.assert_close(split([a, b]), full(torch.cat([a, b], 2)))
    with pytest.raises(ValueError, match="expected widths"):
        split([a, a])
    with pytest.raises(ValueError, match="expected"):
        split.load_state_dict({"weight": torch.zeros(G, 3, 6), "bias": torch.zeros(G, 3)})
    src = param_sources(nn.Sequential(split))
    assert src["0.weight_1"] == ("0.weight", slice(5, 7))


def test_stacked_clipping_equals_clipping_each_network() -> None:
    torch.manual_seed(2)
    nets = [nn.Linear(4, 3) for _ in range(G)]
    stacked = StackedLinear(G, 4, 3)
    stacked.load_state_dict(stack_state([m.state_dict() for m in nets]))
    x = torch.randn(G, 6, 4) * torch.tensor([1.0, 10.0, 0.01]).view(G, 1, 1)
    stacked(x).pow(2).sum().backward()
    for i, m in enumerate(nets):
        m(x[i]).pow(2).sum().backward()
        torch.nn.utils.clip_grad_norm_(m.parameters(), 0.5)
    clip_grad_norm_stacked(stacked.parameters(), 0.5, G)
    assert stacked.weight.grad is not None
    for i, m in enumerate(nets):
        assert m.weight.grad is not None
        torch.testing.assert_close(stacked.weight.grad[i], m.weight.grad)


@pytest.mark.parametrize("kind", ["mlp", "cnn_lstm", "cnn", "cnn_lstm_stride2"])
@pytest.mark.parametrize("shared", [False, True])
def test_actor_ensemble_equals_single_actors(kind: str, shared: bool) -> None:
    torch.manual_seed(3)
    k, c = 3, (1 if kind == "mlp" else 3)
    kw = {"conv2_stride": 2} if kind.endswith("stride2") else {}
    kind = kind.removesuffix("_stride2")
    nets = [build_actor(kind, (c, 5, 5), 4, k if shared else 0, **kw)
            for _ in range(1 if shared else k)]  # fmt: skip
    ens = ActorEnsemble(nets, k)
    t, n = 4, 2
    grid = torch.randint(0, 3, (t, n, k, c, 5, 5)).to(torch.uint8)
    vec = torch.rand(t, n, k, 4)
    first = torch.zeros(t, n, dtype=torch.bool)
    first[2, 1] = True
    logits, hidden = ens.forward_sequence(grid, vec, first)
    for i in range(k):
        net = nets[0] if shared else nets[i]
        ids = i if shared else None
        want, h = net.forward_sequence(grid[:, :, i], vec[:, :, i], first, None, ids)
        torch.testing.assert_close(logits[:, :, i], want, atol=1e-5, rtol=1e-4)
        if h is not None:
            assert hidden is not None
            torch.testing.assert_close(hidden[0][:, i], h[0], atol=1e-5, rtol=1e-4)
    with pytest.raises(ValueError, match="grid must be"):
        ens.forward_sequence(grid[:, :, :2], vec[:, :, :2], first)


@pytest.mark.parametrize("kind", ["mlp", "cnn"])
@pytest.mark.parametrize("shared", [False, True])
def test_critic_ensemble_equals_single_critics(kind: str, shared: bool) -> None:
    torch.manual_seed(4)
    k, a = 3, 5
    nets = [build_critic(kind, (5, 6, 7), 11, k, k if shared else 0)
            for _ in range(1 if shared else k)]  # fmt: skip
    ens = CriticEnsemble(nets, k)
    n = 4
    sg = torch.randint(0, 3, (n, 5, 6, 7)).to(torch.uint8)
    sv = torch.rand(n, 11)
    joints = torch.rand(n, k, k * a, requires_grad=True)
    q = ens(sg, sv, joints)
    for i in range(k):
        net = nets[0] if shared else nets[i]
        want = net(sg, sv, joints[:, i], i if shared else None)[:, 0]
        torch.testing.assert_close(q[:, i], want, atol=1e-5, rtol=1e-4)
    # frozen: gradient to the joint actions only
    q_f = ens.score(ens.encode(sg, sv, frozen=True), sv, joints, frozen=True)
    q_f.sum().backward()
    assert joints.grad is not None and joints.grad.abs().sum() > 0
    assert all(p.grad is None for p in ens.parameters())
    with pytest.raises(ValueError, match="joints must be"):
        ens(sg, sv, joints[:, :2])
