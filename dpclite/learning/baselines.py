"""Corrections that see no image: what DPC-Net must beat.

On real KITTI trajectories of libviso2, a *constant* correction fitted on training
sequences already removes more segment error than the paper reports for DPC-Net. A
VO's error has a part that does not depend on the scene (a scale bias from calibration,
a drift in pitch...), and a correction that sees no image learns exactly that part. So
every learned correction is shown beside these two, with the same interface:

- :class:`ConstantCorrector`: ``xi = mean_i log(T*_i)`` (one 6-vector; eq. 1's targets);
- :class:`LinearCorrector`: ``xi = A [xi_hat; 1]``, least squares of the targets'
  ``log(T*_i)`` on the VO's own estimate ``xi_hat = log(That_{i,i+dp})`` and a constant
  (7 x 6 numbers).

Both are fitted in milliseconds. numpy only.
"""

from __future__ import annotations

import numpy as np

from dpclite.learning.targets import CorrectionSamples


class ConstantCorrector:
    """The mean target correction ``xi = mean log(T*)`` whatever the input."""

    kind = "constant"
    target = "pose"

    def __init__(self, xi_mean: np.ndarray | None = None):
        self.xi_mean = None if xi_mean is None else np.asarray(xi_mean, dtype=np.float64).reshape(6)

    def fit(self, samples: CorrectionSamples) -> "ConstantCorrector":
        if len(samples) < 1:
            raise ValueError("ConstantCorrector.fit: no training samples")
        self.xi_mean = samples.xi_target.mean(axis=0)
        return self

    def predict(self, xi_vo: np.ndarray) -> np.ndarray:
        """``[N, 6]`` corrections for the VO estimates ``xi_vo`` ``[N, 6]`` (ignored but for N)."""
        if self.xi_mean is None:
            raise RuntimeError("ConstantCorrector: fit it first")
        return np.tile(self.xi_mean, (np.asarray(xi_vo).shape[0], 1))

    def state(self) -> dict:
        return {"xi_mean": self.xi_mean.tolist()}

    @classmethod
    def from_state(cls, state: dict) -> "ConstantCorrector":
        return cls(np.asarray(state["xi_mean"]))


class LinearCorrector:
    """``xi = A^T [xi_hat; 1]``: least squares of ``log(T*)`` on the VO's ``log(That)`` and a constant.

    ``ridge`` (default 1e-9 relative to the data's scale) only keeps the normal equations
    well posed when a component of ``xi_hat`` never varies (e.g. a VO that never rolls).
    """

    kind = "linear"
    target = "pose"

    def __init__(self, A: np.ndarray | None = None, ridge: float = 1e-9):
        self.A = None if A is None else np.asarray(A, dtype=np.float64).reshape(7, 6)
        self.ridge = ridge

    @staticmethod
    def design(xi_vo: np.ndarray) -> np.ndarray:
        xi_vo = np.asarray(xi_vo, dtype=np.float64)
        if xi_vo.ndim != 2 or xi_vo.shape[1] != 6:
            raise ValueError(f"xi_vo must be [N, 6], got {xi_vo.shape}")
        return np.hstack([xi_vo, np.ones((xi_vo.shape[0], 1))])

    def fit(self, samples: CorrectionSamples) -> "LinearCorrector":
        X = self.design(samples.xi_vo)
        if X.shape[0] < 7:
            raise ValueError(f"LinearCorrector.fit: {X.shape[0]} samples for 7 unknowns per component; need >= 7")
        G = X.T @ X
        G += self.ridge * np.trace(G) / 7 * np.eye(7)
        self.A = np.linalg.solve(G, X.T @ samples.xi_target)
        return self

    def predict(self, xi_vo: np.ndarray) -> np.ndarray:
        if self.A is None:
            raise RuntimeError("LinearCorrector: fit it first")
        return self.design(xi_vo) @ self.A

    def state(self) -> dict:
        return {"A": self.A.tolist(), "ridge": self.ridge}

    @classmethod
    def from_state(cls, state: dict) -> "LinearCorrector":
        return cls(np.asarray(state["A"]), state.get("ridge", 1e-9))


BLIND = {"constant": ConstantCorrector, "linear": LinearCorrector}
