"""Shared test fixtures: seeded randomness and the (optional) real KITTI excerpt."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dpclite.paths import kitti_excerpt_dir

torch.set_num_threads(2)


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator: every random test is reproducible."""
    return np.random.default_rng(20180101)


@pytest.fixture
def kitti_excerpt():
    """Root of the real KITTI excerpt (data/kitti_excerpt); skips the test when absent."""
    path = kitti_excerpt_dir()
    if path is None:
        pytest.skip("the KITTI excerpt is not linked at data/kitti_excerpt (see data/README.md)")
    return path
