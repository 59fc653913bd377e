"""Independent plain-NumPy reference implementation of the closed loop in docs/theory.md.

Written from docs/theory.md and docs/motion.md only (no dependency on the ``regiontrack`` package); cubic
keyframes and rotation vectors come from scipy (``CubicSpline``, ``Rotation``, ``expm``), not from the
closed forms the core uses. Every per-agent term is
vectorised over agents; pair terms are vectorised either densely (all N^2 pairs) or sparsely
(``scipy.spatial.cKDTree.query_pairs`` + ``np.bincount`` scatter).

Row convention: positions are stored as (N, n) arrays, so a matrix-vector product ``A @ x_i`` for
all agents is written ``X @ A.T``.

Scenarios are duck-typed: the builders below, or a ``regiontrack.Scenario``. The robustness gains
``sigma_theta``, ``sigma_beta`` and ``delta_min`` (docs/theory.md section 8) are read when present and
are 0 (the seed's law) otherwise. A scenario's ``plant`` (docs/theory.md section 19) is read from its
attributes (kind, per_axis, drag, gravity, hills); without one it is Appendix C's M x'' + eta x'. The
plants are written here as dense matrices M(x), C(x, x'), D(x') and g(x) and a dense regressor
Y (N, n, p), with x'' = M^-1 (tau - C x' - D x' - g - tau_d) solved by ``np.linalg.solve``.
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

try:  # scipy is only needed for the sparse (kdtree) pair path
    from scipy.spatial import cKDTree
except Exception:  # pragma: no cover
    cKDTree = None

LN2 = math.log(2.0)


class ReferenceCollision(Exception):
    """Raised when a pair of agents has q = |T_i - T_j|^2 <= r^2 (singular collision potential)."""


# ----------------------------------------------------------------------------------------------
# Keyframes and the transformation A(t): docs/theory.md section 2
# ----------------------------------------------------------------------------------------------

def keyframe_value_rate(kf, t):
    """Piecewise-linear keyframe value and right-continuous rate at time t.

    Holds the first value before the first time and the last value after the last time.
    Rate: on [t_k, t_{k+1}) the slope of that segment; 0 before the first time and from the
    last time on.
    Returns (value, rate) with value/rate of shape values.shape[1:].
    """
    times = np.asarray(kf.times, dtype=float)
    values = np.asarray(kf.values, dtype=float)
    t = float(t)
    K = times.shape[0]
    if K == 1 or t <= times[0]:
        value = values[0].copy()
        rate = np.zeros_like(value)
        if K > 1 and t == times[0]:
            rate = (values[1] - values[0]) / (times[1] - times[0])
        return value, rate
    if t >= times[-1]:
        return values[-1].copy(), np.zeros_like(values[-1])
    k = int(np.searchsorted(times, t, side="right")) - 1  # times[k] <= t < times[k+1]
    h = times[k + 1] - times[k]
    rate = (values[k + 1] - values[k]) / h
    lam = (t - times[k]) / h
    value = values[k] + lam * (values[k + 1] - values[k])
    return value, rate


def keyframe_derivatives(kf, t):
    """(value, rate, second derivative) of keyframes at time t.

    ``kf.interpolation`` "linear" (the default when absent): ``keyframe_value_rate``, second
    derivative 0. "cubic": scipy's natural cubic spline (``CubicSpline(bc_type="natural")``) and its
    first two derivatives on [t_0, t_{K-1}); the first value before t_0 and the last from t_{K-1} on,
    with zero rates there (as for linear keyframes).
    """
    if getattr(kf, "interpolation", "linear") == "linear":
        value, rate = keyframe_value_rate(kf, t)
        return value, rate, np.zeros_like(np.asarray(value, float))
    from scipy.interpolate import CubicSpline

    times = np.asarray(kf.times, dtype=float)
    values = np.asarray(kf.values, dtype=float)
    t = float(t)
    if times.shape[0] == 1 or not (times[0] <= t < times[-1]):
        value = (values[0] if t < times[0] else values[-1]).copy()
        return value, np.zeros_like(value), np.zeros_like(value)
    spline = CubicSpline(times, values, bc_type="natural", axis=0)
    return spline(t), spline(t, 1), spline(t, 2)


def _cross(v):
    """[v]x, the matrix of v x (.)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rotation_and_derivs(r, r_dot, r_ddot):
    """R = exp([r]x) and its first two time derivatives along r(t) with r' = r_dot, r'' = r_ddot.

    R from scipy's ``Rotation.from_rotvec``; R' and R'' from scipy's ``expm`` of the block upper
    triangular matrix [[X0, X1, X2], [0, X0, X1], [0, 0, X0]] with X(t + h) = X0 + X1 h + X2 h^2 + O(h^3),
    X = [r]x: such matrices multiply as polynomials in h modulo h^3, so its exponential holds the
    Taylor coefficients of exp(X(t + h)), R in the (0, 0) block, R' in (0, 1) and R''/2 in (0, 2).
    """
    from scipy.linalg import expm
    from scipy.spatial.transform import Rotation

    X0, X1, X2 = _cross(r), _cross(r_dot), 0.5 * _cross(r_ddot)
    Z = np.zeros((3, 3))
    E = expm(np.block([[X0, X1, X2], [Z, X0, X1], [Z, Z, X0]]))
    return Rotation.from_rotvec(np.asarray(r, float)).as_matrix(), E[:3, 3:6], 2.0 * E[:3, 6:9]


def _rot_T_and_derivs(phi, n):
    """R(phi)^T, d/dphi R^T, d^2/dphi^2 R^T (rotation about z; 2-D plane rotation)."""
    c, s = math.cos(phi), math.sin(phi)
    RT = np.eye(n)
    dRT = np.zeros((n, n))
    d2RT = np.zeros((n, n))
    RT[:2, :2] = [[c, s], [-s, c]]
    dRT[:2, :2] = [[-s, c], [-c, -s]]
    d2RT[:2, :2] = [[-c, -s], [s, -c]]
    return RT, dRT, d2RT


def transform(motion, t, n):
    """A(t) = S^-1 R^T and its exact derivatives, plus x_o, x_o' and x_o''.

    R turns by phi about z (``motion.angle``), or, when ``motion.rotation`` is given (3-D), is
    exp([r]x) of the rotation vector r(t) (``rotation_and_derivs``). Each part's keyframes are linear
    or cubic (``keyframe_derivatives``).

    Returns dict with A, A_dot, A_ddot, A_inv (n, n), x_o, x_o_dot, x_o_ddot (n,), and also
    scale, scale_dot (n,), phi, phi_dot (0 with a rotation vector).
    """
    x_o, x_o_dot, x_o_ddot = (np.asarray(p, float).reshape(n) for p in keyframe_derivatives(motion.center, t))
    sc, sc_dot, sc_ddot = (np.asarray(p, float).reshape(n) for p in keyframe_derivatives(motion.scale, t))
    rotation = getattr(motion, "rotation", None)
    if rotation is None:
        phi, phi_dot, phi_ddot = (float(np.asarray(p).reshape(())) for p in keyframe_derivatives(motion.angle, t))
        RT, dRT, d2RT = _rot_T_and_derivs(phi, n)
        RT_d = phi_dot * dRT
        RT_dd = phi_dot**2 * d2RT + phi_ddot * dRT
    else:
        phi = phi_dot = 0.0
        R, R_d, R_dd = rotation_and_derivs(*(np.asarray(p, float).reshape(3) for p in
                                             keyframe_derivatives(rotation, t)))
        RT, RT_d, RT_dd = R.T, R_d.T, R_dd.T

    Sinv = np.diag(1.0 / sc)
    Sinv_d = np.diag(-sc_dot / sc**2)
    Sinv_dd = np.diag(2.0 * sc_dot**2 / sc**3 - sc_ddot / sc**2)

    A = Sinv @ RT
    A_dot = Sinv_d @ RT + Sinv @ RT_d
    A_ddot = Sinv_dd @ RT + 2.0 * Sinv_d @ RT_d + Sinv @ RT_dd
    A_inv = RT.T @ np.diag(sc)  # R S
    return dict(A=A, A_dot=A_dot, A_ddot=A_ddot, A_inv=A_inv, x_o=x_o, x_o_dot=x_o_dot,
                x_o_ddot=x_o_ddot, scale=sc, scale_dot=sc_dot, phi=phi, phi_dot=phi_dot)


