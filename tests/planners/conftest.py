"""Planner tests: one torch thread (planners never use torch, other imports might)."""

import pytest
import torch


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)
