"""Every argument is checked at the Python boundary and again in Rust, and every error names the
argument, the expected form and what was given."""
import re

import numpy as np
import pytest

import regiontrack as rt
from regiontrack import _core
from regiontrack._scenario import AGENT_PARAMETERS, DEFAULTS
from regiontrack._simulation import core_arguments


def raises(exc, name, fn, /, *args, **kwargs):
    """fn(...) raises `exc` whose message starts with (or names) `name` and says expected/got."""
    with pytest.raises(exc, match=re.escape(name)) as info:
        fn(*args, **kwargs)
    text = str(info.value)
    assert "expected" in text and "got" in text, text
    return text


def region2(**kw):
    return rt.Region([rt.Ball(3.0)], **kw)


POS = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])


def scenario(**kw):
    kw.setdefault("positions", POS)
    kw.setdefault("region", region2())
    return rt.Scenario(**kw)


# --- positions, velocities, region, potential -------------------------------------------------

@pytest.mark.parametrize("positions, exc", [
    (np.zeros(3), ValueError),                 # 1-D
    (np.zeros((2, 2, 2)), ValueError),         # 3-D
    (np.zeros((3, 1)), ValueError),            # dimension 1
    (np.zeros((3, 4)), ValueError),            # dimension 4
    (np.zeros((0, 2)), ValueError),            # no agent
    ([[0.0, np.nan], [1.0, 1.0]], ValueError),
    ([[0.0, np.inf], [1.0, 1.0]], ValueError),
    ([[0.0, 10**400], [1.0, 1.0]], ValueError),
    ([[0.0, 0.0], [1.0]], ValueError),         # ragged
    ("0 0", TypeError),
    (None, TypeError),
    (np.array([[1 + 1j, 0], [0, 1]]), TypeError),
    (np.array([[True, False], [False, True]]), TypeError),
    ([["0", "1"], ["1", "0"]], TypeError),
    (np.array([[0.0, None], [1.0, 1.0]], dtype=object), TypeError),
])
def test_positions(positions, exc):
    raises(exc, "positions", scenario, positions=positions)


def test_velocities():
    raises(ValueError, "velocities", scenario, velocities=np.zeros((2, 2)))
    raises(ValueError, "velocities", scenario, velocities=np.full((3, 2), np.nan))
    raises(ValueError, "velocities", scenario, velocities=np.zeros((3, 3)))


def test_region_and_potential():
    raises(TypeError, "region", scenario, region=rt.Ball(1.0))
    raises(ValueError, "potential", scenario, potential="cosh")
    raises(ValueError, "potential", scenario, potential=None)


def test_motion_and_shape_dimension_must_match_the_agents():
    motion3 = rt.Motion(center=rt.Keyframes([0.0], [[0.0, 0.0, 0.0]]))
    raises(ValueError, "motion", scenario, region=rt.Region([rt.Ball(3.0)], motion3))
    raises(ValueError, "region", scenario, region=rt.Region([rt.Ball(3.0, center=[0.0, 0.0, 0.0])]))
    raises(ValueError, "region", scenario, region=rt.Region([rt.Ellipsoid([1.0, 2.0, 3.0])]))
    with pytest.raises(ValueError, match="dimension"):
        rt.Region([rt.Ball(3.0, center=[0.0, 0.0])], motion3).dim()


# --- the pair potential and the per-agent parameters --------------------------------------------

def test_pair_potential_parameters():
    raises(ValueError, "k_p", scenario, k_p=-0.1)
    raises(ValueError, "k_p", scenario, k_p=[0.5, 0.5, 0.6])  # one value for all agents
    raises(ValueError, "sensing_range", scenario, sensing_range=0.0)
    raises(ValueError, "sensing_range", scenario, sensing_range=-1.0)
    raises(ValueError, "min_distance", scenario, min_distance=0.0)
    raises(ValueError, "min_distance", scenario, min_distance=1.0, sensing_range=1.0)
    raises(ValueError, "min_distance", scenario, min_distance=2.0, sensing_range=1.0)
    raises(TypeError, "sensing_range", scenario, sensing_range="1")
    raises(ValueError, "sensing_range", scenario, sensing_range=np.inf)


