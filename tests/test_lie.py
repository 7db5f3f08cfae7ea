"""Tests of dpclite.geometry.lie (chapter 1): one template run over SO(3) and SE(3).

Round trips and J J^-1 = I to 1e-12 in float64 at the awkward angles (0, 1e-9, ..., pi),
left Jacobians against central finite differences (eq. 8), float32 against float64 (the
1e-5 requirement on listed angles and a dense sweep, and the eps-sized bounds that
chapter 1 states on both sides of ``lie.TAYLOR_THRESHOLD``), float32 gradients against
float64 at small angles, finite values and gradients at 0 and pi, so3_log near pi, bad
input, numpy/torch agreement and batching.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from dpclite import lie

torch.set_num_threads(2)

PI = math.pi
ANGLES = [0.0, 1e-9, 1e-6, 1e-4, 1e-2, 1.0, 3.0, PI - 1e-7, PI]
AXES = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [1.0, 1.0, 0] / np.sqrt(2)])


class SO3:
    name, dim = "so3", 3
    exp, log = staticmethod(lie.so3_exp), staticmethod(lie.so3_log)
    jac, inv_jac = staticmethod(lie.so3_left_jacobian), staticmethod(lie.so3_inv_left_jacobian)
    wedge, vee = staticmethod(lie.so3_wedge), staticmethod(lie.so3_vee)

    @staticmethod
    def inv(X):
        return np.swapaxes(X, -1, -2)

    @staticmethod
    def tangent(phi, rng):
        return phi


class SE3:
    name, dim = "se3", 6
    exp, log = staticmethod(lie.se3_exp), staticmethod(lie.se3_log)
    jac, inv_jac = staticmethod(lie.se3_left_jacobian), staticmethod(lie.se3_inv_left_jacobian)
    wedge, vee = staticmethod(lie.se3_wedge), staticmethod(lie.se3_vee)
    inv = staticmethod(lie.se3_inv)

    @staticmethod
    def tangent(phi, rng):
        """``[rho; phi]`` with a random unit-size translation part."""
        rho = rng.normal(size=phi.shape)
        rho /= np.linalg.norm(rho, axis=-1, keepdims=True)
        return np.concatenate([rho, phi], axis=-1)


GROUPS = [SO3, SE3]
group = pytest.mark.parametrize("G", GROUPS, ids=[g.name for g in GROUPS])


def unit_directions(rng, n_random=4):
    d = rng.normal(size=(n_random, 3))
    return np.concatenate([AXES, d / np.linalg.norm(d, axis=1, keepdims=True)])


def tangents_at(angle, G, rng):
    """Tangent vectors whose rotation angle is ``angle``: axes and random directions."""
    return G.tangent(angle * unit_directions(rng), rng)


def exact_half_turns():
    """Rotations by exactly pi, written down exactly (R = 2 a a^T - I)."""
    Rs = [np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])]
    a = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    Rs.append(2.0 * np.outer(a, a) - np.eye(3))
    return np.stack(Rs)


# ----------------------------------------------------------------------------- float64


@group
@pytest.mark.parametrize("angle", ANGLES)
def test_exp_of_log_is_identity_float64(G, angle, rng):
    X = G.exp(tangents_at(angle, G, rng))
    assert np.abs(G.exp(G.log(X)) - X).max() <= 1e-12


@group
@pytest.mark.parametrize("angle", [a for a in ANGLES if a < PI])
def test_log_of_exp_recovers_tangent_float64(G, angle, rng):
    xi = tangents_at(angle, G, rng)
    assert np.abs(G.log(G.exp(xi)) - xi).max() <= 1e-12


def test_exact_half_turns_round_trip():
    R = exact_half_turns()
    phi = lie.so3_log(R)
    np.testing.assert_allclose(np.linalg.norm(phi, axis=-1), PI, rtol=0, atol=1e-12)
    assert np.abs(lie.so3_exp(phi) - R).max() <= 1e-12
    T = lie.se3_exp(np.concatenate([np.ones((4, 3)), phi], axis=-1))
    T[..., :3, :3] = R
    assert np.abs(lie.se3_exp(lie.se3_log(T)) - T).max() <= 1e-12


@group
@pytest.mark.parametrize("angle", ANGLES)
def test_jacobian_times_inverse_is_identity_float64(G, angle, rng):
    xi = tangents_at(angle, G, rng)
    eye = np.eye(G.dim)
    assert np.abs(G.jac(xi) @ G.inv_jac(xi) - eye).max() <= 1e-12
    assert np.abs(G.inv_jac(xi) @ G.jac(xi) - eye).max() <= 1e-12


def finite_difference_jacobians(G, xi, h=1e-5):
    """Central differences of log(exp(xi + h e_k) exp(xi)^-1) (-> J) and of
    log(exp(h e_k) exp(xi)) (-> J^-1), all columns k in one batch."""
    steps = h * np.eye(G.dim)  # row k is h e_k
    X = G.exp(xi)
    X_inv = G.inv(X)
    J = (G.log(G.exp(xi + steps) @ X_inv) - G.log(G.exp(xi - steps) @ X_inv)).T / (2 * h)
    J_inv = (G.log(G.exp(steps) @ X) - G.log(G.exp(-steps) @ X)).T / (2 * h)
    return J, J_inv


@group
@pytest.mark.parametrize("where", ["random", "near_zero", "zero", "large"])
def test_left_jacobians_match_finite_differences(G, where, rng):
    """eq. 8: exp((xi + d)^) ~ exp((J d)^) exp(xi^), to 1e-8 in float64."""
    scale = {"random": 1.0, "near_zero": 1e-7, "zero": 0.0, "large": 2.5}[where]
    for _ in range(5):
        xi = rng.normal(size=G.dim)
        xi[-3:] *= scale / np.linalg.norm(xi[-3:])
        J_fd, J_inv_fd = finite_difference_jacobians(G, xi)
        assert np.abs(G.jac(xi) - J_fd).max() <= 1e-8
        assert np.abs(G.inv_jac(xi) - J_inv_fd).max() <= 1e-8


def test_se3_jacobian_equals_its_series(rng):
    """Independent check of the closed-form Q block: J = sum_n ad(xi)^n / (n + 1)!."""
    for scale in (1e-3, 0.3, 1.0, 2.0):
        xi = rng.normal(size=6)
        xi[3:] *= scale / np.linalg.norm(xi[3:])
        ad = lie.se3_curly_wedge(xi)
        series, term = np.eye(6), np.eye(6)
        for n in range(1, 60):
            term = term @ ad / (n + 1)
            series = series + term
        assert np.abs(lie.se3_left_jacobian(xi) - series).max() <= 1e-12


def _wedge_longdouble(v):
    x, y, z = v
    return np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]], dtype=np.longdouble)


@pytest.mark.skipif(np.finfo(np.longdouble).eps > 1e-18, reason="needs 80-bit long double")
def test_float64_jacobians_accurate_to_a_few_ulp(rng):
    """Against the series sum_n ad(xi)^n/(n+1)! in extended precision, on 1e-6 .. 1 rad:
    this is what the float64 Taylor threshold (0.1 rad) buys; the closed forms alone
    lose about 1e-12 at 1e-4 rad."""
    worst = 0.0
    for angle in np.geomspace(1e-6, 1.0, 60):
        xi = SE3.tangent(angle * unit_directions(rng, 1)[-1:], rng)[0]
        x = xi.astype(np.longdouble)
        ad = np.zeros((6, 6), dtype=np.longdouble)
        ad[:3, :3] = ad[3:, 3:] = _wedge_longdouble(x[3:])
        ad[:3, 3:] = _wedge_longdouble(x[:3])
        ref, term = np.eye(6, dtype=np.longdouble), np.eye(6, dtype=np.longdouble)
        for n in range(1, 30):
            term = term @ ad / (n + 1)
            ref = ref + term
        worst = max(worst, float(np.abs(lie.se3_left_jacobian(xi) - ref).max()),
                    float(np.abs(lie.se3_inv_left_jacobian(xi) @ ref - np.eye(6)).max()))
    assert worst <= 1e-14


def test_so3_log_accurate_just_below_pi(rng):
    phi = (PI - 1e-7) * unit_directions(rng, n_random=20)
    assert np.abs(lie.so3_log(lie.so3_exp(phi)) - phi).max() <= 1e-6


def test_adjoint_and_inverse(rng):
    T = lie.se3_exp(rng.normal(size=(8, 6)))
    xi = rng.normal(size=(8, 6))
    lhs = T @ lie.se3_exp(xi) @ lie.se3_inv(T)
    rhs = lie.se3_exp((lie.se3_adjoint(T) @ xi[..., None])[..., 0])
    assert np.abs(lhs - rhs).max() <= 1e-12
    assert np.abs(T @ lie.se3_inv(T) - np.eye(4)).max() <= 1e-12
    # Ad(exp(xi)) = exp(ad(xi)): compare with the matrix series of the curly wedge
    ad = lie.se3_curly_wedge(xi[0])
    series, term = np.eye(6), np.eye(6)
    for n in range(1, 60):
        term = term @ ad / n
        series = series + term
    assert np.abs(lie.se3_adjoint(lie.se3_exp(xi[0])) - series).max() <= 1e-10


@group
def test_wedge_vee_are_inverse(G, rng):
    xi = rng.normal(size=(5, G.dim))
    W = G.wedge(xi)
    assert np.array_equal(G.vee(W), xi)
    w = rng.normal(size=(5, 3))
    np.testing.assert_allclose(lie.so3_wedge(w[0]) @ w[1], np.cross(w[0], w[1]), atol=1e-15)


# ----------------------------------------------------------------------------- float32


def assert_float32_close(G, xi64, tol=1e-5):
    xi32 = xi64.astype(np.float32)
    for f in (G.exp, G.jac, G.inv_jac):
        out32 = f(xi32)
        assert out32.dtype == np.float32
        assert np.isfinite(out32).all()
        err = np.abs(out32.astype(np.float64) - f(xi64)).max()
        assert err <= tol, f"{G.name} {f.__name__}: float32 error {err:.2e}"
    X = G.exp(xi64)
    phi32 = G.log(X.astype(np.float32))
    assert phi32.dtype == np.float32 and np.isfinite(phi32).all()
    ref, got = G.log(X), phi32.astype(np.float64)
    ok = np.abs(got - ref).max(axis=-1) <= tol
    # at angle pi, phi and -phi are the same rotation (and float32 cannot tell pi - 1e-7
    # from pi): accept the other sign when it gives the same group element
    other = ~ok & (np.linalg.norm(ref[..., -3:], axis=-1) > PI - 1e-3)
    if other.any():
        assert np.abs(G.exp(got[other]) - X[other]).max() <= tol
    assert (ok | other).all(), f"{G.name} log: float32 error {np.abs(got - ref).max():.2e}"


@group
@pytest.mark.parametrize("angle", ANGLES)
def test_float32_matches_float64_at_listed_angles(G, angle, rng):
    assert_float32_close(G, tangents_at(angle, G, rng))


@group
def test_float32_matches_float64_on_dense_sweep(G, rng):
    """Every angle from 1e-4 to 0.5 rad, where the closed-form Q coefficients cancel."""
    angles = np.geomspace(1e-4, 0.5, 3000)
    d = rng.normal(size=(angles.size, 3))
    phi = angles[:, None] * d / np.linalg.norm(d, axis=1, keepdims=True)
    assert_float32_close(G, G.tangent(phi, rng))


# ----------------------------------------------------------------------------- gradients


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("angle", [0.0, PI - 1e-7, PI])
def test_values_and_gradients_finite_at_zero_and_pi(dtype, angle):
    """All four AXES in one batch (each sample's gradient depends on its own input only)."""
    phi = torch.tensor(angle * AXES, dtype=dtype, requires_grad=True)
    xi = torch.cat([torch.tensor([[0.3, -0.2, 0.5]], dtype=dtype).expand(len(AXES), 3), phi], dim=-1)
    outputs = [lie.so3_exp(phi), lie.so3_left_jacobian(phi), lie.so3_inv_left_jacobian(phi),
               lie.se3_exp(xi), lie.se3_left_jacobian(xi), lie.se3_inv_left_jacobian(xi)]
    for out in outputs:
        assert torch.isfinite(out).all()
        weights = torch.linspace(-1, 1, out[0].numel(), dtype=dtype).reshape(out.shape[1:])
        (grad,) = torch.autograd.grad((out * weights).sum(), phi)
        assert torch.isfinite(grad).all()
    R = lie.so3_exp(torch.tensor(angle * AXES, dtype=torch.float64)).to(dtype).requires_grad_(True)
    out = lie.so3_log(R)
    assert torch.isfinite(out).all()
    (grad,) = torch.autograd.grad((out * torch.tensor([1.0, 2.0, 3.0], dtype=dtype)).sum(), R)
    assert torch.isfinite(grad).all()
    T = lie.se3_exp(xi.detach()).requires_grad_(True)
    out = lie.se3_log(T)
    (grad,) = torch.autograd.grad((out * torch.arange(6, dtype=dtype)).sum(), T)
    assert torch.isfinite(grad).all()


EPS32 = float(np.finfo(np.float32).eps)
EPS64 = float(np.finfo(np.float64).eps)
# A float32 gradient entry here is a weighted sum over at most 36 output entries, each a
# product of O(1) factors that carry a few roundings of eps/2. Measured on 1e-6 .. 3 rad
# (same float32 input for both dtypes): at most 1.6 eps below 1e-2 rad and 6.5 eps overall
# (J^-1 near 3 rad), relative to max(1, |g|). 16 eps (1.9e-6) leaves a factor 2.5 over the
# worst case; a textbook sin(t)/t exponential misses it by up to 1000 eps at small angles.
GRAD_TOL32 = 16 * EPS32


def weighted_gradient(f, x64, dtype, seed=5):
    """Gradient of ``sum(w * f(x))`` for fixed random weights ``w`` in [-1, 1]."""
    x = torch.tensor(x64, dtype=dtype, requires_grad=True)
    out = f(x)
    w = np.random.default_rng(seed).uniform(-1.0, 1.0, size=tuple(out.shape[1:]))
    (grad,) = torch.autograd.grad((out * torch.tensor(w, dtype=dtype)).sum(), x)
    return grad.double().numpy()


def central_difference_gradient(f, x64, h=1e-6, seed=5):
    """The same gradient by float64 central differences, one input coordinate at a time
    (the whole batch at once)."""
    flat = np.asarray(x64, np.float64).reshape(len(x64), -1)
    out = f(torch.tensor(x64, dtype=torch.float64))
    w = np.random.default_rng(seed).uniform(-1.0, 1.0, size=tuple(out.shape[1:]))
    grad = np.zeros_like(flat)
    for k in range(flat.shape[1]):
        step = np.zeros_like(flat)
        step[:, k] = h
        plus = f(torch.tensor((flat + step).reshape(x64.shape))).numpy()
        minus = f(torch.tensor((flat - step).reshape(x64.shape))).numpy()
        grad[:, k] = ((plus - minus) * w).reshape(len(flat), -1).sum(axis=1) / (2 * h)
    return grad.reshape(x64.shape)


GRADIENT_FUNCTIONS = {
    "so3_exp": (lambda x: lie.so3_exp(x[..., 3:]), "xi"),
    "se3_exp": (lie.se3_exp, "xi"),
    "se3_left_jacobian": (lie.se3_left_jacobian, "xi"),
    "se3_inv_left_jacobian": (lie.se3_inv_left_jacobian, "xi"),
    "so3_log": (lambda R: lie.so3_log(R, check=False), "R"),
    "se3_log": (lambda T: lie.se3_log(T, check=False), "T"),
}


def gradient_inputs(angles, rng):
    """Float32-representable inputs (so both dtypes see the same numbers): tangents with
    unit-size rho and the given rotation angles, and their rotations and poses."""
    d = rng.normal(size=(len(angles), 3))
    xi = SE3.tangent(np.asarray(angles)[:, None] * d / np.linalg.norm(d, axis=1, keepdims=True), rng)
    as32 = lambda a: a.astype(np.float32).astype(np.float64)  # noqa: E731
    return {"xi": as32(xi), "R": as32(lie.so3_exp(xi[:, 3:])), "T": as32(lie.se3_exp(xi))}


@pytest.mark.parametrize("name", list(GRADIENT_FUNCTIONS))
def test_float32_gradients_at_small_angles(name, rng):
    """Training runs in float32 and corrections are small: autograd in float32 at 1e-6 ..
    1e-2 rad agrees with float64 to GRAD_TOL32 (relative to max(1, |g|)), and the float64
    autograd gradient agrees with float64 central differences."""
    f, kind = GRADIENT_FUNCTIONS[name]
    x = gradient_inputs(np.geomspace(1e-6, 1e-2, 24), rng)[kind]
    g32 = weighted_gradient(f, x, torch.float32)
    g64 = weighted_gradient(f, x, torch.float64)
    scale = np.maximum(1.0, np.abs(g64).reshape(len(x), -1).max(axis=1))
    err = np.abs(g32 - g64).reshape(len(x), -1).max(axis=1) / scale
    assert np.isfinite(g32).all() and err.max() <= GRAD_TOL32, f"{err.max() / EPS32:.1f} eps"
    # h = 1e-6: truncation ~h^2 = 1e-12, rounding ~eps64 / h = 2e-10 per output entry
    assert np.abs(central_difference_gradient(f, x) - g64).max() <= 1e-8


def test_float32_gradients_match_float64(rng):
    """The same bound on the listed angles and a sweep through both Taylor thresholds up
    to 3 rad (the log only below pi, where it is differentiable)."""
    angles = np.concatenate([ANGLES, np.geomspace(1e-4, 3.0, 200)])
    inputs = gradient_inputs(angles, rng)
    below_pi = angles < 3.1
    for name, (f, kind) in GRADIENT_FUNCTIONS.items():
        x = inputs[kind] if kind == "xi" else inputs[kind][below_pi]
        g32 = weighted_gradient(f, x, torch.float32)
        g64 = weighted_gradient(f, x, torch.float64)
        scale = np.maximum(1.0, np.abs(g64).reshape(len(x), -1).max(axis=1))
        err = np.abs(g32 - g64).reshape(len(x), -1).max(axis=1) / scale
        assert np.isfinite(g32).all() and err.max() <= GRAD_TOL32, f"{name}: {err.max() / EPS32:.1f} eps"


# ----------------------------------------------------------------------------- Taylor thresholds


def series_reference(xi, n_terms=30):
    """float64 references from the defining series (accurate to about 1 eps64 up to 1 rad):
    exp(xi^) = sum (xi^)^n / n! and J(xi) = sum (xi curly-wedge)^n / (n + 1)!."""
    A, ad = lie.se3_wedge(xi), lie.se3_curly_wedge(xi)
    E, J = np.broadcast_to(np.eye(4), A.shape).copy(), np.broadcast_to(np.eye(6), ad.shape).copy()
    tE, tJ = E.copy(), J.copy()
    for n in range(1, n_terms):
        tE, tJ = tE @ A / n, tJ @ ad / (n + 1)
        E, J = E + tE, J + tJ
    return E, J


def stated_bound(angles, dtype):
    """The bound chapter 1 states: series below the threshold within 2 eps; closed forms
    above it within 4 eps + 2 eps / theta (the t - sin t cancellation), unit-size rho."""
    eps = float(np.finfo(dtype).eps)
    return np.where(angles < lie.TAYLOR_THRESHOLD[np.dtype(dtype).name], 2 * eps, 4 * eps + 2 * eps / angles)


def test_taylor_thresholds_are_the_stated_ones():
    assert lie.TAYLOR_THRESHOLD == {"float32": 0.5, "float64": 0.1}


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_error_within_stated_bound_on_both_sides_of_threshold(dtype, rng):
    """float32 against float64 on the same float32 input, 1e-4 .. 3 rad; float64 against
    the series reference, 1e-4 .. 1 rad (one more eps64 for the reference's own error)."""
    top = 3.0 if dtype == np.float32 else 1.0
    angles = np.geomspace(1e-4, top, 2000)
    xi = gradient_inputs(angles, rng)["xi"]
    thr = lie.TAYLOR_THRESHOLD[np.dtype(dtype).name]
    assert (angles < thr).sum() > 100 and (angles >= thr).sum() > 100  # both sides sampled
    if dtype == np.float32:
        x32 = xi.astype(np.float32)
        errs = [np.abs(f(x32).astype(np.float64) - f(xi)).max(axis=(-1, -2))
                for f in (lie.se3_exp, lie.se3_left_jacobian, lie.se3_inv_left_jacobian)]
        T = lie.se3_exp(xi[angles < 3.1]).astype(np.float32)
        err_log = np.abs(lie.se3_log(T).astype(np.float64) - lie.se3_log(T.astype(np.float64))).max(-1)
        assert (err_log <= stated_bound(angles[angles < 3.1], dtype)).all()
        slack = 0.0
    else:
        E, J = series_reference(xi)
        errs = [np.abs(lie.se3_exp(xi) - E).max(axis=(-1, -2)),
                np.abs(lie.se3_left_jacobian(xi) - J).max(axis=(-1, -2)),
                np.abs(lie.se3_inv_left_jacobian(xi) @ J - np.eye(6)).max(axis=(-1, -2))]
        slack = EPS64
    for err in errs:
        assert (err <= stated_bound(angles, dtype) + slack).all()


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_series_and_closed_form_join_at_threshold(dtype, rng):
    """The last representable angle below the threshold uses the series, the first one
    at it the closed form: the results differ by no more than the stated bound."""
    thr = dtype(lie.TAYLOR_THRESHOLD[np.dtype(dtype).name])
    below, above = np.nextafter(thr, dtype(0)), thr
    direction = np.array([1.0, 0.0, 0.0])  # |phi|^2 = angle^2 exactly: each side stays on its side
    rho = rng.normal(size=3)
    rho /= np.linalg.norm(rho)
    for f in (lie.so3_exp, lie.so3_left_jacobian, lie.so3_inv_left_jacobian,
              lie.se3_exp, lie.se3_left_jacobian, lie.se3_inv_left_jacobian):
        outs = []
        for angle in (below, above):
            phi = (direction * angle).astype(dtype)
            x = phi if f.__name__.startswith("so3") else np.concatenate([rho.astype(dtype), phi])
            outs.append(f(x).astype(np.float64))
        assert np.abs(outs[0] - outs[1]).max() <= 2 * stated_bound(np.array([float(thr)]), dtype)[0], f.__name__


def test_right_jacobian_is_left_jacobian_of_minus_xi(rng):
    """exp((xi + d)^) ~ exp(xi^) exp((J(-xi) d)^) to second order, and J(xi) = Ad(exp(xi^)) J(-xi)."""
    xi = rng.normal(size=6)
    d = rng.normal(size=6)
    T = lie.se3_exp(xi)
    assert np.abs(lie.se3_left_jacobian(xi)
                  - lie.se3_adjoint(T) @ lie.se3_left_jacobian(-xi)).max() <= 1e-12
    errs = [np.abs(lie.se3_log(lie.se3_inv(T) @ lie.se3_exp(xi + h * d))
                   - h * lie.se3_left_jacobian(-xi) @ d).max() for h in (1e-3, 1e-4)]
    assert errs[1] < 0.02 * errs[0]  # second order: a 10x smaller step, a 100x smaller error


def test_exact_half_turn_log_gradient_finite():
    R = torch.tensor(exact_half_turns(), requires_grad=True)
    (grad,) = torch.autograd.grad(lie.so3_log(R).sum(), R)
    assert torch.isfinite(grad).all()


@pytest.mark.slow
@pytest.mark.parametrize("scale", [0.0, 1e-4, 1.0, 2.8])
def test_gradients_match_gradcheck(scale, rng):
    """Autograd through every branch (series, closed form, near-pi log) is correct."""
    xi = rng.normal(size=(3, 6))
    xi[:, 3:] *= scale / np.linalg.norm(xi[:, 3:], axis=1, keepdims=True)
    x = torch.tensor(xi, requires_grad=True)
    for f in (lie.se3_exp, lie.se3_left_jacobian, lie.se3_inv_left_jacobian):
        assert torch.autograd.gradcheck(f, (x,))
    T = lie.se3_exp(x.detach()).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda T: lie.se3_log(T, check=False), (T,))


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("kind", ["scaled", "reflection", "random", "nan", "sheared"])
def test_non_rotation_raises(kind, rng):
    R = lie.so3_exp(np.array([0.1, 0.2, 0.3]))
    bad = {"scaled": 1.001 * R,
           "reflection": R @ np.diag([1.0, 1.0, -1.0]),
           "random": rng.normal(size=(3, 3)),
           "nan": np.full((3, 3), np.nan),
           "sheared": R @ np.array([[1, 1e-3, 0], [0, 1, 0], [0, 0, 1.0]])}[kind]
    with pytest.raises(ValueError, match="not a rotation"):
        lie.so3_log(bad)
    with pytest.raises(ValueError, match="not a rotation"):
        lie.check_rotation(torch.tensor(bad))
    T = np.eye(4)
    T[:3, :3] = bad
    with pytest.raises(ValueError, match="not a rotation"):
        lie.se3_log(T)
    if kind == "reflection":
        with pytest.raises(ValueError, match="reflection"):
            lie.check_rotation(bad)


