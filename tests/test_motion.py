"""Cubic keyframes and 3-D rotation vectors (docs/motion.md): the curves against scipy, A(t) and its
derivatives against scipy's rotations and finite differences, the closed loop against the NumPy
reference, the seed's experiment with cubic keyframes, the schema, and bad input."""
import math
import pickle
import zlib

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

import reference as ref
import regiontrack as rt
from regiontrack import plot

TERMS = ("zeta", "xr_dot", "xr_ddot", "s", "tau", "v_dot", "theta_hat_dot", "beta_hat_dot", "delta_dot")


def banking_motion(interpolation="cubic"):
    """A 3-D region that flies a curve, breathes, and banks and pitches about a turning axis (through
    r = 0, and past pi, where the rotation vector's series and closed forms both serve)."""
    times = [0.0, 4.0, 10.0, 18.0, 25.0]
    center = [[-4.0, 0.0, 0.0], [0.0, 2.0, 0.5], [5.0, 3.0, 1.0], [9.0, 0.0, 0.0], [12.0, -2.0, -0.5]]
    scale = [[1.0, 1.0, 1.0], [1.3, 0.9, 1.1], [1.1, 0.8, 1.2], [1.4, 1.0, 0.9], [1.2, 1.1, 1.0]]
    rotation = [[0.0, 0.0, 0.0], [0.5, -0.2, 0.3], [1.2, 0.4, 1.5], [0.3, 1.8, 2.9], [-0.2, 0.6, 1.0]]
    return rt.Motion(center=rt.Keyframes(times, center, interpolation), scale=rt.Keyframes(times, scale, interpolation),
                     rotation=rt.Keyframes(times, rotation, interpolation))


def assert_close(actual, expected, rtol, what):
    scale = max(np.max(np.abs(expected)), 1e-300)
    err = np.max(np.abs(actual - expected)) / scale
    assert err <= rtol, f"{what}: relative error {err:.3e} > {rtol}"


# -------------------------------------------------------------------------------------------------
# The curves
# -------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("times,values", [
    ([0.0, 2.0], [[1.0, -1.0], [3.0, 0.5]]),  # two keyframes: the straight line
    ([0.0, 1.0, 3.5], [0.0, 2.0, -1.0]),
    ([-2.0, 0.5, 1.0, 4.0, 4.2, 9.0], np.random.default_rng(1).normal(size=(6, 3))),
])
def test_cubic_keyframes_are_scipys_natural_spline_with_its_derivatives(times, values):
    kf = rt.Keyframes(times, values, "cubic")
    spline = CubicSpline(times, values, bc_type="natural")
    t = np.linspace(times[0], times[-1], 997, endpoint=False)
    scale = np.abs(values).max()
    for nu in (0, 1, 2):
        got, want = kf(t, nu), spline(t, nu)
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * scale * max(1.0, np.abs(want).max()))
    # The ends are natural (S'' = 0) and the spline interpolates the keyframes.
    np.testing.assert_allclose(kf(times[:-1]), np.asarray(values)[:-1], atol=1e-13 * scale)
    assert np.abs(kf(times[0], 2)).max() == 0.0
    # Outside [t_0, t_K-1) the end values hold and every rate is 0 (as for linear keyframes).
    outside = np.array([times[0] - 3.0, times[-1], times[-1] + 5.0])
    np.testing.assert_array_equal(kf(outside), np.asarray(values)[[0, -1, -1]])
    for nu in (1, 2):
        assert np.all(kf(outside, nu) == 0.0)


def test_motion_derivatives_of_cubic_parts_are_the_splines():
    motion = banking_motion()
    t = np.linspace(0.0, 24.9, 301)
    d = motion.derivatives(t)
    for key, nu in (("center", 0), ("center_dot", 1), ("center_ddot", 2)):
        want = CubicSpline(motion.center.times, motion.center.values, bc_type="natural")(t, nu)
        np.testing.assert_allclose(d[key], want, rtol=0, atol=1e-12 * np.abs(want).max())