@pytest.mark.parametrize("name, minimum, strict", AGENT_PARAMETERS)
def test_per_agent_parameters(name, minimum, strict):
    default = DEFAULTS[name]
    raises(ValueError, name, scenario, **{name: [default, default]})          # wrong length
    raises(ValueError, name, scenario, **{name: np.full((3, 2), default)})    # wrong shape
    raises(ValueError, name, scenario, **{name: [default, np.nan, default]})  # not finite
    raises(ValueError, name, scenario, **{name: np.inf})
    raises(TypeError, name, scenario, **{name: "1"})
    raises(TypeError, name, scenario, **{name: True})
    raises(TypeError, name, scenario, **{name: 1 + 2j})
    if minimum is not None:
        below = minimum if strict else minimum - 1.0
        raises(ValueError, name, scenario, **{name: below})
        raises(ValueError, name, scenario, **{name: [default, below, default]})
    sc = scenario(**{name: [default, default, default]})  # an (N,) array is fine
    assert getattr(sc, name).shape == (3,)


def test_signs_of_plant_and_gains():
    raises(ValueError, "mass", scenario, mass=0.0)
    raises(ValueError, "mass", scenario, mass=-1.0)
    for gain in ("k_g", "k_s", "k_theta", "k_beta", "k_delta", "alpha", "damping", "delta"):
        raises(ValueError, gain, scenario, **{gain: -1e-9})
    scenario(k_g=0.0, k_s=0.0, k_theta=0.0, k_beta=0.0, k_delta=0.0, damping=0.0)  # zero gains are allowed


# --- shapes, keyframes, motion, region -----------------------------------------------------------

def test_shapes():
    for bad in (0.0, -1.0, np.nan, np.inf):
        raises(ValueError, "Ball.radius", rt.Ball, bad)
    raises(TypeError, "Ball.radius", rt.Ball, "1")
    raises(ValueError, "Ball.center", rt.Ball, 1.0, [0.0, np.nan])
    raises(ValueError, "Ellipsoid.semi_axes", rt.Ellipsoid, [1.0, 0.0])
    raises(ValueError, "Ellipsoid.semi_axes", rt.Ellipsoid, [1.0, -2.0])
    raises(ValueError, "Ellipsoid.semi_axes", rt.Ellipsoid, [[1.0, 2.0]])
    raises(ValueError, "Ring.inner", rt.Ring, 2.0, 1.0)
    raises(ValueError, "Ring.inner", rt.Ring, 1.0, 1.0)
    raises(ValueError, "Ring.inner", rt.Ring, 0.0, 1.0)
    raises(ValueError, "Ring.outer", rt.Ring, 1.0, np.inf)
    raises(ValueError, "Halfspace.normal", rt.Halfspace, [0.0, 0.0], 1.0)
    raises(ValueError, "Halfspace.offset", rt.Halfspace, [1.0, 0.0], np.nan)
    raises(ValueError, "Ellipsoid", lambda: rt.Ellipsoid([1.0, 2.0], center=[0.0, 0.0, 0.0]).dim())
    rt.Halfspace([1e-200, 0.0], 0.0)  # tiny but not zero: fine (Rust agrees, see test_core_* below)


def test_keyframes():
    raises(ValueError, "K.times", rt.Keyframes, [0.0, 0.0], [1.0, 2.0], name="K")
    raises(ValueError, "K.times", rt.Keyframes, [1.0, 0.0], [1.0, 2.0], name="K")
    raises(ValueError, "K.times", rt.Keyframes, [], [], name="K")
    raises(ValueError, "K.times", rt.Keyframes, [0.0, np.nan], [1.0, 2.0], name="K")
    raises(ValueError, "K.values", rt.Keyframes, [0.0, 1.0], [1.0, 2.0, 3.0], name="K")
    raises(ValueError, "K.values", rt.Keyframes, [0.0, 1.0], [[1.0, 2.0]], name="K")
    raises(ValueError, "K.values", rt.Keyframes, [0.0, 1.0], np.zeros((2, 2, 2)), name="K")
    raises(ValueError, "K.values", rt.Keyframes, [0.0, 1.0], [1.0, np.inf], name="K")
    raises(ValueError, "K.values", rt.Keyframes, [0.0, 1.0], [[1.0], [2.0, 3.0]], name="K")
    rt.Keyframes([-1e308, 1e308], [0.0, 1.0])  # a span that overflows is still increasing


