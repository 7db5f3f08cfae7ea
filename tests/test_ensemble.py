"""An ensemble of correctors: the mean of the members' corrections (beyond the paper)."""

from __future__ import annotations

import numpy as np
import pytest

from dpclite.learning.correct import LoadedCorrector
from dpclite.learning.ensemble import EnsembleCorrector
from dpclite.learning.train import CHECKPOINT_FORMAT, CHECKPOINT_VERSION, train_network
from test_learning import _config, _fake_data


def _constant(xi, cov_scale=1.0, source="c.pt"):
    payload = dict(format=CHECKPOINT_FORMAT, version=CHECKPOINT_VERSION, kind="constant", target="pose",
                   state={"xi_mean": list(map(float, xi))}, residual_covariance=(cov_scale * np.eye(6)).tolist(),
                   covariance=(2 * cov_scale * np.eye(6)).tolist(), vo_error_covariance=np.eye(6).tolist())
    return LoadedCorrector(payload, source)


class _Samples:
    def __init__(self, n):
        self.xi_vo = np.zeros((n, 6))


def test_an_ensemble_predicts_the_mean_correction_and_averages_sigma_c():
    a, b = _constant(np.arange(6) * 0.01, 1.0), _constant(-np.arange(6) * 0.03, 3.0)
    ens = EnsembleCorrector([a, b])
    got = ens.predict(_Samples(5))
    np.testing.assert_allclose(got, np.tile(-np.arange(6) * 0.01, (5, 1)))
    np.testing.assert_allclose(ens.payload["residual_covariance"], 2.0 * np.eye(6))
    np.testing.assert_allclose(ens.payload["covariance"], 4.0 * np.eye(6))
    assert ens.kind == "constant" and not ens.sees_images
    np.testing.assert_allclose(EnsembleCorrector([a]).predict(_Samples(3)), a.predict(_Samples(3)))


def test_members_of_another_kind_are_refused_by_name():
    payload = dict(_constant(np.zeros(6)).payload, kind="linear", state={"A": np.zeros((7, 6)).tolist()})
    with pytest.raises(ValueError, match=r"other\.pt: kind 'linear'"):
        EnsembleCorrector([_constant(np.zeros(6)), LoadedCorrector(payload, "other.pt")])
    with pytest.raises(ValueError, match="at least one"):
        EnsembleCorrector([])


@pytest.mark.slow
def test_a_network_ensemble_shuffles_every_member_alike(rng):
    import torch

    torch.set_num_threads(2)
    train, val = [_fake_data(rng, "00", m=24)], [_fake_data(rng, "01", m=24)]
    members = [LoadedCorrector(train_network(train, val, _config(epochs=1, seed=s, lr=1e-2), progress=lambda m: None))
               for s in (1, 2)]
    s = val[0].samples((4,), "nonoverlapping")
    frames = {"01": val[0].frames}
    each = [m.predict(s, frames, shuffle_images=np.random.default_rng(5)) for m in members]
    assert not np.allclose(each[0], each[1])  # two seeds, two networks
    got = EnsembleCorrector(members).predict(s, frames, shuffle_images=np.random.default_rng(5))
    np.testing.assert_allclose(got, 0.5 * (each[0] + each[1]), atol=1e-12)
