"""bench_replay returns the figures the CLI prints."""

import pytest

from covermarl.buffers.bench import bench_replay


def test_bench_replay_small() -> None:
    out = bench_replay(capacity=1000, batch_size=32, repeats=5)
    assert out["capacity"] == 1000 and out["batch_size"] == 32
    for key in ("sample_us", "update_us", "uniform_sample_us"):
        assert out[key] > 0.0
    with pytest.raises(ValueError, match="repeats"):
        bench_replay(repeats=0)