def test_motion():
    raises(TypeError, "Motion.center", rt.Motion, center=[[0.0, 0.0]])
    raises(ValueError, "Motion.scale", rt.Motion, scale=rt.Keyframes([0.0, 1.0], [[1.0, 1.0], [0.0, 1.0]]))
    raises(ValueError, "Motion.scale", rt.Motion, scale=rt.Keyframes([0.0], [[1.0, -1.0]]))
    raises(ValueError, "Motion.angle", rt.Motion, angle=rt.Keyframes([0.0], [[0.0, 1.0]]))
    raises(ValueError, "Motion.center", rt.Motion, center=rt.Keyframes([0.0], [0.0]))
    raises(ValueError, "Motion", rt.Motion, center=rt.Keyframes([0.0], [[0.0, 0.0]]),
           scale=rt.Keyframes([0.0], [[1.0, 1.0, 1.0]]))


def test_region():
    raises(ValueError, "Region.shapes", rt.Region, [])
    raises(TypeError, "Region.shapes", rt.Region, [rt.Ball(1.0), "ball"])
    raises(TypeError, "Region.shapes", rt.Region, 3)
    raises(TypeError, "Region.motion", rt.Region, [rt.Ball(1.0)], motion="still")
    raises(ValueError, "shape.kind", rt._shapes.shape_from_dict, {"kind": "torus"})


# --- agents that start at or inside min_distance -------------------------------------------------

def test_agents_starting_inside_min_distance_in_t_space():
    close = np.array([[0.0, 0.0], [0.3, 0.0], [5.0, 5.0]])
    text = raises(ValueError, "positions", rt.Simulation, scenario(positions=close, region=rt.Region([rt.Ball(10.0)])))
    assert "agents 0 and 1" in text and "min_distance" in text
    same = np.array([[1.0, 1.0], [1.0, 1.0]])
    raises(ValueError, "positions", rt.Simulation, scenario(positions=same))
    exactly = np.array([[0.0, 0.0], [0.4, 0.0]])  # at min_distance counts as a collision
    raises(ValueError, "positions", rt.Simulation, scenario(positions=exactly))
    # 0.5 apart in x, but the region is scaled by 2: T-distance 0.25 < 0.4.
    scaled = rt.Region([rt.Ball(3.0)], rt.Motion(scale=rt.Keyframes([0.0], [[2.0, 2.0]])))
    text = raises(ValueError, "positions", rt.Simulation, scenario(positions=[[0.0, 0.0], [0.5, 0.0]], region=scaled))
    assert "agents 0 and 1" in text
    rt.Simulation(scenario(positions=[[0.0, 0.0], [0.5, 0.0]]))  # 0.5 > 0.4 unscaled: fine


# --- run, evaluate, Simulation --------------------------------------------------------------------

@pytest.fixture(scope="module")
def sim():
    return rt.Simulation(scenario())


@pytest.mark.parametrize("kwargs, exc, name", [
    (dict(t_end=-1.0), ValueError, "t_end"),
    (dict(t_end=np.nan), ValueError, "t_end"),
    (dict(t_end=np.inf), ValueError, "t_end"),
    (dict(t_end="1"), TypeError, "t_end"),
    (dict(t_end=10**400), ValueError, "t_end"),
    (dict(dt=0.0), ValueError, "dt"),
    (dict(dt=-0.01), ValueError, "dt"),
    (dict(dt=np.nan), ValueError, "dt"),
    (dict(dt=np.inf), ValueError, "dt"),
    (dict(dt=None), TypeError, "dt"),
    (dict(dt=5e-324), ValueError, "dt"),  # below the input bound (t_end / dt would overflow)
    (dict(dt=1e-16), ValueError, "t_end / dt"),   # too many steps
    (dict(record_every=0), ValueError, "record_every"),
    (dict(record_every=-1), ValueError, "record_every"),
    (dict(record_every=2**70), ValueError, "record_every"),
    (dict(record_every=1.5), TypeError, "record_every"),
    (dict(record_every=True), TypeError, "record_every"),
    (dict(record="position"), ValueError, "record"),
    (dict(record=["x", "q"]), ValueError, "record"),
    (dict(record=5), TypeError, "record"),
])
def test_run_arguments(sim, kwargs, exc, name):
    args = dict(t_end=0.05, dt=0.01)
    args.update(kwargs)
    raises(exc, name, sim.run, **args)
    raises(exc, name, rt.simulate, sim.scenario, **args)


