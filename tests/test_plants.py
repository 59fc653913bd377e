"""The plants of the seed's eq. (1) (regiontrack.plants, docs/theory.md section 19): the core's terms
and trajectories against the independent NumPy reference (tests/reference.py) for every plant in 2-D
and 3-D, the regressor identity, the terrain's energy, the seed's run over hills, the live
controllers, and the checks of bad input."""
import zlib
from types import SimpleNamespace

import numpy as np
import pytest

import reference as ref
import regiontrack as rt
from regiontrack.plants import MassDamper, Terrain

TERMS = ("zeta", "xr_dot", "xr_ddot", "s", "tau", "v_dot", "theta_hat_dot", "beta_hat_dot", "delta_dot")

HILLS = [(0.6, (-1.0, 0.5), 1.2), (-0.4, (2.0, -1.0), 0.8), (0.9, (0.5, 2.5), 1.5)]

#: Every plant, by name: (plant, dims).
PLANTS = {
    "seed": (lambda d: MassDamper(), (2, 3)),
    "per_axis": (lambda d: MassDamper(per_axis=True), (2, 3)),
    "drag": (lambda d: MassDamper(drag=True), (2, 3)),
    "gravity": (lambda d: MassDamper(gravity=(0.0, -9.81) if d == 2 else (0.0, 0.0, -9.81)), (2, 3)),
    "all": (lambda d: MassDamper(per_axis=True, drag=True, gravity=np.linspace(-1.0, -9.81, d)), (2, 3)),
    "terrain": (lambda d: Terrain(HILLS), (2,)),
}
CASES = [(name, d) for name, (_, dims) in PLANTS.items() for d in dims]


def plant_scenario(name, dim, rng):
    plant = PLANTS[name][0](dim)
    side = 4 if dim == 2 else 3
    lattice = ref.grid((side,) * dim, 1.0, np.zeros(dim))
    n = len(lattice)
    positions = lattice * 1.3 + rng.uniform(-0.05, 0.05, size=(n, dim))
    positions[:, 0] -= 2.0
    per_agent = lambda lo, hi: rng.uniform(lo, hi, size=n)  # noqa: E731
    axis = (lambda lo, hi: rng.uniform(lo, hi, size=(n, dim))) if plant.per_axis else per_agent
    extra = dict(drag=axis(0.05, 0.4), drag_hat=axis(0.0, 0.2)) if plant.drag else {}
    motion = rt.Motion(rt.Keyframes([0.0, 10.0], np.array([[0.0] * dim, [3.0] + [1.0] * (dim - 1)])),
                       rt.Keyframes([0.0, 10.0], np.ones((2, dim))), rt.Keyframes([0.0, 10.0], [0.0, 0.5]))
    return rt.Scenario(
        positions, rt.Region([rt.Ball(3.0)], motion), velocities=rng.normal(0, 0.3, (n, dim)), plant=plant,
        k_g=per_agent(0.1, 0.4), k_p=0.5, sensing_range=1.0, min_distance=0.3, k_s=per_agent(0.5, 1.5),
        k_theta=per_agent(0.05, 0.2), k_beta=per_agent(0.05, 0.2), k_delta=per_agent(0.2, 0.8),
        alpha=per_agent(0.5, 1.5), mass=axis(0.5, 2.0), damping=axis(0.1, 1.0), mass_hat=axis(0.2, 1.0),
        damping_hat=axis(0.0, 0.5), beta_hat=per_agent(0.0, 0.3), delta=per_agent(1.0, 10.0),
        disturbance_amplitude=per_agent(0.05, 0.2), disturbance_frequency=per_agent(0.5, 1.5), **extra)


def random_state(sc, rng):
    p = len(sc.parameter_names)
    x = sc.positions + rng.normal(0, 0.03, sc.positions.shape)
    v = rng.normal(0, 0.5, sc.positions.shape)
    theta = rng.uniform(0.2, 2.0, (sc.n_agents, p))
    return x, v, theta, rng.uniform(0, 1, sc.n_agents), rng.uniform(0.01, 5, sc.n_agents)


