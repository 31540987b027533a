"""Tests for the actor networks (MLP and CNN-LSTM) and their common interface."""

from __future__ import annotations

import pytest
import torch

from covermarl.models import CNNLSTMActor, MLPActor, build_actor, reset_hidden
from covermarl.models.mlp import ActorNet, normalise_obs_grid

torch.set_num_threads(1)

WINDOWS = [3, 5, 9, 17]


def etr_obs(b: int, z: int, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Random ETR observation: grid (b, 3, z, z) uint8 with valid codes, vector (b, 4)."""
    occ = torch.randint(0, 3, (b, 1, z, z), generator=gen)
    static = torch.randint(0, 2, (b, 1, z, z), generator=gen)
    visits = torch.randint(0, 256, (b, 1, z, z), generator=gen)
    grid = torch.cat([occ, static, visits], dim=1).to(torch.uint8)
    return grid, torch.rand(b, 4, generator=gen)


def pil_obs(b: int, z: int, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Random PIL observation: grid (b, 1, z, z) uint8 codes 0..3, vector (b, 2)."""
    grid = torch.randint(0, 4, (b, 1, z, z), generator=gen).to(torch.uint8)
    return grid, torch.rand(b, 2, generator=gen)


def seq_obs(t: int, b: int, z: int, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    grid, vec = etr_obs(t * b, z, gen)
    return grid.reshape(t, b, 3, z, z), vec.reshape(t, b, 4)


# ----------------------------------------------------------------- normalisation
def test_normalise_obs_grid_ranges() -> None:
    pil = torch.tensor([0, 1, 2, 3], dtype=torch.uint8).reshape(1, 1, 2, 2)
    assert torch.allclose(normalise_obs_grid(pil).flatten(), torch.tensor([0, 1 / 3, 2 / 3, 1]))
    etr = torch.zeros(1, 3, 1, 2, dtype=torch.uint8)
    etr[0, 0, 0] = torch.tensor([0, 2])
    etr[0, 1, 0] = torch.tensor([1, 0])
    etr[0, 2, 0] = torch.tensor([0, 255])
    out = normalise_obs_grid(etr)
    assert out.dtype == torch.float32
    assert torch.allclose(out[0, :, 0], torch.tensor([[0.0, 1.0], [1.0, 0.0], [0.0, 1.0]]))
    # uint8 and float inputs with the same values give the same result.
    assert torch.equal(normalise_obs_grid(etr.float()), out)
    with pytest.raises(ValueError, match="channels"):
        normalise_obs_grid(torch.zeros(1, 2, 3, 3))


# ----------------------------------------------------------------- shapes
@pytest.mark.parametrize("z", WINDOWS)
@pytest.mark.parametrize("use_lstm", [True, False])
def test_cnn_actor_shapes(z: int, use_lstm: bool) -> None:
    gen = torch.Generator().manual_seed(z)
    actor = CNNLSTMActor((3, z, z), 4, use_lstm=use_lstm)
    grid, vec = etr_obs(6, z, gen)
    logits, hidden = actor(grid, vec)
    assert logits.shape == (6, 5)
    assert torch.isfinite(logits).all()
    if use_lstm:
        assert hidden is not None
        assert hidden[0].shape == (6, 64) and hidden[1].shape == (6, 64)
        assert actor.is_recurrent
    else:
        assert hidden is None and not actor.is_recurrent
    g, v = seq_obs(4, 3, z, gen)
    seq_logits, _ = actor.forward_sequence(g, v, torch.zeros(4, 3, dtype=torch.bool))
    assert seq_logits.shape == (4, 3, 5)


@pytest.mark.parametrize("z", WINDOWS)
def test_mlp_actor_shapes(z: int) -> None:
    gen = torch.Generator().manual_seed(z)
    actor = MLPActor(z * z + 2)
    grid, vec = pil_obs(7, z, gen)
    logits, hidden = actor(grid, vec)
    assert logits.shape == (7, 5) and hidden is None
    assert actor.initial_hidden(7) is None
    # Three linear layers, as in the paper.
    assert sum(isinstance(m, torch.nn.Linear) for m in actor.modules()) == 3
    g = grid.reshape(7, 1, 1, z, z).expand(7, 2, 1, z, z)
    v = vec.reshape(7, 1, 2).expand(7, 2, 2)
    seq, _ = actor.forward_sequence(g, v, torch.zeros(7, 2, dtype=torch.bool))
    assert seq.shape == (7, 2, 5)
    # Per-step application: every column equals the single-step logits.
    assert torch.allclose(seq[:, 0], logits, atol=1e-6)
    assert torch.allclose(seq[:, 1], logits, atol=1e-6)


def test_agent_id_input_changes_output_and_is_required() -> None:
    gen = torch.Generator().manual_seed(0)
    grid, vec = etr_obs(4, 5, gen)
    for actor in (CNNLSTMActor((3, 5, 5), 4, n_agent_ids=3), MLPActor(75 + 4, n_agent_ids=3)):
        a0, _ = actor(grid, vec, agent_id=0)
        a2, _ = actor(grid, vec, agent_id=torch.full((4,), 2))
        assert not torch.allclose(a0, a2)
        a0t, _ = actor(grid, vec, agent_id=torch.zeros(4, dtype=torch.int64))
        assert torch.equal(a0, a0t)
        with pytest.raises(ValueError, match="agent_id"):
            actor(grid, vec)
        with pytest.raises(ValueError, match="agent_id"):
            actor(grid, vec, agent_id=3)
    with pytest.raises(ValueError, match="agent_id"):
        CNNLSTMActor((3, 5, 5), 4)(grid, vec, agent_id=0)


# ----------------------------------------------------------------- recurrence
def step_by_step(
    actor: CNNLSTMActor,
    grid: torch.Tensor,
    vec: torch.Tensor,
    first: torch.Tensor,
    hidden: tuple[torch.Tensor, torch.Tensor] | None,
) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor] | None]:
    """Reference: single forward steps with a manual reset of the rows where first is True."""
    outs = []
    b = grid.shape[1]
    if hidden is None:
        hidden = (torch.zeros(b, 64), torch.zeros(b, 64))
    for t in range(grid.shape[0]):
        keep = (~first[t]).float().unsqueeze(1)
        hidden = (hidden[0] * keep, hidden[1] * keep)
        logits, new_hidden = actor(grid[t], vec[t], hidden)
        assert new_hidden is not None
        hidden = new_hidden
        outs.append(logits)
    return torch.stack(outs), hidden


