"""Replay for covermarl: `Storage` keeps the data, samplers pick indices (TorchRL's split).

Typical use::

    storage = Storage({"obs": ((k, 3, z, z), np.uint8), "first": ((), bool), ...},
                      capacity_steps=100_000 // E, num_envs=E)
    sampler = PrioritizedSampler(storage, alpha=0.6, beta_start=0.4, beta_steps=50_000)
    storage.add(step); sampler.on_add()               # each env step
    batch = sampler.sample(128, rng)                   # SampleBatch(t_idx, e_idx, weights)
    data = storage.gather(batch.t_idx, batch.e_idx)    # {key: (B, *shape)}
    sampler.update_priorities(batch.t_idx, batch.e_idx, td_abs_mean_over_agents)
"""

from covermarl.buffers.prioritized import PrioritizedSampler, PriorityCore, combine_td_errors
from covermarl.buffers.sequences import SequenceBatch, SequenceSampler
from covermarl.buffers.storage import Spec, Storage
from covermarl.buffers.sum_tree import SumTree
from covermarl.buffers.uniform import SampleBatch, Sampler, UniformSampler

__all__ = [
    "PrioritizedSampler",
    "PriorityCore",
    "SampleBatch",
    "Sampler",
    "SequenceBatch",
    "SequenceSampler",
    "Spec",
    "Storage",
    "SumTree",
    "UniformSampler",
    "combine_td_errors",
]
