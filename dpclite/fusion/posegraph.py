"""Pose-graph relaxation of a window of VO poses with one deep pose correction (paper,
"Pose Graph Relaxation", eqs. 21-25, figure 3).

DPC-Net predicts a correction for the motion across ``dp`` frames, ``That_{0,dp}^corr =
exp(xi^) That_{0,dp}`` (eq. 4), while the VO gives every frame-to-frame motion
``That_{k,k+1}``. Figure 3's window of ``dp + 1`` poses has ``dp`` VO edges and one
correction edge from the first pose to the last; relaxation finds the poses that
best agree with both (eq. 21).

Convention (notation in ``notebooks/00_notation.md``). The unknowns are the paper's
``T_k = T_{t_k,n}``: the navigation frame ``n`` into frame ``k``. Here ``n`` is the
window's first frame, so ``T_0 = I`` is held fixed (the gauge) and ``T_k = T_{k,0} =
T_{0k}^-1`` in terms of KITTI-style poses ``T_{0k}``. A relative motion ``T_{k,k+1}``
(frame ``k+1`` into frame ``k``, ``dpclite.geometry.trajectory``) is ``T_k T_{k+1}^-1``.
The error of an edge ``1 -> 2`` with measurement ``That_12`` is eq. 25,

    e_12 = log(That_12 T_2 T_1^-1)^v   in R^6, [rho; phi],

zero when the poses reproduce the measurement (``T_2 T_1^-1 = T_21 = That_12^-1``). The cost
is ``O_t = O_v + O_c`` (eq. 22) with ``O_v = sum_k e_{k,k+1}^T Sigma_v^-1 e_{k,k+1}``
(eq. 23) and ``O_c = e_{0,dp}^T Sigma_c^-1 e_{0,dp}`` (eq. 24), where the correction edge's
measurement is ``That_{0,dp}^corr``. ``Sigma_v`` is thus the covariance of a LEFT
perturbation of the VO's ``That_{k,k+1} = exp(eps^) T_{k,k+1}``, which is exactly what
``dpclite.odometry.vo.VOResult.covariances`` reports (its ``[1:]``; the first and bridged
frames are NaN there and must be replaced before they come here).

Jacobians (left perturbations ``T_k <- exp(d_k^) T_k``; ``J`` is the SE(3) left Jacobian of
eq. 8, ``Ad`` the adjoint, ``T exp(d^) T^-1 = exp((Ad(T) d)^)``, and eq. 9,
``log(exp(a^) exp(e^)) ~ e + J(e)^-1 a`` for small ``a``). Write ``E = That_12 T_2 T_1^-1 =
exp(e^)``.

* Perturbing ``T_2``: ``That_12 exp(d_2^) T_2 T_1^-1 = exp((Ad(That_12) d_2)^) E``, so
  ``de/dd_2 = J(e)^-1 Ad(That_12)``.
* Perturbing ``T_1``: ``T_1^-1 <- T_1^-1 exp(-d_1^)`` and ``E exp(-d_1^) = exp(-(Ad(E) d_1)^) E``,
  so ``de/dd_1 = -J(e)^-1 Ad(exp(e^))`` (which equals ``-J(-e)^-1``).
* The correction edge ``e_{0,dp} = log(That_{0,dp}^corr T_dp T_0^-1)`` with ``T_0 = I`` fixed
  depends on ``d_dp`` only: ``J(e)^-1 Ad(That_{0,dp}^corr)``.

Gauss-Newton solves ``H d = -g`` with ``H = sum A^T Sigma^-1 A`` and ``g = sum A^T Sigma^-1 e``
over the edges' Jacobian rows ``A``, for the ``6 dp`` unknowns ``d_1..d_dp``; the window is tiny
(dense solve) and every window has the same structure, so all windows of a sequence are
solved at once (batched). A step that would raise the cost is rejected and the system
damped (Levenberg-Marquardt, ``H + lambda diag(H)``), so the cost never increases;
iteration stops when the step's largest component falls below ``step_tol``, when the
linearised cost predicts a decrease below ``cost_tol`` times the cost (rounding level: the
step is then taken only if it does not raise the cost), or after ``max_iterations``.
Convergence is quadratic when the VO and the correction nearly agree (small final
residuals: 4 steps with the synthetic 2 cm / 0.3 deg per-frame noise of
``benchmarks/posegraph_bench.py``, the last one often rejected at rounding level) and only
linear when they disagree strongly (a large-residual problem: corrections of about a
radian take 7-11 steps in ``tests/test_posegraph.py``).

:func:`fuse_trajectory` relaxes non-overlapping windows ``i = 0, dp, 2 dp, ...`` of a whole
sequence and chains them (a trailing partial window keeps the VO); :func:`replace_trajectory`
is the unfused alternative in which each window's ``That_{i,i+dp}`` is simply replaced by the
corrected one.

Eq. 23 treats the ``dp`` VO edges of a window as independent: their chained covariance is about
``dp Sigma_v``. :func:`error_autocorrelation` and :func:`chained_variance_factor` measure how far
a VO's frame-to-frame errors are from that (correlated errors make the variance of a window's
error grow faster than ``dp``; chapter 8).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dpclite.geometry.lie import (check_pose, se3_adjoint, se3_exp, se3_inv,
                                  se3_inv_left_jacobian, se3_log)
from dpclite.geometry.trajectory import poses_from_relative, relative_from_poses

__all__ = ["RelaxResult", "pose_error", "pose_error_jacobians", "relax_window",
           "fuse_trajectory", "replace_trajectory", "error_autocorrelation", "chained_variance_factor"]

# Levenberg-Marquardt damping: first value after a rejected pure Gauss-Newton step, growth
# on rejection, shrink on acceptance (below LAMBDA_MIN it returns to pure Gauss-Newton).
LAMBDA_FIRST = 1e-4
LAMBDA_FACTOR = 10.0
LAMBDA_MIN = 1e-9


# --------------------------------------------------------------------------- edge error


def pose_error(T_hat_12, T_1, T_2) -> np.ndarray:
    """The pose error of eq. 25, ``e_12 = log(That_12 T_2 T_1^-1)^v`` (``[..., 6]``, ``[rho; phi]``),
    for poses ``T_k = T_{k,n}`` and a measured ``That_12 = T_{1,2}`` (batched over ``...``)."""
    return se3_log(np.asarray(T_hat_12) @ np.asarray(T_2) @ se3_inv(np.asarray(T_1)), check=False)


def pose_error_jacobians(T_hat_12, T_1, T_2):
    """``(e, de/dd_1, de/dd_2)`` of eq. 25 under left perturbations ``T_k <- exp(d_k^) T_k``:
    ``de/dd_1 = -J(e)^-1 Ad(exp(e^))`` and ``de/dd_2 = J(e)^-1 Ad(That_12)`` (``[..., 6, 6]``;
    derivation in the module docstring)."""
    T_hat_12 = np.asarray(T_hat_12, dtype=np.float64)
    E = T_hat_12 @ np.asarray(T_2, dtype=np.float64) @ se3_inv(np.asarray(T_1, dtype=np.float64))
    e = se3_log(E, check=False)
    Jinv = se3_inv_left_jacobian(e)
    return e, -Jinv @ se3_adjoint(E), Jinv @ se3_adjoint(T_hat_12)


# --------------------------------------------------------------------------- result


@dataclass
class RelaxResult:
    """Output of :func:`relax_window` (shapes for one window; a batch of ``W`` windows adds a
    leading ``W`` axis, after the iteration axis for ``cost_history``).

    ``relative``: ``[dp, 4, 4]`` relaxed ``T_{k,k+1}``; ``poses``: ``[dp + 1, 4, 4]`` the
    relaxed ``T_k = T_{k,0}`` (``T_0 = I``); ``iterations``: Gauss-Newton steps solved;
    ``rejected``: how many of them would have raised the cost (not taken, damping raised);
    ``converged``: the last step was below ``step_tol`` or predicted a decrease below
    ``cost_tol`` times the cost; ``cost_history``: ``[n + 1]`` cost
    ``O_t`` (eq. 22) at the start and after each of the ``n`` iterations (a converged window
    of a batch repeats its final cost)."""

    relative: np.ndarray
    poses: np.ndarray
    iterations: np.ndarray
    rejected: np.ndarray
    converged: np.ndarray
    cost_history: np.ndarray

    @property
    def initial_cost(self):
        return self.cost_history[0]

    @property
    def final_cost(self):
        return self.cost_history[-1]


# --------------------------------------------------------------------------- validation


def _poses_array(x, name: str, shape: tuple) -> np.ndarray:
    """``x`` as float64 poses of exactly ``shape + (4, 4)``, checked to be in SE(3)."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}: not an array of 4x4 poses ({err})") from None
    if a.shape != tuple(shape) + (4, 4):
        raise ValueError(f"{name}: expected shape {list(shape) + [4, 4]}, got {list(a.shape)}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name}: contains NaN or inf")
    check_pose(a, name=name)
    return a


