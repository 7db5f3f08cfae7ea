"""SO(3) and SE(3): wedge/vee, exp/log, left Jacobians, adjoint (chapter 1, notebook 01).

Notation follows ``notebooks/00_notation.md`` (Barfoot's "State Estimation for Robotics", used by the
paper): tangent vectors are ``xi = [rho; phi]`` (translation first), ``exp(xi^) =
[[exp(phi^), J(phi) rho], [0, 1]]`` and ``J`` is the LEFT Jacobian, so that
``exp((xi + d)^) ~ exp((J(xi) d)^) exp(xi^)`` (eq. 8) and, for small ``xi_1``,
``log(exp(xi_1^) exp(xi_2^)) ~ J(xi_2)^-1 xi_1 + xi_2`` (eq. 9).

Every function takes numpy arrays or torch tensors and returns the same type, batched
over leading dimensions (``[..., 3]``, ``[..., 6]``, ``[..., 3, 3]``, ``[..., 4, 4]``), in
float32 or float64 (integers and Python lists are read as float64), and is differentiable
under torch autograd with finite gradients at zero rotation and at pi. There is one code
path: ``_ns(x)`` picks the numpy or torch namespace, whose function names agree.

Numerics:

* Every angle-dependent coefficient is evaluated by its Taylor series below a
  dtype-aware threshold ``TAYLOR_THRESHOLD`` (rad) and by a closed form above it. The
  closed forms use half-angle rewrites (``1 - cos t = 2 sin^2(t/2)``) where those remove
  the cancellation; the remaining cancellations (``t - sin t``) cost ``eps / t`` relative
  to the input size above the threshold, i.e. 1e-15 in float64 and 2.4e-7 in float32.
  The series are generated with exact rational coefficients and keep enough terms that
  their truncation error at the threshold is below 1e-13.
* The series are evaluated in ``t^2 = |phi|^2`` (never ``sqrt``), and each branch of a
  ``where`` sees safe dummy inputs where it is not selected, so autograd never meets
  ``0 * inf``.
* ``so3_log`` never takes ``acos`` of the trace: the angle is ``atan2(sin, cos)`` with
  ``sin`` from the skew part and ``cos`` from the trace; above pi/2 the axis comes from
  the symmetric part ``(R + R^T)/2 - cos(t) I = (1 - cos t) a a^T`` (the column with the
  largest diagonal entry), its sign from the skew part. At exactly pi the sign is
  arbitrary (``phi`` and ``-phi`` are the same rotation); the function returns the one
  whose largest axis component is positive.

Measured on the 2-core course machine (tests/test_lie.py asserts looser bounds): float32
within 1.2e-7 of float64 for exp, log and both SE(3) Jacobians on 2000 angles from 1e-4
to 0.5 rad with unit-size rho; float64 Jacobians within 4e-15 of an extended-precision
series from 1e-6 to 1 rad (about 2 eps/theta just above the 0.1 rad threshold, 1.5 eps below); ``so3_log`` at pi - 1e-7 within 1e-15 (acos of the trace: 0.1).
"""

from __future__ import annotations

from fractions import Fraction
from math import factorial

import sys

import numpy as np

__all__ = [
    "so3_wedge", "so3_vee", "so3_exp", "so3_log", "so3_left_jacobian",
    "so3_inv_left_jacobian", "so3_angle",
    "se3_wedge", "se3_vee", "se3_exp", "se3_log", "se3_left_jacobian",
    "se3_inv_left_jacobian", "se3_adjoint", "se3_inv", "se3_curly_wedge",
    "check_rotation", "check_pose", "normalize",
    "TAYLOR_THRESHOLD", "ROTATION_TOL",
]

# Below this angle (rad) the coefficients use their Taylor series (see module docstring).
TAYLOR_THRESHOLD = {"float32": 0.5, "float64": 0.1}
# so3_log's small-angle branch (asin(s)/s as a series in s^2 = sin^2 t): only needed to
# avoid 0/0 and an infinite gradient at the identity; the atan2 branch is exact above it.
LOG_SMALL_ANGLE = 1e-3
# check_rotation's default tolerance on max|R^T R - I| and |det R - 1|. Loose enough for
# KITTI's 7-digit ground truth (about 2e-7 there) and long float32 products, tight enough
# to reject scalings, shears, reflections and random matrices.
ROTATION_TOL = {"float32": 1e-4, "float64": 1e-5}