def test_linear_keyframes_keep_their_curve_and_right_continuous_rate():
    kf = rt.Keyframes([1.0, 2.0, 4.0], [0.0, 1.0, 0.0])
    assert kf.interpolation == "linear" and kf == rt.Keyframes([1.0, 2.0, 4.0], [0.0, 1.0, 0.0], "linear")
    np.testing.assert_array_equal(kf(np.array([0.0, 1.0, 1.5, 2.0, 3.0, 4.0, 9.0])), [0, 0, 0.5, 1, 0.5, 0, 0])
    np.testing.assert_array_equal(kf(np.array([0.0, 1.0, 2.0, 3.0, 4.0]), 1), [0, 1, -0.5, -0.5, 0])
    assert np.all(kf(np.array([1.5, 2.0, 3.0]), 2) == 0.0)
    assert kf != rt.Keyframes([1.0, 2.0, 4.0], [0.0, 1.0, 0.0], "cubic")


# -------------------------------------------------------------------------------------------------
# A(t) and its derivatives
# -------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("interpolation", ["linear", "cubic"])
def test_a_is_s_inverse_r_transpose_with_r_from_scipy(interpolation):
    motion = banking_motion(interpolation)
    t = np.concatenate([np.linspace(-1.0, 26.0, 271), motion.rotation.times])
    d = motion.derivatives(t)
    R = Rotation.from_rotvec(motion.rotation(t)).as_matrix()
    A = np.swapaxes(R, 1, 2) / motion.scale(t)[:, :, None]
    np.testing.assert_allclose(d["A"], A, rtol=0, atol=2e-15 * np.abs(A).max())
    A_frame, x_o = motion.frame(t)
    np.testing.assert_array_equal(A_frame, d["A"])
    np.testing.assert_array_equal(x_o, d["center"])
    # A scalar time gives one frame.
    one = motion.derivatives(7.5)
    assert one["A"].shape == (3, 3) and one["center_ddot"].shape == (3,)
    np.testing.assert_array_equal(one["A_ddot"], motion.derivatives([7.5])["A_ddot"][0])


@pytest.mark.parametrize("interpolation", ["linear", "cubic"])
def test_a_rate_and_accel_are_finite_differences_and_the_reference(interpolation):
    motion = banking_motion(interpolation)
    h = 1e-5
    # Inside segments (the linear keyframes' rates jump at the knots; the cubic's A''' does).
    for t in (0.7, 2.9, 6.1, 13.3, 21.0, 24.4):
        d, plus, minus = (motion.derivatives(t + dt) for dt in (0.0, h, -h))
        scale = np.abs(d["A_ddot"]).max()
        np.testing.assert_allclose((plus["A"] - minus["A"]) / (2 * h), d["A_dot"], atol=1e-8 * scale)
        np.testing.assert_allclose((plus["A_dot"] - minus["A_dot"]) / (2 * h), d["A_ddot"], atol=1e-8 * scale)
        np.testing.assert_allclose((plus["center_dot"] - minus["center_dot"]) / (2 * h), d["center_ddot"],
                                   atol=1e-8 * max(1.0, np.abs(d["center_ddot"]).max()))
        tr = ref.transform(motion, t, 3)  # R', R'' from scipy's expm: nothing shared with the core
        for key, ref_key in (("A", "A"), ("A_dot", "A_dot"), ("A_ddot", "A_ddot"), ("center_ddot", "x_o_ddot")):
            np.testing.assert_allclose(d[key], tr[ref_key], rtol=0, atol=1e-13 * max(1.0, np.abs(tr[ref_key]).max()))
    if interpolation == "cubic":
        # C^2 at the interior knots: nothing the law uses jumps there.
        for t in motion.rotation.times[1:-1]:
            below, above = motion.derivatives(t - 1e-9), motion.derivatives(t + 1e-9)
            for key in ("A_dot", "A_ddot", "center_dot", "center_ddot"):
                np.testing.assert_allclose(below[key], above[key], atol=1e-7, err_msg=f"{key} at {t}")


def test_a_small_rotation_vector_is_exact():
    # The series below |r| = 2 rad: at r = 0 R = I, R' = [r']x, R'' = [r'']x + [r']x^2.
    times = [0.0, 1.0, 2.0]
    r = [[-1e-9, 2e-9, 0.0], [1e-9, 0.0, -3e-9], [0.3, -0.1, 0.2]]
    motion = rt.Motion(rotation=rt.Keyframes(times, r, "cubic"))
    for t in (0.2, 0.5, 0.999, 1.3, 1.9):
        d, tr = motion.derivatives(t, n=3), ref.transform(motion.resolved(3), t, 3)
        for key in ("A", "A_dot", "A_ddot"):
            np.testing.assert_allclose(d[key], tr[key], rtol=0, atol=1e-15 * max(1.0, np.abs(tr[key]).max()))


