"""Sparse stereo visual odometry (S-VO), the estimator DPC-Net corrects (paper, "Sparse Visual Odometry").

Chapter 05 (``notebooks/05_stereo_vo.ipynb``) explains it. Frame to frame, in the spirit
of libviso2:

1. stereo keypoints tracked between two stereo pairs with the circular check
   (``dpclite.stereo_features``);
2. each match gives a point ``p = g^-1(y_t)`` triangulated at t and a measurement
   ``y_t+1`` at t+1; the image error of eqs. 26-27 is ``e = y_t+1 - g(T p)``,
   ``e ~ N(0, Sigma_y)``, with ``g`` the rectified stereo projection
   (``dpclite.stereo_camera``);
   With ``VOParams.right_row`` (the default, libviso2's) the measurement ``y`` holds the right
   image's row too, predicted from the point triangulated on the left row;
3. 3-point RANSAC: each hypothesis is a few Gauss-Newton steps on 3 random matches,
   all hypotheses solved and scored at once (vectorised); once the VO knows its velocity, a
   **motion gate** keeps the winner within what a car can do in one frame of the
   constant-velocity prediction, so a vehicle that fills the view cannot carry the estimate away;
4. Gauss-Newton on all inliers (eq. 28) with the analytic Jacobian of ``g`` under a LEFT
   perturbation ``T <- exp(delta^) T`` (chapter 1, eq. 8), weighted by ``Sigma_y^-1``;
5. the covariance of each estimate: the inverse Gauss-Newton Hessian of the final solve,
   scaled by the measured residual variance (:func:`motion_covariance`).

Failure is a normal outcome: a blank/black/saturated frame, too few matches or too few
inliers flag the frame, which is bridged at constant velocity; the run goes on.

CLI: ``python -m dpclite vo --data ROOT --sequence NN [--camera gray|colour]
[--frames a:b] --out EST.txt [--stats STATS.json]``. Each frame of ``--stats`` holds
``relative`` (``T_{i-1,i}``, 12 numbers, row-major 3x4) and ``covariance`` (36 numbers,
row-major 6x6, of ``relative = exp(eps^) relative_hat``, ``eps = [rho; phi]``; null for
the first and the bridged frames).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from dpclite.geometry.lie import se3_adjoint, se3_exp, se3_inv, se3_log, so3_wedge
from dpclite.geometry.trajectory import poses_from_relative, resolve_frames
from dpclite.odometry.stereo_camera import StereoCamera, reprojection_jacobian, transform_points
from dpclite.odometry.stereo_features import FeatureParams, StereoFeatures, image_is_degenerate, new_features, track

CACHE_VERSION = 4  # part of the cache key: bump it when the estimator's output changes (2: colour pair
# modelled with the y and z offsets of its camera centres; 3: per-frame covariance; 4: the right row)


@dataclass(frozen=True)
class VOParams:
    """Back-end knobs (RANSAC and Gauss-Newton) plus the front end's ``FeatureParams``."""

    features: FeatureParams = field(default_factory=FeatureParams)
    sigma_px: float = 1.0  # Sigma_y = sigma_px^2 I (eq. 27)
    ransac_hypotheses: int = 100
    ransac_gn_steps: int = 4
    inlier_px: float = 2.0  # inlier if |e| (2-norm over uL, vL, uR) is below this, px (libviso2's rule)
    gn_steps: int = 10
    gn_rounds: int = 2  # GN on inliers, re-select inliers, GN again
    min_matches: int = 12
    min_inliers: int = 10
    max_bridge: int = 3  # frames a reference is kept across degenerate images
    # down-weight matches far from the image centre: sigma^2 grows as |uL - cu| / cu + 0.05
    # (libviso2 grows sigma itself by that factor; this milder form measured better on the synthetic
    # world, segment error 0.27 vs 0.53 %, and about the same on the real excerpt)
    centre_weighting: bool = True
    # also use the reverse errors y_t - g(T^-1 g^-1(y_t+1)) in the final Gauss-Newton: measured
    # better on the synthetic world (segment error 0.27 -> 0.17 %), slightly worse on the real 06
    symmetric: bool = False
    # measure the right image's row too and predict it from the point triangulated on the left row
    # (libviso2's four-number measurement, dpclite.odometry.stereo_camera): on a rig whose right image
    # is rotated in its own plane this makes the steady roll bias of real stereo VO (chapter 6)
    right_row: bool = True
    # the motion gate: once the VO knows its velocity, RANSAC picks the best hypothesis whose motion
    # differs from the constant-velocity prediction by at most gate_m (m) and gate_rad (rad) a frame.
    # A car cannot change its velocity by more in 0.1 s (10 m/s^2 is 0.1 m a frame); a vehicle passing
    # close moves by metres against the scene, so the hypothesis that follows it falls outside.
    # 0 switches it off.
    gate_m: float = 0.3
    gate_rad: float = 0.03
    # a gated frame where no motion within the gate has min_inliers (a vehicle filling the view, a
    # bare stretch with few features) is bridged at constant velocity rather than solved outside the
    # gate on whatever it holds; after gate_patience such frames in a row the next frame is solved
    # without the gate (the prediction itself may be wrong: the car started or stopped unseen).
    # 0: no patience, such a frame falls back at once to the best hypothesis of all. 6 frames (0.6 s)
    # removed a failure on a bare stretch, where the solve without the gate after 3 bridged frames
    # followed the car's own shadow, 0.45 m a frame off (docs/measurements.md); not yet the default.
    gate_patience: int = 3
    # with the gate and its patience: a Gauss-Newton refinement of RANSAC's pick that ends outside the
    # gate is not trusted either (the frame is bridged). Off by default until chapters 6-9 are checked
    # with it (docs/measurements.md).
    gate_bounds_refinement: bool = False
    seed: int = 0

    @property
    def gate_on(self) -> bool:
        """Whether the motion gate is on (both of its sizes above 0)."""
        return self.gate_m > 0 and self.gate_rad > 0

    def to_dict(self) -> dict:
        return asdict(self)