# --------------------------------------------------------------------------- backend


def _is_tensor(x) -> bool:
    """Whether ``x`` is a torch tensor. torch is never imported here: if the caller has not
    imported it, ``x`` cannot be a tensor, so numpy-only work runs without loading torch."""
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(x, torch.Tensor)


def _ns(x):
    """The array namespace of ``x``: ``torch`` for tensors, ``numpy`` otherwise."""
    return sys.modules["torch"] if _is_tensor(x) else np


def _as_float(x, name: str = "input"):
    """Return ``x`` as a float32/float64 numpy array or torch tensor."""
    if _is_tensor(x):
        torch = sys.modules["torch"]
        if x.dtype in (torch.float32, torch.float64):
            return x
        if x.dtype.is_floating_point or x.is_complex():
            raise TypeError(f"dpclite.lie: {name} has dtype {x.dtype}; use float32 or float64")
        return x.to(torch.float64)
    x = np.asarray(x)
    if x.dtype in (np.float32, np.float64):
        return x
    if np.issubdtype(x.dtype, np.integer) or x.dtype == bool:
        return x.astype(np.float64)
    raise TypeError(f"dpclite.lie: {name} has dtype {x.dtype}; use float32 or float64")


def _dtype_name(x) -> str:
    if _is_tensor(x):
        return "float32" if x.dtype == sys.modules["torch"].float32 else "float64"
    return "float32" if x.dtype == np.float32 else "float64"


def _eye(n: int, like):
    if _is_tensor(like):
        return sys.modules["torch"].eye(n, dtype=like.dtype, device=like.device)
    return np.eye(n, dtype=like.dtype)


def _arange(n: int, like):
    if _is_tensor(like):
        return sys.modules["torch"].arange(n, device=like.device)
    return np.arange(n)


def _const(value, like):
    """A scalar of ``like``'s type/dtype, broadcastable against it."""
    if _is_tensor(like):
        return sys.modules["torch"].as_tensor(value, dtype=like.dtype, device=like.device)
    return np.asarray(value, dtype=like.dtype)


def _T(m):
    """Transpose of the last two axes."""
    return _ns(m).swapaxes(m, -1, -2)


def _check_last(x, shape: tuple, fn: str, what: str):
    if tuple(x.shape[len(x.shape) - len(shape):]) != shape or len(x.shape) < len(shape):
        raise ValueError(f"dpclite.lie.{fn}: expected {what} of shape [..., "
                         f"{', '.join(map(str, shape))}], got shape {tuple(x.shape)}")


# --------------------------------------------------------------------------- coefficients


def _series(terms) -> list[float]:
    return [float(t) for t in terms]


# Terms kept in each series: the first neglected term is below 1e-13 (relative) at the
# float32 threshold (0.5 rad) and below 1e-20 at the float64 one (0.1 rad).
N_TERMS = 6
# sin t / t
_A = _series(Fraction((-1) ** k, factorial(2 * k + 1)) for k in range(N_TERMS))
# (1 - cos t) / t^2
_B = _series(Fraction((-1) ** k, factorial(2 * k + 2)) for k in range(N_TERMS))
# (t - sin t) / t^3
_C = _series(Fraction((-1) ** k, factorial(2 * k + 3)) for k in range(N_TERMS))
# (t^2 + 2 cos t - 2) / (2 t^4)
_C2 = _series(Fraction((-1) ** k, factorial(2 * k + 4)) for k in range(N_TERMS))
# (2 t - 3 sin t + t cos t) / (2 t^5) = sum_{k>=2} (-1)^k (k-1)/(2k+1)! t^(2k-4)
_C3 = _series(Fraction((-1) ** k * (k - 1), factorial(2 * k + 1)) for k in range(2, N_TERMS + 2))
# (1 - (t/2) cot(t/2)) / t^2 = sum_{n>=1} |B_2n| / (2n)! t^(2n-2)   (Bernoulli numbers)
_BERNOULLI_ABS = [Fraction(1, 6), Fraction(1, 30), Fraction(1, 42), Fraction(1, 30),
                  Fraction(5, 66), Fraction(691, 2730)]