def test_simulation_and_evaluate_arguments(sim):
    raises(TypeError, "scenario", rt.Simulation, "paper_2d")
    state = sim.state()
    raises(ValueError, "t", sim.evaluate, np.nan, **state)
    raises(ValueError, "x", sim.evaluate, 0.0, **dict(state, x=np.zeros((2, 2))))
    raises(ValueError, "v", sim.evaluate, 0.0, **dict(state, v=np.full((3, 2), np.inf)))
    raises(ValueError, "theta_hat", sim.evaluate, 0.0, **dict(state, theta_hat=np.zeros((3, 3))))
    raises(ValueError, "beta_hat", sim.lyapunov, 0.0, **dict(state, beta_hat=np.zeros(4)))
    raises(ValueError, "delta", sim.lyapunov, 0.0, **dict(state, delta=[np.nan] * 3))
    terms = sim.evaluate(0.0, **state)
    assert np.all(np.isfinite(terms.tau))


def test_continuing_with_another_dt_asks_for_reset():
    s = rt.Simulation(scenario())
    s.run(0.02, 0.01)
    raises(ValueError, "dt", s.run, 0.04, 0.02)
    raises(ValueError, "t_end", s.run, 0.01, 0.01)  # before the current time
    s.reset()
    s.run(0.04, 0.02)


# --- the Rust checks, called directly (no Python validation in between) ------------------------

def core_kwargs(sc=None):
    return core_arguments(sc or scenario())


def scenario_params():
    return dict(core_kwargs()["params"])


def params_with(column, value):
    """The core's params dict with agent 1's `column` set to `value` (the column becomes an array)."""
    params = dict(core_kwargs()["params"])
    n = core_kwargs()["positions"].shape[0]
    array = np.full(n, params[column], dtype=float)
    array[1] = value
    params[column] = array
    return params


F = np.array
CORE_CASES = [
    (dict(positions=np.zeros((3, 4))), ValueError, "positions"),
    (dict(positions=np.zeros((0, 2))), ValueError, "positions"),
    (dict(positions=np.zeros(3)), ValueError, "positions"),
    (dict(positions=F([[0.0, 0.0], [1.0, np.nan], [0.0, 1.0]])), ValueError, "positions"),
    (dict(positions=F([[0.0, 0.0], [0.1, 0.0], [0.0, 1.0]])), ValueError, "positions"),  # inside min_distance
    (dict(velocities=np.zeros((2, 2))), ValueError, "velocities"),
    (dict(velocities=np.full((3, 2), np.inf)), ValueError, "velocities"),
    (dict(potential="cosh"), ValueError, "potential"),
    (dict(shapes=[]), ValueError, "region.shapes"),
    (dict(shapes=[("torus", [1.0])]), ValueError, "shape kind"),
    (dict(shapes=[("ball", [1.0])]), ValueError, "ball parameters"),
    (dict(shapes=[("ball", [0.0, 0.0, 0.0])]), ValueError, "Ball.radius"),
    (dict(shapes=[("ball", [np.nan, 0.0, 0.0])]), ValueError, "Ball.radius"),
    (dict(shapes=[("ball", [1.0, 0.0, np.inf])]), ValueError, "Ball.center"),
    (dict(shapes=[("ball", [10**400, 0.0, 0.0])]), ValueError, "ball parameters[0]"),
    (dict(shapes=[("ellipsoid", [1.0, -1.0, 0.0, 0.0])]), ValueError, "Ellipsoid.semi_axes"),
    (dict(shapes=[("ring", [2.0, 1.0, 0.0, 0.0])]), ValueError, "Ring.inner"),
    (dict(shapes=[("ring", [0.0, 1.0, 0.0, 0.0])]), ValueError, "Ring.inner"),
    (dict(shapes=[("halfspace", [0.0, 0.0, 1.0])]), ValueError, "Halfspace.normal"),
    (dict(shapes=[("halfspace", [1.0, 0.0, np.nan])]), ValueError, "Halfspace.offset"),
    (dict(center=(F([0.0, 0.0]), F([[0.0, 0.0], [1.0, 1.0]]))), ValueError, "motion.center.times"),
    (dict(center=(F([1.0, 0.0]), F([[0.0, 0.0], [1.0, 1.0]]))), ValueError, "motion.center.times"),
    (dict(center=(F([]), F([]).reshape(0, 2))), ValueError, "motion.center.times"),
    (dict(center=(F([0.0, 1.0]), F([[0.0, 0.0]]))), ValueError, "motion.center.values"),
    (dict(center=(F([0.0]), F([[0.0, 0.0, 0.0]]))), ValueError, "motion.center.values"),
    (dict(center=(F([0.0]), F([[0.0, np.nan]]))), ValueError, "motion.center.values"),
    (dict(scale=(F([0.0]), F([[1.0, 0.0]]))), ValueError, "motion.scale.values"),
    (dict(scale=(F([0.0]), F([[1.0, -2.0]]))), ValueError, "motion.scale.values"),
    (dict(angle=(F([0.0]), F([[0.0, 1.0]]))), ValueError, "motion.angle.values"),
    (dict(angle=(F([np.inf]), F([0.0]))), ValueError, "motion.angle.times"),
    (dict(k_p=-1.0), ValueError, "k_p"),
    (dict(k_p=np.nan), ValueError, "k_p"),
    (dict(k_p=10**400), ValueError, "k_p"),
    (dict(k_p=True), TypeError, "k_p"),
    (dict(k_p="0.5"), TypeError, "k_p"),
    (dict(sensing_range=0.0), ValueError, "sensing_range"),
    (dict(sensing_range=np.inf), ValueError, "sensing_range"),
    (dict(min_distance=-0.1), ValueError, "min_distance"),
    (dict(min_distance=1.0, sensing_range=1.0), ValueError, "min_distance"),
    (dict(params={k: val for k, val in scenario_params().items() if k != "k_s"}), ValueError, "k_s"),
    (dict(params=dict(scenario_params(), mass=np.ones(2))), ValueError, "mass"),
    (dict(params=dict(scenario_params(), mass="1")), TypeError, "mass"),
    (dict(params=params_with("mass", 0.0)), ValueError, "mass[1]"),
    (dict(params=params_with("damping", -1.0)), ValueError, "damping[1]"),
    (dict(params=params_with("k_s", -1.0)), ValueError, "k_s[1]"),
    (dict(params=params_with("sigma_beta", -1.0)), ValueError, "sigma_beta[1]"),
    (dict(params=params_with("k_g", np.nan)), ValueError, "k_g"),
    (dict(params=dict(scenario_params(), delta_min=-1.0)), ValueError, "delta_min"),
    (dict(theta_hat=np.zeros((3, 3))), ValueError, "theta_hat"),
    (dict(beta_hat=F([0.0, np.nan, 0.0])), ValueError, "beta_hat"),
    (dict(delta=np.zeros(2)), ValueError, "delta"),
]