# --------------------------------------------------------------------------- solvers
def _gn_step(cam: StereoCamera, T: np.ndarray, p: np.ndarray, y: np.ndarray, w: np.ndarray | None = None,
             damping: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """One Gauss-Newton step of eq. 28 for a batch: ``T [..., 4, 4]``, ``p, y [..., N, 3]``.

    Returns ``(T_new, cost_before)`` with ``T_new = exp(delta^) T``; ``w [..., N]`` are
    per-match weights (``Sigma_y^-1 = w I``).
    """
    q = transform_points(T, p)
    e = y - cam.project(q)  # [..., N, 3]
    G = reprojection_jacobian(cam, q)  # [..., N, 3, 6], de/ddelta = -G
    if w is None:
        w = np.ones(e.shape[:-1])
    Gw = G * w[..., None, None]
    A = np.einsum("...nki,...nkj->...ij", Gw, G) + damping * np.eye(6)
    g = np.einsum("...nki,...nk->...i", Gw, e)
    delta = np.linalg.solve(A, g[..., None])[..., 0]
    cost = np.einsum("...nk,...nk,...n->...", e, e, w)
    return se3_exp(delta) @ T, cost


def _gn_step_symmetric(cam, T, p0, y0, p1, y1, w):
    """One Gauss-Newton step on the errors of both directions, ``y1 - g(T p0)`` and ``y0 - g(T^-1 p1)``.

    Under ``T <- exp(delta^) T`` the reverse point moves as ``T^-1 exp(-delta^) p1``, so its
    Jacobian is ``dg/dq R^T [I, -p1^]`` with the sign of the error flipped.
    """
    q = transform_points(T, p0)
    e = y1 - cam.project(q)
    G = reprojection_jacobian(cam, q)
    Ti = se3_inv(T)
    qi = transform_points(Ti, p1)
    ei = y0 - cam.project(qi)
    Jp = np.zeros(p1.shape[:-1] + (3, 6))
    Jp[..., :, :3] = np.eye(3)
    Jp[..., :, 3:] = -so3_wedge(p1)
    H = cam.projection_jacobian(qi) @ (Ti[:3, :3] @ Jp)  # d ei / d delta
    Gw, Hw = G * w[:, None, None], H * w[:, None, None]
    A = np.einsum("nki,nkj->ij", Gw, G) + np.einsum("nki,nkj->ij", Hw, H)
    g = np.einsum("nki,nk->i", Gw, e) - np.einsum("nki,nk->i", Hw, ei)
    delta = np.linalg.solve(A + 1e-9 * np.eye(6), g)
    return se3_exp(delta) @ T


def stereo_residuals(cam: StereoCamera, T: np.ndarray, p: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Image errors ``e = y - g(T p)`` of eq. 26, broadcast over leading dims of ``T``."""
    q = transform_points(T, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        e = y - cam.project(q)
    e[~np.isfinite(e)] = 1e6
    e[q[..., 2] <= 0] = 1e6  # behind the camera: never an inlier
    return e


def gauss_newton(cam: StereoCamera, p: np.ndarray, y: np.ndarray, T0: np.ndarray | None = None,
                 steps: int = 10, sigma_px: float | np.ndarray = 1.0, tol: float = 1e-8,
                 symmetric: bool = False) -> tuple[np.ndarray, float]:
    """Maximum-likelihood ``T`` of eq. 28 on matches ``p [N, 3]`` (points at t) -> ``y [N, 3]``.

    ``sigma_px`` is the image noise (``Sigma_y = sigma^2 I``), one value or one per match.
    ``symmetric`` adds the reverse errors ``y_t - g(T^-1 g^-1(y_t+1))`` (``VOParams.symmetric``).
    Returns ``(T, cost)`` with ``cost = sum e^T Sigma_y^-1 e`` at the returned ``T``.
    """
    T = np.eye(4) if T0 is None else np.array(T0, dtype=np.float64)
    w = np.broadcast_to(1.0 / np.asarray(sigma_px, dtype=np.float64) ** 2, (len(p),))
    for _ in range(steps):
        if symmetric:
            T_new = _gn_step_symmetric(cam, T, p, cam.project(p), cam.triangulate(y), y, w)
        else:
            T_new, _ = _gn_step(cam, T, p, y, w)
        step = np.abs(T_new - T).max()
        T = T_new
        if step < tol:
            break
    e = stereo_residuals(cam, T, p, y)
    return T, float(np.sum(e * e * w[:, None]))


def motion_covariance(cam: StereoCamera, T: np.ndarray, p: np.ndarray, y: np.ndarray,
                      sigma_px: float | np.ndarray = 1.0) -> tuple[np.ndarray, float]:
    """Covariance of the eq. 28 estimate ``T`` (``T_t+1,t``) from the matches it was solved on.

    Left perturbation ``T = exp(delta^) That``, ``delta = [rho; phi]`` (the solve's): the
    inverse Gauss-Newton Hessian ``s^2 (sum_l G_l^T Sigma_l^-1 G_l)^-1``, scaled by the
    measured variance factor ``s^2 = sum_l e_l^T Sigma_l^-1 e_l / (3N - 6)`` (3 residuals
    per match, 6 unknowns; eq. 27 with ``Sigma_l = sigma_l^2 I``), so only the relative
    weights of ``sigma_px`` matter. Returns ``(cov [6, 6], s^2)``; NaN when ``3N <= 6`` or
    the Hessian is singular. Only the forward errors of eq. 26 enter (also with
    ``VOParams.symmetric``, whose reverse errors reuse the same measurements). With the right row
    (``cam.right_row``) a match has 4 residuals, and ``4N - 6`` degrees of freedom.
    """
    n = len(p)
    dof = cam.measurement_size * n - 6
    nan = np.full((6, 6), np.nan)
    if dof <= 0:
        return nan, float("nan")
    w = np.broadcast_to(1.0 / np.asarray(sigma_px, dtype=np.float64) ** 2, (n,))
    q = transform_points(T, p)
    e = y - cam.project(q)
    G = reprojection_jacobian(cam, q)
    A = np.einsum("nki,nkj,n->ij", G, G, w)
    s2 = float(np.einsum("nk,nk,n->", e, e, w)) / dof
    try:
        cov = s2 * np.linalg.inv(A)
    except np.linalg.LinAlgError:
        return nan, s2
    if not np.all(np.isfinite(cov)):
        return nan, s2
    return 0.5 * (cov + cov.T), s2


def relative_covariance(relative: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Move the covariance of ``T_t+1,t = exp(delta^) That`` onto ``relative = M T_t+1,t^-1``
    (``T_{i-1,i}``; ``M`` is known, identity unless frames were bridged).

    ``relative = M That^-1 exp(-delta^) = exp((-Ad(relative) delta)^) relative_hat`` (the
    adjoint identity of chapter 1), so the left-perturbation covariance of ``relative`` is
    ``Ad(relative) cov Ad(relative)^T``.
    """
    Ad = se3_adjoint(np.asarray(relative, dtype=np.float64))
    return Ad @ cov @ Ad.T


def ransac(cam: StereoCamera, p: np.ndarray, y: np.ndarray, rng: np.random.Generator, T0: np.ndarray | None = None,
           hypotheses: int = 100, gn_steps: int = 4, inlier_px: float = 2.0,
           gate: tuple[float, float] | None = None, min_inliers: int = 3, fallback: bool = True
           ) -> tuple[np.ndarray, np.ndarray]:
    """3-point RANSAC on stereo reprojection error; returns ``(T_best, inlier_mask)``.

    Every hypothesis is ``gn_steps`` Gauss-Newton steps on 3 random matches from ``T0``
    (identity by default); all hypotheses are solved and scored at once.

    ``gate = (metres, radians)``: ``T0`` is a prediction, itself one more hypothesis, and the
    winner is the hypothesis with the most inliers among those within the gate of it
    (``|rho|, |phi|`` of ``log(T T0^-1)``). Where none there has ``min_inliers``: with ``fallback``
    the best of all wins, without it the best within the gate still does (and the caller sees
    fewer than ``min_inliers``).
    """
    n = len(p)
    if n < 3:
        raise ValueError(f"ransac needs at least 3 matches, got {n}")
    # 3 distinct indices per hypothesis
    idx = np.argsort(rng.random((hypotheses, n)), axis=1)[:, :3] if n < 64 else _distinct_triplets(rng, n, hypotheses)
    T = np.broadcast_to(np.eye(4) if T0 is None else T0, (hypotheses, 4, 4)).copy()
    ps, ys = p[idx], y[idx]
    with np.errstate(all="ignore"):
        for _ in range(gn_steps):
            T, _ = _gn_step(cam, T, ps, ys, damping=1e-6)
    good = np.all(np.isfinite(T.reshape(hypotheses, -1)), axis=1)
    T[~good] = np.eye(4)
    if gate is not None:
        T = np.concatenate([T, np.asarray(T0, dtype=np.float64)[None]])  # the prediction competes too
    e = stereo_residuals(cam, T, p[None], y[None])  # [H, N, 3]
    inl = np.einsum("...k,...k->...", e, e) < inlier_px**2
    count = inl.sum(axis=1)
    if gate is not None:
        inside = within_gate(T, T0, gate)
        if not fallback or np.any(inside & (count >= min_inliers)):
            count = np.where(inside, count, -1)
    best = int(np.argmax(count))
    return T[best], inl[best]


def within_gate(T: np.ndarray, T0: np.ndarray, gate: tuple[float, float]) -> np.ndarray:
    """Whether each motion ``T [..., 4, 4]`` lies within ``gate = (metres, radians)`` of ``T0``:
    ``|rho| <= metres`` and ``|phi| <= radians`` for ``[rho; phi] = log(T T0^-1)``."""
    dev = se3_log(T @ se3_inv(T0), check=False)
    return (np.linalg.norm(dev[..., :3], axis=-1) <= gate[0]) & (np.linalg.norm(dev[..., 3:], axis=-1) <= gate[1])


def _distinct_triplets(rng: np.random.Generator, n: int, m: int) -> np.ndarray:
    a = rng.integers(0, n, size=(m, 3))
    while True:
        bad = (a[:, 0] == a[:, 1]) | (a[:, 0] == a[:, 2]) | (a[:, 1] == a[:, 2])
        if not bad.any():
            return a
        a[bad] = rng.integers(0, n, size=(int(bad.sum()), 3))


def match_sigmas(cam: StereoCamera, y: np.ndarray, params: VOParams = VOParams()) -> np.ndarray:
    """Per-match image noise ``sigma_l`` (px) that ``estimate_motion`` assumes (eq. 27):
    ``sigma_px``, grown with the distance from the principal point when ``centre_weighting``."""
    sigma = np.full(len(y), params.sigma_px, dtype=np.float64)
    if params.centre_weighting:  # sigma^2 grows with the distance from the principal point (VOParams)
        sigma = sigma * np.sqrt(np.abs(y[:, 0] - cam.cu) / cam.cu + 0.05)
    return sigma


def estimate_motion(cam: StereoCamera, p: np.ndarray, y: np.ndarray, rng: np.random.Generator,
                    params: VOParams = VOParams(), T0: np.ndarray | None = None, gate_frames: int = 0
                    ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """RANSAC then Gauss-Newton on the inliers (eqs. 26-28).

    ``gate_frames > 0``: ``T0`` is a trusted constant-velocity prediction over that many frames,
    and RANSAC keeps within ``gate_frames`` times ``params.gate_m``, ``params.gate_rad`` of it
    (:func:`ransac`; no gate where either is 0; with ``params.gate_patience > 0`` no fallback
    outside it: where no motion within the gate has ``min_inliers``, RANSAC's best within it comes
    back unrefined with its inliers, fewer than ``min_inliers``; with ``params.gate_bounds_refinement``
    also where the Gauss-Newton refinement of RANSAC's pick ends outside the gate, re-selecting its
    inliers onto something that moves on its own: RANSAC's pick comes back unrefined with no inliers.
    Either way the caller bridges the frame).

    Returns ``(T_t+1,t, inlier_mask, cost, cov)``: ``cost`` and ``cov``
    (:func:`motion_covariance`, left perturbation of ``T_t+1,t``) belong to the final solve,
    on the inliers it was solved on (the returned mask is re-selected after it).
    """
    gate = None
    if gate_frames > 0 and T0 is not None and params.gate_on:
        gate = (params.gate_m * gate_frames, params.gate_rad * gate_frames)
    T, inl = ransac(cam, p, y, rng, T0, params.ransac_hypotheses, params.ransac_gn_steps, params.inlier_px, gate,
                    params.min_inliers, fallback=params.gate_patience <= 0)
    cost = np.inf
    cov = np.full((6, 6), np.nan)
    strict = gate is not None and params.gate_patience > 0  # nothing outside the gate is trusted
    if strict and inl.sum() < params.min_inliers:
        return T, inl, cost, cov  # no motion within the gate has the support: not refined (it could leave the gate)
    T_ransac = T
    sigma = match_sigmas(cam, y, params)
    for _ in range(params.gn_rounds):
        if inl.sum() < 3:
            break
        T, cost = gauss_newton(cam, p[inl], y[inl], T, params.gn_steps, sigma[inl], symmetric=params.symmetric)
        cov, _ = motion_covariance(cam, T, p[inl], y[inl], sigma[inl])
        e = stereo_residuals(cam, T, p, y)
        inl = np.einsum("nk,nk->n", e, e) < params.inlier_px**2
    if strict and params.gate_bounds_refinement and not within_gate(T, T0, gate):
        # the gate bounds the estimate, not only RANSAC's choice: a refinement that left it is not trusted
        return T_ransac, np.zeros(len(p), dtype=bool), np.inf, np.full((6, 6), np.nan)
    return T, inl, cost, cov


# --------------------------------------------------------------------------- estimator
@dataclass
class _Reference:
    left: np.ndarray
    right: np.ndarray
    feats: StereoFeatures
    k: int  # frame count since this reference, for constant-velocity prediction


class StereoVO:
    """Frame-to-frame stereo VO: feed stereo pairs with ``step(left, right)``.

    Each call returns a stats dict: ``relative`` (``T_{i-1,i}``, the pose of frame i in
    frame i-1, the convention of ``Sequence.relative_pose``), ``inliers``, ``matches``,
    ``cost`` (final eq. 28 cost over the inliers), ``covariance`` (6x6, see below),
    ``status`` ("first", "ok", or "bridged: <reason>") and ``ms`` (processing time, images
    already decoded).

    ``covariance`` is that of ``relative = exp(eps^) relative_hat``, ``eps = [rho; phi]``
    (left perturbation, :func:`motion_covariance` moved by :func:`relative_covariance`).
    It is all NaN for the first frame and for bridged frames (nothing was measured). The
    frame that ends a bridge measures the motion across the whole bridge from the last
    reference; its covariance is that measurement's, i.e. it does not include the
    unknown error of the constant-velocity split over the bridged frames.
    """

    def __init__(self, cam: StereoCamera, params: VOParams = VOParams()):
        self.cam = replace(cam, right_row=params.right_row)  # the rows it measures are the VO's choice
        self.params = params
        self.rng = np.random.default_rng(params.seed)
        self.ref: _Reference | None = None
        self.velocity = np.eye(4)  # last good T_{i,i-1} (points of i-1 into i)
        self.knows_velocity = False  # True once velocity was measured (the motion gate needs it)
        self.gate_misses = 0  # gated frames in a row bridged for want of a motion within the gate
        self.n_frames = 0

    def step(self, left: np.ndarray, right: np.ndarray) -> dict:
        t0 = time.perf_counter()
        fp = self.params.features
        out = dict(relative=np.eye(4), inliers=0, matches=0, cost=float("nan"), covariance=np.full((6, 6), np.nan),
                   status="ok")
        first = self.n_frames == 0
        self.n_frames += 1
        bad = image_is_degenerate(left) or image_is_degenerate(right)
        if first:
            out["status"] = "first"
            if bad:
                out["status"] = f"first (bridged: {bad})"
            else:
                self.ref = _Reference(left, right, new_features(left, right, fp), 1)
            return self._finish(out, t0)
        if bad or self.ref is None:
            out["status"] = f"bridged: {bad or 'no reference frame'}"
            out["relative"] = se3_inv(self.velocity)
            if self.ref is not None:
                self.ref.k += 1
                if self.ref.k > self.params.max_bridge:
                    self.ref = None
            if not bad:  # a usable image without a reference: start again from it
                self.ref = _Reference(left, right, new_features(left, right, fp), 1)
            return self._finish(out, t0)
        ref = self.ref
        T_pred = np.linalg.matrix_power(self.velocity, ref.k)  # T_{cur,ref}, constant velocity
        p_ref = self.cam.triangulate(ref.feats.measurements())
        q_pred = transform_points(T_pred, p_ref)
        guess = self.cam.project(q_pred)[:, :2]
        ok_guess = np.all(np.isfinite(guess), axis=1) & (q_pred[:, 2] > 0.1)
        guess = np.where(ok_guess[:, None], guess, ref.feats.left)
        idx, cur = track(ref.feats, ref.left, ref.right, left, right, fp, guess)
        out["matches"] = int(len(idx))
        T_cur_ref = None
        if len(idx) >= self.params.min_matches:
            gated = (self.params.gate_on and self.knows_velocity
                     and not (0 < self.params.gate_patience <= self.gate_misses))
            T, inl, cost, cov = estimate_motion(self.cam, p_ref[idx], cur.measurements(self.cam.right_row), self.rng,
                                                self.params, T_pred, ref.k if gated else 0)
            out["inliers"], out["cost"] = int(inl.sum()), float(cost)
            if inl.sum() >= self.params.min_inliers and np.all(np.isfinite(T)):
                T_cur_ref = T
                cur = StereoFeatures(cur.left[inl], cur.right[inl], cur.age[inl])
                self.gate_misses = 0
            elif gated and self.params.gate_patience > 0:
                out["status"] = "bridged: no motion within the gate"
                self.gate_misses += 1
            else:
                out["status"] = "bridged: too few inliers"
        else:
            out["status"] = "bridged: too few matches"
        if T_cur_ref is None:
            out["relative"] = se3_inv(self.velocity)
            self.ref = _Reference(left, right, new_features(left, right, fp), 1)
            return self._finish(out, t0)
        # T_{i-1,i}: the k-1 bridged frames since the reference were placed at constant
        # velocity, T_{ref,i-1} = velocity^-(k-1), so T_{i-1,i} = velocity^(k-1) T_{ref,i}
        # (k = 1 in the normal case)
        out["relative"] = np.linalg.matrix_power(self.velocity, ref.k - 1) @ se3_inv(T_cur_ref)
        out["covariance"] = relative_covariance(out["relative"], cov)
        if ref.k == 1:
            self.velocity = T_cur_ref
            self.knows_velocity = True
        self.ref = _Reference(left, right, new_features(left, right, fp, existing=cur), 1)
        return self._finish(out, t0)

    @staticmethod
    def _finish(out: dict, t0: float) -> dict:
        out["ms"] = (time.perf_counter() - t0) * 1e3
        return out


# --------------------------------------------------------------------------- runs
@dataclass
class VOResult:
    """Output of ``run_vo``: ``poses [N, 4, 4]`` (T_0i of the left camera, first identity)."""

    poses: np.ndarray
    stats: list[dict]
    frames: tuple[int, int]
    camera: str
    from_cache: bool = False

    @property
    def n_flagged(self) -> int:
        """Frames whose motion was bridged (not estimated)."""
        return sum("bridged" in s["status"] for s in self.stats)

    @property
    def relative(self) -> np.ndarray:
        """``[N, 4, 4]`` per-frame ``T_{i-1,i}`` (identity for the first frame)."""
        return np.stack([s["relative"] for s in self.stats])

    @property
    def covariances(self) -> np.ndarray:
        """``[N, 6, 6]`` covariance of each ``T_{i-1,i}`` (left perturbation, ``[rho; phi]``);
        all NaN for the first and the bridged frames (``StereoVO``)."""
        return np.stack([np.asarray(s.get("covariance", np.full((6, 6), np.nan)), dtype=np.float64)
                         for s in self.stats])

    def summary(self) -> dict:
        ms = np.array([s["ms"] for s in self.stats[1:]]) if len(self.stats) > 1 else np.zeros(1)
        inl = np.array([s["inliers"] for s in self.stats[1:]]) if len(self.stats) > 1 else np.zeros(1)
        return dict(frames=list(self.frames), camera=self.camera, n_frames=len(self.stats), n_flagged=self.n_flagged,
                    median_ms=float(np.median(ms)), mean_ms=float(np.mean(ms)), median_inliers=float(np.median(inl)))

    def to_json(self) -> dict:
        per_frame = []
        for i, s in enumerate(self.stats):
            per_frame.append(dict(frame=self.frames[0] + i, status=s["status"], inliers=s["inliers"],
                                  matches=s["matches"], cost=None if not np.isfinite(s["cost"]) else s["cost"],
                                  ms=s["ms"], relative=np.asarray(s["relative"])[:3].ravel().tolist(),
                                  covariance=_covariance_json(s.get("covariance"))))
        return dict(summary=self.summary(), frames=per_frame)


def _covariance_json(cov) -> list[float] | None:
    """36 numbers (row-major 6x6), or None where the frame has no covariance (NaN)."""
    if cov is None:
        return None
    cov = np.asarray(cov, dtype=np.float64)
    return cov.ravel().tolist() if np.all(np.isfinite(cov)) else None


def _covariance_from_json(value) -> np.ndarray:
    return np.full((6, 6), np.nan) if value is None else np.asarray(value, dtype=np.float64).reshape(6, 6)


def cache_key(seq, frames: tuple[int, int], camera: str, params: VOParams) -> str:
    """The content fingerprint of a run (``dpclite.cache``): the bytes of the stereo images of
    ``frames`` and of ``calib.txt``, the camera, the parameters and ``CACHE_VERSION``. A dataset
    rebuilt in place gets a new key; a copied one keeps its key."""
    from dpclite.cache import fingerprint
    from dpclite.odometry.stereo_camera import camera_indices

    cams = camera_indices(camera)
    files = [seq.path / "calib.txt"] + [seq.image_path(i, c) for i in range(*frames) for c in cams]
    return fingerprint(dict(kind="vo", camera=camera, n_frames=frames[1] - frames[0], params=params.to_dict(),
                            version=CACHE_VERSION), files=files)


def _cache_path(seq, frames: tuple[int, int], camera: str, params: VOParams) -> Path:
    from dpclite.paths import data_dir

    h = cache_key(seq, frames, camera, params)[:16]
    return data_dir() / "cache" / "vo" / f"{seq.seq_id}_{camera}_{frames[0]}-{frames[1]}_{h}.npz"


def run_vo(seq, frames: tuple[int, int | None] | None = None, camera: str = "gray", params: VOParams = VOParams(),
           cache: bool = False, progress: bool = False) -> VOResult:
    """Run ``StereoVO`` over ``frames = (a, b)`` (b exclusive) of a ``dpclite.kitti.Sequence``.

    ``frames``: Python slice semantics (``dpclite.cli.parse_frames``); None for all frames.
    With ``cache=True`` the result is stored under ``data/cache/vo/`` keyed on the content
    of the images and calibration it reads and on the parameters (:func:`cache_key`), and
    read back on the next call.
    """
    if not hasattr(seq, "stereo_pair"):
        raise TypeError(f"run_vo needs a dpclite.kitti.Sequence, got {type(seq).__name__}")
    from dpclite.odometry.stereo_camera import camera_indices

    n = seq.frames_available(camera_indices(camera)[0])
    a, b = resolve_frames(frames, n, f"the {camera} images of {seq.path}")
    path = _cache_path(seq, (a, b), camera, params) if cache else None
    if path is not None and path.exists():
        z = np.load(path, allow_pickle=False)
        stats = json.loads(str(z["stats"]))
        for s in stats:
            s["relative"] = np.asarray(s["relative"])
            s["cost"] = float("nan") if s["cost"] is None else s["cost"]
            s["covariance"] = _covariance_from_json(s.get("covariance"))
        return VOResult(z["poses"], stats, (a, b), camera, from_cache=True)
    cam = StereoCamera.from_sequence(seq, camera)
    vo = StereoVO(cam, params)
    stats = []
    for i in range(a, b):
        left, right = seq.stereo_pair(i, camera, gray=True)
        s = vo.step(left, right)
        stats.append(s)
        if progress and ((i - a) % 10 == 0 or i == b - 1):
            print(f"vo {seq.seq_id} {camera}: frame {i + 1 - a}/{b - a}, inliers {s['inliers']}, {s['status']}",
                  file=sys.stderr, flush=True)
    res = VOResult(poses_from_relative([s["relative"] for s in stats[1:]]), stats, (a, b), camera)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        js = [dict(s, relative=np.asarray(s["relative"]).tolist(), cost=None if not np.isfinite(s["cost"]) else s["cost"],
                   covariance=_covariance_json(s["covariance"])) for s in stats]
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, poses=res.poses, stats=json.dumps(js))
        tmp.replace(path)
    return res


def run_vo_many(seqs, frames: tuple[int, int | None] | None = None, camera: str = "gray",
                progress: bool = False) -> list[VOResult]:
    """:func:`run_vo` (default parameters, cached) over several sequences, those not yet in the
    cache computed side by side, one process per core (:mod:`dpclite.parallel`); the
    results are read back from the cache in order, the same as one :func:`run_vo` call each."""
    from dpclite.odometry.stereo_camera import camera_indices

    seqs = list(seqs)
    ranges = [resolve_frames(frames, seq.frames_available(camera_indices(camera)[0]), f"the {camera} images of {seq.path}")
              for seq in seqs]
    prefetch_vo(list(zip(seqs, ranges)), camera, progress)
    return [run_vo(seq, ab, camera, cache=True, progress=progress) for seq, ab in zip(seqs, ranges)]


def prefetch_vo(items, camera: str = "gray", progress: bool = False) -> None:
    """Fill the cache of :func:`run_vo` (default parameters) for ``items``, pairs ``(seq, (a, b))``
    of a sequence and its frame range, side by side, one process per core; those already cached
    are skipped, and a single missing one is left to the caller's own :func:`run_vo`."""
    from dpclite import parallel, paths

    missing = [(seq, ab) for seq, ab in items if not _cache_path(seq, ab, camera, VOParams()).exists()]
    n_workers = paths.workers(len(missing))
    if len(missing) > 1 and n_workers > 1:
        code = ("import sys; from dpclite.datasets.kitti import Sequence; from dpclite.vo import run_vo; "
                "run_vo(Sequence(sys.argv[1], sys.argv[2]), (int(sys.argv[3]), int(sys.argv[4])), sys.argv[5], "
                "cache=True, progress=sys.argv[6] == '1')")

        def one(item):
            seq, (a, b) = item
            parallel.python_process(code, seq.root, seq.seq_id, a, b, camera, int(progress),
                                    what=f"{seq.path}: the VO of frames {a}:{b}")

        list(parallel.side_by_side(one, missing, n_workers))


# --------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    from dpclite.cli import frames_argument

    parser.add_argument("--data", required=True, help="KITTI odometry root (holds sequences/ and poses/)")
    parser.add_argument("--sequence", required=True, help="sequence id, e.g. 06")
    parser.add_argument("--camera", default="gray", choices=["gray", "colour"], help="stereo pair: gray 0/1 or colour 2/3")
    parser.add_argument("--frames", default=None, type=frames_argument,
                        help="a:b, Python slice: frames a..b-1 (default: all frames present)")
    parser.add_argument("--out", required=True, help="estimated poses of the left camera, KITTI format")
    parser.add_argument("--stats", default=None,
                        help="per-frame statistics as JSON (status, inliers, cost, relative pose, 6x6 covariance)")
    parser.add_argument("--no-cache", action="store_true", help="do not read or write data/cache/vo/")


def main(args: argparse.Namespace) -> int:
    from dpclite.datasets.kitti import Sequence, write_poses

    seq = Sequence(args.data, args.sequence)
    res = run_vo(seq, args.frames, args.camera, cache=not args.no_cache, progress=True)
    if res.from_cache:
        print("vo: read from the cache under data/cache/vo/ (pass --no-cache to recompute)", file=sys.stderr)
    write_poses(args.out, res.poses)
    summary = res.summary()
    if args.stats:
        Path(args.stats).write_text(json.dumps(res.to_json(), indent=1))
    print(f"wrote {len(res.poses)} poses to {args.out}; flagged {summary['n_flagged']} frame(s); "
          f"median {summary['median_ms']:.1f} ms/frame", file=sys.stderr)
    return 0