def assert_close(actual, expected, rtol, what):
    scale = max(np.max(np.abs(expected)), 1e-300)
    err = np.max(np.abs(actual - expected)) / scale
    assert err <= rtol, f"{what}: relative error {err:.3e} > {rtol}"


def test_parameter_layout_and_names():
    assert MassDamper().parameter_names(2) == ("mass", "damping")
    assert MassDamper(drag=True).parameter_names(3) == ("mass", "damping", "drag")
    assert MassDamper(per_axis=True, drag=True).parameter_names(3) == (
        "mass_x", "mass_y", "mass_z", "damping_x", "damping_y", "damping_z", "drag_x", "drag_y", "drag_z")
    assert Terrain(HILLS).parameter_names(2) == ("mass", "damping")
    sc = plant_scenario("all", 3, np.random.default_rng(0))
    assert rt.Simulation(sc).state()["theta_hat"].shape == (sc.n_agents, 9)
    np.testing.assert_array_equal(rt.Simulation(sc).state()["theta_hat"], sc.theta_hat0())


@pytest.mark.parametrize("name,dim", CASES)
def test_core_terms_match_reference_at_random_states(name, dim):
    rng = np.random.default_rng(zlib.crc32(f"{name}-{dim}".encode()))
    sc = plant_scenario(name, dim, rng)
    sim = rt.Simulation(sc)
    for t in rng.uniform(0.0, 12.0, size=5):
        state = random_state(sc, rng)
        try:
            expected = ref.evaluate(sc, t, *state)
        except ref.ReferenceCollision:
            continue
        got = sim.evaluate(t, *state)
        for term in TERMS:
            assert_close(getattr(got, term), expected[term], 1e-9, f"{term} at t={t}")
        assert_close(sim.lyapunov(t, *state), ref.lyapunov(sc, t, *state), 1e-9, "V")


@pytest.mark.parametrize("name,dim", CASES)
def test_rk4_trajectory_matches_reference(name, dim):
    rng = np.random.default_rng(zlib.crc32(f"trajectory-{name}-{dim}".encode()))
    sc = plant_scenario(name, dim, rng)
    expected = ref.rk4(sc, 3.0, 0.01, record_every=10)
    got = rt.simulate(sc, 3.0, 0.01, record_every=10)
    for field in ("x", "v", "tau", "zeta", "theta_hat", "beta_hat", "delta"):
        assert got.__dict__[field].shape == expected[field].shape, field
        assert_close(got.__dict__[field], expected[field], 1e-8, field)


@pytest.mark.parametrize("name,dim", CASES)
def test_every_cpu_path_runs_each_plant_to_the_same_bits(name, dim):
    # Each plant without obstacles runs a fused pass compiled for its kind, in lanes of 8 robots on
    # the SIMD paths (3-D: 27 robots, a partial block) and one at a time on the scalar path.
    rng = np.random.default_rng(zlib.crc32(f"paths-{name}-{dim}".encode()))
    sc = plant_scenario(name, dim, rng)
    before = rt.cpu_path()
    runs = {}
    try:
        for path in rt.cpu_paths():
            rt.set_cpu_path(path)
            runs[path] = rt.simulate(sc, 0.5, 0.01, record_every=10).arrays()
    finally:
        rt.set_cpu_path(before)
    for path, arrays in runs.items():
        for field, values in runs["scalar"].items():
            np.testing.assert_array_equal(np.asarray(arrays[field]).view(np.uint64),
                                          np.asarray(values).view(np.uint64), err_msg=f"{path}: {field}")


