"""Self-checks of the NumPy reference (tests/reference.py) alone: no regiontrack import.

Equations and section numbers: docs/theory.md.
"""
import math
import os
import sys
import zlib

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import reference as ref  # noqa: E402


def _fd_grad(fun, X, h=1e-6):
    """Central-difference gradient of scalar fun at X (any shape)."""
    G = np.zeros_like(X)
    for idx in np.ndindex(X.shape):
        Xp = X.copy()
        Xp[idx] += h
        Xm = X.copy()
        Xm[idx] -= h
        G[idx] = (fun(Xp) - fun(Xm)) / (2 * h)
    return G


def _fd_jac(fun, X, h=1e-6):
    """Central-difference Jacobian d fun(X)[a] / d X[b] with shape fun.shape + X.shape."""
    f0 = fun(X)
    Jm = np.zeros(f0.shape + X.shape)
    for idx in np.ndindex(X.shape):
        Xp = X.copy()
        Xp[idx] += h
        Xm = X.copy()
        Xm[idx] -= h
        Jm[(Ellipsis,) + idx] = (fun(Xp) - fun(Xm)) / (2 * h)
    return Jm


SHAPE_SETS = {
    "ball": lambda n: [ref.Ball(1.0, center=0.1 * np.arange(1, n + 1))],
    "ellipsoid": lambda n: [ref.Ellipsoid(np.linspace(0.8, 1.4, n))],
    "ring": lambda n: [ref.Ring(0.6, 1.1, center=np.full(n, -0.05))],
    "intersection": lambda n: [ref.Ball(1.2), ref.Halfspace(np.eye(n)[0] + 0.3, 0.2),
                               ref.Ellipsoid(np.linspace(1.0, 1.5, n), center=np.full(n, 0.1))],
}


