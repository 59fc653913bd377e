"""Static obstacles in the control law against the independent NumPy reference (tests/reference.py):
the terms at random states, the obstacle term and zeta' by finite differences, a trajectory, the
collision checks and the run's closest approach."""
import zlib

import numpy as np
import pytest

import reference as ref
import regiontrack as rt
from regiontrack import obstacles as ob
from test_against_reference import assert_close, heterogeneous_scenario

TERMS = ("zeta", "xr_dot", "xr_ddot", "s", "tau", "v_dot", "theta_hat_dot", "beta_hat_dot", "delta_dot")


def obstacle_set(dim):
    """Obstacles of every kind the reference covers, placed among the test swarm (which sits
    around x = -4 on a lattice of spacing 1.3)."""
    if dim == 2:
        return [ob.Sphere(0.2, [-4.65, 0.65]),
                ob.Box([0.25, 0.15], [-2.7, -0.65], angle=0.4),
                ob.Capsule([-7.1, -1.3], [-7.1, 1.3], 0.1),
                ob.ConvexPolygon([[-3.6, 1.6], [-3.1, 1.7], [-3.0, 2.1], [-3.5, 2.2]])]
    return [ob.Sphere(0.2, [-4.0, 0.65, 0.65]),
            ob.Box([0.2, 0.2, 0.2], [-3.35, 0.0, 0.65]),
            ob.Capsule([-4.65, -1.95, 0.0], [-4.65, 1.95, 0.0], 0.1)]


def obstacle_scenario(dim, shapes="ball", seed=0, k_o=0.05, obstacle_range=0.8, clearance=0.05, n=None):
    rng = np.random.default_rng(zlib.crc32(f"obstacles-{dim}-{shapes}-{seed}".encode()))
    sc = heterogeneous_scenario(dim, "logcosh", shapes, rng, n=n)
    return sc.replace(obstacles=obstacle_set(dim), k_o=k_o, obstacle_range=obstacle_range,
                      clearance=clearance), rng


def random_state(sc, rng):
    x = sc.positions + rng.normal(0, 0.05, sc.positions.shape)
    v = rng.normal(0, 0.5, sc.positions.shape)
    theta = np.column_stack([rng.uniform(0.2, 2, sc.n_agents), rng.uniform(-0.5, 1, sc.n_agents)])
    return x, v, theta, rng.uniform(0, 1, sc.n_agents), rng.uniform(0.01, 5, sc.n_agents)


def random_states(sc, rng, count):
    """`count` pairs (t, state): the times uniform on [0, 45] s (drawn first), each with a random_state."""
    for t in rng.uniform(0.0, 45.0, size=count):
        yield t, random_state(sc, rng)


def assert_terms_match_reference(got, expected, t):
    """Simulation.evaluate's terms `got` against reference.evaluate's `expected` at the same t and
    state: the law's terms (TERMS), the obstacle term and U_O, each to 1e-9 relative."""
    for name in TERMS:
        assert_close(getattr(got, name), expected[name], 1e-9, f"{name} at t={t}")
    assert_close(got.obstacle, expected["obstacle"], 1e-9, f"obstacle at t={t}")
    np.testing.assert_allclose(got.obstacle_energy, expected["U_O"], rtol=1e-9, atol=1e-300)


def active_count(sc, x):
    return int(np.sum(np.any(ref.obstacle_terms(ref.scenario_obstacles(sc), x, sc.k_o, sc.obstacle_range,
                                                sc.clearance)[1] != 0, axis=1)))


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("shapes", ["ball", "ring"])
def test_terms_with_obstacles_match_the_reference_at_random_states(dim, shapes):
    sc, rng = obstacle_scenario(dim, shapes)
    sim = rt.Simulation(sc)
    active = 0
    for t, state in random_states(sc, rng, 6):
        try:
            expected = ref.evaluate(sc, t, *state)
        except ref.ReferenceCollision:
            with pytest.raises(rt.CollisionError):
                sim.evaluate(t, *state)
            continue
        assert_terms_match_reference(sim.evaluate(t, *state), expected, t)
        active += active_count(sc, state[0])
    assert active >= 5, "too few robots within range of an obstacle to test the term"


@pytest.mark.parametrize("dim", [2, 3])
def test_the_obstacle_term_is_the_gradient_of_the_independent_distances(dim):
    sc, rng = obstacle_scenario(dim)
    x, *rest = random_state(sc, rng)
    got = rt.Simulation(sc).evaluate(3.0, x, *rest)
    # Finite differences of U_O built on shapely's distances (2-D polygons, boxes) and closed forms.
    u, gradient = ref.obstacle_potential_and_gradient(ref.scenario_obstacles(sc), x, sc.k_o, sc.obstacle_range,
                                                      sc.clearance)
    assert np.count_nonzero(np.any(gradient != 0, axis=1)) >= 3
    np.testing.assert_allclose(got.obstacle, gradient, rtol=1e-6, atol=1e-6 * np.abs(gradient).max())
    np.testing.assert_allclose(got.obstacle_energy, u, rtol=1e-6, atol=1e-12)