def test_tolerance_is_stated_and_used():
    R = lie.so3_exp(np.array([0.1, 0.2, 0.3]))
    near = R * (1 + 1e-7)  # like KITTI's 7-digit ground truth
    lie.check_rotation(near)  # within the default 1e-5
    drifted = R * (1 + 2e-5)  # |R^T R - I| = 4e-5: too far for float64, fine for float32
    lie.check_rotation(drifted.astype(np.float32))
    with pytest.raises(ValueError, match="tolerance 1e-05"):
        lie.check_rotation(drifted)
    with pytest.raises(ValueError, match="tolerance 1e-08"):
        lie.check_rotation(near, tol=1e-8)
    assert lie.ROTATION_TOL == {"float32": 1e-4, "float64": 1e-5}


def test_bad_pose_and_bad_shapes_raise():
    T = np.eye(4)
    T[3, 0] = 0.1
    with pytest.raises(ValueError, match="not a pose"):
        lie.se3_log(T)
    with pytest.raises(ValueError, match=r"shape \[\.\.\., 3\]"):
        lie.so3_exp(np.zeros(4))
    with pytest.raises(ValueError, match=r"shape \[\.\.\., 6\]"):
        lie.se3_exp(np.zeros((2, 3)))
    with pytest.raises(TypeError, match="float16"):
        lie.so3_exp(np.zeros(3, dtype=np.float16))