def _whitener(sigma, name: str, full: tuple, allowed: list[tuple]) -> np.ndarray:
    """``L^-1`` with ``Sigma = L L^T`` (so ``|L^-1 e|^2 = e^T Sigma^-1 e``), broadcast to
    ``full + (6, 6)``; ``sigma`` must have one of the ``allowed`` leading shapes and be
    finite, symmetric and positive definite (ValueError naming ``name`` otherwise)."""
    try:
        s = np.asarray(sigma, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}: not an array of 6x6 covariances ({err})") from None
    if s.ndim < 2 or s.shape[-2:] != (6, 6) or s.shape[:-2] not in allowed:
        want = " or ".join(str(list(a) + [6, 6]) for a in allowed)
        raise ValueError(f"{name}: expected shape {want}, got {list(s.shape)}")
    flat = s.reshape(-1, 6, 6)
    bad = ~np.isfinite(flat).all(axis=(1, 2))
    if bad.any():
        raise ValueError(f"{name}: covariance {int(np.argmax(bad))} contains NaN or inf "
                         "(a bridged VO frame? give it a large finite covariance)")
    scale = np.abs(flat).max(axis=(1, 2))
    asym = np.abs(flat - np.swapaxes(flat, 1, 2)).max(axis=(1, 2))
    if (asym > 1e-9 * scale).any():
        raise ValueError(f"{name}: covariance {int(np.argmax(asym > 1e-9 * scale))} is not symmetric")
    sym = 0.5 * (flat + np.swapaxes(flat, 1, 2))
    eig_min = np.linalg.eigvalsh(sym)[:, 0]
    if (eig_min <= 0.0).any():
        k = int(np.argmax(eig_min <= 0.0))
        raise ValueError(f"{name}: covariance {k} is not positive definite "
                         f"(smallest eigenvalue {eig_min[k]:.3g})")
    Linv = np.linalg.inv(np.linalg.cholesky(sym)).reshape(s.shape)
    return np.broadcast_to(Linv, tuple(full) + (6, 6))


