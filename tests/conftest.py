"""Shared fixtures: where the reference data lives, and skips with a clear reason when it does not."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


@pytest.fixture(autouse=True)
def _deterministic_torch():
    """Seeded, and one intra-op thread: the suite's networks are small and CI has 2 cores."""
    threads = torch.get_num_threads()
    torch.manual_seed(0)
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def zoo_dir() -> Path:
    """The published zoo agents, from ``TORCHRL_ERE_ZOO`` (CI sets it to ../shared/zoo)."""
    value = os.environ.get("TORCHRL_ERE_ZOO")
    if not value:
        pytest.skip("TORCHRL_ERE_ZOO is not set: zoo-agent tests need the published agents")
    path = Path(value)
    if not path.is_dir():
        pytest.skip(f"TORCHRL_ERE_ZOO={value} is not a directory")
    return path


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    """The original gym_compete scene XMLs (../shared/reference/gym_compete_assets)."""
    path = SHARED / "reference" / "gym_compete_assets"
    if not path.is_dir():
        pytest.skip(f"{path} is absent: structural-fidelity tests need the original gym_compete XMLs")
    return path