def test_forward_sequence_matches_stepping_with_resets() -> None:
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(3)
    actor = CNNLSTMActor((3, 5, 5), 4)
    t, b = 7, 3
    grid, vec = seq_obs(t, b, 5, gen)
    first = torch.zeros(t, b, dtype=torch.bool)
    first[0, 0] = True
    first[3, 1] = True
    first[5, 0] = True
    h0 = (torch.randn(b, 64), torch.randn(b, 64))
    seq_logits, seq_h = actor.forward_sequence(grid, vec, first, h0)
    ref_logits, ref_h = step_by_step(actor, grid, vec, first, h0)
    assert torch.allclose(seq_logits, ref_logits, atol=1e-5)
    assert seq_h is not None and ref_h is not None
    assert torch.allclose(seq_h[0], ref_h[0], atol=1e-5)
    assert torch.allclose(seq_h[1], ref_h[1], atol=1e-5)


def test_hidden_reset_changes_output() -> None:
    torch.manual_seed(1)
    gen = torch.Generator().manual_seed(4)
    actor = CNNLSTMActor((3, 5, 5), 4)
    t, b = 6, 2
    grid, vec = seq_obs(t, b, 5, gen)
    no_reset = torch.zeros(t, b, dtype=torch.bool)
    reset = no_reset.clone()
    reset[3, 0] = True
    a, _ = actor.forward_sequence(grid, vec, no_reset)
    r, _ = actor.forward_sequence(grid, vec, reset)
    # Identical before the reset and in the untouched column; different after it.
    assert torch.allclose(a[:3], r[:3])
    assert torch.allclose(a[:, 1], r[:, 1])
    assert not torch.allclose(a[3:, 0], r[3:, 0])
    # A reset at the step equals starting fresh from that step.
    fresh, _ = actor.forward_sequence(grid[3:], vec[3:], no_reset[3:])
    assert torch.allclose(r[3:, 0], fresh[:, 0], atol=1e-5)


def test_hidden_carries_information() -> None:
    torch.manual_seed(2)
    gen = torch.Generator().manual_seed(5)
    actor = CNNLSTMActor((3, 3, 3), 4)
    grid, vec = etr_obs(2, 3, gen)
    _, h = actor(grid, vec)
    with_h, _ = actor(grid, vec, h)
    without, _ = actor(grid, vec, None)
    assert not torch.allclose(with_h, without)


