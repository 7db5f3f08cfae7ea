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


@pytest.fixture(scope="session")
def kitti_fake():
    """The tiny KITTI-layout builders of ``tests/kitti_fixtures.py`` (``make_dataset``,
    ``projection``, ``CENTRES``, ``FX``, ...), loaded by path so that tests need no
    ``sys.path`` trick and work under any pytest import mode."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).with_name("kitti_fixtures.py")
    spec = importlib.util.spec_from_file_location("dpclite_tests_kitti_fixtures", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def tiny_world(tmp_path_factory):
    """Three 40-frame synthetic sequences (gray pair only), built once for every test that
    trains, corrects or runs the paper's pipeline end to end."""
    from dpclite.sim import synthetic_dataset

    root = tmp_path_factory.mktemp("world") / "w"
    return synthetic_dataset("small", root=root, n_sequences=3, n_frames=40, colour=False)


@pytest.fixture
def tiny_world_with_colour(tiny_world, tmp_path):
    """A copy of :func:`tiny_world` whose gray images also stand in as the colour pair (cameras 2 and 3):
    only their presence counts for the camera choice."""
    import shutil

    from dpclite.datasets.kitti import list_sequences

    copy = tmp_path / "with-colour"
    shutil.copytree(tiny_world, copy)
    for s in list_sequences(copy):
        for gray, colour in (("image_0", "image_2"), ("image_1", "image_3")):
            shutil.copytree(copy / "sequences" / s / gray, copy / "sequences" / s / colour)
    return copy