def test_normalize_projects_near_rotations(rng):
    R = lie.so3_exp(rng.normal(size=(10, 3)))
    noisy = R + 1e-3 * rng.normal(size=R.shape)
    with pytest.raises(ValueError):
        lie.check_rotation(noisy)
    fixed = lie.normalize(noisy)
    lie.check_rotation(fixed, tol=1e-12)
    assert np.abs(fixed - R).max() < 5e-3
    assert np.abs(lie.normalize(R) - R).max() <= 1e-12  # a rotation is left alone
    # a matrix whose nearest orthogonal matrix is a reflection still gets a rotation
    flat = R[0] @ np.diag([1.0, 1.0, -1e-3])
    lie.check_rotation(lie.normalize(flat), tol=1e-12)
    assert np.abs(lie.normalize(flat) - R[0]).max() <= 1e-12
    # poses: rotation block projected, translation kept, bottom row repaired
    T = lie.se3_exp(rng.normal(size=(10, 6)))
    noisy_T = T.copy()
    noisy_T[:, :3, :3] = noisy
    noisy_T[:, 3, :3] = 1e-4
    fixed_T = lie.normalize(noisy_T)
    lie.check_pose(fixed_T, tol=1e-12)
    assert np.array_equal(fixed_T[:, :3, 3], T[:, :3, 3])
    assert np.abs(lie.normalize(torch.tensor(noisy)).numpy() - fixed).max() <= 1e-12