# ----------------------------------------------------------------------------------------------
# Region: constraints f_l, potential, gradient xi and Hessian H_G: docs/theory.md sections 3-4
# ----------------------------------------------------------------------------------------------

def _center(shape, n):
    c = getattr(shape, "center", None)
    return np.zeros(n) if c is None else np.asarray(c, float).reshape(n)


def constraints(region, T):
    """List of (f (N,), grad f (N,n), Hess f (n,n) constant) for every constraint of every shape."""
    N, n = T.shape
    out = []
    for sh in region.shapes:
        kind = sh.kind
        if kind == "ball":
            d = T - _center(sh, n)
            out.append((np.einsum("ij,ij->i", d, d) - float(sh.radius) ** 2, 2.0 * d,
                        2.0 * np.eye(n)))
        elif kind == "ellipsoid":
            a = np.asarray(sh.semi_axes, float).reshape(n)
            d = T - _center(sh, n)
            inv2 = 1.0 / a**2
            out.append((np.einsum("ij,ij,j->i", d, d, inv2) - 1.0, 2.0 * d * inv2,
                        np.diag(2.0 * inv2)))
        elif kind == "ring":
            d = T - _center(sh, n)
            q = np.einsum("ij,ij->i", d, d)
            out.append((q - float(sh.outer) ** 2, 2.0 * d, 2.0 * np.eye(n)))
            out.append((float(sh.inner) ** 2 - q, -2.0 * d, -2.0 * np.eye(n)))
        elif kind == "halfspace":
            m = np.asarray(sh.normal, float).reshape(n)
            out.append((T @ m - float(sh.offset), np.broadcast_to(m, (N, n)).copy(),
                        np.zeros((n, n))))
        else:
            raise ValueError(f"unknown shape kind {kind!r}")
    return out


def logcosh(f):
    """ln cosh(f) for f >= 0, stable: f + log1p(exp(-2f)) - ln 2."""
    f = np.abs(f)
    return f + np.log1p(np.exp(-2.0 * f)) - LN2


def region_terms(scenario, T, T_dot=None, hessian=False):
    """Region potential P_G (N,), force xi (N,n), H_G T_dot (N,n) and optionally H_G (N,n,n)."""
    N, n = T.shape
    k_g = np.broadcast_to(np.asarray(scenario.k_g, float), (N,))
    P = np.zeros(N)
    xi = np.zeros((N, n))
    HTd = np.zeros((N, n)) if T_dot is not None else None
    H = np.zeros((N, n, n)) if hessian else None
    quad = scenario.potential == "quadratic"
    if scenario.potential not in ("logcosh", "quadratic"):
        raise ValueError(f"unknown potential {scenario.potential!r}")
    for f, g, Hf in constraints(scenario.region, T):
        active = f > 0.0
        fp = np.where(active, f, 0.0)
        if quad:
            P += k_g * fp**2
            c1 = 2.0 * k_g * fp                              # xi coefficient
            w_gg = np.where(active, 2.0 * k_g, 0.0)          # coefficient of grad grad^T
            w_H = 2.0 * k_g * fp                             # coefficient of Hess f
        else:
            th = np.tanh(fp)
            P += k_g * logcosh(fp)
            c1 = k_g * th
            w_gg = np.where(active, k_g * (1.0 - th**2), 0.0)
            w_H = k_g * th
        xi += c1[:, None] * g
        if T_dot is not None:
            HTd += (w_gg * np.einsum("ij,ij->i", g, T_dot))[:, None] * g \
                + w_H[:, None] * (T_dot @ Hf.T)
        if hessian:
            H += w_gg[:, None, None] * g[:, :, None] * g[:, None, :] \
                + w_H[:, None, None] * Hf[None]
    return P, xi, HTd, H


# ----------------------------------------------------------------------------------------------
# Collision avoidance pair terms: docs/theory.md section 5
# ----------------------------------------------------------------------------------------------

def _pair_g(q, k_p, R, r):
    """U(q), g(q), g'(q) for q < R^2 (arrays)."""
    R2, r2 = R * R, r * r
    m = q - R2
    d = q - r2
    U = k_p * m**2 / d**2
    g = 4.0 * k_p * (R2 - r2) * m / d**3
    gp = 4.0 * k_p * (R2 - r2) * (1.0 / d**3 - 3.0 * m / d**4)
    return U, g, gp


def _check_collision(q, r2):
    if q.size and np.any(q <= r2):
        k = int(np.argmin(q))
        raise ReferenceCollision(f"collision: q = {q.flat[k]!r} <= r^2 = {r2!r}")


def collision_dense(T, k_p, R, r, T_dot=None, jacobian=False):
    """Dense collision terms: U_total (sum over i<j), rho (N,n), sum_j J_ij (Td_i - Td_j) (N,n),
    optionally J (N,N,n,n) (zero for i == j and q >= R^2)."""
    N, n = T.shape
    dT = T[:, None, :] - T[None, :, :]
    q = np.einsum("ijk,ijk->ij", dT, dT)
    offdiag = ~np.eye(N, dtype=bool)
    _check_collision(q[offdiag], r * r)
    mask = offdiag & (q < R * R)
    qs = np.where(mask, q, R * R)  # safe value where inactive
    U, g, gp = _pair_g(qs, k_p, R, r)
    U = np.where(mask, U, 0.0)
    g = np.where(mask, g, 0.0)
    gp = np.where(mask, gp, 0.0)
    rho = np.einsum("ij,ijk->ik", g, dT)
    JdTd = None
    if T_dot is not None:
        dTd = T_dot[:, None, :] - T_dot[None, :, :]
        proj = np.einsum("ijk,ijk->ij", dT, dTd)
        JdTd = np.einsum("ij,ijk->ik", g, dTd) + np.einsum("ij,ijk->ik", 2.0 * gp * proj, dT)
    J = None
    if jacobian:
        J = g[:, :, None, None] * np.eye(n) + 2.0 * gp[:, :, None, None] \
            * dT[:, :, :, None] * dT[:, :, None, :]
    return 0.5 * float(U.sum()), rho, JdTd, J


def _scatter(i, j, F, N):
    """out[i] += F, out[j] -= F, columnwise bincount."""
    n = F.shape[1]
    out = np.empty((N, n))
    for k in range(n):
        out[:, k] = np.bincount(i, F[:, k], minlength=N) - np.bincount(j, F[:, k], minlength=N)
    return out