_D = _series(b / factorial(2 * n) for n, b in enumerate(_BERNOULLI_ABS, start=1))
# asin(s) / s as a series in s^2
_ASIN = _series(Fraction(factorial(2 * k), 4 ** k * factorial(k) ** 2 * (2 * k + 1))
                for k in range(4))


def _horner(x, coeffs):
    out = coeffs[-1] + 0 * x
    for c in reversed(coeffs[:-1]):
        out = out * x + c
    return out


class _Angle:
    """The angle coefficients of one rotation vector batch, ``t^2 = |phi|^2`` of shape
    ``[..., 1, 1]``: each is its Taylor series below ``TAYLOR_THRESHOLD`` and its closed
    form above; both branches see safe inputs where unused (no ``0 * inf`` in autograd).
    Shared pieces (mask, ``sqrt``, ``sin``, ``cos``) are computed once and cached."""

    def __init__(self, t2):
        xp = self.xp = _ns(t2)
        thr = TAYLOR_THRESHOLD[_dtype_name(t2)]
        self.small = t2 < thr * thr
        self.tt = xp.where(self.small, xp.ones_like(t2), t2)  # safe t^2 for closed forms
        self.ts = xp.where(self.small, t2, xp.zeros_like(t2))  # safe t^2 for the series
        self.t = xp.sqrt(self.tt)
        self._cache = {}

    def _cached(self, key, compute):
        if key not in self._cache:
            self._cache[key] = compute()
        return self._cache[key]

    def sin(self):
        return self._cached("sin", lambda: self.xp.sin(self.t))

    def sin_half(self):
        return self._cached("sin_half", lambda: self.xp.sin(0.5 * self.t))

    def _coef(self, key, closed, series):
        def compute():
            if self.xp is np:  # numpy: skip a branch no angle uses (the same values, less work)
                if not self.small.any():
                    return closed()
                if self.small.all():
                    return _horner(self.ts, series)
            return self.xp.where(self.small, _horner(self.ts, series), closed())
        return self._cached(key, compute)

    def A(self):  # sin t / t
        return self._coef("A", lambda: self.sin() / self.t, _A)

    def B(self):  # (1 - cos t) / t^2 = 2 sin^2(t/2) / t^2
        return self._coef("B", lambda: 2.0 * self.sin_half() ** 2 / self.tt, _B)

    def C(self):  # (t - sin t) / t^3
        return self._coef("C", lambda: (self.t - self.sin()) / (self.tt * self.t), _C)

    def C2(self):  # (t^2 + 2 cos t - 2)/(2 t^4) = (t - 2 sin(t/2))(t + 2 sin(t/2))/(2 t^4)
        def closed():
            s2 = 2.0 * self.sin_half()
            return (self.t - s2) * (self.t + s2) / (2.0 * self.tt * self.tt)
        return self._coef("C2", closed, _C2)

    def C3(self):  # (2 t - 3 sin t + t cos t) / (2 t^5)
        def closed():
            t = self.t
            return (2.0 * t - 3.0 * self.sin() + t * self.xp.cos(t)) / (2.0 * self.tt * self.tt * t)
        return self._coef("C3", closed, _C3)

    def D(self):  # (1 - (t/2) cot(t/2)) / t^2
        def closed():
            h = 0.5 * self.t
            return (1.0 - h * self.xp.cos(h) / self.sin_half()) / self.tt
        return self._coef("D", closed, _D)


def _sq_norm(v):
    return _ns(v).sum(v * v, axis=-1)


# --------------------------------------------------------------------------- SO(3)