def _correction_matrices(correction, name: str, batch: tuple) -> np.ndarray:
    """Correction ``exp(xi^)`` (eq. 4) of shape ``batch + (4, 4)`` from 6-vectors ``xi`` or 4x4 poses."""
    try:
        c = np.asarray(correction, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}: not an array of 6-vectors or 4x4 poses ({err})") from None
    if c.shape == tuple(batch) + (6,):
        if not np.isfinite(c).all():
            raise ValueError(f"{name}: contains NaN or inf")
        return se3_exp(c)
    if c.shape == tuple(batch) + (4, 4):
        return _poses_array(c, name, batch)
    raise ValueError(f"{name}: expected shape {list(batch) + [6]} (xi = [rho; phi]) or "
                     f"{list(batch) + [4, 4]} (exp(xi^)), got {list(c.shape)}")


def _check_positive_int(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name}: expected an integer >= 1, got {value!r}")
    return int(value)


# --------------------------------------------------------------------------- solver


def _evaluate(T, That, Tc, Lv, Lc):
    """Edge products, errors and whitened residuals of the current poses ``T [W, dp+1, 4, 4]``."""
    E = That @ T[:, 1:] @ se3_inv(T[:, :-1])                  # [W, dp, 4, 4]
    ev = se3_log(E, check=False)                               # eq. 25 for each VO edge
    rv = (Lv @ ev[..., None])[..., 0]
    cost = np.einsum("wki,wki->w", rv, rv)                     # eq. 23
    if Tc is None:
        return E, ev, rv, None, None, cost
    ec = se3_log(Tc @ T[:, -1], check=False)                   # e_{0,dp}, T_0 = I
    rc = (Lc @ ec[..., None])[..., 0]
    return E, ev, rv, ec, rc, cost + np.einsum("wi,wi->w", rc, rc)  # eq. 22 = 23 + 24