@pytest.mark.parametrize("name,dim", CASES)
def test_regressor_identity(name, dim):
    """Y(x, x', x', x'') theta = tau - tau_d: the core's plant acceleration x'' under its own tau, put
    into the reference's regressor with the true theta, gives back tau - tau_d; and the reference's
    Y theta is its M xr'' + C xr' + D xr' + g at any xr', xr''."""
    rng = np.random.default_rng(zlib.crc32(f"identity-{name}-{dim}".encode()))
    sc = plant_scenario(name, dim, rng)
    sim = rt.Simulation(sc)
    x, v, theta_hat, beta_hat, delta = random_state(sc, rng)
    t = 1.3
    got = sim.evaluate(t, x, v, theta_hat, beta_hat, delta)
    model = ref.plant_model(sc)
    theta = ref.true_theta(sc, sc.n_agents, dim)
    expected = ref.evaluate(sc, t, x, v, theta_hat, beta_hat, delta)
    Y = ref.regressor(model, x, v, v, got.v_dot) if model is not None else np.stack([got.v_dot, v], axis=-1)
    assert_close(np.einsum("ijk,ik->ij", Y, theta), got.tau - expected["tau_d"], 1e-10, "Y theta")
    xr_dot, xr_ddot = rng.normal(size=x.shape), rng.normal(size=x.shape)
    M, C, D, g = ref.plant_matrices(model, theta, x, v)
    Y = ref.regressor(model, x, v, xr_dot, xr_ddot) if model is not None else np.stack([xr_ddot, xr_dot], -1)
    rhs = np.einsum("ijk,ik->ij", M, xr_ddot) + np.einsum("ijk,ik->ij", C + D, xr_dot) + g
    assert_close(np.einsum("ijk,ik->ij", Y, theta), rhs, 1e-12, "reference Y theta")


def test_terrain_matrices_satisfy_the_proofs_structure():
    """M' - 2C is skew-symmetric (M' by a central difference along x'), M(x) is symmetric positive
    definite, and grad h, H_h are h's derivatives (finite differences)."""
    rng = np.random.default_rng(5)
    x, v = rng.normal(size=(6, 2)), rng.normal(size=(6, 2))
    model = ref.plant_model(SimpleNamespace(plant=Terrain(HILLS)))
    theta = np.column_stack([rng.uniform(0.5, 2, 6), rng.uniform(0, 1, 6)])
    M, C, _, _ = ref.plant_matrices(model, theta, x, v)
    e = 1e-6
    ahead, behind = (ref.plant_matrices(model, theta, x + k * e * v, v)[0] for k in (1, -1))
    Mdot = (ahead - behind) / (2 * e)
    S = Mdot - 2 * C
    np.testing.assert_allclose(S, -np.swapaxes(S, 1, 2), atol=1e-7)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    h, grad, hess = ref.terrain_geometry(model["hills"], x)
    for k in range(2):
        dx = np.zeros(2)
        dx[k] = e
        hu, gu, _ = ref.terrain_geometry(model["hills"], x + dx)
        hd, gd, _ = ref.terrain_geometry(model["hills"], x - dx)
        np.testing.assert_allclose((hu - hd) / (2 * e), grad[:, k], atol=1e-8)
        np.testing.assert_allclose((gu - gd) / (2 * e), hess[:, :, k], atol=1e-8)
    np.testing.assert_allclose(h, Terrain(HILLS).height(x), rtol=1e-14)


def test_terrain_conserves_energy_without_damping_input_or_disturbance():
    """With eta = 0, tau = 0 (no gains, no estimates, no robust term) and tau_d = 0 the terrain plant
    conserves E = x'^T M(x) x' / 2 + m a0 h(x)."""
    plant = Terrain(HILLS)
    positions = np.array([[-2.0, 0.0], [1.0, 2.0], [3.0, -1.5]])
    velocities = np.array([[1.0, 0.3], [-0.5, -0.8], [0.2, 0.9]])
    sc = rt.Scenario(positions, rt.Region([rt.Ball(10.0)]), velocities=velocities, plant=plant, k_g=0.0,
                     k_p=0.0, k_s=0.0, k_theta=0.0, k_beta=0.0, mass=1.3, damping=0.0, mass_hat=0.0,
                     damping_hat=0.0, beta_hat=0.0, disturbance_amplitude=0.0, sensing_range=0.5,
                     min_distance=0.1)
    sim = rt.Simulation(sc)
    state = sim.state()
    assert np.all(sim.evaluate(0.0, **state).tau == 0.0)
    res = rt.simulate(sc, 5.0, 0.001, record_every=500)

    def energy(x, v):
        M, _, _, _ = ref.plant_matrices(ref.plant_model(sc), np.array([[1.3, 0.0]] * 3), x, v)
        return np.sum(0.5 * np.einsum("ij,ijk,ik->i", v, M, v) + 1.3 * 9.81 * plant.height(x))

    E = np.array([energy(x, v) for x, v in zip(res.x, res.v)])
    assert np.ptp(res.x[:, :, 0]) > 1.0  # the robots do travel over the hills
    assert np.max(np.abs(E - E[0])) <= 1e-9 * abs(E[0]), np.max(np.abs(E - E[0]))