def _random_points(n, N, rng, spread=1.6):
    return rng.uniform(-spread, spread, size=(N, n))


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("potential", ["logcosh", "quadratic"])
@pytest.mark.parametrize("shapes", list(SHAPE_SETS))
def test_region_gradient_and_hessian(n, potential, shapes):
    rng = np.random.default_rng(zlib.crc32(repr((n, potential, shapes)).encode()))  # stable across runs
    T = _random_points(n, 12, rng)
    sc = ref.make_scenario(T, SHAPE_SETS[shapes](n), potential=potential,
                           k_g=rng.uniform(0.1, 0.5, 12))
    # keep points away from the (non-smooth) boundaries f_l = 0
    fs = np.stack([c[0] for c in ref.constraints(sc.region, T)])
    keep = np.all(np.abs(fs) > 1e-2, axis=0)
    T = T[keep]
    sc = ref.make_scenario(T, sc.region.shapes, potential=potential, k_g=sc.k_g[keep])
    Td = rng.normal(size=T.shape)
    P, xi, HTd, H = ref.region_terms(sc, T, Td, hessian=True)
    Psum = lambda X: ref.region_terms(sc, X)[0].sum()  # noqa: E731 (P_G^i depends on T_i only)
    np.testing.assert_allclose(xi, _fd_grad(Psum, T), rtol=1e-6, atol=1e-8)
    Jfd = _fd_jac(lambda X: ref.region_terms(sc, X)[1], T)  # (N,n,N,n)
    N = T.shape[0]
    Hfd = Jfd[np.arange(N), :, np.arange(N), :]
    np.testing.assert_allclose(H, Hfd, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(HTd, np.einsum("ijk,ik->ij", H, Td), rtol=1e-12, atol=1e-12)
    # symmetry of the Hessian
    np.testing.assert_allclose(H, np.transpose(H, (0, 2, 1)), atol=1e-14)


def test_logcosh_stable_large_f():
    sc = ref.make_scenario(np.array([[1e3, 0.0], [0.0, 0.0]]), [ref.Ball(1.0)])
    P, xi, _, _ = ref.region_terms(sc, sc.positions)
    f = 1e6 - 1.0
    assert np.isfinite(P).all() and np.isfinite(xi).all()
    np.testing.assert_allclose(P[0], 0.2 * (f - math.log(2.0)), rtol=1e-14)
    assert P[1] == 0.0


@pytest.mark.parametrize("n", [2, 3])
def test_collision_gradient_and_jacobian(n):
    k_p, R, r = 0.5, 1.0, 0.2
    N = 10
    off = ~np.eye(N, dtype=bool)
    for seed in range(1000):  # first deterministic draw with well-separated pairs
        rng = np.random.default_rng(seed)
        T = rng.uniform(-0.9, 0.9, size=(N, n))
        dT = T[:, None] - T[None]
        q = np.einsum("ijk,ijk->ij", dT, dT)
        # no collision, and no pair near q = R^2 where g' jumps
        if np.all(q[off] > 1.5 * r * r) and np.all(np.abs(q[off] - R * R) > 1e-3):
            break
    else:
        raise AssertionError("no sample")
    assert np.sum(q[off] < R * R) > 10  # many interacting pairs
    U, rho, _, J = ref.collision_dense(T, k_p, R, r, jacobian=True)
    Ufun = lambda X: ref.collision_dense(X, k_p, R, r)[0]  # noqa: E731
    np.testing.assert_allclose(rho, _fd_grad(Ufun, T), rtol=1e-6, atol=1e-8)
    # d rho_i / d T_j = -J_ij (j != i), d rho_i / d T_i = sum_j J_ij
    Jfd = _fd_jac(lambda X: ref.collision_dense(X, k_p, R, r)[1], T)  # (N,n,N,n)
    Jfd = np.transpose(Jfd, (0, 2, 1, 3))  # (i, j, a, b)
    expect = -J.copy()
    expect[np.arange(N), np.arange(N)] = J.sum(axis=1)
    np.testing.assert_allclose(Jfd, expect, rtol=1e-6, atol=1e-6)
    # J_ij is also the Jacobian of F_ij w.r.t. dT
    i, j = np.argwhere(off & (q < R * R))[0]
    F = lambda d: ref._pair_g(np.array(d @ d), k_p, R, r)[1] * d  # noqa: E731
    np.testing.assert_allclose(J[i, j], _fd_jac(F, dT[i, j].copy()), rtol=1e-6, atol=1e-7)


def test_collision_raises():
    T = np.array([[0.0, 0.0], [0.3, 0.0], [5.0, 5.0]])
    sc = ref.make_scenario(T, [ref.Ball(4.0)])
    args = (T, np.zeros_like(T), np.zeros((3, 2)), np.zeros(3), np.ones(3))
    for mode in ("dense", "kdtree"):
        with pytest.raises(ref.ReferenceCollision):
            ref.evaluate(sc, 0.0, *args, pairs=mode)
    T2 = np.array([[0.0, 0.0], [0.4, 0.0]])  # q == r^2 exactly is a collision too
    sc2 = ref.make_scenario(T2, [ref.Ball(4.0)])
    with pytest.raises(ref.ReferenceCollision):
        ref.evaluate(sc2, 0.0, T2, np.zeros_like(T2), np.zeros((2, 2)), np.zeros(2), np.ones(2))


def _moving_scenario(n, N, rng, potential="logcosh", spacing=0.6, vel_scale=0.3):
    """Scenario with a region that translates, scales and rotates at t in (0, 2)."""
    c0 = np.zeros(n)
    c1 = np.zeros(n)
    c1[:2] = [1.0, -0.5]
    s0 = np.ones(n)
    s1 = np.linspace(1.5, 0.7, n)
    motion = ref.SimpleNamespace(center=ref.keyframes([0.0, 2.0], [c0, c1]),
                                 scale=ref.keyframes([0.0, 2.0], [s0, s1]),
                                 angle=ref.keyframes([-1.0, 2.0], [0.0, 1.2]))
    X = ref.grid((int(round(N ** (1 / n))),) * n, spacing, np.zeros(n))
    X = X + rng.uniform(-0.1, 0.1, size=X.shape)
    V = rng.normal(scale=vel_scale, size=X.shape)
    shapes = [ref.Ball(1.0), ref.Halfspace(np.eye(n)[1], 0.4)]
    Nn = X.shape[0]
    sc = ref.make_scenario(X, shapes, motion, velocities=V, potential=potential, min_distance=0.25,
                           k_g=rng.uniform(0.1, 0.4, Nn), alpha=rng.uniform(0.5, 1.5, Nn),
                           k_s=rng.uniform(0.5, 1.5, Nn), mass=rng.uniform(0.8, 1.2, Nn),
                           damping=rng.uniform(0.3, 0.7, Nn), mass_hat=rng.uniform(0.3, 0.7, Nn),
                           damping_hat=rng.uniform(0.0, 0.2, Nn),
                           beta_hat=rng.uniform(0.0, 0.5, Nn), delta=rng.uniform(0.5, 2.0, Nn))
    return sc


def _state(sc):
    return ref.initial_state(sc)


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("potential", ["logcosh", "quadratic"])
def test_transform_derivatives(n, potential):
    rng = np.random.default_rng(3)
    sc = _moving_scenario(n, 9 if n == 2 else 8, rng, potential)
    motion = sc.region.motion
    t, h = 0.7, 1e-5
    tr = ref.transform(motion, t, n)
    tp, tm = ref.transform(motion, t + h, n), ref.transform(motion, t - h, n)
    np.testing.assert_allclose(tr["A_dot"], (tp["A"] - tm["A"]) / (2 * h), rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(tr["A_ddot"], (tp["A_dot"] - tm["A_dot"]) / (2 * h),
                               rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(tr["A_ddot"], (tp["A"] - 2 * tr["A"] + tm["A"]) / h**2,
                               rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(tr["A_inv"] @ tr["A"], np.eye(n), atol=1e-14)
    np.testing.assert_allclose(tr["x_o_dot"], (tp["x_o"] - tm["x_o"]) / (2 * h), rtol=1e-8)
    # A = S^-1 R^T explicitly
    c, s = math.cos(tr["phi"]), math.sin(tr["phi"])
    R = np.eye(n)
    R[:2, :2] = [[c, -s], [s, c]]
    np.testing.assert_allclose(tr["A"], np.diag(1 / tr["scale"]) @ R.T, atol=1e-15)


def test_keyframe_hold_and_right_continuous_rate():
    kf = ref.keyframes([1.0, 2.0, 4.0], [0.0, 1.0, 0.0])
    assert ref.keyframe_value_rate(kf, 0.0) == (0.0, 0.0)
    for t, expected in ((1.0, (0.0, 1.0)), (2.0, (1.0, -0.5)), (3.0, (0.5, -0.5)), (4.0, (0.0, 0.0)),
                        (9.0, (0.0, 0.0))):
        assert ref.keyframe_value_rate(kf, t) == expected, t
    pm = ref.paper_motion(2)
    for t in (0.0, 3.0, 14.9):
        tr = ref.transform(pm, t, 2)
        np.testing.assert_allclose(tr["x_o"], [t - 4, 0], atol=1e-13)
        np.testing.assert_allclose(tr["scale"], [1 + t / 15, 1 - t / 30], atol=1e-14)
        assert tr["phi"] == 0.0
    tr = ref.transform(pm, 22.5, 2)
    assert abs(tr["phi"] - math.pi / 4) < 1e-14 and abs(tr["phi_dot"] - math.pi / 30) < 1e-14
    tr = ref.transform(ref.paper_motion(3), 40.0, 3)
    np.testing.assert_allclose(tr["scale"], [2, 0.5, 1])
    assert tr["phi"] == math.pi / 2 and tr["phi_dot"] == 0.0


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("potential", ["logcosh", "quadratic"])
def test_xr_ddot_is_time_derivative_of_xr_dot(n, potential):
    rng = np.random.default_rng(11 + n)
    sc = _moving_scenario(n, 16 if n == 2 else 27, rng, potential)
    x, v, th, bh, de = _state(sc)
    t, h = 0.8, 1e-6
    e = ref.evaluate(sc, t, x, v, th, bh, de)
    # move along the closed-loop flow
    ep = ref.evaluate(sc, t + h, x + h * v, v + h * e["v_dot"], th, bh, de)
    em = ref.evaluate(sc, t - h, x - h * v, v - h * e["v_dot"], th, bh, de)
    fd = (ep["xr_dot"] - em["xr_dot"]) / (2 * h)
    np.testing.assert_allclose(e["xr_ddot"], fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())
    fdz = (ep["zeta"] - em["zeta"]) / (2 * h)
    np.testing.assert_allclose(e["zeta_dot"], fdz, rtol=1e-6, atol=1e-6 * np.abs(fdz).max())
    fdT = (ep["T"] - em["T"]) / (2 * h)
    np.testing.assert_allclose(e["T_dot"], fdT, rtol=1e-7, atol=1e-8)
    # the test is non-trivial: collisions and region forces are active
    assert np.abs(e["rho"]).max() > 1e-3 and np.abs(e["xi"]).max() > 1e-3


@pytest.mark.parametrize("n", [2, 3])
def test_sliding_identity_and_controller_algebra(n):
    rng = np.random.default_rng(5)
    sc = _moving_scenario(n, 16 if n == 2 else 27, rng)
    x, v, th, bh, de = _state(sc)
    t = 0.4
    e = ref.evaluate(sc, t, x, v, th, bh, de)
    A = e["transform"]["A"]
    np.testing.assert_allclose(e["s"] @ A.T, e["T_dot"] + e["zeta"], rtol=1e-12, atol=1e-12)
    # controller (3) and adaptation laws spelled out per agent
    N = x.shape[0]
    idx = np.arange(1, N + 1)
    for i in range(N):
        s = e["s"][i]
        Y = np.column_stack([e["xr_ddot"][i], e["xr_dot"][i]])
        ns = np.linalg.norm(s)
        vr = -bh[i] ** 2 * s / (bh[i] * ns + de[i])
        tau = -sc.k_s[i] * s - A.T @ e["zeta"][i] + Y @ th[i] + vr
        np.testing.assert_allclose(e["tau"][i], tau, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(e["theta_hat_dot"][i], -sc.k_theta[i] * Y.T @ s, rtol=1e-12,
                                   atol=1e-14)
        assert np.isclose(e["beta_hat_dot"][i], sc.k_beta[i] * ns, rtol=1e-13)
        assert np.isclose(e["delta_dot"][i], -sc.k_delta[i] * de[i], rtol=1e-13)
        tau_d = sc.disturbance_amplitude[i] * math.sin(sc.disturbance_frequency[i] * idx[i] * t)
        vd = (tau - sc.damping[i] * v[i] - tau_d * np.ones(n)) / sc.mass[i]
        np.testing.assert_allclose(e["v_dot"][i], vd, rtol=1e-12, atol=1e-12)


def test_robust_term_guard():
    X = np.array([[-4.0, 0.0], [0.0, 3.0]])
    sc = ref.make_scenario(X, [ref.Ball(1.0)], ref.paper_motion(2))
    e = ref.evaluate(sc, 1.0, X, np.zeros_like(X), np.zeros((2, 2)), np.zeros(2), np.zeros(2))
    assert np.all(np.isfinite(e["tau"])) and np.all(e["v_robust"] == 0.0)


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("potential", ["logcosh", "quadratic"])
def test_dense_and_kdtree_agree(n, potential):
    rng = np.random.default_rng(21 + n)
    sc = _moving_scenario(n, 64, rng, potential)
    x, v, th, bh, de = _state(sc)
    ed = ref.evaluate(sc, 0.9, x, v, th, bh, de, pairs="dense")
    ek = ref.evaluate(sc, 0.9, x, v, th, bh, de, pairs="kdtree")
    for k in ("zeta", "xr_dot", "xr_ddot", "s", "tau", "v_dot", "theta_hat_dot", "beta_hat_dot",
              "delta_dot", "xi", "rho", "T", "T_dot", "zeta_dot"):
        scale = max(1.0, np.abs(ed[k]).max())
        np.testing.assert_allclose(ek[k], ed[k], rtol=0, atol=1e-12 * scale, err_msg=k)
    assert abs(ek["U"] - ed["U"]) <= 1e-12 * max(1.0, abs(ed["U"]))
    assert np.abs(ed["rho"]).max() > 1e-3


def test_no_pairs_kdtree():
    X = np.array([[0.0, 0.0], [3.0, 0.0]])
    sc = ref.make_scenario(X, [ref.Ball(1.0)])
    st = ref.initial_state(sc)
    ed = ref.evaluate(sc, 0.0, *st, pairs="dense")
    ek = ref.evaluate(sc, 0.0, *st, pairs="kdtree")
    np.testing.assert_array_equal(ek["rho"], 0.0)
    np.testing.assert_allclose(ek["tau"], ed["tau"], atol=1e-15)


def test_rk4_recording_and_times():
    sc = ref.make_scenario(ref.grid((3, 3), 1.5, (-4.0, 0.0)), [ref.Ball(4.0)], ref.paper_motion(2))
    out = ref.rk4(sc, 0.1, 0.01, record_every=3)
    np.testing.assert_array_equal(out["t"], np.array([0, 3, 6, 9, 10]) * 0.01)
    assert out["x"].shape == (5, 9, 2) and out["theta_hat"].shape == (5, 9, 2)
    assert out["beta_hat"].shape == (5, 9) and out["delta"].shape == (5, 9)
    full = ref.rk4(sc, 0.1, 0.01)
    assert full["t"].shape == (11,)
    np.testing.assert_array_equal(full["x"][[0, 3, 6, 9, 10]], out["x"])
    # recorded tau/zeta belong to the recorded state
    e = ref.evaluate(sc, out["t"][-1], out["x"][-1], out["v"][-1], out["theta_hat"][-1],
                     out["beta_hat"][-1], out["delta"][-1])
    np.testing.assert_array_equal(e["tau"], out["tau"][-1])
    np.testing.assert_array_equal(e["zeta"], out["zeta"][-1])
    # delta' = -k_delta delta integrates to 10 exp(-0.5 t) to RK4 accuracy
    np.testing.assert_allclose(full["delta"][:, 0], 10 * np.exp(-0.5 * full["t"]), rtol=1e-10)
    # initial state
    np.testing.assert_array_equal(out["x"][0], sc.positions)
    np.testing.assert_array_equal(out["theta_hat"][0], np.tile([0.5, 0.0], (9, 1)))


def test_seed_grid_layout():
    sc = ref.seed_scenario_2d()
    assert sc.positions.shape == (49, 2)
    np.testing.assert_allclose(sc.positions.mean(axis=0), [-4.0, 0.0], atol=1e-14)
    assert np.isclose(np.abs(sc.positions - [-4, 0]).max(), 4.5)
    sc3 = ref.seed_scenario_3d()
    assert sc3.positions.shape == (125, 3)


@pytest.fixture(scope="module")
def seed_run():
    sc = ref.seed_scenario_2d()
    out = ref.rk4(sc, 5.0, 0.01, record_every=5)
    V = np.array([ref.lyapunov(sc, t, x, v, th, b, d) for t, x, v, th, b, d in
                  zip(out["t"], out["x"], out["v"], out["theta_hat"], out["beta_hat"],
                      out["delta"])])
    return sc, out, V


def test_lyapunov_nonincreasing_seed(seed_run):
    sc, out, V = seed_run
    sel = out["t"] >= 0.5 - 1e-12
    Vs = V[sel]
    dV = np.diff(Vs)
    tol = 1e-8 * max(1.0, np.abs(Vs).max())
    assert dV.max() <= tol, (dV.max(), tol)
    assert Vs[-1] < Vs[0]  # and it actually decreases
    # no knot inside [0, 15): holds from t = 0 too
    assert np.diff(V).max() <= tol


def test_lyapunov_derivative_bound(seed_run):
    """V' <= -sum (k_s + eta)|s|^2 - sum |zeta|^2 (robust term only helps), via finite difference."""
    sc, out, V = seed_run
    t = out["t"]
    for k in range(2, len(t) - 1, 17):
        e = ref.evaluate(sc, t[k], out["x"][k], out["v"][k], out["theta_hat"][k],
                         out["beta_hat"][k], out["delta"][k])
        bound = -np.sum((sc.k_s + sc.damping) * np.sum(e["s"] ** 2, axis=1)) \
            - np.sum(e["zeta"] ** 2)
        dVdt = (V[k + 1] - V[k - 1]) / (t[k + 1] - t[k - 1])
        assert dVdt <= bound + 1e-3 * abs(bound) + 1e-6, (t[k], dVdt, bound)


def test_lyapunov_logcosh_stable():
    X = np.array([[500.0, 0.0]])
    sc = ref.make_scenario(X, [ref.Ball(1.0)])
    V = ref.lyapunov(sc, 0.0, *ref.initial_state(sc))
    assert np.isfinite(V)


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("potential", ["logcosh", "quadratic"])
def test_lyapunov_derivative_identity(n, potential):
    """Pointwise along the flow: V' = -sum (k_s+eta)|s|^2 - sum |zeta|^2
    + sum [s.(v_robust - tau_d) + (beta_hat - beta)|s| - delta]   (exact, from the proof)."""
    rng = np.random.default_rng(31 + n)
    sc = _moving_scenario(n, 16 if n == 2 else 27, rng, potential, spacing=0.95, vel_scale=0.1)
    y = ref.initial_state(sc)
    t, h = 0.6, 1e-6
    e = ref.evaluate(sc, t, *y)
    yd = (y[1], e["v_dot"], e["theta_hat_dot"], e["beta_hat_dot"], e["delta_dot"])
    Vp = ref.lyapunov(sc, t + h, *[a + h * b for a, b in zip(y, yd)])
    Vm = ref.lyapunov(sc, t - h, *[a - h * b for a, b in zip(y, yd)])
    fd = (Vp - Vm) / (2 * h)
    s, ns = e["s"], np.linalg.norm(e["s"], axis=1)
    beta = np.abs(sc.disturbance_amplitude) * math.sqrt(n)
    exact = -np.sum((sc.k_s + sc.damping) * ns**2) - np.sum(e["zeta"] ** 2) \
        + np.sum(np.einsum("ij,ij->i", s, e["v_robust"] - e["tau_d"]) + (y[3] - beta) * ns - y[4])
    assert abs(fd - exact) <= 1e-6 * max(1.0, abs(exact)), (fd, exact)
    assert np.abs(e["rho"]).max() > 1e-2 and np.abs(e["xi"]).max() > 1e-2


def test_rk4_fourth_order_on_smooth_flow():
    """Away from the non-smooth sets (f_l = 0, q = R^2, keyframe knots) RK4 converges at order 4."""
    X = ref.grid((3, 3), 2.0, (0.0, 0.0)) + np.array([4.0, 1.0])
    sc = ref.make_scenario(X, [ref.Ball(1.0)], ref.paper_motion(2), k_g=0.05)
    ends = []
    for dt in (0.05, 0.025, 0.0125):
        o = ref.rk4(sc, 1.0, dt, record_every=10**6)
        ends.append(o["x"][-1])
        e = ref.evaluate(sc, 1.0, o["x"][-1], o["v"][-1], o["theta_hat"][-1], o["beta_hat"][-1],
                         o["delta"][-1])
        assert np.sum(e["T"] ** 2, axis=1).min() > 1.0 + 1.0  # stayed strictly outside (f > 0)
        assert np.all(e["rho"] == 0.0)
    e1 = np.abs(ends[0] - ends[1]).max()
    e2 = np.abs(ends[1] - ends[2]).max()
    assert 10.0 < e1 / e2 < 24.0, (e1, e2)


# ----------------------------------------------------------------------------------------------
# Robustness modifications (docs/theory.md sections 8 and 10) and the sampled-data loop (section 13)
# ----------------------------------------------------------------------------------------------

def _robust_scenario(n, rng, potential="logcosh", **overrides):
    """A moving-region scenario with per-agent sigma_theta, sigma_beta and delta_min."""
    sc = _moving_scenario(n, 16 if n == 2 else 27, rng, potential, spacing=0.95, vel_scale=0.1)
    N = sc.positions.shape[0]
    gains = dict(sigma_theta=rng.uniform(0.2, 2.0, N), sigma_beta=rng.uniform(0.2, 2.0, N),
                 delta_min=rng.uniform(0.01, 0.3, N), **overrides)
    for name, value in gains.items():
        setattr(sc, name, np.array(np.broadcast_to(np.asarray(value, float), (N,))))
    return sc


def _perturbed_state(sc, rng):
    """The initial state with estimates away from their initial values (so the leakage acts)."""
    x, v, th, bh, de = ref.initial_state(sc)
    N = x.shape[0]
    return x, v, th + rng.normal(0.0, 0.3, th.shape), bh + rng.uniform(0.0, 0.5, N), de


@pytest.mark.parametrize("n", [2, 3])
def test_modified_adaptation_laws_spelled_out(n):
    """theta_hat' = -k_theta (Y^T s + sigma_theta (theta_hat - theta_hat(0))), beta_hat' = k_beta (|s| -
    sigma_beta beta_hat), delta' = -k_delta (delta - delta_min), per agent; the controller itself unchanged."""
    rng = np.random.default_rng(41 + n)
    sc = _robust_scenario(n, rng)
    state = _perturbed_state(sc, rng)
    x, v, th, bh, de = state
    e = ref.evaluate(sc, 0.5, *state)
    th0 = np.column_stack([sc.mass_hat, sc.damping_hat])
    for i in range(x.shape[0]):
        s = e["s"][i]
        Y = np.column_stack([e["xr_ddot"][i], e["xr_dot"][i]])
        expected = -sc.k_theta[i] * (Y.T @ s + sc.sigma_theta[i] * (th[i] - th0[i]))
        np.testing.assert_allclose(e["theta_hat_dot"][i], expected, rtol=1e-12, atol=1e-14)
        assert np.isclose(e["beta_hat_dot"][i], sc.k_beta[i] * (np.linalg.norm(s) - sc.sigma_beta[i] * bh[i]),
                          rtol=1e-12, atol=1e-15)
        assert np.isclose(e["delta_dot"][i], -sc.k_delta[i] * (de[i] - sc.delta_min[i]), rtol=1e-13)
    # The leakage acts (the test is not trivially the seed's law), and nothing but the three rates changes.
    seed = ref.evaluate(_moving_scenario(n, 16 if n == 2 else 27, np.random.default_rng(41 + n), spacing=0.95,
                                         vel_scale=0.1), 0.5, *state)
    assert np.abs(e["theta_hat_dot"] - seed["theta_hat_dot"]).max() > 1e-3
    assert np.abs(e["beta_hat_dot"] - seed["beta_hat_dot"]).min() > 1e-4
    for key in ("zeta", "xr_dot", "xr_ddot", "s", "tau", "v_dot", "zeta_dot", "T", "T_dot"):
        np.testing.assert_array_equal(e[key], seed[key], err_msg=key)


def test_seed_law_is_the_default():
    """A scenario without the three gains (as one from before them) and one with them all 0 give the seed's law
    bit for bit: theta_hat' = -k_theta Y^T s, beta_hat' = k_beta |s|, delta' = -k_delta delta."""
    rng = np.random.default_rng(47)
    sc = _moving_scenario(2, 16, rng)
    state = _perturbed_state(sc, rng)
    with_zeros = ref.evaluate(sc, 0.3, *state)
    for name in ref.ROBUSTNESS_GAINS:
        assert np.all(getattr(sc, name) == 0.0)
        delattr(sc, name)
    without = ref.evaluate(sc, 0.3, *state)
    for key, value in with_zeros.items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(without[key], value, err_msg=key)
    Ys = np.einsum("ijk,ij->ik", without["Y"], without["s"])
    np.testing.assert_array_equal(without["theta_hat_dot"], -sc.k_theta[:, None] * Ys)
    np.testing.assert_array_equal(without["beta_hat_dot"], sc.k_beta * np.linalg.norm(without["s"], axis=1))
    np.testing.assert_array_equal(without["delta_dot"], -sc.k_delta * state[4])


@pytest.mark.parametrize("n", [2, 3])
def test_leakage_closed_forms_on_the_sliding_surface(n):
    """With s = 0 the estimates only leak: theta_hat' = -k_theta sigma_theta (theta_hat - theta_hat(0)),
    beta_hat' = -k_beta sigma_beta beta_hat; and delta' vanishes at delta = delta_min."""
    rng = np.random.default_rng(53 + n)
    sc = _robust_scenario(n, rng)
    x, v, th, bh, _ = _perturbed_state(sc, rng)
    delta = sc.delta_min.copy()
    # xr' = x_o' - A^-1 (A' dx + zeta) does not depend on the velocity, so v = xr' puts every agent on s = 0.
    first = ref.evaluate(sc, 0.7, x, v, th, bh, delta)
    on_surface = ref.evaluate(sc, 0.7, x, first["xr_dot"], th, bh, delta)
    np.testing.assert_array_equal(on_surface["xr_dot"], first["xr_dot"])
    assert np.abs(on_surface["s"]).max() <= 1e-14 * max(1.0, np.abs(first["xr_dot"]).max())
    th0 = np.column_stack([sc.mass_hat, sc.damping_hat])
    scale = np.abs(on_surface["Y"]).max()  # Y^T s is a rounding error of this size times |s|
    np.testing.assert_allclose(on_surface["theta_hat_dot"], -(sc.k_theta * sc.sigma_theta)[:, None] * (th - th0),
                               rtol=1e-12, atol=1e-13 * scale)
    np.testing.assert_allclose(on_surface["beta_hat_dot"], -sc.k_beta * sc.sigma_beta * bh, rtol=1e-12,
                               atol=1e-14)
    np.testing.assert_array_equal(on_surface["delta_dot"], 0.0)
    assert np.abs(on_surface["theta_hat_dot"]).min() > 1e-4  # the leakage is really there


def _flow_derivative(sc, t, y, h=1e-6):
    """dV/dt along the closed-loop flow at (t, y), by a central difference."""
    e = ref.evaluate(sc, t, *y)
    rate = (y[1], e["v_dot"], e["theta_hat_dot"], e["beta_hat_dot"], e["delta_dot"])
    Vp = ref.lyapunov(sc, t + h, *[a + h * b for a, b in zip(y, rate)])
    Vm = ref.lyapunov(sc, t - h, *[a - h * b for a, b in zip(y, rate)])
    return (Vp - Vm) / (2 * h), e


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("potential", ["logcosh", "quadratic"])
def test_lyapunov_derivative_identity_with_modifications(n, potential):
    """V' = [the seed's identity] - sum sigma_theta theta_tilde.(theta_hat - theta_hat(0))
    - sum sigma_beta beta_tilde beta_hat + sum delta_min   (section 10.1, exact)."""
    rng = np.random.default_rng(59 + n)
    sc = _robust_scenario(n, rng, potential)
    y = _perturbed_state(sc, rng)
    x, v, th, bh, de = y
    fd, e = _flow_derivative(sc, 0.6, y)
    s, ns = e["s"], np.linalg.norm(e["s"], axis=1)
    theta = np.column_stack([sc.mass, sc.damping])
    th0 = np.column_stack([sc.mass_hat, sc.damping_hat])
    beta = np.abs(sc.disturbance_amplitude) * math.sqrt(n)
    seed_part = -np.sum((sc.k_s + sc.damping) * ns**2) - np.sum(e["zeta"] ** 2) \
        + np.sum(np.einsum("ij,ij->i", s, e["v_robust"] - e["tau_d"]) + (bh - beta) * ns - de)
    leak = -np.sum(sc.sigma_theta * np.einsum("ij,ij->i", th - theta, th - th0)) \
        - np.sum(sc.sigma_beta * (bh - beta) * bh) + np.sum(sc.delta_min)
    exact = seed_part + leak
    tol = 1e-6 * max(1.0, abs(exact))
    assert abs(fd - exact) <= tol, (fd, exact)
    assert abs(fd - seed_part) > 100 * tol  # the seed's identity alone would not pass: the new terms matter


@pytest.mark.parametrize("n", [2, 3])
def test_dissipation_inequality_with_explicit_constants(n):
    """V' <= -sum[(k_s + eta)|s|^2 + |zeta|^2 + sigma_theta/2 |theta_tilde|^2 + sigma_beta/2 beta_tilde^2] + epsilon
    <= -c V_e - sum |zeta|^2 + epsilon, at many states (beta_hat >= 0, delta > 0)."""
    rng = np.random.default_rng(61 + n)
    for trial in range(6):
        sc = _robust_scenario(n, rng, "logcosh" if trial % 2 else "quadratic")
        y = list(_perturbed_state(sc, rng))
        y[4] = rng.uniform(1e-3, 2.0, y[4].shape)  # any delta > 0: below, at or above delta_min
        fd, e = _flow_derivative(sc, rng.uniform(0.0, 1.8), y)
        theta = np.column_stack([sc.mass, sc.damping])
        beta = np.abs(sc.disturbance_amplitude) * math.sqrt(n)
        ns2 = np.sum(e["s"] ** 2, axis=1)
        zeta2 = float(np.sum(e["zeta"] ** 2))
        dissipation = np.sum((sc.k_s + sc.damping) * ns2) + zeta2 \
            + np.sum(0.5 * sc.sigma_theta * np.sum((y[2] - theta) ** 2, axis=1)) \
            + np.sum(0.5 * sc.sigma_beta * (y[3] - beta) ** 2)
        constants = ref.robustness_constants(sc, n)
        tol = 1e-6 * max(1.0, abs(fd))
        assert fd <= -dissipation + constants["epsilon"] + tol, (trial, fd, -dissipation + constants["epsilon"])
        parts = ref.lyapunov_split(sc, 0.0, *y)
        assert dissipation >= constants["c"] * parts["error"] + zeta2 - 1e-12 * dissipation
        assert constants["c"] > 0 and constants["epsilon"] > 0


def test_robustness_constants_closed_form():
    X = np.array([[0.0, 0.0], [2.0, 0.0]])
    sc = ref.make_scenario(X, [ref.Ball(4.0)], k_s=[1.0, 2.0], mass=[1.0, 4.0], damping=[0.5, 0.0],
                           k_theta=[0.1, 0.2], k_beta=[0.1, 0.3], sigma_theta=[2.0, 3.0], sigma_beta=[4.0, 1.0],
                           delta_min=[0.01, 0.02], mass_hat=[0.5, 1.0], damping_hat=[0.0, 0.5],
                           disturbance_amplitude=[0.1, -0.2])
    got = ref.robustness_constants(sc, 2)
    # c = min(2*1.5/1, 2*0.1, 4*0.1; 2*2/4, 3*0.2, 1*0.3) = 0.2
    assert got["c"] == pytest.approx(0.2, rel=1e-15)
    # |theta - theta_hat(0)|^2 = 0.25 + 0.25 and 9 + 0.25; beta^2 = 0.02 and 0.08
    expected = (1.0 * 0.5 + 2.0 * 0.02 + 0.01) + (1.5 * 9.25 + 0.5 * 0.08 + 0.02)
    assert got["epsilon"] == pytest.approx(expected, rel=1e-14)
    assert ref.robustness_constants(ref.make_scenario(X, [ref.Ball(4.0)]), 2) == {"c": 0.0, "epsilon": 0.0}


def test_pair_distance_bound_inverts_the_pair_potential():
    k_p, R, r = 0.5, 1.0, 0.4
    previous = R * R
    for V in (1e-3, 0.1, 1.0, 61.0, 5e4):
        q = ref.pair_distance_squared_bound(V, k_p, R, r)
        assert r * r < q < previous  # a larger energy allows a closer pair, never a collision
        U = ref._pair_g(np.array(q), k_p, R, r)[0]
        assert U == pytest.approx(V, rel=1e-10)
        previous = q


def test_step_count_rounds_ties_away_from_zero():
    assert [ref.step_count(t, 1.0) for t in (0.5, 1.5, 2.5, 3.5, 0.49999999999999994)] == [1, 2, 3, 4, 0]
    assert ref.step_count(40.0, 0.01) == 4000 and ref.step_count(0.1, 0.01) == 10
    assert ref.step_count(0.0, 0.01) == 0 and ref.step_count(0.004, 0.01) == 0
    assert math.floor(0.49999999999999994 + 0.5) == 1  # why it is not floor(x + 1/2)


def test_rk4_delta_follows_the_rk4_factor_to_its_floor():
    """delta' = -k_delta (delta - delta_min) is linear: each RK4 step multiplies delta - delta_min by
    1 - z + z^2/2 - z^3/6 + z^4/24, z = k_delta dt (section 11)."""
    sc = ref.make_scenario(ref.grid((2, 2), 1.5, (-4.0, 0.0)), [ref.Ball(4.0)], ref.paper_motion(2),
                           delta_min=[0.0, 0.05, 0.5, 12.0], k_delta=[0.5, 0.5, 2.0, 1.0], sigma_beta=0.5,
                           sigma_theta=1.0)
    dt = 0.05
    out = ref.rk4(sc, 4.0, dt)
    z = sc.k_delta * dt
    factor = 1 - z + z**2 / 2 - z**3 / 6 + z**4 / 24
    k = np.arange(len(out["t"]))[:, None]
    expected = sc.delta_min + (10.0 - sc.delta_min) * factor**k
    np.testing.assert_allclose(out["delta"], expected, rtol=1e-13)
    # against the exact decay: |R^k - e^{-kz}| <= k |R - e^{-z}| <= k z^5/120 (both factors in (0, 1))
    exact = sc.delta_min + (10.0 - sc.delta_min) * np.exp(-sc.k_delta * out["t"][:, None])
    bound = np.abs(10.0 - sc.delta_min) * k * z**5 / 120 + 1e-14
    assert np.all(np.abs(out["delta"] - exact) <= bound)
    assert np.all(out["delta"][1:, 3] > 10.0) and np.all(out["delta"][:, 2] > 0.5)  # from below and from above


def test_estimate_update_is_euler_with_exact_delta_decay():
    rng = np.random.default_rng(67)
    sc = _robust_scenario(2, rng)
    x, v, th, bh, de = _perturbed_state(sc, rng)
    e = ref.evaluate(sc, 0.2, x, v, th, bh, de)
    h = 0.05
    th1, bh1, de1 = ref.estimate_update(sc, h, th, bh, de, e)
    np.testing.assert_array_equal(th1, th + h * e["theta_hat_dot"])
    np.testing.assert_array_equal(bh1, bh + h * e["beta_hat_dot"])
    # delta after k periods is the closed form delta_min + (delta_0 - delta_min) exp(-k_delta k h), whatever
    # the state: the rule composes like the exact flow; and delta_min is its fixed point.
    d = de
    for _ in range(40):
        d = ref.estimate_update(sc, h, th, bh, d, e)[2]
    np.testing.assert_allclose(d, sc.delta_min + (de - sc.delta_min) * np.exp(-sc.k_delta * 40 * h), rtol=1e-12)
    np.testing.assert_array_equal(ref.estimate_update(sc, h, th, bh, sc.delta_min, e)[2], sc.delta_min)


def test_sampled_loop_holds_its_input_and_tends_to_the_continuous_loop():
    """Zero-order hold between ticks, estimates constant between ticks, and the sampled loop approaches the
    continuous one at first order in the control period (section 13)."""
    sc = ref.make_scenario(ref.grid((3, 3), 1.5, (-4.0, 0.0)), [ref.Ball(4.0)], ref.paper_motion(2),
                           sigma_theta=0.5, sigma_beta=0.5, delta_min=0.1)
    dt, t_end = 0.0025, 1.0
    sampled = ref.sampled_rk4(sc, t_end, dt, control_period=4 * dt)
    assert sampled["t"].shape == (401,)
    for key in ("tau", "theta_hat", "beta_hat", "delta"):
        held = sampled[key][:-1].reshape((100, 4) + sampled[key].shape[1:])
        np.testing.assert_array_equal(held, np.broadcast_to(held[:, :1], held.shape), err_msg=key)
        assert np.abs(np.diff(held[:, 0], axis=0)).max() > 0  # and it does change at the ticks
    # at every tick the command is the law at the state of that tick
    for k in (0, 40, 400):
        e = ref.evaluate(sc, sampled["t"][k], sampled["x"][k], sampled["v"][k], sampled["theta_hat"][k],
                         sampled["beta_hat"][k], sampled["delta"][k])
        np.testing.assert_array_equal(sampled["tau"][k], e["tau"])
    continuous = ref.rk4(sc, t_end, dt)
    errors = [np.abs(ref.sampled_rk4(sc, t_end, dt, control_period=m * dt)["x"][-1] - continuous["x"][-1]).max()
              for m in (16, 8, 4)]
    assert 1.6 < errors[0] / errors[1] < 2.5 and 1.6 < errors[1] / errors[2] < 2.5, errors
    with pytest.raises(ValueError, match="control_period"):
        ref.sampled_rk4(sc, t_end, dt, control_period=2.5 * dt)


def test_integrated_dissipation_inequality_on_a_run():
    """V(t) + integral of (c V_e + sum |zeta|^2) <= V(0) + epsilon t on a knot-free run (section 10.3 (c))."""
    X = ref.grid((3, 3), 0.9, (0.0, 0.0)) + np.array([3.5, 0.0])
    sc = ref.make_scenario(X, [ref.Ball(2.0)], sigma_theta=1.0, sigma_beta=1.0, delta_min=0.05, delta=1.0,
                           beta_hat=0.3)
    dt, t_end = 0.01, 5.0
    out = ref.rk4(sc, t_end, dt)
    constants = ref.robustness_constants(sc, 2)
    V, rate = [], []
    for k in range(len(out["t"])):
        state = (out["x"][k], out["v"][k], out["theta_hat"][k], out["beta_hat"][k], out["delta"][k])
        parts = ref.lyapunov_split(sc, out["t"][k], *state)
        V.append(parts["error"] + parts["potential"] + parts["delta"])
        rate.append(constants["c"] * parts["error"] + float(np.sum(out["zeta"][k] ** 2)))
    V, rate = np.array(V), np.array(rate)
    integral = np.concatenate([[0.0], np.cumsum(0.5 * dt * (rate[1:] + rate[:-1]))])
    slack = V[0] + constants["epsilon"] * out["t"] - (V + integral)
    assert slack.min() >= -1e-6 * V[0], slack.min()
    assert V[-1] < 0.5 * V[0]  # the run does something: the swarm is pulled in


# ----------------------------------------------------------------------------------------------
# Cubic keyframes and rotation vectors (docs/motion.md)
# ----------------------------------------------------------------------------------------------

def _tilting_motion(interpolation="cubic"):
    """Every part cubic (or linear), turning by rotation vectors about a changing axis."""
    times = [0.0, 0.8, 1.6, 3.0]
    return ref.SimpleNamespace(
        center=ref.keyframes(times, [[0.0, 0.0, 0.0], [0.5, -0.3, 0.2], [1.0, 0.4, -0.1], [1.2, 0.0, 0.3]],
                             interpolation),
        scale=ref.keyframes(times, [[1.0, 1.0, 1.0], [1.3, 0.8, 1.1], [1.1, 0.9, 1.2], [1.0, 1.0, 1.0]],
                            interpolation),
        angle=None,
        rotation=ref.keyframes(times, [[0.0, 0.0, 0.0], [0.4, -0.3, 0.2], [1.5, 0.6, -0.9], [0.2, 2.0, 0.5]],
                               interpolation))


def test_cubic_keyframe_derivatives_are_time_derivatives_and_hold_outside():
    kf = ref.keyframes([0.0, 1.0, 2.5, 3.0], [[0.0, 1.0], [2.0, -1.0], [1.0, 0.5], [0.5, 0.0]], "cubic")
    h = 1e-6
    for t in (0.3, 1.7, 2.9):
        v, r, a = ref.keyframe_derivatives(kf, t)
        vp, rp, _ = ref.keyframe_derivatives(kf, t + h)
        vm, rm, _ = ref.keyframe_derivatives(kf, t - h)
        np.testing.assert_allclose(r, (vp - vm) / (2 * h), atol=1e-8)
        np.testing.assert_allclose(a, (rp - rm) / (2 * h), atol=1e-7)
    # interpolates, natural ends, held outside with zero rates; continuous second derivative at a knot
    np.testing.assert_allclose(ref.keyframe_derivatives(kf, 1.0)[0], [2.0, -1.0], atol=1e-14)
    assert np.abs(ref.keyframe_derivatives(kf, 0.0)[2]).max() < 1e-14
    for t, row in ((-1.0, 0), (3.0, 3), (7.0, 3)):
        v, r, a = ref.keyframe_derivatives(kf, t)
        np.testing.assert_array_equal(v, kf.values[row])
        assert np.all(r == 0.0) and np.all(a == 0.0)
    below, above = ref.keyframe_derivatives(kf, 1.0 - 1e-9), ref.keyframe_derivatives(kf, 1.0 + 1e-9)
    np.testing.assert_allclose(below[2], above[2], atol=1e-7)
    # linear keyframes: the old value and rate, second derivative 0
    lin = ref.keyframes([1.0, 2.0], [0.0, 4.0])
    assert ref.keyframe_derivatives(lin, 1.5)[:2] == ref.keyframe_value_rate(lin, 1.5)
    assert ref.keyframe_derivatives(lin, 1.5)[2] == 0.0


def test_rotation_and_derivs_are_rodrigues_and_time_derivatives():
    r0, r1, r2 = np.array([0.7, -0.4, 1.1]), np.array([0.3, 0.5, -0.2]), np.array([-0.4, 0.2, 0.6])
    path = lambda t: ref.rotation_and_derivs(r0 + r1 * t + r2 * t * t, r1 + 2 * r2 * t, 2 * r2)  # noqa: E731
    R, R_d, R_dd = path(0.0)
    theta = np.linalg.norm(r0)
    K = ref._cross(r0 / theta)
    np.testing.assert_allclose(R, np.eye(3) + math.sin(theta) * K + (1 - math.cos(theta)) * K @ K, atol=1e-15)
    h = 1e-5
    np.testing.assert_allclose(R_d, (path(h)[0] - path(-h)[0]) / (2 * h), atol=1e-9)
    np.testing.assert_allclose(R_dd, (path(h)[1] - path(-h)[1]) / (2 * h), atol=1e-9)
    # R' = [omega]x R with the spatial angular velocity omega: R' R^T is skew-symmetric
    W = R_d @ R.T
    np.testing.assert_allclose(W, -W.T, atol=1e-15)
    # at r = 0: R' = [r']x and R'' = [r'']x + [r']x^2
    _, Z_d, Z_dd = ref.rotation_and_derivs(np.zeros(3), r1, r2)
    np.testing.assert_allclose(Z_d, ref._cross(r1), atol=1e-16)
    np.testing.assert_allclose(Z_dd, ref._cross(r2) + ref._cross(r1) @ ref._cross(r1), atol=1e-16)


@pytest.mark.parametrize("interpolation", ["linear", "cubic"])
def test_transform_derivatives_with_a_rotation_vector(interpolation):
    motion = _tilting_motion(interpolation)
    h = 1e-5
    for t in (0.5, 1.1, 2.2):
        tr, tp, tm = (ref.transform(motion, t + dt, 3) for dt in (0.0, h, -h))
        np.testing.assert_allclose(tr["A_dot"], (tp["A"] - tm["A"]) / (2 * h), atol=1e-8)
        np.testing.assert_allclose(tr["A_ddot"], (tp["A_dot"] - tm["A_dot"]) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(tr["x_o_ddot"], (tp["x_o_dot"] - tm["x_o_dot"]) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(tr["A_inv"] @ tr["A"], np.eye(3), atol=1e-14)


def test_xr_ddot_is_time_derivative_of_xr_dot_with_cubic_keyframes_and_a_rotation_vector():
    rng = np.random.default_rng(29)
    sc = _moving_scenario(3, 27, rng)
    sc.region.motion = _tilting_motion()
    x, v, th, bh, de = _state(sc)
    t, h = 1.2, 1e-6
    e = ref.evaluate(sc, t, x, v, th, bh, de)
    ep = ref.evaluate(sc, t + h, x + h * v, v + h * e["v_dot"], th, bh, de)
    em = ref.evaluate(sc, t - h, x - h * v, v - h * e["v_dot"], th, bh, de)
    fd = (ep["xr_dot"] - em["xr_dot"]) / (2 * h)
    np.testing.assert_allclose(e["xr_ddot"], fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())
    assert np.abs(e["transform"]["x_o_ddot"]).max() > 0.1  # x_o'' is in it