def _normal_equations(E, ev, rv, ec, rc, AdThat, AdTc, Lv, Lc):
    """Whitened Jacobian rows of every edge, assembled into ``H [W, 6dp, 6dp]`` and ``g [W, 6dp]``."""
    W, dp = ev.shape[:2]
    n_rows = 6 * dp + (0 if ec is None else 6)
    A = np.zeros((W, n_rows, 6 * dp))
    Jinv = se3_inv_left_jacobian(ev)
    A2 = Lv @ Jinv @ AdThat                                    # de_{k,k+1}/dd_{k+1}
    A1 = -(Lv @ Jinv @ se3_adjoint(E))                         # de_{k,k+1}/dd_k
    for k in range(dp):
        A[:, 6 * k:6 * k + 6, 6 * k:6 * k + 6] = A2[:, k]
        if k > 0:  # d_0 is the gauge
            A[:, 6 * k:6 * k + 6, 6 * (k - 1):6 * k] = A1[:, k]
    r = rv.reshape(W, 6 * dp)
    if ec is not None:
        A[:, 6 * dp:, 6 * (dp - 1):] = Lc @ se3_inv_left_jacobian(ec) @ AdTc
        r = np.concatenate([r, rc], axis=1)
    At = np.swapaxes(A, 1, 2)
    return At @ A, (At @ r[..., None])[..., 0]


def _relax(That, Tc, Lv, Lc, max_iterations: int, step_tol: float, cost_tol: float) -> RelaxResult:
    """Batched Levenberg-Marquardt over ``W`` windows (``That [W, dp, 4, 4]``, ``Tc [W, 4, 4]`` the
    corrected ``That_{0,dp}^corr`` or None). Starts from the VO (``O_v = 0``)."""
    W, dp = That.shape[:2]
    T = np.empty((W, dp + 1, 4, 4))
    T[:, 0] = np.eye(4)
    for k in range(dp):  # T_{k+1} = T_{k+1,k} T_k = That_{k,k+1}^-1 T_k
        T[:, k + 1] = se3_inv(That[:, k]) @ T[:, k]
    AdThat = se3_adjoint(That)
    AdTc = None if Tc is None else se3_adjoint(Tc)
    E, ev, rv, ec, rc, cost = _evaluate(T, That, Tc, Lv, Lc)
    lam = np.zeros(W)
    iterations = np.zeros(W, dtype=int)
    rejected = np.zeros(W, dtype=int)
    converged = np.zeros(W, dtype=bool)
    active = np.ones(W, dtype=bool)
    history = [cost.copy()]
    for _ in range(max_iterations):
        idx = np.nonzero(active)[0]
        if idx.size == 0:
            break
        sub = (lambda x: None if x is None else x[idx])
        H, g = _normal_equations(E[idx], ev[idx], rv[idx], sub(ec), sub(rc), AdThat[idx],
                                 sub(AdTc), Lv[idx], sub(Lc))
        diag = np.einsum("wii->wi", H)
        step = -np.linalg.solve(H + (lam[idx, None] * diag)[..., None] * np.eye(6 * dp), g[..., None])[..., 0]
        # decrease of the cost that the linearised model predicts for this step
        predicted = -2.0 * np.einsum("wi,wi->w", g, step) - np.einsum("wi,wij,wj->w", step, H, step)
        d = step.reshape(idx.size, dp, 6)
        T_new = T[idx].copy()
        T_new[:, 1:] = se3_exp(d) @ T_new[:, 1:]
        E_n, ev_n, rv_n, ec_n, rc_n, cost_n = _evaluate(T_new, That[idx], sub(Tc), Lv[idx], sub(Lc))
        cost_prev = cost[idx]
        accept = cost_n <= cost_prev
        a = idx[accept]
        T[a], E[a], ev[a], rv[a], cost[a] = T_new[accept], E_n[accept], ev_n[accept], rv_n[accept], cost_n[accept]
        if ec is not None:
            ec[a], rc[a] = ec_n[accept], rc_n[accept]
        lam_i = lam[idx]
        lam[idx] = np.where(accept, np.where(lam_i / LAMBDA_FACTOR < LAMBDA_MIN, 0.0, lam_i / LAMBDA_FACTOR),
                            np.maximum(lam_i * LAMBDA_FACTOR, LAMBDA_FIRST))
        iterations[idx] += 1
        rejected[idx[~accept]] += 1
        small = np.abs(d).max(axis=(1, 2)) < step_tol
        small |= predicted <= cost_tol * cost_prev
        converged[idx[small]] = True
        active[idx[small]] = False
        history.append(cost.copy())
    relative = T[:, :-1] @ se3_inv(T[:, 1:])                   # T_{k,k+1} = T_k T_{k+1}^-1
    return RelaxResult(relative=relative, poses=T, iterations=iterations, rejected=rejected,
                       converged=converged, cost_history=np.stack(history))