def collision_kdtree(T, k_p, R, r, T_dot=None):
    """Sparse collision terms via cKDTree.query_pairs (each unordered pair once)."""
    N, n = T.shape
    R2, r2 = R * R, r * r
    # a hair larger than R so rounding in the tree never drops a pair with q < R^2
    pairs = cKDTree(T).query_pairs(R * (1.0 + 1e-9), output_type="ndarray")
    if pairs.size == 0:
        z = np.zeros((N, n))
        return 0.0, z, (z.copy() if T_dot is not None else None), None
    i, j = pairs[:, 0], pairs[:, 1]
    dT = T[i] - T[j]
    q = np.einsum("pk,pk->p", dT, dT)
    _check_collision(q, r2)
    keep = q < R2
    if not np.all(keep):
        i, j, dT, q = i[keep], j[keep], dT[keep], q[keep]
    U, g, gp = _pair_g(q, k_p, R, r)
    rho = _scatter(i, j, g[:, None] * dT, N)
    JdTd = None
    if T_dot is not None:
        dTd = T_dot[i] - T_dot[j]
        proj = np.einsum("pk,pk->p", dT, dTd)
        # J_ji (Td_j - Td_i) = -J_ij (Td_i - Td_j): same antisymmetric scatter as F
        JdTd = _scatter(i, j, g[:, None] * dTd + (2.0 * gp * proj)[:, None] * dT, N)
    return float(U.sum()), rho, JdTd, None


def collision(T, k_p, R, r, T_dot=None, pairs="dense"):
    if pairs == "dense":
        return collision_dense(T, k_p, R, r, T_dot)
    if pairs == "kdtree":
        return collision_kdtree(T, k_p, R, r, T_dot)
    raise ValueError(f"unknown pairs mode {pairs!r}")


# ----------------------------------------------------------------------------------------------
# Controller (3), adaptation laws and plant: docs/theory.md sections 1, 7, 8
# ----------------------------------------------------------------------------------------------

def _agent(scenario, name, N):
    return np.broadcast_to(np.asarray(getattr(scenario, name), float), (N,))


ROBUSTNESS_GAINS = ("sigma_theta", "sigma_beta", "delta_min")


def _robustness(scenario, N):
    """sigma_theta, sigma_beta, delta_min per agent; a scenario without them has the seed's law (all 0)."""
    return {k: np.broadcast_to(np.asarray(getattr(scenario, k, 0.0), float), (N,)) for k in ROBUSTNESS_GAINS}


def initial_estimates(scenario, N):
    """theta_hat(0) per agent (N, p) ([M_hat(0), eta_hat(0)] for Appendix C's plant): the anchor of
    the sigma-modification."""
    model = plant_model(scenario)
    if model is None:
        return np.stack([_agent(scenario, "mass_hat", N), _agent(scenario, "damping_hat", N)], axis=1)
    n = np.asarray(scenario.positions).shape[1]
    return _stacked(scenario, model, "_hat", N, n)


# ----------------------------------------------------------------------------------------------
# The plants of eq. (1): docs/theory.md section 19
# ----------------------------------------------------------------------------------------------

def plant_model(scenario):
    """The scenario's plant as a plain dict (kind, per_axis, drag, gravity, hills, a0); None for
    Appendix C's plant (no plant, or MassDamper() without per_axis, drag or gravity)."""
    plant = getattr(scenario, "plant", None)
    if plant is None:
        return None
    kind = plant.kind
    if kind == "terrain":
        return dict(kind=kind, per_axis=False, drag=False, gravity=None,
                    hills=[(float(a), np.asarray(c, float), float(w)) for a, c, w in plant.hills],
                    a0=float(plant.gravity_constant))
    if not (plant.per_axis or plant.drag or plant.gravity is not None):
        return None
    return dict(kind=kind, per_axis=bool(plant.per_axis), drag=bool(plant.drag),
                gravity=None if plant.gravity is None else np.asarray(plant.gravity, float), hills=[], a0=0.0)


def _group_counts(model, n):
    if model is None or model["kind"] == "terrain":
        return [("mass", 1), ("damping", 1)]
    k = n if model["per_axis"] else 1
    return [("mass", k), ("damping", k)] + ([("drag", k)] if model["drag"] else [])


def _stacked(scenario, model, suffix, N, n):
    """theta (suffix "") or theta_hat(0) (suffix "_hat") (N, p), read from the scenario's mass, damping,
    drag (N,) or, per axis, (N, n)."""
    cols = []
    for group, k in _group_counts(model, n):
        a = np.asarray(getattr(scenario, group + suffix), float)
        cols.append(np.broadcast_to(a, (N, n)) if k == n and k > 1 else np.broadcast_to(a, (N,))[:, None])
    return np.concatenate(cols, axis=1)


def terrain_geometry(hills, x):
    """h (N,), grad h (N, 2) and the Hessian H_h (N, 2, 2) of h = sum_k a_k exp(-|x - c_k|^2/(2 w_k^2))."""
    N = x.shape[0]
    h = np.zeros(N)
    grad = np.zeros((N, 2))
    hess = np.zeros((N, 2, 2))
    for a, c, w in hills:
        d = x - c
        e = a * np.exp(-np.einsum("ij,ij->i", d, d) / (2.0 * w * w))
        h += e
        grad += -(e / w**2)[:, None] * d
        hess += e[:, None, None] * (np.einsum("ij,ik->ijk", d, d) / w**4 - np.eye(2) / w**2)
    return h, grad, hess


def plant_matrices(model, theta, x, v):
    """M(x), C(x, x'), D(x') (N, n, n) and g(x) (N, n) of the true plant theta (N, p)."""
    N, n = x.shape
    eye = np.broadcast_to(np.eye(n), (N, n, n))
    if model is not None and model["kind"] == "terrain":
        m, eta = theta[:, 0], theta[:, 1]
        _, gr, H = terrain_geometry(model["hills"], x)
        M = m[:, None, None] * (eye + np.einsum("ij,ik->ijk", gr, gr))
        Hv = np.einsum("ijk,ik->ij", H, v)
        C = m[:, None, None] * np.einsum("ij,ik->ijk", gr, Hv)
        D = eta[:, None, None] * eye
        g = (m * model["a0"])[:, None] * gr
        return M, C, D, g
    counts = dict(_group_counts(model, n))
    k = counts["mass"]
    m = np.broadcast_to(theta[:, 0:k], (N, n))
    eta = np.broadcast_to(theta[:, k:2 * k], (N, n))
    speed = np.sqrt(np.einsum("ij,ij->i", v, v))[:, None]
    c = np.broadcast_to(theta[:, 2 * k:3 * k], (N, n)) if counts.get("drag") else np.zeros((N, n))
    M = m[:, :, None] * eye
    D = (eta + c * speed)[:, :, None] * eye
    a = np.zeros(n) if model is None or model["gravity"] is None else model["gravity"]
    g = -m * a
    return M, np.zeros((N, n, n)), D, g


def regressor(model, x, v, xr_dot, xr_ddot):
    """Y(x, x', xr', xr'') (N, n, p): Y theta = M(x) xr'' + C(x, x') xr' + D(x') xr' + g(x)."""
    N, n = x.shape
    if model is not None and model["kind"] == "terrain":
        _, gr, H = terrain_geometry(model["hills"], x)
        curvature = np.einsum("ij,ijk,ik->i", v, H, xr_dot)
        mass = xr_ddot + gr * (np.einsum("ij,ij->i", gr, xr_ddot) + curvature + model["a0"])[:, None]
        return np.stack([mass, xr_dot], axis=-1)
    a = np.zeros(n) if model is None or model["gravity"] is None else model["gravity"]
    speed = np.sqrt(np.einsum("ij,ij->i", v, v))[:, None]
    columns = [xr_ddot - a, xr_dot] + ([speed * xr_dot] if model is not None and model["drag"] else [])
    if model is None or not model["per_axis"]:
        return np.stack(columns, axis=-1)
    Y = np.zeros((N, n, len(columns) * n))
    for g, col in enumerate(columns):
        for k in range(n):
            Y[:, k, g * n + k] = col[:, k]
    return Y


