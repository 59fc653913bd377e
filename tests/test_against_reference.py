"""The Rust core against the independent NumPy reference (tests/reference.py)."""
import zlib

import numpy as np
import pytest

import reference as ref
import regiontrack as rt

TERMS = ("zeta", "xr_dot", "xr_ddot", "s", "tau", "v_dot", "theta_hat_dot", "beta_hat_dot", "delta_dot")


def lively_motion(dim):
    """Every part of A(t) changes on [0, 40], with knots at 0, 10, 25, 40."""
    times = [0.0, 10.0, 25.0, 40.0]
    center = np.zeros((4, dim))
    center[:, 0] = [-4.0, 2.0, 5.0, 6.0]
    center[:, 1] = [0.0, 1.5, -1.0, 0.5]
    scale = np.ones((4, dim))
    scale[:, 0] = [1.0, 1.6, 1.2, 2.0]
    scale[:, 1] = [1.0, 0.7, 0.9, 0.5]
    if dim == 3:
        scale[:, 2] = [1.0, 1.3, 0.8, 1.1]
        center[:, 2] = [0.0, -1.0, 0.5, 0.0]
    return rt.Motion(rt.Keyframes(times, center), rt.Keyframes(times, scale),
                     rt.Keyframes(times, [0.0, 0.8, -0.4, 1.6]))


SHAPE_SETS = {
    "ball": lambda d: [rt.Ball(3.0)],
    "ring": lambda d: [rt.Ring(1.5, 3.5, center=np.full(d, 0.2))],
    "ellipsoid_and_halfspace": lambda d: [rt.Ellipsoid(np.linspace(2.5, 3.5, d), center=np.full(d, -0.1)),
                                          rt.Halfspace(np.eye(d)[0] + 0.3, 1.0)],
}


def heterogeneous_scenario(dim, potential, shapes, rng, n=None):
    side = 5 if dim == 2 else 3
    lattice = ref.grid((side,) * dim, 1.0, np.zeros(dim))
    n = n or len(lattice)
    positions = lattice[:n] * 1.3 + rng.uniform(-0.05, 0.05, size=(n, dim))
    positions[:, 0] -= 4.0  # around x_o(0), so that the swarm starts near the region
    per_agent = lambda lo, hi: rng.uniform(lo, hi, size=n)
    return rt.Scenario(
        positions, rt.Region(SHAPE_SETS[shapes](dim), lively_motion(dim)), velocities=rng.normal(0, 0.3, (n, dim)),
        potential=potential, k_g=per_agent(0.1, 0.4), k_p=0.5, sensing_range=1.0, min_distance=0.3,
        k_s=per_agent(0.5, 1.5), k_theta=per_agent(0.05, 0.2), k_beta=per_agent(0.05, 0.2),
        k_delta=per_agent(0.2, 0.8), alpha=per_agent(0.5, 1.5), mass=per_agent(0.5, 2.0),
        damping=per_agent(0.1, 1.0), mass_hat=per_agent(0.2, 1.0), damping_hat=per_agent(0.0, 0.5),
        beta_hat=per_agent(0.0, 0.3), delta=per_agent(1.0, 10.0),
        disturbance_amplitude=per_agent(0.05, 0.2), disturbance_frequency=per_agent(0.5, 1.5),
    )


def random_state(sc, rng):
    x = sc.positions + rng.normal(0, 0.03, sc.positions.shape)
    v = rng.normal(0, 0.5, sc.positions.shape)
    theta = np.column_stack([rng.uniform(0.2, 2, sc.n_agents), rng.uniform(-0.5, 1, sc.n_agents)])
    return x, v, theta, rng.uniform(0, 1, sc.n_agents), rng.uniform(0.01, 5, sc.n_agents)