def so3_wedge(phi):
    """``phi^``: ``[..., 3] -> [..., 3, 3]`` skew-symmetric matrix (``phi^ v = phi x v``)."""
    phi = _as_float(phi, "phi")
    _check_last(phi, (3,), "so3_wedge", "phi")
    xp = _ns(phi)
    x, y, z = phi[..., 0], phi[..., 1], phi[..., 2]
    if xp is np:  # the same entries, written in place (faster than stacking small arrays)
        W = np.zeros(phi.shape[:-1] + (3, 3), dtype=phi.dtype)
        W[..., 0, 1], W[..., 0, 2] = -z, y
        W[..., 1, 0], W[..., 1, 2] = z, -x
        W[..., 2, 0], W[..., 2, 1] = -y, x
        return W
    o = xp.zeros_like(x)
    return xp.stack([xp.stack([o, -z, y], axis=-1),
                     xp.stack([z, o, -x], axis=-1),
                     xp.stack([-y, x, o], axis=-1)], axis=-2)


def so3_vee(W):
    """Inverse of ``so3_wedge``: ``[..., 3, 3] -> [..., 3]`` (reads the entries of a skew matrix)."""
    W = _as_float(W, "W")
    _check_last(W, (3, 3), "so3_vee", "W")
    return _ns(W).stack([W[..., 2, 1], W[..., 0, 2], W[..., 1, 0]], axis=-1)


def _wedge_and_angle(phi):
    W = so3_wedge(phi)
    return W, W @ W, _Angle(_sq_norm(phi)[..., None, None])


def _exp_from(W, WW, angle):
    return _eye(3, W) + angle.A() * W + angle.B() * WW


def _jac_from(W, WW, angle):
    return _eye(3, W) + angle.B() * W + angle.C() * WW


def _inv_jac_from(W, WW, angle):
    return _eye(3, W) - 0.5 * W + angle.D() * WW


def so3_exp(phi):
    """``exp(phi^) = I + (sin t / t) phi^ + ((1 - cos t)/t^2) phi^ phi^`` with ``t = |phi|``."""
    phi = _as_float(phi, "phi")
    _check_last(phi, (3,), "so3_exp", "phi")
    W, WW, angle = _wedge_and_angle(phi)
    return _exp_from(W, WW, angle)