def true_theta(scenario, N, n):
    """theta_i (N, p) in the plant's layout [mass, damping, drag]."""
    return _stacked(scenario, plant_model(scenario), "", N, n)


def evaluate(scenario, t, x, v, theta_hat, beta_hat, delta, pairs="dense"):
    """Closed-loop right-hand side and all intermediate controller quantities at time t.

    Controller (3) as in docs/theory.md section 7, the adaptation laws with the robustness
    modifications of section 8 (the seed's laws when sigma_theta = sigma_beta = delta_min = 0).
    """
    x = np.asarray(x, float)
    v = np.asarray(v, float)
    theta_hat = np.asarray(theta_hat, float)
    beta_hat = np.asarray(beta_hat, float)
    delta = np.asarray(delta, float)
    N, n = x.shape
    P = {k: _agent(scenario, k, N) for k in (
        "k_s", "k_theta", "k_beta", "k_delta", "alpha", "disturbance_amplitude", "disturbance_frequency")}
    tr = transform(scenario.region.motion, t, n)
    A, A_dot, A_ddot, A_inv = tr["A"], tr["A_dot"], tr["A_ddot"], tr["A_inv"]

    dx = x - tr["x_o"]
    dxd = v - tr["x_o_dot"]
    T = dx @ A.T
    T_dot = dx @ A_dot.T + dxd @ A.T

    P_G, xi, HTd, _ = region_terms(scenario, T, T_dot)
    U, rho, JdTd, _ = collision(T, float(scenario.k_p), float(scenario.sensing_range),
                                float(scenario.min_distance), T_dot, pairs)
    alpha = P["alpha"][:, None]
    zeta = alpha * xi + rho
    zeta_dot = alpha * HTd + JdTd
    # Static obstacles (docs/theory.md, "Static obstacles"): zeta gains A^-T g_O, so that A^T zeta gains
    # g_O = dU_O/dx, and zeta' gains d/dt (A^-T g_O) = A^-T (H_O x' - A'^T A^-T g_O).
    obstacles = scenario_obstacles(scenario)
    U_O, g_O = np.zeros(N), np.zeros((N, n))
    if obstacles:
        U_O, g_O, H_O = obstacle_terms(obstacles, x, float(scenario.k_o), float(scenario.obstacle_range),
                                       float(scenario.clearance))
        pulled = g_O @ A_inv
        zeta = zeta + pulled
        zeta_dot = zeta_dot + (np.einsum("ijk,ik->ij", H_O, v) - pulled @ A_dot) @ A_inv

    w = dx @ A_dot.T + zeta
    w_dot = dx @ A_ddot.T + dxd @ A_dot.T + zeta_dot
    xr_dot = tr["x_o_dot"] - w @ A_inv.T
    B = A_inv @ A_dot @ A_inv
    xr_ddot = tr["x_o_ddot"] + w @ B.T - w_dot @ A_inv.T
    s = v - xr_dot

    # Y_i = [xr_i'', xr_i'], theta_i = [M_i, eta_i] for Appendix C's plant; the plant's Y otherwise.
    model = plant_model(scenario)
    if model is None:
        Y = np.stack([xr_ddot, xr_dot], axis=-1)  # (N, n, 2)
        Ytheta = xr_ddot * theta_hat[:, 0:1] + xr_dot * theta_hat[:, 1:2]
    else:
        Y = regressor(model, x, v, xr_dot, xr_ddot)
        Ytheta = np.einsum("ijk,ik->ij", Y, theta_hat)
    ns = np.sqrt(np.einsum("ij,ij->i", s, s))
    den = beta_hat * ns + delta
    safe = den != 0.0
    coef = np.where(safe, -beta_hat**2 / np.where(safe, den, 1.0), 0.0)
    v_rob = coef[:, None] * s
    tau = -P["k_s"][:, None] * s - zeta @ A + Ytheta + v_rob

    # theta_hat' = -k_theta (Y^T s + sigma_theta (theta_hat - theta_hat(0))), beta_hat' = k_beta (|s| -
    # sigma_beta beta_hat), delta' = -k_delta (delta - delta_min): docs/theory.md section 8.
    rob = _robustness(scenario, N)
    leak = rob["sigma_theta"][:, None] * (theta_hat - initial_estimates(scenario, N))
    theta_hat_dot = -P["k_theta"][:, None] * (np.einsum("ijk,ij->ik", Y, s) + leak)
    beta_hat_dot = P["k_beta"] * (ns - rob["sigma_beta"] * beta_hat)
    delta_dot = -P["k_delta"] * (delta - rob["delta_min"])

    idx = np.arange(1, N + 1, dtype=float)
    tau_d = (P["disturbance_amplitude"] * np.sin(P["disturbance_frequency"] * idx * t))[:, None] \
        * np.ones(n)
    if model is None:
        v_dot = (tau - _agent(scenario, "damping", N)[:, None] * v - tau_d) / _agent(scenario, "mass", N)[:, None]
    else:
        M, C, D, g = plant_matrices(model, true_theta(scenario, N, n), x, v)
        rhs = tau - np.einsum("ijk,ik->ij", C + D, v) - g - tau_d
        v_dot = np.linalg.solve(M, rhs[:, :, None])[:, :, 0]

    return dict(zeta=zeta, zeta_dot=zeta_dot, xr_dot=xr_dot, xr_ddot=xr_ddot, s=s, tau=tau,
                v_dot=v_dot, theta_hat_dot=theta_hat_dot, beta_hat_dot=beta_hat_dot,
                delta_dot=delta_dot, xi=xi, rho=rho, T=T, T_dot=T_dot, P_G=P_G, U=U, U_O=U_O, obstacle=g_O,
                v_robust=v_rob, tau_d=tau_d, Y=Y, transform=tr)


def initial_state(scenario):
    """(x, v, theta_hat, beta_hat, delta) at t = 0, from the scenario."""
    x = np.array(scenario.positions, dtype=float)
    v = np.array(scenario.velocities, dtype=float)
    N = x.shape[0]
    return x, v, initial_estimates(scenario, N).copy(), _agent(scenario, "beta_hat", N).copy(), \
        _agent(scenario, "delta", N).copy()


def step_count(t_end, dt):
    """round(t_end / dt), ties away from zero (docs/theory.md section 11; Rust's f64::round)."""
    ratio = float(t_end) / float(dt)
    whole = math.trunc(ratio)
    return int(whole + math.copysign(1.0, ratio) if abs(ratio - whole) >= 0.5 else whole)