def test_a_rotation_about_z_is_the_angle():
    times = [0.0, 3.0, 7.0]
    phi = [0.0, 1.1, -0.4]
    by_angle = rt.Motion(scale=rt.Keyframes(times, [[1, 1, 1], [2, 0.5, 1.3], [1.5, 1, 1]], "cubic"),
                         angle=rt.Keyframes(times, phi, "cubic"))
    by_vector = rt.Motion(scale=by_angle.scale, rotation=rt.Keyframes(times, [[0, 0, p] for p in phi], "cubic"))
    t = np.linspace(0.0, 7.5, 77)
    a, b = by_angle.derivatives(t), by_vector.derivatives(t)
    for key in a:
        np.testing.assert_allclose(a[key], b[key], rtol=0, atol=1e-13 * max(1.0, np.abs(a[key]).max()), err_msg=key)


# -------------------------------------------------------------------------------------------------
# The closed loop against the reference
# -------------------------------------------------------------------------------------------------

def rotating_scenario(rng, motion=None, n=27, potential="logcosh"):
    lattice = ref.grid((3, 3, 3), 1.0, np.zeros(3))[:n]
    positions = lattice * 1.2 + rng.uniform(-0.05, 0.05, size=(n, 3)) + [-4.0, 0.0, 0.0]
    per_agent = lambda lo, hi: rng.uniform(lo, hi, size=n)  # noqa: E731
    region = rt.Region([rt.Ellipsoid([3.0, 2.5, 2.0]), rt.Halfspace([0.3, 0.0, 1.0], 1.5)], motion or banking_motion())
    return rt.Scenario(
        positions, region, velocities=rng.normal(0, 0.3, (n, 3)), potential=potential,
        k_g=per_agent(0.1, 0.4), k_p=0.5, sensing_range=1.0, min_distance=0.3, k_s=per_agent(0.5, 1.5),
        k_theta=per_agent(0.05, 0.2), k_beta=per_agent(0.05, 0.2), k_delta=per_agent(0.2, 0.8),
        alpha=per_agent(0.5, 1.5), mass=per_agent(0.5, 2.0), damping=per_agent(0.1, 1.0),
        mass_hat=per_agent(0.2, 1.0), damping_hat=per_agent(0.0, 0.5), beta_hat=per_agent(0.0, 0.3),
        delta=per_agent(1.0, 10.0), disturbance_amplitude=per_agent(0.05, 0.2),
        disturbance_frequency=per_agent(0.5, 1.5),
    )


@pytest.mark.parametrize("potential", ["logcosh", "quadratic"])
@pytest.mark.parametrize("interpolation", ["linear", "cubic"])
def test_evaluate_with_a_rotation_vector_matches_the_reference(potential, interpolation):
    rng = np.random.default_rng(zlib.crc32(f"rot-{potential}-{interpolation}".encode()))
    sc = rotating_scenario(rng, banking_motion(interpolation), potential=potential)
    sim = rt.Simulation(sc)
    checked_pairs = 0
    for t in rng.uniform(0.0, 27.0, size=8):
        x = sc.positions + rng.normal(0, 0.03, sc.positions.shape)
        v = rng.normal(0, 0.5, sc.positions.shape)
        theta = np.column_stack([rng.uniform(0.2, 2, sc.n_agents), rng.uniform(-0.5, 1, sc.n_agents)])
        state = (x, v, theta, rng.uniform(0, 1, sc.n_agents), rng.uniform(0.01, 5, sc.n_agents))
        expected = ref.evaluate(sc, t, *state)
        got = sim.evaluate(t, *state)
        for name in TERMS:
            assert_close(getattr(got, name), expected[name], 1e-10, f"{name} at t={t}")
        assert_close(sim.lyapunov(t, *state), ref.lyapunov(sc, t, *state), 1e-10, "V")
        checked_pairs += int(np.any(expected["rho"] != 0))
    assert checked_pairs > 0


