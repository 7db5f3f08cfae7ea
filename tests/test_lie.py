"""Tests of dpclite.lie (issue 2, section 2): one template run over SO(3) and SE(3).

Every numerical requirement of the issue is a test here: round trips and J J^-1 = I to
1e-12 in float64 at the awkward angles, left Jacobians against central finite
differences, float32 against float64 (listed angles and a dense sweep), finite values and
gradients at 0 and pi, so3_log near pi, bad input, numpy/torch agreement, batching.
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
    log(exp(h e_k) exp(xi)) (-> J^-1), column by column."""
    steps = h * np.eye(G.dim)
    X_inv = G.inv(G.exp(xi))
    X = G.exp(xi)
    J = np.stack([(G.log(G.exp(xi + s) @ X_inv) - G.log(G.exp(xi - s) @ X_inv)) / (2 * h)
                  for s in steps], axis=-1)
    J_inv = np.stack([(G.log(G.exp(s) @ X) - G.log(G.exp(-s) @ X)) / (2 * h)
                      for s in steps], axis=-1)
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


def rotation_at(angle, axis, dtype):
    return lie.so3_exp(torch.tensor(angle * axis, dtype=torch.float64)).to(dtype)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("angle", [0.0, PI - 1e-7, PI])
def test_values_and_gradients_finite_at_zero_and_pi(dtype, angle):
    for axis in AXES:
        phi = torch.tensor(angle * axis, dtype=dtype, requires_grad=True)
        xi = torch.cat([torch.tensor([0.3, -0.2, 0.5], dtype=dtype), phi])
        outputs = [lie.so3_exp(phi), lie.so3_left_jacobian(phi), lie.so3_inv_left_jacobian(phi),
                   lie.se3_exp(xi), lie.se3_left_jacobian(xi), lie.se3_inv_left_jacobian(xi)]
        for out in outputs:
            assert torch.isfinite(out).all()
            weights = torch.linspace(-1, 1, out.numel(), dtype=dtype).reshape(out.shape)
            (grad,) = torch.autograd.grad((out * weights).sum(), phi)
            assert torch.isfinite(grad).all()
        R = rotation_at(angle, axis, dtype).requires_grad_(True)
        out = lie.so3_log(R)
        assert torch.isfinite(out).all()
        (grad,) = torch.autograd.grad((out * torch.tensor([1.0, 2.0, 3.0], dtype=dtype)).sum(), R)
        assert torch.isfinite(grad).all()
        T = lie.se3_exp(xi.detach()).requires_grad_(True)
        out = lie.se3_log(T)
        (grad,) = torch.autograd.grad((out * torch.arange(6, dtype=dtype)).sum(), T)
        assert torch.isfinite(grad).all()


def weighted_gradient(f, x64, dtype):
    x = torch.tensor(x64, dtype=dtype, requires_grad=True)
    out = f(x)
    weights = torch.linspace(-1, 1, out[0].numel(), dtype=dtype).reshape(out.shape[1:])
    (grad,) = torch.autograd.grad((out * weights).sum(), x)
    return grad.double().numpy()


def test_float32_gradients_match_float64(rng):
    """Training runs in float32: its gradients (through the series and the closed forms)
    stay within 1e-5 of float64 on the listed angles and the dense sweep."""
    angles = np.concatenate([ANGLES, np.geomspace(1e-4, 0.5, 300)])
    d = rng.normal(size=(angles.size, 3))
    xi = SE3.tangent(angles[:, None] * d / np.linalg.norm(d, axis=1, keepdims=True), rng)
    for f in (lie.se3_exp, lie.se3_left_jacobian, lie.se3_inv_left_jacobian,
              lambda x: lie.so3_exp(x[..., 3:])):
        err = np.abs(weighted_gradient(f, xi, torch.float32) - weighted_gradient(f, xi, torch.float64))
        assert np.isfinite(err).all() and err.max() <= 1e-5
    below_pi = angles < 3.1  # at pi the log jumps between phi and -phi: no gradient to compare
    T = lie.se3_exp(xi[below_pi])
    err = np.abs(weighted_gradient(lie.se3_log, T, torch.float32)
                 - weighted_gradient(lie.se3_log, T, torch.float64))
    assert err.max() <= 1e-5


def test_exact_half_turn_log_gradient_finite():
    R = torch.tensor(exact_half_turns(), requires_grad=True)
    (grad,) = torch.autograd.grad(lie.so3_log(R).sum(), R)
    assert torch.isfinite(grad).all()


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