def rk4(scenario, t_end, dt, record_every=1, pairs="dense"):
    """Classical RK4 on (x, v, theta_hat, beta_hat, delta); step k is at time k*dt (docs/theory.md section 11).

    round(t_end / dt) steps; stage times of step k: t_k = k*dt, t_k + dt/2, t_k + dt/2, t_{k+1} = (k+1)*dt.
    Records steps 0, record_every, 2*record_every, ... and always the last step.
    """
    nsteps = step_count(t_end, dt)
    record_every = max(1, int(record_every))
    rec_steps = list(range(0, nsteps + 1, record_every))
    if rec_steps[-1] != nsteps:
        rec_steps.append(nsteps)
    rec_set = set(rec_steps)
    y = list(initial_state(scenario))
    out = {k: [] for k in ("t", "x", "v", "tau", "zeta", "theta_hat", "beta_hat", "delta")}

    def deriv(t, st):
        e = evaluate(scenario, t, *st, pairs=pairs)
        return (st[1], e["v_dot"], e["theta_hat_dot"], e["beta_hat_dot"], e["delta_dot"]), e

    def record(t, st, e):
        out["t"].append(t)
        for name, val in zip(("x", "v", "theta_hat", "beta_hat", "delta"), st):
            out[name].append(np.array(val, copy=True))
        out["tau"].append(e["tau"].copy())
        out["zeta"].append(e["zeta"].copy())

    for k in range(nsteps + 1):
        t = k * dt
        k1, e1 = deriv(t, y)
        if k in rec_set:
            record(t, y, e1)
        if k == nsteps:
            break
        th = t + 0.5 * dt
        t1 = (k + 1) * dt
        y2 = [a + 0.5 * dt * b for a, b in zip(y, k1)]
        k2, _ = deriv(th, y2)
        y3 = [a + 0.5 * dt * b for a, b in zip(y, k2)]
        k3, _ = deriv(th, y3)
        y4 = [a + dt * b for a, b in zip(y, k3)]
        k4, _ = deriv(t1, y4)
        y = [a + (dt / 6.0) * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
             for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4)]
    return {k: np.array(vals) for k, vals in out.items()}


def _true_parameters(scenario, N, n):
    """theta_i = [M_i, eta_i] (N, 2) and the disturbance bound beta_i = |a_i| sqrt(n) (N,)."""
    theta = true_theta(scenario, N, n)
    return theta, np.abs(_agent(scenario, "disturbance_amplitude", N)) * math.sqrt(n)


def lyapunov_split(scenario, t, x, v, theta_hat, beta_hat, delta, pairs="dense"):
    """The three parts of V (B5) of docs/theory.md section 10.2, as floats:

    error     = V_e = sum_i [M|s|^2/2 + |theta_tilde|^2/(2 k_theta) + beta_tilde^2/(2 k_beta)]
    potential = V_p = sum_i alpha P_G + sum_{i<j} U_Rij + sum_i sum_o U_O(x_i)
    delta     = V_delta = sum_i delta/k_delta
    with theta_tilde = theta_hat - theta, beta_tilde = beta_hat - beta and beta_i = |a_i| sqrt(n).
    """
    x = np.asarray(x, float)
    N, n = x.shape
    e = evaluate(scenario, t, x, v, theta_hat, beta_hat, delta, pairs=pairs)
    theta, beta = _true_parameters(scenario, N, n)
    s = e["s"]
    # s^T M(x) s / 2 (M = M_i I for Appendix C's plant)
    M = plant_matrices(plant_model(scenario), theta, x, np.asarray(v, float))[0]
    error = 0.5 * np.einsum("ij,ijk,ik->i", s, M, s) \
        + np.sum((np.asarray(theta_hat) - theta) ** 2, axis=1) / (2.0 * _agent(scenario, "k_theta", N)) \
        + (np.asarray(beta_hat) - beta) ** 2 / (2.0 * _agent(scenario, "k_beta", N))
    potential = float(np.sum(_agent(scenario, "alpha", N) * e["P_G"])) + e["U"] + float(np.sum(e["U_O"]))
    return dict(error=float(error.sum()), potential=potential,
                delta=float(np.sum(np.asarray(delta) / _agent(scenario, "k_delta", N))))


def lyapunov(scenario, t, x, v, theta_hat, beta_hat, delta, pairs="dense"):
    """V of (B5) (docs/theory.md section 9): sum_i [M|s|^2/2 + |theta_tilde|^2/(2 k_theta) + alpha P_G
    + beta_tilde^2/(2 k_beta) + delta/k_delta] + sum_{i<j} U_Rij, with beta_i = |a_i| sqrt(n)."""
    parts = lyapunov_split(scenario, t, x, v, theta_hat, beta_hat, delta, pairs=pairs)
    return parts["error"] + parts["potential"] + parts["delta"]


def robustness_constants(scenario, n):
    """c and epsilon of V' <= -c V_e - sum |zeta|^2 + epsilon (docs/theory.md sections 10.1-10.2):

    c       = min_i min(2 (k_s + eta)/M, sigma_theta k_theta, sigma_beta k_beta)
    epsilon = sum_i [sigma_theta/2 |theta - theta_hat(0)|^2 + sigma_beta/2 beta^2 + delta_min]
    """
    N = np.asarray(scenario.positions).shape[0]
    P = {k: _agent(scenario, k, N) for k in ("k_s", "k_theta", "k_beta", "mass", "damping")}
    rob = _robustness(scenario, N)
    theta, beta = _true_parameters(scenario, N, n)
    rates = np.stack([2.0 * (P["k_s"] + P["damping"]) / P["mass"], rob["sigma_theta"] * P["k_theta"],
                      rob["sigma_beta"] * P["k_beta"]])
    epsilon = 0.5 * rob["sigma_theta"] * np.sum((theta - initial_estimates(scenario, N)) ** 2, axis=1) \
        + 0.5 * rob["sigma_beta"] * beta**2 + rob["delta_min"]
    return dict(c=float(rates.min()), epsilon=float(epsilon.sum()))


def pair_distance_squared_bound(V_bound, k_p, R, r):
    """Smallest q = |T_i - T_j|^2 with U_Rij(q) <= V_bound (docs/theory.md section 10.3):
    q >= (R^2 + u r^2) / (1 + u), u = sqrt(V_bound / k_p)."""
    u = math.sqrt(V_bound / k_p)
    return (R * R + u * r * r) / (1.0 + u)


# ----------------------------------------------------------------------------------------------
# Sampled-data controller: docs/theory.md section 13 (no measurement noise, no latency)
# ----------------------------------------------------------------------------------------------

def estimate_update(scenario, h, theta_hat, beta_hat, delta, terms):
    """One control period of the discrete estimate update from the rates of the last command `terms`
    (an ``evaluate`` result at that state): explicit Euler for theta_hat and beta_hat, and delta's decay
    exact, delta_{k+1} = delta_min + (delta_k - delta_min) exp(-k_delta h)."""
    N = np.asarray(beta_hat).shape[0]
    delta_min = _robustness(scenario, N)["delta_min"]
    decay = np.exp(-_agent(scenario, "k_delta", N) * h)
    return (np.asarray(theta_hat) + h * terms["theta_hat_dot"], np.asarray(beta_hat) + h * terms["beta_hat_dot"],
            delta_min + (np.asarray(delta) - delta_min) * decay)