def test_rk4_trajectory_with_a_rotation_vector_matches_the_reference():
    # 3 s of the banking motion: the region turns by about 0.4 rad about a tilted axis, pairs come in
    # and out of range and the neighbour list is kept and rebuilt.
    sc = rotating_scenario(np.random.default_rng(29))
    expected = ref.rk4(sc, 3.0, 0.01, record_every=7)
    sim = rt.Simulation(sc)
    got = sim.run(3.0, 0.01, record_every=7)
    np.testing.assert_array_equal(got.t, expected["t"])
    for name in ("x", "v", "tau", "zeta", "theta_hat", "beta_hat", "delta"):
        assert_close(got.__dict__[name], expected[name], 1e-9, name)
    assert 1 <= sim._core.neighbour_builds < 300 and np.isfinite(got.min_distance).any()


def test_every_cpu_path_gives_bitwise_the_same_rotating_run():
    sc = rotating_scenario(np.random.default_rng(3))
    before = rt.cpu_path()
    try:
        runs = {}
        for path in rt.cpu_paths():
            rt.set_cpu_path(path)
            runs[path] = rt.simulate(sc, 0.5, 0.01, record_every=5)
    finally:
        rt.set_cpu_path(before)
    scalar = {k: np.ascontiguousarray(a).view(np.uint64) for k, a in runs["scalar"].arrays().items()}
    for path, res in runs.items():
        for k, a in res.arrays().items():
            assert np.array_equal(np.ascontiguousarray(a).view(np.uint64), scalar[k]), (path, k)


def test_the_live_controller_follows_a_rotating_region():
    sc = rotating_scenario(np.random.default_rng(5))
    controller = rt.SwarmController(sc)
    state = rt.Simulation(sc).state()
    tau = controller.command(4.0, state["x"], state["v"])
    np.testing.assert_allclose(tau, rt.Simulation(sc).evaluate(4.0, **state).tau, rtol=1e-12, atol=1e-12)


# -------------------------------------------------------------------------------------------------
# The seed's experiment with cubic keyframes
# -------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def seed_runs():
    cubic = rt.Region([rt.Ball(4.0)], rt.scenarios.seed_motion(2, interpolation="cubic"))
    return (rt.simulate(rt.scenarios.paper_2d(), 40.0, 0.01),
            rt.simulate(rt.scenarios.paper_2d(region=cubic), 40.0, 0.01))


def test_cubic_seed_motion_goes_through_the_seed_waypoints():
    linear, cubic = rt.scenarios.seed_motion(2), rt.scenarios.seed_motion(2, interpolation="cubic")
    knots = np.array([0.0, 15.0, 30.0, 45.0])
    for part in ("scale", "angle"):
        np.testing.assert_array_equal(getattr(cubic, part).times, knots)
        np.testing.assert_allclose(getattr(cubic, part)(knots), getattr(linear, part)(knots), atol=1e-15)
    assert cubic.center == linear.center
    # No knot inside the seed's 40 s run: the rates may jump only at 0 and 45 s (and where the
    # centre's straight line ends, far later).
    np.testing.assert_array_equal(cubic.knots()[:2], [0.0, 45.0])
    np.testing.assert_array_equal(linear.knots()[:3], [0.0, 15.0, 30.0])
    slow = rt.scenarios.seed_motion(3, time_scale=2.0, interpolation="cubic")
    np.testing.assert_array_equal(slow.angle.times, 2.0 * knots)