def test_seed_experiment_over_hills_has_no_collision_and_v_rises_only_at_knots():
    sc = rt.scenarios.paper_hills()
    res = rt.simulate(sc, 40.0, 0.01, record_every=5, record=("x", "theta_hat"))
    assert res.complete
    knots = sc.region.motion.knots()
    spans_knot = np.array([np.any((knots > a) & (knots <= b)) for a, b in zip(res.t[:-1], res.t[1:])])
    V = res.lyapunov
    rises = np.diff(V)[~spans_knot]
    assert spans_knot.sum() >= 2
    assert rises.max() <= 1e-6 * V[0], rises.max()
    assert V[-1] < 0.5 * V[0]
    assert res.info["closest_distance"] > sc.min_distance
    heights = sc.plant.height(res.x)
    assert np.ptp(heights) > 0.3  # the swarm does climb


@pytest.mark.parametrize("name,dim", CASES)
def test_live_controllers_command_what_evaluate_gives(name, dim):
    rng = np.random.default_rng(zlib.crc32(f"live-{name}-{dim}".encode()))
    sc = plant_scenario(name, dim, rng)
    sim = rt.Simulation(sc)
    x, v, *_ = random_state(sc, rng)
    state = sim.state()
    expected = sim.evaluate(0.7, x, v, state["theta_hat"], state["beta_hat"], state["delta"])
    swarm = rt.SwarmController(sc)
    np.testing.assert_array_equal(swarm.command(0.7, x, v), expected.tau)
    np.testing.assert_array_equal(swarm.estimates()["theta_hat"], sc.theta_hat0())
    swarm.update(0.1)
    np.testing.assert_allclose(swarm.estimates()["theta_hat"], sc.theta_hat0() + 0.1 * expected.theta_hat_dot,
                               rtol=1e-14, atol=1e-15)
    robot = rt.RobotController(sc, 2)
    others = [j for j in range(sc.n_agents) if j != 2]
    tau = robot.command(0.7, x[2], v[2], x[others], v[others])
    np.testing.assert_allclose(tau, expected.tau[2], rtol=1e-12, atol=1e-14)
    assert robot.estimates()["theta_hat"].shape == (len(sc.parameter_names),)


def test_bad_plant_input_is_refused_naming_the_argument():
    rng = np.random.default_rng(1)
    sc = plant_scenario("per_axis", 3, rng)
    args = sc.arguments()
    with pytest.raises(ValueError, match="^mass: .*shape"):
        rt.Scenario(**{**args, "mass": np.ones((sc.n_agents, 2))})
    # The core names the parameter of the axis (and the agent) that breaks its rule.
    with pytest.raises(ValueError, match="^mass_y: .*> 0"):
        rt.Scenario(**{**args, "mass": [1.0, -1.0, 1.0]})
    with pytest.raises(ValueError, match=r"^damping_x\[0\]: .*>= 0"):
        rt.Scenario(**{**args, "damping": np.full((sc.n_agents, 3), -0.1)})
    seed = plant_scenario("seed", 3, rng).arguments()
    with pytest.raises(ValueError, match="^mass: .*per_axis"):
        rt.Scenario(**{**seed, "mass": [1.0, 2.0, 3.0]})
    with pytest.raises(ValueError, match="^hills"):
        rt.Scenario(**{**seed, "plant": Terrain(HILLS)})
    with pytest.raises(ValueError, match="^gravity"):
        rt.Scenario(**{**seed, "plant": MassDamper(gravity=(0.0, -9.81))})
    with pytest.raises(ValueError, match="^drag: .*without drag"):
        rt.Scenario(**{**seed, "drag": 0.3})
    with pytest.raises(TypeError, match="^plant"):
        rt.Scenario(**{**seed, "plant": "terrain"})
    with pytest.raises(TypeError, match="^per_axis"):
        MassDamper(per_axis=1)
    with pytest.raises(ValueError, match=r"^hills\[0\] width"):
        Terrain([(1.0, (0.0, 0.0), 0.0)])
    with pytest.raises(ValueError, match="^gravity"):
        MassDamper(gravity=[0.0, 0.0, 0.0, 1.0])