# --------------------------------------------------------------------------- public API


def relax_window(vo_relative, correction, sigma_v, sigma_c=None, *, max_iterations: int = 20,
                 step_tol: float = 1e-10, cost_tol: float = 1e-12) -> RelaxResult:
    """Relax one window of figure 3 (eq. 21), or a batch of windows at once.

    ``vo_relative``: ``[dp, 4, 4]`` VO motions ``That_{k,k+1}`` (or ``[W, dp, 4, 4]``);
    ``correction``: the window's correction, applied on the left of the VO's composed
    ``That_{0,dp}`` (eq. 4), as ``xi = [rho; phi]`` ``[6]`` or as ``exp(xi^)`` ``[4, 4]`` (a
    leading ``W`` for a batch), or None for no correction edge; ``sigma_v``: ``[6, 6]``
    shared, ``[dp, 6, 6]`` per edge (or ``[W, dp, 6, 6]``), the left-perturbation covariance
    of each ``That_{k,k+1}`` (eq. 23); ``sigma_c``: ``[6, 6]`` (or ``[W, 6, 6]``), that of the
    corrected ``That_{0,dp}`` (eq. 24). Minimises ``O_t`` (eq. 22) from the VO guess by
    Gauss-Newton / Levenberg-Marquardt, stopping on ``step_tol``, ``cost_tol`` or
    ``max_iterations`` (module docstring). Returns a :class:`RelaxResult`. ValueError names
    the argument at fault."""
    try:
        ndim = np.ndim(vo_relative)
    except (TypeError, ValueError):
        ndim = -1
    if ndim not in (3, 4):
        raise ValueError(f"vo_relative: expected shape [dp, 4, 4] or [W, dp, 4, 4], got "
                         f"{list(np.shape(vo_relative)) if ndim >= 0 else type(vo_relative).__name__}")
    single = ndim == 3
    shape = np.shape(vo_relative)
    batch, dp = (() if single else (shape[0],)), shape[-3]
    if dp < 1:
        raise ValueError("vo_relative: a window needs dp >= 1 VO motions, got 0")
    That = _poses_array(vo_relative, "vo_relative", batch + (dp,)).reshape(-1, dp, 4, 4)
    W = That.shape[0]
    Lv = _whitener(sigma_v, "sigma_v", (W, dp), [(), (dp,), batch + (dp,)])
    Tc = Lc = None
    if correction is not None:
        if sigma_c is None:
            raise ValueError("sigma_c: required with a correction (a [6, 6] covariance)")
        C = _correction_matrices(correction, "correction", batch).reshape(-1, 4, 4)
        T0dp = That[:, 0].copy()
        for k in range(1, dp):
            T0dp = T0dp @ That[:, k]
        Tc = C @ T0dp                                          # eq. 4
        Lc = _whitener(sigma_c, "sigma_c", (W,), [()] + ([batch] if batch else []))
    max_iterations = _check_positive_int(max_iterations, "max_iterations")
    if not step_tol > 0:
        raise ValueError(f"step_tol: expected a positive number, got {step_tol!r}")
    if not cost_tol >= 0:
        raise ValueError(f"cost_tol: expected a number >= 0, got {cost_tol!r}")
    res = _relax(That, Tc, Lv, Lc, max_iterations, float(step_tol), float(cost_tol))
    if single:
        res = RelaxResult(relative=res.relative[0], poses=res.poses[0], iterations=int(res.iterations[0]),
                          rejected=int(res.rejected[0]), converged=bool(res.converged[0]),
                          cost_history=res.cost_history[:, 0])
    return res