def hull_scenario(seed=0):
    """obstacle_scenario(3) with a convex hull of random points among the swarm too."""
    sc, rng = obstacle_scenario(3, seed=seed)
    points = np.random.default_rng(43).normal(0.0, 0.12, (10, 3)) + [-4.65, -1.3, -0.65]
    return sc.replace(obstacles=list(sc.obstacles) + [ob.ConvexHull(points)]), rng


def test_terms_with_a_hull_match_the_reference_at_random_states():
    sc, rng = hull_scenario()
    sim = rt.Simulation(sc)
    hull = sc.obstacles[-1]
    near_hull = 0
    for t, state in random_states(sc, rng, 6):
        assert_terms_match_reference(sim.evaluate(t, *state), ref.evaluate(sc, t, *state), t)
        near_hull += int(np.sum(hull.distance(state[0]) < sc.obstacle_range))
    assert near_hull >= 5, "too few robots within range of the hull to test its term"


def test_the_obstacle_term_with_a_hull_is_the_gradient_of_the_independent_distances():
    sc, rng = hull_scenario(seed=1)
    x, *rest = random_state(sc, rng)
    got = rt.Simulation(sc).evaluate(3.0, x, *rest)
    # Finite differences of U_O built on the closed forms and the distance to scipy's hull triangles.
    u, gradient = ref.obstacle_potential_and_gradient(ref.scenario_obstacles(sc), x, sc.k_o, sc.obstacle_range,
                                                      sc.clearance)
    assert np.sum(sc.obstacles[-1].distance(x) < sc.obstacle_range) >= 2
    np.testing.assert_allclose(got.obstacle, gradient, rtol=1e-6, atol=1e-6 * np.abs(gradient).max())
    np.testing.assert_allclose(got.obstacle_energy, u, rtol=1e-6, atol=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_xr_ddot_with_obstacles_is_the_time_derivative_of_xr_dot(dim):
    # xr' = x_o' - A^-1 (A' (x - x_o) + zeta) depends on (t, x) only, so along x' = v its derivative
    # is (xr'(t + h, x + h v) - xr'(t - h, x - h v)) / 2h + O(h^2): zeta' and its obstacle part
    # A^-T (H_O x' - A'^T A^-T g_O) included.
    sc, rng = obstacle_scenario(dim)
    sim = rt.Simulation(sc)
    x, v, *estimates = random_state(sc, rng)
    t, h = 12.5, 1e-5
    got = sim.evaluate(t, x, v, *estimates)
    plus = sim.evaluate(t + h, x + h * v, v, *estimates).xr_dot
    minus = sim.evaluate(t - h, x - h * v, v, *estimates).xr_dot
    assert active_count(sc, x) >= 3
    numeric = (plus - minus) / (2 * h)
    assert_close(got.xr_ddot, numeric, 1e-6, "xr_ddot against central differences")


@pytest.mark.parametrize("dim", [2, 3])
def test_a_run_with_obstacles_matches_the_reference_trajectory(dim):
    sc, _ = obstacle_scenario(dim, n=10 if dim == 2 else 12)
    result = rt.simulate(sc, t_end=2.5, dt=0.01, record_every=50)
    expected = ref.rk4(sc, 2.5, 0.01, record_every=50)
    for name in ("x", "v", "tau", "zeta", "theta_hat", "beta_hat"):
        assert_close(getattr(result, name), expected[name], 1e-9, name)
    assert result.closest_obstacle_distance < sc.obstacle_range  # the obstacle term acted
    x = result.x.reshape(-1, dim)
    distances = np.min([o.distance(x) for o in sc.obstacles], axis=0)
    # The recorded steps are some of the steps the run-wide extreme is taken over.
    assert result.closest_obstacle_distance <= distances.min() + 1e-15
    assert result.closest_obstacle_distance > sc.clearance


def test_the_law_without_obstacles_is_unchanged_and_a_far_obstacle_changes_no_value():
    sc = rt.scenarios.paper_2d()
    plain = rt.simulate(sc, t_end=3.0, dt=0.01, record_every=30)
    far = rt.simulate(sc.replace(obstacles=[ob.Sphere(1.0, [0.0, 40.0])]), t_end=3.0, dt=0.01, record_every=30)
    for name in ("x", "v", "tau", "zeta", "theta_hat", "beta_hat", "delta", "lyapunov"):
        np.testing.assert_array_equal(getattr(far, name), getattr(plain, name), err_msg=name)
    assert plain.closest_obstacle_distance is None
    assert far.closest_obstacle_distance == pytest.approx(
        min(np.linalg.norm(far.x[k] - [0.0, 40.0], axis=1).min() - 1.0 for k in range(len(far.t))), abs=1.0)


def test_a_robot_driven_into_an_obstacle_raises_collision_error_naming_it():
    # The region sweeps through a post that repels nothing (k_o = 0): a robot reaches its clearance.
    sc = rt.scenarios.paper_2d()
    post = ob.Capsule([3.0, -6.0], [3.0, 6.0], 0.2)
    with pytest.raises(rt.CollisionError, match=r"at t = [0-9.]+: robot [0-9]+ is .* from obstacle 0"):
        rt.simulate(sc.replace(obstacles=[post], k_o=0.0), t_end=20.0, dt=0.01)


def test_a_robot_starting_within_the_clearance_is_refused():
    sc = rt.scenarios.paper_2d()
    with pytest.raises(ValueError, match=r"robot \d+ at distance .* from obstacles\[1\]"):
        sc.replace(obstacles=[ob.Sphere(0.1, [30.0, 0.0]), ob.Sphere(0.3, sc.positions[7] + [0.35, 0.0])])
    # The core refuses it on its own too (the Scenario's check bypassed).
    args = rt._simulation.core_arguments(sc)
    args.update(obstacles=[ob.Sphere(0.3, sc.positions[7])._spec()], k_o=0.5, obstacle_range=0.6, clearance=0.1)
    with pytest.raises(ValueError, match="robot 7"):
        rt._core.Core(**args)


@pytest.mark.parametrize("change, match", [
    (dict(clearance=0.6), "clearance"),
    (dict(clearance=0.7, obstacle_range=0.6), "clearance"),
    (dict(k_o=-1.0), "k_o"),
    (dict(obstacle_range=0.0), "obstacle_range"),
    (dict(obstacles=[ob.Sphere(1.0, [0.0, 0.0, 0.0])]), r"obstacles\[0\]: expected a 2-D obstacle"),
    (dict(obstacles=[{"kind": "sphere"}]), r"obstacles\[0\]"),
    (dict(obstacles=ob.Sphere(1.0, [50.0, 0.0])), "obstacles"),
])
def test_bad_obstacle_arguments_are_refused_naming_them(change, match):
    sc = rt.scenarios.paper_2d()
    with pytest.raises((ValueError, TypeError), match=match):
        sc.replace(**change)


def test_scenarios_with_obstacles_round_trip_through_dicts():
    sc = obstacle_scenario(2)[0]
    back = rt.Scenario.from_dict(sc.to_dict())
    assert back == sc
    assert back.obstacles == sc.obstacles and back.clearance == sc.clearance
    with pytest.raises(ValueError, match=r"scenario\.obstacles\[0\]: Sphere.radius"):
        rt.Scenario.from_dict({**sc.to_dict(), "obstacles": [{"kind": "sphere", "radius": -1.0, "center": [0, 0]}]})


def test_dopri5_and_the_sampled_loop_run_with_obstacles():
    # The seed's swarm with a post in its way and a wall behind it. The loop is only piecewise smooth
    # (f+, the robust term, the obstacles' features), so RK4 and dopri5 agree to their accuracy here.
    sc = rt.scenarios.paper_2d().replace(obstacles=[ob.Sphere(0.3, [1.3, 0.75]),
                                                    ob.Capsule([-9.2, -3.0], [-9.2, 3.0], 0.1)])
    rk4 = rt.simulate(sc, t_end=3.0, dt=0.0025, record_every=1200)
    adaptive = rt.simulate(sc, t_end=3.0, dt=0.1, method="dopri5", rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(adaptive.x[-1], rk4.x[-1], atol=1e-2)
    assert adaptive.closest_obstacle_distance == pytest.approx(rk4.closest_obstacle_distance, abs=1e-3)
    assert adaptive.closest_obstacle_distance < sc.obstacle_range  # the post acted
    sampled = rt.simulate(sc, t_end=3.0, dt=0.005, control_period=0.01)
    assert sampled.closest_obstacle_distance == pytest.approx(rk4.closest_obstacle_distance, abs=1e-2)


def test_live_controllers_with_obstacles_command_what_evaluate_computes():
    sc, rng = obstacle_scenario(2)
    sim, ctrl = rt.Simulation(sc), rt.SwarmController(sc)
    x, v, theta_hat, beta_hat, delta = random_state(sc, rng)
    assert active_count(sc, x) >= 3
    ctrl.set_estimates(theta_hat=theta_hat, beta_hat=beta_hat, delta=delta)
    tau = ctrl.command(4.0, x, v)
    np.testing.assert_allclose(tau, sim.evaluate(4.0, x, v, theta_hat, beta_hat, delta).tau, rtol=1e-12, atol=1e-12)
    x_bad = x.copy()
    x_bad[3] = sc.obstacles[0].center
    with pytest.raises(rt.CollisionError, match="robot 3.*obstacle 0"):
        ctrl.command(4.0, x_bad, v)