def test_the_cubic_seed_run_has_no_knot_jumps_in_v_and_loses_the_knot_peaks(seed_runs):
    linear, cubic = seed_runs
    V_lin, V_cub = np.asarray(linear.lyapunov), np.asarray(cubic.lyapunov)
    rise_lin, rise_cub = np.diff(V_lin), np.diff(V_cub)
    # The piecewise-linear motion makes V jump up at the knots 15 s and 30 s.
    at_knots = [rise_lin[int(round(k / 0.01)) - 1] for k in (15.0, 30.0)]
    assert min(at_knots) > 1e-3 * V_lin[0], at_knots
    # The cubic one: V never rises by more than the integration error anywhere in the run (the
    # bound test_lyapunov.py holds the linear run to between its knots), as the linear run between
    # its knots.
    between = np.ones(len(rise_lin), bool)
    between[[1499, 2999]] = False
    assert rise_cub.max() <= 1e-6 * V_cub[0], rise_cub.max()
    assert rise_cub.max() <= 2.0 * rise_lin[between].max(), (rise_cub.max(), rise_lin[between].max())
    assert V_cub[-1] < 0.1 * V_cub[0]
    # Peak inputs: the knots' peaks (the largest inputs after the first seconds) go.
    peak_lin, peak_cub = linear.tau_norm.max(axis=1), cubic.tau_norm.max(axis=1)
    late = linear.t >= 5.0
    k = int(np.argmax(np.where(late, peak_lin, -1.0)))
    assert linear.t[k] in (15.0, 30.0)
    assert peak_cub[late].max() < 0.2 * peak_lin[late].max(), (peak_cub[late].max(), peak_lin[late].max())
    for knot in (15.0, 30.0):
        near = np.abs(linear.t - knot) <= 1.0
        assert peak_cub[near].max() < 0.1 * peak_lin[near].max()
    # The overall peak is the start's (robots outside the circle), in both runs, and no larger.
    assert linear.t[np.argmax(peak_lin)] < 2.0 and cubic.t[np.argmax(peak_cub)] < 2.0
    assert peak_cub.max() <= peak_lin.max()


def test_the_cubic_seed_runs_rises_are_integration_error():
    # Halving dt shrinks the largest rise of V (it is RK4's error, not the controller's).
    cubic = rt.Region([rt.Ball(4.0)], rt.scenarios.seed_motion(2, interpolation="cubic"))
    sc = rt.scenarios.paper_2d(region=cubic)
    worst = [np.diff(rt.simulate(sc, 40.0, dt, record_every=int(round(0.05 / dt)), record=("x",)).lyapunov).max()
             for dt in (0.01, 0.005)]
    assert worst[1] < 0.7 * worst[0], worst


# -------------------------------------------------------------------------------------------------
# Figures and the viewer draw the rotated region
# -------------------------------------------------------------------------------------------------

def test_the_boundary_of_a_rotating_region_is_the_rotated_outline():
    region = rt.Region([rt.Ellipsoid([3.0, 2.0, 1.0])], banking_motion())
    outline = plot.region_outline(region, 3, 25, 5)  # boundary's 3-D wireframe: max(points // 5, 25) points
    for t in (0.0, 6.0, 17.0, 30.0):
        R = Rotation.from_rotvec(region.motion.rotation(t)).as_matrix()
        S = np.diag(region.motion.scale(t))
        x_o = region.motion.center(t)
        for world, T in zip(plot.boundary(region, t, 3, 61, 5), outline):
            ok = np.isfinite(T).all(axis=1)
            np.testing.assert_allclose(world[ok], x_o + T[ok] @ (R @ S).T, atol=1e-12)


def test_the_viewer_page_carries_the_rotated_frames(tmp_path):
    from regiontrack import viewer

    sc = rotating_scenario(np.random.default_rng(2))
    res = rt.simulate(sc, 2.0, 0.05)
    meta, blobs = viewer._page_data(res, 50, 100)
    import base64

    A_inv = np.frombuffer(base64.b64decode(blobs["A_inv"]), dtype="<f4").reshape(-1, 3, 3)
    t = np.frombuffer(base64.b64decode(blobs["t"]), dtype="<f4").astype(float)
    motion = sc.region.motion
    R = Rotation.from_rotvec(motion.rotation(t)).as_matrix()
    np.testing.assert_allclose(A_inv, R * motion.scale(t)[:, None, :], atol=1e-5)
    assert meta["knots"] == []  # a cubic motion's knots are at its ends, outside the run
    page = tmp_path / "view.html"
    viewer.to_html(res, page)
    assert page.stat().st_size > 0


def test_knots_list_every_linear_time_and_a_cubic_parts_ends():
    motion = rt.Motion(center=rt.Keyframes([0.0, 5.0, 9.0], [[0, 0], [1, 1], [2, 0]], "cubic"),
                       angle=rt.Keyframes([2.0, 4.0, 6.0], [0.0, 1.0, 0.5]))
    np.testing.assert_array_equal(motion.knots(), [0.0, 2.0, 4.0, 6.0, 9.0])