def _skew_and_cos(R):
    """``v = vee((R - R^T)/2) = sin(t) a`` and ``c = (tr R - 1)/2 = cos(t)`` (clipped)."""
    xp = _ns(R)
    v = 0.5 * xp.stack([R[..., 2, 1] - R[..., 1, 2],
                        R[..., 0, 2] - R[..., 2, 0],
                        R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    c = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    return v, xp.clip(c, -1.0, 1.0)


def so3_log(R, check: bool = True):
    """``log(R)^v``: ``[..., 3, 3] -> [..., 3]``, angle in ``[0, pi]``, no ``acos``.

    ``check`` runs :func:`check_rotation` first (ValueError for a non-rotation)."""
    R = _as_float(R, "R")
    _check_last(R, (3, 3), "so3_log", "R")
    if check:
        check_rotation(R, name="so3_log input")
    xp = _ns(R)
    v, c = _skew_and_cos(R)
    s2 = _sq_norm(v)
    near_pi = c < 0.0  # angle above pi/2: axis from the symmetric part
    small = (s2 < LOG_SMALL_ANGLE ** 2) & ~near_pi
    mid = ~small & ~near_pi
    one, zero = xp.ones_like(c), xp.zeros_like(c)

    # small angles: phi = v * asin(s)/s, a series in s^2 (smooth at the identity)
    f_small = _horner(xp.where(small, s2, zero), _ASIN)
    # mid angles: phi = v * atan2(s, c) / s   (dummy s = 1, c = 0 where unused)
    s_mid = xp.sqrt(xp.where(mid, s2, one))
    f_mid = xp.arctan2(s_mid, xp.where(mid, c, zero)) / s_mid
    phi_main = v * xp.where(small, f_small, xp.where(mid, f_mid, zero))[..., None]

    # near pi: (R + R^T)/2 - c I = (1 - c) a a^T; take its largest-diagonal column.
    c_pi = xp.where(near_pi, c, -one)  # dummy c = -1 keeps M positive definite where unused
    M = 0.5 * (R + _T(R)) - c_pi[..., None, None] * _eye(3, R)
    diag = xp.stack([M[..., 0, 0], M[..., 1, 1], M[..., 2, 2]], axis=-1)
    k = xp.argmax(diag, axis=-1)
    onehot = (_arange(3, R) == k[..., None])
    onehot = onehot.to(R.dtype) if xp is not np else onehot.astype(R.dtype)
    col = (M @ onehot[..., None])[..., 0]
    axis = col / xp.sqrt(_sq_norm(col))[..., None]
    d = xp.sum(axis * v, axis=-1)  # = +-sin(t)
    sign = xp.where(d < 0.0, -one, one)
    angle = xp.arctan2(xp.abs(d), c_pi)
    phi_pi = (sign * angle)[..., None] * axis
    return xp.where(near_pi[..., None], phi_pi, phi_main)


def so3_left_jacobian(phi):
    """Left Jacobian ``J(phi) = I + ((1 - cos t)/t^2) phi^ + ((t - sin t)/t^3) phi^ phi^``."""
    phi = _as_float(phi, "phi")
    _check_last(phi, (3,), "so3_left_jacobian", "phi")
    W, WW, angle = _wedge_and_angle(phi)
    return _jac_from(W, WW, angle)


def so3_inv_left_jacobian(phi):
    """``J(phi)^-1 = I - phi^/2 + ((1 - (t/2) cot(t/2))/t^2) phi^ phi^`` (finite for t < 2 pi)."""
    phi = _as_float(phi, "phi")
    _check_last(phi, (3,), "so3_inv_left_jacobian", "phi")
    W, WW, angle = _wedge_and_angle(phi)
    return _inv_jac_from(W, WW, angle)


def so3_angle(R):
    """Rotation angle in ``[0, pi]`` (rad) of ``[..., 3, 3]`` rotations or the rotation block of
    ``[..., 4, 4]`` poses: ``atan2(|vee(skew)|, (tr - 1)/2)`` of the re-orthonormalised matrix
    (:func:`normalize`), accurate near 0 and pi. A metric: do not differentiate through it
    (the SVD in ``normalize`` has no finite gradient at an exact rotation); use
    ``|so3_log(R)|`` for gradients."""
    R = _as_float(R, "R")
    if tuple(R.shape[-2:]) == (4, 4):
        R = R[..., :3, :3]
    _check_last(R, (3, 3), "so3_angle", "R (or a pose T)")
    xp = _ns(R)
    v, c = _skew_and_cos(normalize(R))
    return xp.arctan2(xp.sqrt(_sq_norm(v)), c)


# --------------------------------------------------------------------------- checks


def check_rotation(R, tol: float | None = None, name: str = "R"):
    """Raise ValueError unless every ``[..., 3, 3]`` matrix is a rotation: finite,
    ``max|R^T R - I| <= tol`` and ``|det R - 1| <= tol`` (default ``ROTATION_TOL``: 1e-5 in
    float64, 1e-4 in float32). Returns ``R`` unchanged."""
    R = _as_float(R, name)
    _check_last(R, (3, 3), "check_rotation", name)
    tol = ROTATION_TOL[_dtype_name(R)] if tol is None else float(tol)
    Rn = R.detach().cpu().numpy() if _is_tensor(R) else R
    Rn = Rn.astype(np.float64).reshape(-1, 3, 3)
    if Rn.shape[0] == 0:
        return R
    if not np.isfinite(Rn).all():
        raise ValueError(f"{name} is not a rotation: it contains NaN or inf")
    orth = np.abs(np.swapaxes(Rn, -1, -2) @ Rn - np.eye(3)).max(axis=(-1, -2))
    det = np.linalg.det(Rn)
    bad = (orth > tol) | (np.abs(det - 1.0) > tol)
    if bad.any():
        i = int(np.argmax(np.maximum(orth, np.abs(det - 1.0))))
        what = "a reflection (det < 0)" if det[i] < 0 else (
            "not orthogonal" if orth[i] > tol else "det != 1")
        where = np.unravel_index(i, R.shape[:-2]) if R.ndim > 2 else ()
        raise ValueError(
            f"{name} is not a rotation: {int(bad.sum())} of {len(Rn)} matrices fail; worst at "
            f"index {tuple(int(j) for j in where)} is {what}: max|R^T R - I| = {orth[i]:.3g}, "
            f"det = {det[i]:.6g} (tolerance {tol:g}); dpclite.lie.normalize() projects "
            "near-rotations onto SO(3)")
    return R


def check_pose(T, tol: float | None = None, name: str = "T"):
    """Raise ValueError unless every ``[..., 4, 4]`` matrix is a pose: rotation block passes
    :func:`check_rotation` and the bottom row is ``[0, 0, 0, 1]`` within ``tol``."""
    T = _as_float(T, name)
    _check_last(T, (4, 4), "check_pose", name)
    tol_ = ROTATION_TOL[_dtype_name(T)] if tol is None else float(tol)
    Tn = T.detach().cpu().numpy() if _is_tensor(T) else T
    row_err = np.abs(Tn[..., 3, :].astype(np.float64) - np.array([0.0, 0.0, 0.0, 1.0]))
    if row_err.size and not (row_err.max() <= tol_):
        raise ValueError(f"{name} is not a pose: its bottom row is not [0, 0, 0, 1] "
                         f"(max deviation {row_err.max():.3g}, tolerance {tol_:g})")
    check_rotation(T[..., :3, :3], tol, name=f"{name} (rotation block)")
    return T


def normalize(R_or_T):
    """Project near-rotations ``[..., 3, 3]`` onto SO(3) (nearest rotation in Frobenius norm,
    ``U diag(1, 1, det(U V^T)) V^T`` from the SVD), or near-poses ``[..., 4, 4]`` onto SE(3)
    (rotation block projected, translation kept, bottom row set to ``[0, 0, 0, 1]``).
    For data, not for gradients: torch's SVD backward is not finite at an exact rotation
    (three equal singular values)."""
    X = _as_float(R_or_T, "R_or_T")
    xp = _ns(X)
    if tuple(X.shape[-2:]) == (4, 4) and X.ndim >= 2:
        return _pose(normalize(X[..., :3, :3]), X[..., :3, 3])
    _check_last(X, (3, 3), "normalize", "R (or a pose T of shape [..., 4, 4])")
    U, _, Vh = xp.linalg.svd(X)
    d = xp.linalg.det(U @ Vh)
    one = xp.ones_like(d)
    scale = xp.stack([one, one, d], axis=-1)
    return (U * scale[..., None, :]) @ Vh


# --------------------------------------------------------------------------- SE(3)


def _pose(R, t):
    """Assemble ``[[R, t], [0, 1]]`` from ``[..., 3, 3]`` and ``[..., 3]``."""
    xp = _ns(R)
    if xp is np:  # the same entries, written in place
        T = np.zeros(R.shape[:-2] + (4, 4), dtype=np.result_type(R, t))
        T[..., :3, :3], T[..., :3, 3], T[..., 3, 3] = R, t, 1.0
        return T
    top = xp.concatenate([R, t[..., None]], axis=-1)
    bottom = xp.zeros_like(top[..., :1, :])
    bottom = xp.concatenate([bottom[..., :3], xp.ones_like(bottom[..., 3:])], axis=-1)
    return xp.concatenate([top, bottom], axis=-2)


def _blocks(A, B, C, D):
    """``[[A, B], [C, D]]`` from four ``[..., 3, 3]`` blocks."""
    xp = _ns(A)
    return xp.concatenate([xp.concatenate([A, B], axis=-1),
                           xp.concatenate([C, D], axis=-1)], axis=-2)


def _split(xi, fn):
    xi = _as_float(xi, "xi")
    _check_last(xi, (6,), fn, "xi = [rho; phi]")
    return xi[..., :3], xi[..., 3:]


def se3_wedge(xi):
    """``xi^``: ``[..., 6] -> [..., 4, 4]``, ``[[phi^, rho], [0, 0]]``."""
    rho, phi = _split(xi, "se3_wedge")
    W = so3_wedge(phi)
    top = _ns(W).concatenate([W, rho[..., None]], axis=-1)
    return _ns(W).concatenate([top, _ns(W).zeros_like(top[..., :1, :])], axis=-2)


def se3_vee(X):
    """Inverse of ``se3_wedge``: ``[..., 4, 4] -> [..., 6] = [rho; phi]``."""
    X = _as_float(X, "X")
    _check_last(X, (4, 4), "se3_vee", "X")
    return _ns(X).concatenate([X[..., :3, 3], so3_vee(X[..., :3, :3])], axis=-1)


def se3_curly_wedge(xi):
    """The adjoint operator ``ad(xi) = xi^curly = [[phi^, rho^], [0, phi^]]`` (6x6)."""
    rho, phi = _split(xi, "se3_curly_wedge")
    P = so3_wedge(phi)
    return _blocks(P, so3_wedge(rho), _ns(P).zeros_like(P), P)


def se3_exp(xi):
    """``exp(xi^) = [[exp(phi^), J(phi) rho], [0, 1]]``: ``[..., 6] -> [..., 4, 4]``."""
    rho, phi = _split(xi, "se3_exp")
    W, WW, angle = _wedge_and_angle(phi)
    t = (_jac_from(W, WW, angle) @ rho[..., None])[..., 0]
    return _pose(_exp_from(W, WW, angle), t)


def se3_log(T, check: bool = True):
    """``log(T)^v = [J(phi)^-1 t; log(C)^v]``: ``[..., 4, 4] -> [..., 6]``.

    ``check`` runs :func:`check_pose` first (ValueError for a non-pose)."""
    T = _as_float(T, "T")
    _check_last(T, (4, 4), "se3_log", "T")
    if check:
        check_pose(T, name="se3_log input")
    phi = so3_log(T[..., :3, :3], check=False)
    rho = (so3_inv_left_jacobian(phi) @ T[..., :3, 3:4])[..., 0]
    return _ns(T).concatenate([rho, phi], axis=-1)


def _Q(rho, P, angle):
    """The top-right block of the SE(3) left Jacobian (Barfoot's Q(rho, phi)), ``P = phi^``."""
    Rh = so3_wedge(rho)
    PR, RP = P @ Rh, Rh @ P
    PRP = PR @ P
    return (0.5 * Rh
            + angle.C() * (PR + RP + PRP)
            + angle.C2() * (P @ PR + RP @ P - 3.0 * PRP)
            + angle.C3() * (PRP @ P + P @ PRP))


def se3_left_jacobian(xi):
    """Left SE(3) Jacobian ``[[J, Q], [0, J]]`` (6x6) for ``xi = [rho; phi]`` (eq. 8)."""
    rho, phi = _split(xi, "se3_left_jacobian")
    P, PP, angle = _wedge_and_angle(phi)
    J = _jac_from(P, PP, angle)
    return _blocks(J, _Q(rho, P, angle), _ns(J).zeros_like(J), J)


def se3_inv_left_jacobian(xi):
    """``J(xi)^-1 = [[J^-1, -J^-1 Q J^-1], [0, J^-1]]`` (6x6), used by eqs. 9, 10 and 14."""
    rho, phi = _split(xi, "se3_inv_left_jacobian")
    P, PP, angle = _wedge_and_angle(phi)
    Ji = _inv_jac_from(P, PP, angle)
    return _blocks(Ji, -(Ji @ _Q(rho, P, angle) @ Ji), _ns(Ji).zeros_like(Ji), Ji)


def se3_adjoint(T):
    """``Ad(T) = [[C, t^ C], [0, C]]`` (6x6) for ``[..., 4, 4]`` poses:
    ``T exp(xi^) T^-1 = exp((Ad(T) xi)^)``."""
    T = _as_float(T, "T")
    _check_last(T, (4, 4), "se3_adjoint", "T")
    C = T[..., :3, :3]
    return _blocks(C, so3_wedge(T[..., :3, 3]) @ C, _ns(C).zeros_like(C), C)


def se3_inv(T):
    """``T^-1 = [[C^T, -C^T t], [0, 1]]`` for ``[..., 4, 4]`` poses."""
    T = _as_float(T, "T")
    _check_last(T, (4, 4), "se3_inv", "T")
    Ct = _T(T[..., :3, :3])
    return _pose(Ct, -(Ct @ T[..., :3, 3:4])[..., 0])