@pytest.mark.parametrize("angle", ANGLES)
def test_so3_angle(angle, rng):
    phi = angle * unit_directions(rng)
    R = lie.so3_exp(phi)
    assert np.abs(lie.so3_angle(R) - angle).max() <= 1e-12
    T = lie.se3_exp(SE3.tangent(phi, rng))
    assert np.abs(lie.so3_angle(T) - angle).max() <= 1e-12
    # slightly non-orthonormal input (drifted products): the angle is still right
    drifted = R * (1 + 1e-4)
    assert np.abs(lie.so3_angle(drifted) - angle).max() <= 1e-9
    assert isinstance(lie.so3_angle(torch.tensor(R)), torch.Tensor)


# ----------------------------------------------------------------------------- backends, batching

ALL_TANGENT_FUNCTIONS = {
    3: ["so3_wedge", "so3_exp", "so3_left_jacobian", "so3_inv_left_jacobian"],
    6: ["se3_wedge", "se3_exp", "se3_left_jacobian", "se3_inv_left_jacobian", "se3_curly_wedge"],
}
MATRIX_FUNCTIONS = {3: ["so3_vee", "so3_log", "so3_angle", "normalize"],
                    4: ["se3_vee", "se3_log", "se3_adjoint", "se3_inv", "so3_angle", "normalize"]}


