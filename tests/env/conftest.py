"""Environment tests: one torch thread (the env itself never uses torch)."""

import pytest
import torch


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)