def assert_close(actual, expected, rtol, what):
    scale = max(np.max(np.abs(expected)), 1e-300)
    err = np.max(np.abs(actual - expected)) / scale
    assert err <= rtol, f"{what}: relative error {err:.3e} > {rtol}"


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("potential", ["logcosh", "quadratic"])
@pytest.mark.parametrize("shapes", sorted(SHAPE_SETS))
def test_evaluate_matches_reference_at_random_states(dim, potential, shapes):
    rng = np.random.default_rng(zlib.crc32(f"{dim}-{potential}-{shapes}".encode()))  # stable across runs
    sc = heterogeneous_scenario(dim, potential, shapes, rng)
    sim = rt.Simulation(sc)
    checked_pairs = 0
    for t in rng.uniform(0.0, 45.0, size=8):
        state = random_state(sc, rng)
        try:
            expected = ref.evaluate(sc, t, *state)
        except ref.ReferenceCollision:
            with pytest.raises(rt.CollisionError):
                sim.evaluate(t, *state)
            continue
        got = sim.evaluate(t, *state)
        for name in TERMS:
            assert_close(getattr(got, name), expected[name], 1e-10, f"{name} at t={t}")
        assert_close(got.region_energy, expected["P_G"], 1e-10, "P_G")
        assert_close(sim.lyapunov(t, *state), ref.lyapunov(sc, t, *state), 1e-10, "V")
        checked_pairs += int(np.any(expected["rho"] != 0))
    assert checked_pairs > 0, "the states should exercise the collision potential"


@pytest.mark.parametrize("dim,potential,shapes", [(2, "logcosh", "ring"), (3, "quadratic", "ellipsoid_and_halfspace"),
                                                  (2, "quadratic", "ellipsoid_and_halfspace"), (3, "logcosh", "ball")])
def test_rk4_trajectory_matches_reference(dim, potential, shapes):
    rng = np.random.default_rng(11 + dim)
    sc = heterogeneous_scenario(dim, potential, shapes, rng)
    expected = ref.rk4(sc, 3.0, 0.01, record_every=7)
    got = rt.simulate(sc, 3.0, 0.01, record_every=7)
    np.testing.assert_array_equal(got.t, expected["t"])
    for name in ("x", "v", "tau", "zeta", "theta_hat", "beta_hat", "delta"):
        assert got.__dict__[name].shape == expected[name].shape
        assert_close(got.__dict__[name], expected[name], 1e-9, name)


def test_paper_run_matches_reference_through_the_first_knot():
    # The seed scenario to 16 s crosses T1 = 15 (the stretch stops, the rotation starts).
    sc = rt.scenarios.paper_2d()
    expected = ref.rk4(sc, 16.0, 0.01, record_every=100, pairs="kdtree")
    got = rt.simulate(sc, 16.0, 0.01, record_every=100)
    for name in ("x", "tau", "theta_hat"):
        assert_close(got.__dict__[name], expected[name], 1e-8, name)


def test_recorded_diagnostics_match_their_definitions():
    sc = rt.scenarios.paper_2d()
    res = rt.simulate(sc, 6.0, 0.01, record_every=50)
    rt.Simulation(sc)
    for k in range(len(res.t)):
        state = (res.x[k], res.v[k], res.theta_hat[k], res.beta_hat[k], res.delta[k])
        assert res.lyapunov[k] == pytest.approx(ref.lyapunov(sc, res.t[k], *state), rel=1e-10)
        tr = ref.transform(sc.region.motion, res.t[k], 2)
        T = (res.x[k] - tr["x_o"]) @ tr["A"].T
        inside = np.linalg.norm(T, axis=1) <= 4.0
        assert res.inside_fraction[k] == pytest.approx(inside.mean())
        d = np.linalg.norm(T[:, None] - T[None], axis=-1) + np.eye(len(T)) * 1e9
        # Pairs are seen out to the sensing range plus the Verlet skin; beyond, inf.
        seen = (1.0 + rt._core.SKIN_FRACTION) * sc.sensing_range
        nearest = d.min() if d.min() < seen else np.inf
        assert res.min_distance[k] == pytest.approx(nearest, rel=1e-12)
    assert np.isfinite(res.min_distance).any()