def sampled_rk4(scenario, t_end, dt, control_period, record_every=1, pairs="dense"):
    """The sampled-data loop: at each tick (every m = control_period/dt steps, at the step's time) the
    command tau and the estimates' rates are computed from the state; tau is held (zero-order hold) while
    RK4 steps of size dt integrate the plant x'' = (tau - eta x' - tau_d(t)) / M; at the next tick the
    estimates advance by ``estimate_update``. Records as ``rk4`` does (tau is the held input)."""
    m = step_count(control_period, dt)
    if m < 1 or abs(m * dt - control_period) > 1e-9 * control_period:
        raise ValueError(f"control_period = {control_period!r} is not a whole multiple of dt = {dt!r}")
    h = m * dt
    nsteps = step_count(t_end, dt)
    record_every = max(1, int(record_every))
    x, v, theta_hat, beta_hat, delta = initial_state(scenario)
    N, n = x.shape
    mass = _agent(scenario, "mass", N)[:, None]
    damping = _agent(scenario, "damping", N)[:, None]
    amplitude = _agent(scenario, "disturbance_amplitude", N)
    frequency = _agent(scenario, "disturbance_frequency", N) * np.arange(1, N + 1, dtype=float)

    def acceleration(t, v_, tau):
        tau_d = (amplitude * np.sin(frequency * t))[:, None] * np.ones(n)
        return (tau - damping * v_ - tau_d) / mass

    out = {k: [] for k in ("t", "x", "v", "tau", "theta_hat", "beta_hat", "delta")}
    terms = None
    for k in range(nsteps + 1):
        t = k * dt
        if k % m == 0:
            if terms is not None:
                theta_hat, beta_hat, delta = estimate_update(scenario, h, theta_hat, beta_hat, delta, terms)
            terms = evaluate(scenario, t, x, v, theta_hat, beta_hat, delta, pairs=pairs)
            tau = terms["tau"]
        if k % record_every == 0 or k == nsteps:
            for name, value in (("t", t), ("x", x), ("v", v), ("tau", tau), ("theta_hat", theta_hat),
                                ("beta_hat", beta_hat), ("delta", delta)):
                out[name].append(np.array(value, copy=True))
        if k == nsteps:
            break
        t_mid, t_next = t + 0.5 * dt, (k + 1) * dt
        a1 = acceleration(t, v, tau)
        a2 = acceleration(t_mid, v + 0.5 * dt * a1, tau)
        a3 = acceleration(t_mid, v + 0.5 * dt * a2, tau)
        a4 = acceleration(t_next, v + dt * a3, tau)
        x = x + (dt / 6.0) * (v + 2.0 * (v + 0.5 * dt * a1) + 2.0 * (v + 0.5 * dt * a2) + (v + dt * a3))
        v = v + (dt / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return {k: np.array(vals) for k, vals in out.items()}


# ----------------------------------------------------------------------------------------------
# Tiny scenario builder (duck-typed stand-in for the real classes)
# ----------------------------------------------------------------------------------------------

def keyframes(times, values, interpolation="linear"):
    return SimpleNamespace(times=np.asarray(times, float), values=np.asarray(values, float),
                           interpolation=interpolation)


def Ball(radius, center=None):
    return SimpleNamespace(kind="ball", radius=float(radius),
                           center=None if center is None else np.asarray(center, float))


def Ellipsoid(semi_axes, center=None):
    return SimpleNamespace(kind="ellipsoid", semi_axes=np.asarray(semi_axes, float),
                           center=None if center is None else np.asarray(center, float))


def Ring(inner, outer, center=None):
    return SimpleNamespace(kind="ring", inner=float(inner), outer=float(outer),
                           center=None if center is None else np.asarray(center, float))


def Halfspace(normal, offset):
    return SimpleNamespace(kind="halfspace", normal=np.asarray(normal, float), offset=float(offset))


def static_motion(n):
    return SimpleNamespace(center=keyframes([0.0], [np.zeros(n)]),
                           scale=keyframes([0.0], [np.ones(n)]),
                           angle=keyframes([0.0], [0.0]))


def paper_motion(n):
    """The seed's motion (docs/theory.md section 15): x_o = [t - 4, 0(, 0)];
    s = (1 + t/15, 1 - t/30(, 1)) on [0, 15], then (2, 0.5(, 1)); phi = 0 until 15, linear to pi/2 at 30,
    held after."""
    c0 = np.zeros(n)
    c0[0] = -4.0
    c1 = np.zeros(n)
    c1[0] = 996.0
    s0 = np.ones(n)
    s1 = np.ones(n)
    s1[:2] = [2.0, 0.5]
    return SimpleNamespace(center=keyframes([0.0, 1000.0], [c0, c1]),
                           scale=keyframes([0.0, 15.0], [s0, s1]),
                           angle=keyframes([0.0, 15.0, 30.0], [0.0, 0.0, math.pi / 2]))


SEED_PARAMS = dict(k_g=0.2, k_p=0.5, sensing_range=1.0, min_distance=0.4, k_s=1.0, k_beta=0.1,
                   k_delta=0.5, k_theta=0.1, alpha=1.0, mass=1.0, damping=0.5, mass_hat=0.5,
                   damping_hat=0.0, beta_hat=0.0, delta=10.0, disturbance_amplitude=0.1,
                   disturbance_frequency=1.0, sigma_theta=0.0, sigma_beta=0.0, delta_min=0.0)
_SCALARS = ("k_p", "sensing_range", "min_distance")


def make_scenario(positions, shapes=None, motion=None, velocities=None, potential="logcosh",
                  center=None, scale=None, angle=None, rotation=None, **params):
    """Build a duck-typed scenario. ``motion`` may be given whole, or as keyframe tuples
    center=(times, values[, interpolation]), scale=..., angle=... or (3-D) rotation=(times, (K, 3)
    rotation vectors[, interpolation]) (missing parts static).
    Remaining keyword arguments override SEED_PARAMS; per-agent ones are broadcast to (N,)."""
    positions = np.array(positions, dtype=float)
    N, n = positions.shape
    if shapes is None:
        shapes = [Ball(4.0)]
    if motion is None:
        motion = static_motion(n)
        if center is not None:
            motion.center = keyframes(*center)
        if scale is not None:
            motion.scale = keyframes(*scale)
        if angle is not None:
            motion.angle = keyframes(*angle)
        if rotation is not None:
            motion.rotation = keyframes(*rotation)
    unknown = set(params) - set(SEED_PARAMS)
    if unknown:
        raise TypeError(f"unknown parameters {sorted(unknown)}")
    p = dict(SEED_PARAMS, **params)
    ns = SimpleNamespace(positions=positions,
                         velocities=np.zeros((N, n)) if velocities is None
                         else np.array(velocities, dtype=float),
                         potential=potential,
                         region=SimpleNamespace(shapes=list(shapes), motion=motion))
    for k, val in p.items():
        if k in _SCALARS:
            setattr(ns, k, float(val))
        else:
            setattr(ns, k, np.array(np.broadcast_to(np.asarray(val, float), (N,))))
    return ns


def grid(shape, spacing, center):
    """Regular grid of points (prod(shape), n), centred at `center`, row-major (last axis fastest)."""
    axes = [(np.arange(m) - (m - 1) / 2.0) * spacing for m in shape]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in mesh], axis=1) + np.asarray(center, float)


def seed_scenario_2d(potential="logcosh", **params):
    return make_scenario(grid((7, 7), 1.5, (-4.0, 0.0)), [Ball(4.0)], paper_motion(2),
                         potential=potential, **params)


def seed_scenario_3d(potential="logcosh", **params):
    return make_scenario(grid((5, 5, 5), 1.5, (-4.0, 0.0, 0.0)), [Ball(4.0)], paper_motion(3),
                         potential=potential, **params)


# ---- obstacles (docs/obstacles.md), independently of the core: shapely in 2-D, closed forms in 3-D


