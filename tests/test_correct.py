"""correct_sequence's shuffled-images control: the images permuted among the windows, nothing else."""

from __future__ import annotations

import numpy as np

from dpclite.learning.correct import correct_sequence
from test_ensemble import _constant
from test_learning import _fake_data


class _ImageCorrector:
    """Sees images: each window's correction is its quad's mean brightness on rho_x (a stand-in network)."""

    sees_images = True

    def predict(self, samples, frames, shuffle_images=None):
        (f,) = frames.values()
        means = np.array([f[[s, s + dp]].mean() for s, dp in zip(samples.start, samples.dp)])
        order = np.arange(len(means)) if shuffle_images is None else shuffle_images.permutation(len(means))
        xi = np.zeros((len(means), 6))
        xi[:, 0] = 1e-3 * means[order]
        return xi


def test_shuffling_moves_an_image_corrector_and_not_a_blind_one(rng):
    data = _fake_data(rng, "00", m=41)
    net = _ImageCorrector()
    own, samples, xi = correct_sequence(net, data, 4, "none")
    shuf, _, xs = correct_sequence(net, data, 4, "none", shuffle_images=np.random.default_rng(3))
    assert sorted(xi[:, 0]) == sorted(xs[:, 0]) and not np.allclose(xi, xs)  # the same corrections, other windows
    np.testing.assert_allclose(xs, net.predict(samples, {"00": data.frames}, np.random.default_rng(3)))
    assert not np.allclose(own, shuf)
    blind = _constant(np.full(6, 1e-3))
    a = correct_sequence(blind, data, 4, "none")[0]
    b = correct_sequence(blind, data, 4, "none", shuffle_images=np.random.default_rng(3))[0]
    np.testing.assert_array_equal(a, b)