# -------------------------------------------------------------------------------------------------
# Schema: to_dict, results files, pickles, TOML
# -------------------------------------------------------------------------------------------------

def test_a_rotating_cubic_motion_survives_dicts_pickles_and_results_files(tmp_path):
    motion = banking_motion()
    assert rt.Motion.from_dict(motion.to_dict()) == motion
    assert pickle.loads(pickle.dumps(motion)) == motion
    # Linear motions keep their dictionaries (files written before these keys existed read the same).
    seed = rt.scenarios.seed_motion(2)
    assert set(seed.to_dict()) == {"center", "scale", "angle"} and set(seed.to_dict()["angle"]) == {"times", "values"}
    res = rt.simulate(rotating_scenario(np.random.default_rng(8)), 0.2, 0.01, record_every=10)
    path = tmp_path / "run.npz"
    res.save(path)
    back = rt.load(path)
    assert back.scenario.region.motion == res.scenario.region.motion
    np.testing.assert_array_equal(back.x, res.x)


TOML_3D = """
[agents]
grid = {{ shape = [3, 3, 3], spacing = 1.2, center = [-4, 0, 0] }}
[[region.shapes]]
kind = "ellipsoid"
semi_axes = [3, 2.5, 2]
[region.motion.center]
times = [0, 10, 20]
values = [[-4, 0, 0], [2, 1, 0], [6, 0, 1]]
interpolation = "cubic"
[region.motion.rotation]
times = [0, 10, 20]
values = [[0, 0, 0], [20, 0, 10], [0, 30, 90]]
degrees = true
interpolation = "cubic"
{extra}
[run]
t_end = 0.2
"""


def test_toml_takes_cubic_keyframes_and_rotation_vectors(tmp_path):
    from regiontrack import _toml

    path = tmp_path / "bank.toml"
    path.write_text(TOML_3D.format(extra=""))
    sc, run = _toml.load_scenario(path)
    motion = sc.region.motion
    assert motion.center.interpolation == "cubic" and motion.rotation.interpolation == "cubic"
    assert motion.angle is None
    np.testing.assert_allclose(motion.rotation.values[2], np.radians([0, 30, 90]))
    rt.simulate(sc, run["t_end"], run["dt"])
    example = rt.scenarios.paper_3d()  # the docs' example file loads and runs
    del example
    sc2, run2 = _toml.load_scenario("docs/example_rotation.toml")
    assert sc2.region.motion.rotation is not None and sc2.dim == 3


@pytest.mark.parametrize("extra,message", [
    ("[region.motion.angle]\ntimes = [0]\nvalues = [0]", r"\[region.motion\].*angle.*rotation.*not both"),
    ("[region.motion.scale]\ntimes = [0, 1]\nvalues = [[1, 1, 1], [2, 2, 2]]\ninterpolation = \"spline\"",
     r"\[region.motion.scale\] interpolation"),
])
def test_toml_refuses_bad_motion_tables(tmp_path, extra, message):
    from regiontrack import _toml

    path = tmp_path / "bad.toml"
    path.write_text(TOML_3D.format(extra=extra))
    with pytest.raises(_toml.ScenarioFileError, match=message):
        _toml.load_scenario(path)


def test_toml_refuses_rotation_in_2d(tmp_path):
    from regiontrack import _toml

    path = tmp_path / "flat.toml"
    path.write_text("[agents]\npositions = [[0, 0], [2, 0]]\n[[region.shapes]]\nkind = \"ball\"\nradius = 4\n"
                    "[region.motion.rotation]\ntimes = [0]\nvalues = [[0, 0, 1]]\n")
    with pytest.raises(_toml.ScenarioFileError, match=r"\[region.motion.rotation\].*3-D"):
        _toml.load_scenario(path)


# -------------------------------------------------------------------------------------------------
# Bad input
# -------------------------------------------------------------------------------------------------

