"""The vectorized update (stacked ensembles, fused passes) equals the per-agent loop.

`reference_maddpg.MADDPG` is the update as it was before the ensembles: one network per agent
in a Python loop. Both learners start from the same seed (so the same initial networks), take
the same batches and must give the same losses, TD errors and parameters after several
updates, within float tolerance (the fused Adam kernel and the batched matmuls round
differently from the per-tensor loop).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from covermarl.algos.maddpg import MADDPG, Batch, Dims
from covermarl.algos.maddpg import MADDPGConfig as AlgoConfig
from covermarl.exploration.curiosity import CuriosityConfig
from covermarl.models.config import ModelConfig
from covermarl.models.stacked import stack_state
from tests.algos.reference_maddpg import MADDPG as ReferenceMADDPG

torch.set_num_threads(1)

K, A = 3, 5
PIL = Dims(grid_shape=(1, 3, 3), vector_dim=2, state_shape=(5, 6, 5), state_vector_dim=11,
           n_agents=K)  # fmt: skip
ETR = Dims(grid_shape=(3, 5, 5), vector_dim=4, state_shape=(5, 6, 5), state_vector_dim=11,
           n_agents=K)  # fmt: skip
CASES = {
    "mlp": (PIL, ModelConfig(actor_hidden=(16, 8), critic_hidden=(16, 8))),
    "cnn_lstm": (ETR, ModelConfig(actor="cnn_lstm", critic="cnn")),
    "cnn": (ETR, ModelConfig(actor="cnn", critic="cnn")),
    "mlp_actor_cnn_critic": (PIL, ModelConfig(actor="mlp", critic="cnn")),
}


def seq_batch(dims: Dims, t: int, b: int, burn_in: int, seed: int) -> Batch:
    """A valid window batch (T,B): o'_t = o_{t+1} except at one episode start per window."""
    g = torch.Generator().manual_seed(seed)
    c, z, _ = dims.grid_shape
    k, s = dims.n_agents, dims.state_vector_dim
    hi = 4 if c == 1 else 3

    def obs(n: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        grid = torch.randint(0, hi, (n, b, k, c, z, z), generator=g).to(torch.uint8)
        vec = torch.rand(n, b, k, dims.vector_dim, generator=g)
        sg = torch.randint(0, 3, (n, b, *dims.state_shape), generator=g).to(torch.uint8)
        sv = torch.rand(n, b, s, generator=g)
        return grid, vec, sg, sv

    grid, vec, sg, sv = obs(t + 1)  # o_0 .. o_T
    first = torch.zeros(t + 1, b, dtype=torch.bool)
    nxt = [x[1:].clone() for x in (grid, vec, sg, sv)]
    if t > 2:  # an episode ends after step 1 of window 0: o'_1 is a terminal obs, o_2 a reset
        first[2, 0] = True
        other = obs(1)
        for x, o in zip(nxt, other, strict=True):
            x[1, 0] = o[0, 0]
    mask = torch.rand(t + 1, b, k, A, generator=g) > 0.3
    mask[..., 4] = True
    action = torch.randint(0, A, (t, b, k), generator=g)
    term = torch.rand(t, b, k, generator=g) > 0.9
    return Batch(
        grid=grid[:t], vector=vec[:t], mask=mask[:t], state_grid=sg[:t], state_vector=sv[:t],
        action=action, reward=torch.randn(t, b, k, generator=g), terminated=term,
        next_grid=nxt[0], next_vector=nxt[1], next_mask=mask[1:], next_state_grid=nxt[2],
        next_state_vector=nxt[3], first=first[:t], weights=torch.rand(b, generator=g) + 0.5,
        burn_in=burn_in,
    )  # fmt: skip


def stacked_params(ref_nets: torch.nn.ModuleList) -> dict[str, torch.Tensor]:
    return stack_state([{k: v.detach() for k, v in n.state_dict().items()} for n in ref_nets])


def assert_same_networks(new: MADDPG, ref: ReferenceMADDPG, atol: float) -> None:
    for name in ("actors", "critics", "target_actors", "target_critics"):
        want = stacked_params(getattr(ref, name))
        got = getattr(new, name).state_dict()
        assert set(got) == set(want), name
        for key, value in want.items():
            torch.testing.assert_close(got[key], value, atol=atol, rtol=1e-4, msg=f"{name}.{key}")
    if ref.curiosity is not None:
        assert new.curiosity is not None
        for key, value in ref.curiosity.state_dict().items():
            torch.testing.assert_close(new.curiosity.state_dict()[key], value, atol=atol,
                                       rtol=1e-4, msg=f"curiosity.{key}")  # fmt: skip


@pytest.mark.parametrize("shared", [False, True])
@pytest.mark.parametrize("case", list(CASES))
def test_vectorized_update_equals_per_agent_loop(case: str, shared: bool) -> None:
    dims, model = CASES[case]
    recurrent = model.actor == "cnn_lstm"
    curiosity = CuriosityConfig(enabled=dims is ETR, normalise_reward=True)
    algo = AlgoConfig(share_parameters=shared, grad_clip=0.5)
    new = MADDPG(dims, algo, model, curiosity, seed=3)
    ref = ReferenceMADDPG(dims, algo, model, curiosity, seed=3)
    assert_same_networks(new, ref, atol=0.0)  # same seed: identical initial networks
    t, burn = (6, 2) if recurrent else (1, 0)
    for step in range(3):
        batch = seq_batch(dims, t, 5, burn, seed=10 + step)
        m_new, td_new = new.train_step(dataclasses.replace(batch))
        m_ref, td_ref = ref.update(dataclasses.replace(batch))
        assert set(m_new) == set(m_ref)
        for key, value in m_ref.items():
            assert m_new[key] == pytest.approx(value, rel=1e-4, abs=1e-5), key
        np.testing.assert_allclose(td_new, td_ref, rtol=1e-4, atol=1e-5)
    assert_same_networks(new, ref, atol=1e-5)
    # and the (Gumbel) generators advanced the same way
    assert torch.equal(new.generator.get_state(), ref.generator.get_state())


@pytest.mark.parametrize("shared", [False, True])
def test_actor_passes_equal_per_agent_networks(shared: bool) -> None:
    model = ModelConfig(actor="cnn_lstm", critic="cnn")
    algo = AlgoConfig(share_parameters=shared)
    new = MADDPG(ETR, algo, model, seed=1)
    ref = ReferenceMADDPG(ETR, algo, model, seed=1)
    b = seq_batch(ETR, 5, 4, 0, seed=2)
    got, h_got = new.actor_sequence(b.grid, b.vector, b.first)
    want, h_want = ref.actor_sequence(b.grid, b.vector, b.first)
    torch.testing.assert_close(got, want, atol=1e-5, rtol=1e-4)
    assert h_got is not None and h_want is not None
    torch.testing.assert_close(h_got[0], h_want[0], atol=1e-5, rtol=1e-4)
    step, _ = new.actor_forward(b.grid[0], b.vector[0], h_got)
    step_ref, _ = ref.actor_forward(b.grid[0], b.vector[0], h_want)
    torch.testing.assert_close(step, step_ref, atol=1e-5, rtol=1e-4)
    joints = torch.rand(4, K, K * A)
    q = new.critic_forward(b.state_grid[0], b.state_vector[0], joints)
    q_ref = ref.critic_forward(b.state_grid[0], b.state_vector[0], joints)
    torch.testing.assert_close(q, q_ref, atol=1e-5, rtol=1e-4)


def test_old_per_agent_checkpoint_converts() -> None:
    """A state dict of the per-agent learner (ModuleList layout) loads into the ensembles,
    Adam moments included: the next update is the one the old learner would have made."""
    model = ModelConfig(actor="cnn_lstm", critic="cnn")
    curiosity = CuriosityConfig(enabled=True)
    algo = AlgoConfig()
    ref = ReferenceMADDPG(ETR, algo, model, curiosity, seed=4)
    ref.update(seq_batch(ETR, 6, 3, 2, seed=1))
    new = MADDPG(ETR, algo, model, curiosity, seed=9)
    new.load_state_dict(ref.state_dict())
    assert_same_networks(new, ref, atol=0.0)
    batch = seq_batch(ETR, 6, 3, 2, seed=2)
    m_new, _ = new.train_step(dataclasses.replace(batch))
    m_ref, _ = ref.update(dataclasses.replace(batch))
    for key, value in m_ref.items():
        assert m_new[key] == pytest.approx(value, rel=1e-4, abs=1e-5), key
    assert_same_networks(new, ref, atol=1e-5)


def test_old_checkpoint_with_other_network_count_is_rejected() -> None:
    model = ModelConfig(actor_hidden=(8,), critic_hidden=(8,))
    ref = ReferenceMADDPG(PIL, AlgoConfig(share_parameters=True), model, seed=0)
    new = MADDPG(PIL, AlgoConfig(share_parameters=False), model, seed=0)
    with pytest.raises(ValueError, match="hold 1 networks, this learner has 3"):
        new.load_state_dict(ref.state_dict(), actors_only=True)


def test_bf16_precision_trains_close_to_fp32() -> None:
    """The bf16 option runs (autocast) and stays near the float32 update on one batch."""
    model = ModelConfig(actor="cnn_lstm", critic="cnn")
    curiosity = CuriosityConfig(enabled=True)
    batch = seq_batch(ETR, 6, 4, 2, seed=5)
    m32, _ = MADDPG(ETR, AlgoConfig(), model, curiosity, seed=0).train_step(
        dataclasses.replace(batch)
    )
    learner = MADDPG(ETR, AlgoConfig(), model, curiosity, seed=0, precision="bf16")
    m16, td = learner.train_step(dataclasses.replace(batch))
    assert np.isfinite(td).all()
    for key in ("critic_loss", "q_mean", "q_target_mean", "curiosity_loss"):
        assert m16[key] == pytest.approx(m32[key], rel=0.05, abs=0.05), key
    for p in learner.actors.parameters():
        assert p.dtype == torch.float32
    with pytest.raises(ValueError, match="precision"):
        MADDPG(ETR, AlgoConfig(), model, precision="fp16")  # type: ignore[arg-type]


def test_mismatched_old_checkpoint_is_a_checkpoint_error() -> None:
    from covermarl.training.checkpoint import CheckpointError, load_learner_state

    model = ModelConfig(actor_hidden=(8,), critic_hidden=(8,))
    old = ReferenceMADDPG(PIL, AlgoConfig(share_parameters=True), model, seed=0).state_dict()
    new = MADDPG(PIL, AlgoConfig(share_parameters=False), model, seed=0)
    with pytest.raises(CheckpointError, match=r"old\.pt does not match the networks.*hold 1"):
        load_learner_state(new, old, "old.pt")