def test_a_refused_call_changes_nothing():
    rng = np.random.default_rng(2)
    sc = plant_scenario("all", 2, rng)
    sim = rt.Simulation(sc)
    before = sim.state()
    with pytest.raises(ValueError, match="^theta_hat"):
        sim.evaluate(0.0, before["x"], before["v"], before["theta_hat"][:, :2], before["beta_hat"], before["delta"])
    after = sim.state()
    for k in before:
        np.testing.assert_array_equal(before[k], after[k])
    swarm = rt.SwarmController(sc)
    estimates = swarm.estimates()
    with pytest.raises(ValueError, match="^theta_hat"):
        swarm.set_estimates(theta_hat=np.ones((sc.n_agents, 2)))
    np.testing.assert_array_equal(swarm.estimates()["theta_hat"], estimates["theta_hat"])


def test_default_plant_is_the_seed_bitwise():
    sc = rt.scenarios.paper_2d()
    a = rt.simulate(sc, 2.0, 0.01, record_every=20)
    b = rt.simulate(sc.replace(plant=MassDamper()), 2.0, 0.01, record_every=20)
    for field in ("x", "v", "tau", "theta_hat", "lyapunov"):
        np.testing.assert_array_equal(a.__dict__[field], b.__dict__[field])
    assert sc.to_dict() == rt.scenarios.paper_2d(plant=MassDamper()).to_dict()
    assert "plant" not in sc.to_dict()


@pytest.mark.parametrize("name,dim", [("all", 3), ("terrain", 2), ("drag", 2)])
def test_plant_scenarios_round_trip_through_their_document(name, dim):
    sc = plant_scenario(name, dim, np.random.default_rng(3))
    again = rt.Scenario.from_dict(sc.to_dict())
    assert again == sc
    assert again.plant == sc.plant


@pytest.mark.parametrize("name,dim,method", [("all", 3, "rk4"), ("terrain", 2, "dopri5"), ("per_axis", 2, "sampled")])
def test_a_checkpoint_continues_a_plant_run_bitwise(tmp_path, name, dim, method):
    sc = plant_scenario(name, dim, np.random.default_rng(4))
    kwargs = dict(method="dopri5") if method == "dopri5" else dict(control_period=0.05) if method == "sampled" else {}
    whole = rt.Simulation(sc).run(1.0, 0.01, record_every=10, **kwargs)
    first = rt.Simulation(sc)
    first.run(0.5, 0.01, record_every=10, **kwargs)
    path = first.save(tmp_path / "run.ckpt")
    resumed = rt.Simulation.load(path).run(1.0, 0.01, record_every=10, **kwargs)
    for field in ("x", "v", "theta_hat", "beta_hat", "lyapunov"):
        np.testing.assert_array_equal(resumed.__dict__[field], whole.__dict__[field])


@pytest.mark.parametrize("name,dim", [("all", 3), ("terrain", 2), ("per_axis", 2)])
def test_a_saved_plant_result_loads_back(tmp_path, name, dim):
    sc = plant_scenario(name, dim, np.random.default_rng(6))
    res = rt.simulate(sc, 0.3, 0.01, record_every=10)
    again = rt.load(res.save(tmp_path / "res.npz"))
    assert again.scenario == sc
    np.testing.assert_array_equal(again.theta_hat, res.theta_hat)
    uniform = sc.replace(mass=np.full(dim, 1.5) if sc.plant.per_axis else 1.5)
    assert rt.load(rt.simulate(uniform, 0.1, 0.01).save(tmp_path / "u.npz")).scenario == uniform