def test_reset_hidden_zeroes_rows() -> None:
    h = (torch.ones(3, 4), torch.ones(3, 4))
    out = reset_hidden(h, torch.tensor([False, True, False]))
    assert out is not None
    assert torch.equal(out[0].sum(1), torch.tensor([4.0, 0.0, 4.0]))
    assert reset_hidden(None, torch.tensor([True])) is None


def test_no_lstm_sequence_ignores_first() -> None:
    gen = torch.Generator().manual_seed(6)
    actor = CNNLSTMActor((3, 5, 5), 4, use_lstm=False)
    grid, vec = seq_obs(3, 2, 5, gen)
    a, h = actor.forward_sequence(grid, vec, torch.zeros(3, 2, dtype=torch.bool))
    b, _ = actor.forward_sequence(grid, vec, torch.ones(3, 2, dtype=torch.bool))
    assert h is None and torch.equal(a, b)
    assert actor.initial_hidden(2) is None


# ----------------------------------------------------------------- validation
def test_wrong_shapes_raise_naming_input() -> None:
    gen = torch.Generator().manual_seed(7)
    actor = CNNLSTMActor((3, 5, 5), 4)
    grid, vec = etr_obs(2, 5, gen)
    with pytest.raises(ValueError, match="grid"):
        actor(grid[:, :1], vec)  # wrong channels
    with pytest.raises(ValueError, match="grid"):
        actor(grid[0], vec)  # missing batch dim
    with pytest.raises(ValueError, match="vector"):
        actor(grid, vec[:, :2])
    with pytest.raises(ValueError, match="batch"):
        actor(grid, vec[:1])
    with pytest.raises(ValueError, match="hidden"):
        actor(grid, vec, (torch.zeros(2, 32), torch.zeros(2, 32)))
    g, v = seq_obs(3, 2, 5, gen)
    with pytest.raises(ValueError, match="first"):
        actor.forward_sequence(g, v, torch.zeros(3, 2))
    with pytest.raises(ValueError, match="first"):
        actor.forward_sequence(g, v, torch.zeros(2, 3, dtype=torch.bool))
    with pytest.raises(ValueError, match="grid"):
        actor.forward_sequence(g[0], v, torch.zeros(3, 2, dtype=torch.bool))
    mlp = MLPActor(25 + 2)
    pg, _ = pil_obs(2, 5, gen)
    with pytest.raises(ValueError, match="obs_dim"):
        mlp(pg, torch.zeros(2, 3))
    with pytest.raises(ValueError, match="grid_shape"):
        CNNLSTMActor((2, 5, 5), 4)


# ----------------------------------------------------------------- determinism, factory
def test_determinism_with_manual_seed() -> None:
    gen = torch.Generator().manual_seed(8)
    grid, vec = etr_obs(3, 5, gen)
    outs = []
    for _ in range(2):
        torch.manual_seed(123)
        actor = build_actor("cnn_lstm", (3, 5, 5), 4)
        outs.append(actor(grid, vec)[0])
    assert torch.equal(outs[0], outs[1])
    torch.manual_seed(124)
    other = build_actor("cnn_lstm", (3, 5, 5), 4)
    assert not torch.equal(outs[0], other(grid, vec)[0])


def test_gradients_reach_every_parameter() -> None:
    gen = torch.Generator().manual_seed(9)
    actor = CNNLSTMActor((3, 5, 5), 4)
    g, v = seq_obs(3, 2, 5, gen)
    logits, _ = actor.forward_sequence(g, v, torch.zeros(3, 2, dtype=torch.bool))
    logits.sum().backward()
    for name, p in actor.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


@pytest.mark.parametrize(
    ("kind", "cls", "recurrent"),
    [("mlp", MLPActor, False), ("cnn_lstm", CNNLSTMActor, True), ("cnn", CNNLSTMActor, False)],
)
def test_build_actor(kind: str, cls: type, recurrent: bool) -> None:
    actor = build_actor(kind, (3, 9, 9), 4, n_agent_ids=2)
    assert isinstance(actor, cls) and isinstance(actor, ActorNet)
    assert actor.is_recurrent == recurrent
    grid, vec = etr_obs(2, 9, torch.Generator().manual_seed(0))
    logits, _ = actor(grid, vec, agent_id=1)
    assert logits.shape == (2, 5)


def test_build_actor_unknown_kind() -> None:
    with pytest.raises(ValueError, match="unknown actor kind"):
        build_actor("transformer", (3, 5, 5), 4)
