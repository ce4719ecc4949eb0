"""Shared fixtures: the repository, the shipped checkpoint and a tiny generated dataset."""

from pathlib import Path

import pytest

import mpn

ROOT = Path(__file__).resolve().parents[2]
CHECKPOINT = ROOT / "assets" / "checkpoints" / "mpn"


@pytest.fixture(scope="session")
def root():
    return ROOT


@pytest.fixture(scope="session")
def checkpoint():
    return mpn.MpnPolicy.load(str(CHECKPOINT))


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """12 episodes (10 train, 2 validation) of the tiny preset, 64 × 64 images."""
    out = tmp_path_factory.mktemp("data") / "tiny"
    return mpn.generate_dataset(str(out), preset="tiny", seed=3, episodes=12, validation=2)