def shapely_geometry(obstacle):
    """A 2-D obstacle (its `to_dict()` form) as a shapely geometry: a box or a polygon exactly, a
    disc or a capsule as a buffered point or segment (arcs as polygons of 4 x 4096 sides a circle)."""
    import shapely

    kind = obstacle["kind"]
    if kind == "sphere":
        return shapely.Point(obstacle["center"]).buffer(obstacle["radius"], quad_segs=4096)
    if kind == "capsule":
        return shapely.LineString([obstacle["a"], obstacle["b"]]).buffer(obstacle["radius"], quad_segs=4096)
    if kind == "box":
        hx, hy = obstacle["half_extents"]
        c, s = math.cos(obstacle.get("angle", 0.0)), math.sin(obstacle.get("angle", 0.0))
        cx, cy = obstacle["center"]
        corners = [(sx * hx, sy * hy) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        return shapely.Polygon([(cx + c * x - s * y, cy + s * x + c * y) for x, y in corners])
    return shapely.Polygon(obstacle["vertices"])


def obstacle_distance(obstacle, points):
    """The distance from each point (m, n) to an obstacle given as its `to_dict()` form, 0 inside:
    shapely's for a 2-D box or polygon; closed forms for a sphere (disc) and a capsule, and for a
    3-D axis-aligned box; for a 3-D hull the distance to the nearest of its triangles (scipy's Qhull)."""
    points = np.asarray(points, float)
    kind = obstacle["kind"]
    if kind == "sphere":
        return np.maximum(np.linalg.norm(points - obstacle["center"], axis=1) - obstacle["radius"], 0.0)
    if kind == "capsule":
        return np.maximum(_segment_distance(points, np.asarray(obstacle["a"]), np.asarray(obstacle["b"]))
                          - obstacle["radius"], 0.0)
    if points.shape[1] == 2:
        import shapely

        return shapely.distance(shapely_geometry(obstacle), shapely.points(points))
    if kind == "box":
        outside = np.maximum(np.abs(points - obstacle["center"]) - np.asarray(obstacle["half_extents"]), 0.0)
        return np.linalg.norm(outside, axis=1)
    return _hull_distance(np.asarray(obstacle["points"], float), points)


def _segment_distance(points, a, b):
    """|x - nearest point of the segment [a, b]| for each row x."""
    ab = b - a
    t = np.clip((points - a) @ ab / max(ab @ ab, 1e-300), 0.0, 1.0)
    return np.linalg.norm(points - a - t[:, None] * ab, axis=1)


def _hull_distance(corners, points):
    """Distance to the convex hull of `corners` (scipy's Qhull for the facets): 0 inside; else the
    smallest distance to the hull's triangles (each the nearest of its plane's foot when inside the
    triangle, its edges and its vertices)."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(corners)
    inside = np.all(points @ hull.equations[:, :3].T + hull.equations[:, 3] <= 1e-12, axis=1)
    best = np.full(len(points), np.inf)
    for tri in hull.simplices:
        a, b, c = corners[tri]
        normal = np.cross(b - a, c - a)
        normal /= np.linalg.norm(normal)
        foot = points - ((points - a) @ normal)[:, None] * normal
        # Barycentric test of the foot inside the triangle.
        v0, v1, v2 = b - a, c - a, foot - a
        d00, d01, d11 = v0 @ v0, v0 @ v1, v1 @ v1
        d20, d21 = v2 @ v0, v2 @ v1
        den = d00 * d11 - d01 * d01
        beta, gamma = (d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den
        in_triangle = (beta >= 0) & (gamma >= 0) & (beta + gamma <= 1)
        plane = np.where(in_triangle, np.abs((points - a) @ normal), np.inf)
        edges = np.minimum.reduce([_segment_distance(points, p, q) for p, q in ((a, b), (b, c), (c, a))])
        best = np.minimum(best, np.minimum(plane, edges))
    return np.where(inside, 0.0, best)


def obstacle_potential(distance, k_o, obstacle_range, clearance):
    """U_O = k_o min(0, d^2 - R_o^2)^2 / (d^2 - r_o^2)^2 at each distance d (0 beyond R_o)."""
    s = np.asarray(distance, float) ** 2
    return np.where(s < obstacle_range ** 2,
                    k_o * np.minimum(0.0, s - obstacle_range ** 2) ** 2 / (s - clearance ** 2) ** 2, 0.0)


def obstacle_potential_and_gradient(obstacles, points, k_o, obstacle_range, clearance, h=1e-6):
    """(U, dU/dx) at each point (m, n) of sum_o U_O over obstacles (their `to_dict()` forms): U from
    this module's distances, its gradient by central differences of U with step h."""
    points = np.asarray(points, float)

    def potential(x):
        return sum(obstacle_potential(obstacle_distance(o, x), k_o, obstacle_range, clearance) for o in obstacles)

    gradient = np.stack([(potential(points + h * e) - potential(points - h * e)) / (2 * h)
                         for e in np.eye(points.shape[1])], axis=1)
    return potential(points), gradient


def _nearest_on_segment(points, a, b):
    """(z, interior): the point of the segment [a, b] nearest each row x, and whether it lies strictly
    inside the segment (then dz/dx = e e^T, e the segment's direction; at an end dz/dx = 0)."""
    ab = b - a
    t = (points - a) @ ab / max(ab @ ab, 1e-300)
    interior = (t > 0.0) & (t < 1.0)
    t = np.clip(t, 0.0, 1.0)
    return a + t[:, None] * ab, interior


def _rounded_terms(points, z, radius, projector):
    """d = |x - z| - radius with its gradient u = (x - z)/|x - z| and Hessian (I - P - u u^T)/|x - z|,
    P = dz/dx (N, n, n), at each row x of `points` (nearest core point z). Inside: 0, 0, 0."""
    offset = points - z
    rho = np.linalg.norm(offset, axis=1)
    d = rho - radius
    outside = d > 0.0
    safe = np.where(rho > 0.0, rho, 1.0)
    u = offset / safe[:, None]
    n = points.shape[1]
    hess = (np.eye(n) - projector - u[:, :, None] * u[:, None, :]) / safe[:, None, None]
    return (np.where(outside, d, 0.0), np.where(outside[:, None], u, 0.0),
            np.where(outside[:, None, None], hess, 0.0))


def obstacle_distance_terms(obstacle, points):
    """(d, grad d, Hess d) at each row of `points` (m, n) for an obstacle in its `to_dict()` form, in
    closed form, independently of the core: a sphere's centre, a capsule's or a polygon's edge
    segments, a box's clamped local coordinates give the nearest point z of the obstacle's core and
    P = dz/dx (0 at a vertex, e e^T inside an edge, I - n n^T inside a face), from which
    grad d = u and Hess d = (I - P - u u^T)/|x - z| (docs/obstacles.md); a 3-D hull's from
    `hull_distance_terms`."""
    points = np.asarray(points, float)
    m, n = points.shape
    kind = obstacle["kind"]
    if kind == "sphere":
        return _rounded_terms(points, np.broadcast_to(np.asarray(obstacle["center"], float), points.shape),
                              obstacle["radius"], np.zeros((m, n, n)))
    if kind == "capsule":
        a, b = np.asarray(obstacle["a"], float), np.asarray(obstacle["b"], float)
        z, interior = _nearest_on_segment(points, a, b)
        e = (b - a) / np.linalg.norm(b - a)
        projector = np.where(interior[:, None, None], np.outer(e, e), 0.0)
        return _rounded_terms(points, z, obstacle["radius"], projector)
    if kind == "box":
        angle = obstacle.get("angle", 0.0)
        rot = np.eye(n)
        if n == 2:
            c, s = math.cos(angle), math.sin(angle)
            rot = np.array([[c, -s], [s, c]])
        center, half = np.asarray(obstacle["center"], float), np.asarray(obstacle["half_extents"], float)
        local = (points - center) @ rot
        free = np.abs(local) < half  # the axes along which z moves with x
        z = center + np.clip(local, -half, half) @ rot.T
        projector = np.einsum("ij,mj,kj->mik", rot, free.astype(float), rot)
        return _rounded_terms(points, z, 0.0, projector)
    if kind == "convex_polygon":
        import shapely

        vertices = np.asarray(obstacle["vertices"], float)
        best = (np.full(m, np.inf), np.zeros((m, n)), np.zeros((m, n, n)))
        for k in range(len(vertices)):
            a, b = vertices[k], vertices[(k + 1) % len(vertices)]
            z, interior = _nearest_on_segment(points, a, b)
            e = (b - a) / np.linalg.norm(b - a)
            projector = np.where(interior[:, None, None], np.outer(e, e), 0.0)
            terms = _rounded_terms(points, z, 0.0, projector)
            rho = np.linalg.norm(points - z, axis=1)
            closer = rho < best[0]
            best = (np.where(closer, rho, best[0]), np.where(closer[:, None], terms[1], best[1]),
                    np.where(closer[:, None, None], terms[2], best[2]))
        inside = shapely.contains_xy(shapely.Polygon(vertices), points[:, 0], points[:, 1])
        return (np.where(inside, 0.0, best[0]), np.where(inside[:, None], 0.0, best[1]),
                np.where(inside[:, None, None], 0.0, best[2]))
    if kind == "convex_hull":
        return hull_distance_terms(np.asarray(obstacle["points"], float), points)
    raise NotImplementedError(f"reference obstacle terms for {kind!r}")


def _hull_features(corners, tolerance=1e-9):
    """The faces, edges and vertices of the convex hull of `corners` (3-D) from scipy's Qhull:
    ([(unit outward normal n, offset b, triangles)], [(a, b)], [v]) with n . x = b on a face, its
    coplanar Qhull triangles merged (within `tolerance` of the points' extent), the edges those of
    the triangles not shared by two triangles of one face, the vertices Qhull's."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(corners)
    scale = tolerance * max(1.0, np.ptp(corners, axis=0).max())
    faces = []  # (n, b, [triangle rows])
    for tri, eq in zip(hull.simplices, hull.equations):
        n, b = eq[:3], -eq[3]
        for face in faces:
            if np.abs(face[0] - n).max() < tolerance and abs(face[1] - b) < scale:
                face[2].append(tri)
                break
        else:
            faces.append((n, b, [tri]))
    edges = []
    for _, _, tris in faces:
        count = {}
        for tri in tris:
            for p, q in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
                key = (min(p, q), max(p, q))
                count[key] = count.get(key, 0) + 1
        # An edge of one triangle of the face only is an edge of the face (a diagonal is in two).
        edges.extend(key for key, c in count.items() if c == 1)
    edges = sorted(set(edges))
    return faces, [(corners[p], corners[q]) for p, q in edges], corners[hull.vertices]


def hull_distance_terms(corners, points):
    """(d, grad d, Hess d) at each row of `points` (m, 3) for the convex hull of `corners`, in
    closed form: inside (every facet inequality n . x <= b of scipy's Qhull holds) 0, 0, 0; else the
    nearest of the candidates z of each feature of the hull, with P = dz/dx: the foot of x on a
    face's plane when it lies in that face (P = I - n n^T), the nearest point of an edge's interior
    (P = e e^T), a vertex (P = 0); then grad d = u and Hess d = (I - P - u u^T)/|x - z|
    (docs/obstacles.md)."""
    points = np.asarray(points, float)
    m = len(points)
    faces, edges, vertices = _hull_features(np.asarray(corners, float))
    normals = np.array([n for n, _, _ in faces])
    offsets = np.array([b for _, b, _ in faces])
    inside = np.all(points @ normals.T - offsets <= 0.0, axis=1)
    best = np.full(m, np.inf)
    z_best = np.zeros((m, 3))
    p_best = np.zeros((m, 3, 3))

    def consider(z, projector, valid):
        nonlocal best, z_best, p_best
        rho = np.where(valid, np.linalg.norm(points - z, axis=1), np.inf)
        closer = rho < best
        best = np.where(closer, rho, best)
        z_best = np.where(closer[:, None], z, z_best)
        p_best = np.where(closer[:, None, None], projector, p_best)

    for n, b, tris in faces:
        height = points @ n - b
        foot = points - height[:, None] * n
        in_face = np.zeros(m, bool)
        for tri in tris:
            a, p, q = (np.asarray(corners, float)[k] for k in tri)
            # Barycentric coordinates of the foot in the triangle (a, p, q), inclusive.
            v0, v1, v2 = p - a, q - a, foot - a
            d00, d01, d11 = v0 @ v0, v0 @ v1, v1 @ v1
            d20, d21 = v2 @ v0, v2 @ v1
            den = d00 * d11 - d01 * d01
            beta, gamma = (d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den
            in_face |= (beta >= 0) & (gamma >= 0) & (beta + gamma <= 1)
        consider(foot, np.eye(3) - np.outer(n, n), in_face & (height > 0))
    for a, b in edges:
        z, interior = _nearest_on_segment(points, a, b)
        e = (b - a) / np.linalg.norm(b - a)
        consider(z, np.outer(e, e), interior)
    for v in vertices:
        consider(np.broadcast_to(v, points.shape), np.zeros((3, 3)), np.ones(m, bool))
    d, grad, hess = _rounded_terms(points, z_best, 0.0, p_best)
    return (np.where(inside, 0.0, d), np.where(inside[:, None], 0.0, grad),
            np.where(inside[:, None, None], 0.0, hess))


def obstacle_terms(obstacles, points, k_o, obstacle_range, clearance):
    """(sum_o U_O, sum_o dU_O/dx, sum_o d^2U_O/dx^2) at each row of `points`, with
    U_O = k_o min(0, s - R^2)^2 / (s - r^2)^2, s = d^2: dU/dx = U'(s) 2 d grad d and
    d^2U/dx^2 = U''(s) (2 d grad d)(2 d grad d)^T + U'(s) (2 grad d grad d^T + 2 d Hess d).
    Raises ReferenceCollision for a point at or inside the clearance."""
    points = np.asarray(points, float)
    m, n = points.shape
    U, g, H = np.zeros(m), np.zeros((m, n)), np.zeros((m, n, n))
    R2, r2 = obstacle_range ** 2, clearance ** 2
    for o in obstacles:
        d, grad, hess = obstacle_distance_terms(o, points)
        if np.any(d <= clearance):
            raise ReferenceCollision(f"a point within the clearance of {o}")
        s = d * d
        active = s < R2
        gap = s - r2
        u = k_o * (s - R2) ** 2 / gap ** 2
        du = 2 * k_o * (s - R2) * (R2 - r2) / gap ** 3
        ddu = 2 * k_o * (R2 - r2) * (3 * R2 - r2 - 2 * s) / gap ** 4
        grad_s = 2 * d[:, None] * grad
        hess_s = 2 * grad[:, :, None] * grad[:, None, :] + 2 * d[:, None, None] * hess
        U += np.where(active, u, 0.0)
        g += np.where(active[:, None], du[:, None] * grad_s, 0.0)
        H += np.where(active[:, None, None],
                      ddu[:, None, None] * grad_s[:, :, None] * grad_s[:, None, :] + du[:, None, None] * hess_s, 0.0)
    return U, g, H


def scenario_obstacles(scenario):
    """The scenario's obstacles as `to_dict()` forms (none for a scenario without any)."""
    return [o.to_dict() if hasattr(o, "to_dict") else o for o in getattr(scenario, "obstacles", ())]