def batch_inputs(rng, lead):
    phi = rng.normal(size=lead + (3,))
    xi = rng.normal(size=lead + (6,))
    return {3: phi, 6: xi, "R": lie.so3_exp(phi), "T": lie.se3_exp(xi)}


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_numpy_and_torch_agree(dtype, rng):
    x = batch_inputs(rng, (4, 5))
    tol = 1e-12 if dtype == np.float64 else 1e-5
    tdtype = torch.float64 if dtype == np.float64 else torch.float32
    cases = [(f, x[n]) for n, fs in ALL_TANGENT_FUNCTIONS.items() for f in fs]
    cases += [(f, x["R"] if n == 3 else x["T"]) for n, fs in MATRIX_FUNCTIONS.items() for f in fs]
    for name, arg in cases:
        a = getattr(lie, name)(arg.astype(dtype))
        b = getattr(lie, name)(torch.tensor(arg.astype(dtype)))
        assert isinstance(a, np.ndarray) and isinstance(b, torch.Tensor), name
        assert a.dtype == dtype and b.dtype == tdtype, name
        assert np.abs(a - b.numpy()).max() <= tol, name


@pytest.mark.parametrize("lead", [(), (7,), (2, 3)])
def test_batching_shapes_and_elementwise(lead, rng):
    x = batch_inputs(rng, lead)
    out_shape = {"so3_wedge": (3, 3), "so3_exp": (3, 3), "so3_left_jacobian": (3, 3),
                 "so3_inv_left_jacobian": (3, 3), "se3_wedge": (4, 4), "se3_exp": (4, 4),
                 "se3_left_jacobian": (6, 6), "se3_inv_left_jacobian": (6, 6),
                 "se3_curly_wedge": (6, 6), "so3_vee": (3,), "so3_log": (3,), "se3_vee": (6,),
                 "se3_log": (6,), "se3_adjoint": (6, 6), "se3_inv": (4, 4)}
    for name, shape in out_shape.items():
        arg = x[3] if name.startswith("so3") and name not in ("so3_vee", "so3_log") else None
        if arg is None:
            arg = {"so3_vee": x["R"], "so3_log": x["R"], "se3_vee": x["T"], "se3_log": x["T"],
                   "se3_adjoint": x["T"], "se3_inv": x["T"]}.get(name, x[6])
        out = getattr(lie, name)(arg)
        assert out.shape == lead + shape, name
        flat_in = arg.reshape((-1,) + arg.shape[len(lead):])
        flat_out = out.reshape((-1,) + shape)
        for i in range(flat_in.shape[0]):  # a batch is the same as a loop
            assert np.abs(getattr(lie, name)(flat_in[i]) - flat_out[i]).max() <= 1e-14, name
    assert lie.so3_angle(x["T"]).shape == lead


def test_integers_and_lists_are_read_as_float64():
    assert lie.so3_exp([0, 0, 1]).dtype == np.float64
    assert lie.se3_exp(torch.zeros(6, dtype=torch.int64)).dtype == torch.float64


def test_mixed_batch_equals_each_element_exactly(rng):
    """numpy skips a branch of the series/closed-form choice that no angle of a batch uses; a batch that
    mixes small and large angles (both branches) gives bit for bit what each element gives alone (one)."""
    scales = np.array([1e-9, 1e-5, 1e-3, 0.3, 2.0, 3.0])
    phi = rng.normal(size=(len(scales), 3))
    phi *= (scales / np.linalg.norm(phi, axis=1))[:, None]
    xi = np.concatenate([rng.normal(size=phi.shape), phi], axis=1)
    for name, fs in ALL_TANGENT_FUNCTIONS.items():
        for f in fs:
            arg = phi if name == 3 else xi
            batch = getattr(lie, f)(arg)
            for i in range(len(arg)):
                assert np.array_equal(getattr(lie, f)(arg[i]), batch[i]), (f, scales[i])