def _vo_relative(vo, relative: bool) -> np.ndarray:
    """The VO's frame-to-frame motions ``[N-1, 4, 4]`` from poses ``[N, 4, 4]`` or motions."""
    name = "vo (relative motions)" if relative else "vo (poses)"
    a = np.asarray(vo, dtype=np.float64) if np.ndim(vo) == 3 else None
    if a is None or a.shape[1:] != (4, 4) or (not relative and a.shape[0] < 1):
        raise ValueError(f"{name}: expected shape [{'N-1' if relative else 'N'}, 4, 4], got {list(np.shape(vo))}")
    rel = a if relative else relative_from_poses(_poses_array(a, name, a.shape[:1]))
    return _poses_array(rel, name, rel.shape[:1])


def _windows(vo, corrections, dp, relative: bool):
    """Validated VO motions ``[N-1, 4, 4]``, ``dp``, the number of full windows and their
    corrections ``exp(xi^)`` ``[n, 4, 4]``."""
    rel = _vo_relative(vo, relative)
    dp = _check_positive_int(dp, "dp")
    n_win = rel.shape[0] // dp
    if n_win == 0 and np.size(corrections) == 0:
        return rel, dp, 0, np.zeros((0, 4, 4))
    C = _correction_matrices(corrections, f"corrections (one per full window of {dp} of the "
                             f"{rel.shape[0]} VO motions)", (n_win,))
    return rel, dp, n_win, C


def fuse_trajectory(vo, corrections, dp, sigma_v, sigma_c, *, relative: bool = False,
                    max_iterations: int = 20, step_tol: float = 1e-10, cost_tol: float = 1e-12,
                    return_result: bool = False):
    """Fuse a whole VO trajectory with DPC-Net corrections by pose-graph relaxation (eqs. 21-25).

    ``vo``: ``[N, 4, 4]`` poses ``T_0i`` (KITTI convention; re-based so the output starts at the
    identity), or with ``relative=True`` the ``[N-1, 4, 4]`` motions ``That_{i,i+1}``.
    Non-overlapping windows start at ``i = 0, dp, 2 dp, ...``; ``corrections[k]`` (``[n, 6]``
    vectors ``xi`` or ``[n, 4, 4]`` matrices ``exp(xi^)``, ``n = (N - 1) // dp``) corrects window k's
    ``That_{i,i+dp}`` on the left (eq. 4). ``sigma_v``: ``[6, 6]`` or per motion ``[N-1, 6, 6]``;
    ``sigma_c``: ``[6, 6]`` or per window ``[n, 6, 6]``. All windows are relaxed in one batch and
    chained; the motions after the last full window keep the VO. Returns ``[N, 4, 4]`` poses
    ``T_0i`` (first identity), and the batch :class:`RelaxResult` if ``return_result``."""
    rel, dp, n_win, C = _windows(vo, corrections, dp, relative)
    m = n_win * dp
    out = rel.copy()
    res = None
    if n_win:
        sv = np.asarray(sigma_v, dtype=np.float64) if np.ndim(sigma_v) == 3 else sigma_v
        if np.ndim(sv) == 3:
            if np.shape(sv)[0] != rel.shape[0]:
                raise ValueError(f"sigma_v: expected shape [6, 6] or [{rel.shape[0]}, 6, 6] (one per VO "
                                 f"motion), got {list(np.shape(sv))}")
            sv = sv[:m].reshape(n_win, dp, 6, 6)
        res = relax_window(rel[:m].reshape(n_win, dp, 4, 4), C, sv, sigma_c,
                           max_iterations=max_iterations, step_tol=step_tol, cost_tol=cost_tol)
        out[:m] = res.relative.reshape(m, 4, 4)
    else:
        _whitener(sigma_v, "sigma_v", (rel.shape[0],), [(), (rel.shape[0],)])
        _whitener(sigma_c, "sigma_c", (0,), [(), (0,)])
    poses = poses_from_relative(out)
    return (poses, res) if return_result else poses


