"""drive_shares: each corrector's share of the S-VO's segment errors removed on a test drive, fused,
and for one that sees images the same with its quads shuffled (the shuffled-images control)."""

from __future__ import annotations

import numpy as np

from dpclite import experiment
from dpclite.evaluation import shuffled
from dpclite.evaluation.metrics import evaluate_trajectory
from dpclite.learning import correct, dataset
from test_correct import _ImageCorrector
from test_ensemble import _constant
from test_learning import _fake_data


def test_the_control_shuffles_only_what_sees_images(rng, monkeypatch):
    data = _fake_data(rng, "05", m=241)
    image = _ImageCorrector()
    image.payload = {"best_epoch": 3, "vo_error_covariance": np.eye(6).tolist(),
                     "residual_covariance": np.eye(6).tolist()}
    image.kind = "dpcnet"
    blind = _constant(np.full(6, 1e-3))
    models = {"pose": image, "constant": blind}
    monkeypatch.setattr(dataset, "load_sequences", lambda *a, **k: [data])
    monkeypatch.setattr(experiment, "trained_corrector", lambda root, fold, config, progress=None: config.model)
    monkeypatch.setattr(correct, "load_corrector", lambda m: models["pose" if m == "dpcnet" else "constant"])
    fold = experiment.Fold(("00",), "04", ("05",))
    got = shuffled.drive_shares("plain", "root", fold, "gray", ("pose", "constant"), shuffle_seed=3)
    base = evaluate_trajectory(data.vo, data.gt)
    own = evaluate_trajectory(correct.correct_sequence(blind, data, 4)[0], data.gt)
    assert np.isfinite(got["pose"]["own"]).all()
    assert got["constant"]["own"] == [100 * (1 - own[k] / base[k]) for k in shuffled.COLUMNS]
    assert got["constant"]["shuffled"] is None and got["constant"]["best_epoch"] is None
    assert got["pose"]["best_epoch"] == 3
    assert got["pose"]["own"] != got["pose"]["shuffled"]