@pytest.mark.parametrize("override, exc, name", CORE_CASES)
def test_core_constructor_checks(override, exc, name):
    kwargs = core_kwargs()
    kwargs.update(override)
    raises(exc, name, _core.Core, **kwargs)


@pytest.mark.parametrize("override", [
    dict(positions=np.zeros((3, 2), dtype=np.int64)),
    dict(positions=np.zeros((3, 2), dtype=np.float32)),
    dict(positions=POS.tolist()),
    dict(positions=POS.astype(object)),
    dict(positions=POS.astype(complex)),
    dict(positions=None),
    dict(potential=None),
    dict(shapes="ball"),
    dict(shapes=[("ball", ["1", 0.0, 0.0])]),
    dict(center=None),
    dict(sensing_range=None),
    dict(delta="1"),
])
def test_core_constructor_wrong_types(override):
    kwargs = core_kwargs()
    kwargs.update(override)
    with pytest.raises(TypeError):
        _core.Core(**kwargs)


def test_core_reads_non_contiguous_arrays_as_their_values():
    # Fortran order, a strided view and broadcast (stride-0) arrays are copied value by value: the
    # Core built from them evaluates to the bits of one built from contiguous copies.
    kwargs = core_kwargs()
    n = kwargs["positions"].shape[0]
    odd = dict(kwargs)
    odd["positions"] = np.asfortranarray(kwargs["positions"])
    velocities = np.zeros((n, 4))
    velocities[:, ::2] = [0.1, -0.2]
    odd["velocities"] = velocities[:, ::2]
    odd["beta_hat"] = np.broadcast_to(0.25, (n,))
    odd["delta"] = np.broadcast_to(np.asarray(kwargs["delta"], float)[:1], (n,))
    odd["theta_hat"] = np.broadcast_to(np.asarray(kwargs["theta_hat"], float)[:1], (n, 2))
    plain = {k: np.ascontiguousarray(v) if isinstance(v, np.ndarray) else v for k, v in odd.items()}
    assert not odd["velocities"].flags["C_CONTIGUOUS"] and odd["beta_hat"].strides == (0,)
    state = dict(x=POS.copy(), v=np.full((n, 2), 0.05), theta_hat=np.zeros((n, 2)), beta_hat=np.zeros(n),
                 delta=np.ones(n))
    got, want = _core.Core(**odd).state(), _core.Core(**plain).state()
    for key in want:
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)
    for t in (0.0, 0.5):
        got = _core.Core(**odd).evaluate(t, **state)
        want = _core.Core(**plain).evaluate(t, **state)
        for key in want:
            np.testing.assert_array_equal(got[key], want[key], err_msg=key)
    for name in ("positions", "velocities"):
        with pytest.raises(ValueError, match=name):
            _core.Core(**{**odd, name: np.broadcast_to(np.nan, (n, 2))})