def replace_trajectory(vo, corrections, dp, *, relative: bool = False) -> np.ndarray:
    """Replacement without fusion (a baseline beside :func:`fuse_trajectory`, same inputs; the paper fuses):
    each window's end ``T_{0,i+dp}`` is ``T_{0,i} exp(xi^) That_{i,i+dp}`` (eq. 4), the frames
    inside the window follow the VO from the window's start, and a trailing partial window
    keeps the VO. Returns ``[N, 4, 4]`` poses ``T_0i`` (first identity)."""
    rel, dp, n_win, C = _windows(vo, corrections, dp, relative)
    out = rel.copy()
    for k in range(n_win):
        i = k * dp
        inside = np.eye(4)  # That_{i, i+dp-1}
        for j in range(i, i + dp - 1):
            inside = inside @ rel[j]
        # last motion chosen so that T_{i,i+dp} = That_{i,i+dp-1} x = C_k That_{i,i+dp}
        out[i + dp - 1] = np.linalg.solve(inside, C[k] @ inside @ rel[i + dp - 1])
    return poses_from_relative(out)


# --------------------------------------------------------------------------- error statistics


def error_autocorrelation(errors, max_lag: int) -> np.ndarray:
    """Autocorrelation ``rho_k`` (``k = 0..max_lag``) of each component of a sequence of error
    vectors ``errors [N, d]`` (e.g. the VO's frame-to-frame errors ``log(T_{i,i+1} That_{i,i+1}^-1)``):
    ``rho_k = mean((e_i - m)(e_{i+k} - m)) / var(e)`` with the sample mean ``m``; ``[max_lag + 1, d]``,
    ``rho_0 = 1``. ValueError when ``N <= max_lag + 1`` or a component is constant."""
    e = np.asarray(errors, dtype=np.float64)
    if e.ndim != 2 or not np.isfinite(e).all():
        raise ValueError(f"errors: expected a finite [N, d] array, got shape {list(e.shape)}")
    max_lag = _check_positive_int(max_lag, "max_lag")
    n = e.shape[0]
    if n <= max_lag + 1:
        raise ValueError(f"errors: {n} vectors are too few for lags up to {max_lag}")
    c = e - e.mean(axis=0)
    var = (c * c).mean(axis=0)
    if (var <= 0.0).any():
        raise ValueError(f"errors: component {int(np.argmax(var <= 0.0))} is constant (no autocorrelation)")
    return np.stack([np.ones(e.shape[1])] + [(c[:-k] * c[k:]).mean(axis=0) / var for k in range(1, max_lag + 1)])


def chained_variance_factor(rho, dp: int) -> np.ndarray:
    """How much larger the variance of a sum of ``dp`` consecutive stationary errors is than ``dp``
    times one error's variance, per component: ``1 + 2 sum_{k=1}^{dp-1} (1 - k/dp) rho_k``
    (``rho [>= dp, d]`` from :func:`error_autocorrelation`). 1 for independent errors (the
    assumption of eq. 23's chained edges), ``dp`` for errors equal across the window."""
    r = np.asarray(rho, dtype=np.float64)
    dp = _check_positive_int(dp, "dp")
    if r.ndim != 2 or r.shape[0] < dp:
        raise ValueError(f"rho: expected [>= {dp}, d] autocorrelations (lags 0..{dp - 1}), got {list(r.shape)}")
    k = np.arange(1, dp)[:, None]
    return 1.0 + 2.0 * ((1.0 - k / dp) * r[1:dp]).sum(axis=0)