def test_bad_keyframes_and_motions_are_refused_naming_the_argument():
    with pytest.raises(ValueError, match=r"Keyframes.times: expected strictly increasing"):
        rt.Keyframes([0.0, 1.0, 1.0], [0.0, 1.0, 2.0], "cubic")
    with pytest.raises(ValueError, match=r"Keyframes.times: expected strictly increasing"):
        rt.Keyframes([0.0, 2.0, 1.0], [0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match=r"Keyframes.interpolation: expected 'linear' or 'cubic'"):
        rt.Keyframes([0.0, 1.0], [0.0, 1.0], "spline")
    with pytest.raises(TypeError, match=r"Keyframes.interpolation"):
        rt.Keyframes([0.0, 1.0], [0.0, 1.0], 3)
    with pytest.raises(ValueError, match=r"Keyframes: nu"):
        rt.Keyframes([0.0, 1.0], [0.0, 1.0])(0.5, 3)
    with pytest.raises(ValueError, match=r"Motion.rotation: expected rotation vectors of shape \(K, 3\)"):
        rt.Motion(rotation=rt.Keyframes([0.0, 1.0], [[0.0, 0.0], [1.0, 0.0]]))
    with pytest.raises(ValueError, match=r"Motion.rotation: expected rotation vectors of shape \(K, 3\)"):
        rt.Motion(rotation=rt.Keyframes([0.0, 1.0], [0.0, 1.0]))
    with pytest.raises(ValueError, match=r"Motion: expected angle .* or rotation .*not both"):
        rt.Motion(angle=rt.Keyframes([0.0], [0.0]), rotation=rt.Keyframes([0.0], [[0.0, 0.0, 1.0]]))
    with pytest.raises(ValueError, match=r"Motion.rotation: rotation vectors turn a 3-D region.*2-D"):
        rt.Motion(center=rt.Keyframes([0.0], [[0.0, 0.0]]), rotation=rt.Keyframes([0.0], [[0.0, 0.0, 1.0]]))
    with pytest.raises(TypeError, match=r"Motion.rotation: expected a Keyframes"):
        rt.Motion(rotation=[[0.0, 0.0, 1.0]])
    rotating = rt.Region([rt.Ball(4.0)], rt.Motion(rotation=rt.Keyframes([0.0], [[0.0, 0.0, 1.0]])))
    with pytest.raises(ValueError, match=r"region.motion.rotation: rotation vectors turn a 3-D region.*2-D"):
        rt.Scenario([[0.0, 0.0], [2.0, 0.0]], rotating)
    with pytest.raises(ValueError, match=r"Motion.derivatives: t.*finite"):
        banking_motion().derivatives([0.0, math.nan])


def test_a_cubic_scale_that_dips_below_zero_is_refused_where_it_dips():
    # Positive keyframes, but the natural spline overshoots below 0 near t = 2.42.
    scale = rt.Keyframes([0.0, 1.0, 2.0, 3.0], [[3.0, 1.0], [3.0, 1.0], [0.2, 1.0], [0.2, 1.0]], "cubic")
    sc = rt.scenarios.paper_2d(region=rt.Region([rt.Ball(4.0)], rt.Motion(scale=scale)))
    with pytest.raises(ValueError, match=r"motion.scale: .*cubic scale.*component 0 dipping to -1.59\d*e-1 at t = 2.4"):
        rt.simulate(sc, 0.1, 0.01)


def test_the_core_refuses_bad_motion_arguments():
    from regiontrack._simulation import core_arguments

    args = core_arguments(rotating_scenario(np.random.default_rng(4)))
    for change, error, message in [
        (dict(angle=(np.array([0.0]), np.array([0.0]))), ValueError, r"motion: .*not both"),
        (dict(rotation=(np.array([0.0]), np.zeros((1, 2)))), ValueError, r"motion.rotation.values"),
        (dict(rotation=(np.array([1.0, 0.0]), np.zeros((2, 3)))), ValueError, r"motion.rotation.times"),
        (dict(center=(np.array([0.0]), np.zeros((1, 3)), "quintic")), ValueError, r"center.interpolation"),
        (dict(center=np.zeros(3)), TypeError, r"center: expected \(times, values\)"),
    ]:
        with pytest.raises(error, match=message):
            rt._core.Core(**{**args, **change})
    flat = core_arguments(rt.scenarios.paper_2d())
    with pytest.raises(ValueError, match=r"motion.rotation: expected a 3-D motion"):
        rt._core.Core(**{**flat, "angle": None, "rotation": (np.array([0.0]), np.zeros((1, 3)))})