def test_core_method_checks():
    core = _core.Core(**core_kwargs())
    state = dict(x=POS.copy(), v=np.zeros((3, 2)), theta_hat=np.zeros((3, 2)), beta_hat=np.zeros(3), delta=np.ones(3))
    raises(ValueError, "plan", core.advance, 1)  # before start()
    for args, exc, name in [
        ((-1.0, 0.01, 1, []), ValueError, "t_end"),
        ((np.nan, 0.01, 1, []), ValueError, "t_end"),
        ((1.0, 0.0, 1, []), ValueError, "dt"),
        ((1.0, np.inf, 1, []), ValueError, "dt"),
        ((1.0, 1e-13, 1, []), ValueError, "t_end / dt"),
        ((1.0, 0.01, 0, []), ValueError, "record_every"),
        ((1.0, 0.01, -1, []), ValueError, "record_every"),
        ((1.0, 0.01, 2**70, []), ValueError, "record_every"),
        ((1.0, 0.01, True, []), TypeError, "record_every"),
        ((1.0, 0.01, 1.0, []), TypeError, "record_every"),
        ((1.0, 0.01, 1, ["q"]), ValueError, "record"),
        ((10**400, 0.01, 1, []), ValueError, "t_end"),
    ]:
        raises(exc, name, core.start, *args)
    for t in (np.nan, np.inf, 10**400):
        raises(ValueError, "t", core.evaluate, t, *state.values())
        raises(ValueError, "t", core.lyapunov, t, *state.values())
    raises(ValueError, "x", core.evaluate, 0.0, np.zeros((3, 3)), *list(state.values())[1:])
    raises(ValueError, "delta", core.evaluate, 0.0, *list(state.values())[:4], np.full(3, np.nan))
    core.start(0.02, 0.01, 1, ["x"])
    raises(ValueError, "max_steps", core.advance, -1)
    raises(TypeError, "max_steps", core.advance, "1")
    assert core.advance(10) == 2 and core.finished
    raises(ValueError, "dt", core.restore, 0.0, 1, *state.values())
    raises(ValueError, "step", core.restore, 0.01, -1, *state.values())
    raises(ValueError, "step", core.restore, 0.01, 2**64, *state.values())
    raises(ValueError, "x", core.restore, 0.01, 1, np.full((3, 2), np.nan), *list(state.values())[1:])
    # The evaluate at a state in collision says so.
    with pytest.raises(rt.CollisionError, match=r"agents 0 and 1"):
        core.evaluate(0.0, np.zeros((3, 2)) + [[0, 0], [0.1, 0], [0, 1]], *list(state.values())[1:])


def test_halfspace_with_a_tiny_normal_is_accepted_in_rust_too():
    sc = scenario(region=rt.Region([rt.Halfspace([1e-200, 0.0], 5.0)]))
    rt.simulate(sc, 0.02, 0.01)


def test_a_run_beyond_memory_is_a_memory_error_naming_its_largest_part_and_changes_nothing():
    s = rt.Simulation(scenario())
    first = s.run(0.05, 0.01)
    # 5e10 records cannot fit in memory: refused before any step, by the core's budget.
    with pytest.raises(MemoryError, match="the recording") as info:
        s.run(1e9, 0.01)
    assert "GB" in str(info.value)
    assert s.step == 5 and s.result() == first
    # The refused run left the simulation as it was: it continues as if never asked.
    s.run(0.1, 0.01)
    assert len(s.result().t) == 11
