"""No Rust panic reaches Python: constructors, the compiled core and `simulate`, fed wild floats,
shapes and types, answer with a result, a ValueError / TypeError, or a SimulationError /
CollisionError, and a result never holds NaN. (pyo3's PanicException derives from BaseException,
so `except Exception` would not even see one: it is a bug.)"""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import regiontrack as rt
from regiontrack._simulation import core_arguments
from regiontrack import _core

FUZZ = settings(max_examples=150, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large])
ALLOWED = (ValueError, TypeError, rt.SimulationError)

WILD_FLOATS = [math.nan, -math.nan, math.inf, -math.inf, 1e308, -1e308, 1.7976931348623157e308, -0.0, 0.0,
               5e-324, -5e-324, 2.2250738585072014e-308, 1e-300, 1e154, 1e-154]
wild_float = st.one_of(st.sampled_from(WILD_FLOATS), st.floats(allow_nan=True, allow_infinity=True), st.floats(-5, 5))
sane_float = st.floats(-3, 3)


def mostly(good, bad, odds=4):
    """`good` about odds times as often as `bad`."""
    return st.integers(0, odds).flatmap(lambda k: bad if k == 0 else good)

odd_value = st.one_of(
    st.none(), st.booleans(), st.text(max_size=3), st.complex_numbers(max_magnitude=10), st.integers(-10**400, 10**400),
    st.just([1.0, [2.0]]), st.just(object()), st.just(np.array([1, None], dtype=object)), st.just(b"1"),
)


def arrays_of(shape):
    """Arrays of the given shape, usually valid floats, sometimes wild ones or another dtype."""
    size = int(np.prod(shape))
    floats = st.lists(mostly(sane_float, wild_float, odds=2 * size), min_size=size, max_size=size)
    as_array = floats.map(lambda v: np.array(v, dtype=float).reshape(shape))
    other = st.one_of(
        floats.map(lambda v: np.array(v, dtype=float).reshape(shape).tolist()),
        st.just(np.zeros(shape, dtype=bool)), st.just(np.zeros(shape, dtype=complex)),
        st.just(np.zeros(shape, dtype=np.float32)), st.just(np.zeros(shape, dtype=object)),
        st.just(np.zeros(shape, dtype=np.int64)),
    )
    return mostly(as_array, other)


any_shape = st.lists(st.integers(0, 4), min_size=0, max_size=3).map(tuple)
any_array = st.one_of(any_shape.flatmap(arrays_of), odd_value)


def outcome(fn, *args, **kwargs):
    """fn(...) or the allowed exception; anything else (a PanicException above all) fails the test."""
    try:
        return fn(*args, **kwargs)
    except ALLOWED as exc:
        return exc
    except BaseException as exc:  # noqa: B902 - a panic is a BaseException
        if type(exc).__name__ == "PanicException":
            pytest.fail(f"Rust panic reached Python: {exc!r}")
        raise


def check_result(res):
    """A result holds no NaN; its per-agent fields, times and steps are finite."""
    if isinstance(res, BaseException):
        if hasattr(res, "result"):
            check_result(res.result)
        return
    for name, a in res.arrays().items():
        assert not np.isnan(a).any(), name
        if name in rt.FIELDS or name in ("t", "step"):
            assert np.all(np.isfinite(a)), name


def small_scenario(n=3, dim=2, **kw):
    rng = np.random.default_rng(n * 10 + dim)
    positions = np.array([np.arange(n) * 0.7, *[rng.uniform(-0.1, 0.1, n) for _ in range(dim - 1)]]).T
    kw.setdefault("region", rt.Region([rt.Ball(2.0)]))
    return rt.Scenario(positions, **kw)


PARAMETERS = ["k_g", "k_p", "sensing_range", "min_distance", "k_s", "k_theta", "k_beta", "k_delta", "alpha", "mass",
              "damping", "mass_hat", "damping_hat", "beta_hat", "delta", "disturbance_amplitude", "disturbance_frequency"]


@FUZZ
@given(name=st.sampled_from(PARAMETERS), value=st.one_of(wild_float, st.floats(0, 5), st.floats(0, 5), odd_value, any_array),
       dim=st.sampled_from([2, 3]), dt=mostly(st.sampled_from([0.01, 0.05]), wild_float))
def test_scenario_parameters_and_simulate(name, value, dim, dt):
    sc = outcome(small_scenario, dim=dim, **{name: value})
    if isinstance(sc, BaseException):
        assert name in str(sc) or "min_distance" in str(sc), str(sc)
        return
    if isinstance(dt, float) and math.isfinite(dt) and dt > 0:
        assume(0.05 / dt <= 200)
    check_result(outcome(rt.simulate, sc, 0.05, dt))


@FUZZ
@given(positions=st.one_of(any_array, st.integers(1, 4).flatmap(lambda n: arrays_of((n, 2))),
                           st.integers(1, 4).flatmap(lambda n: arrays_of((n, 3)))),
       velocities=st.one_of(st.none(), any_array), scale=wild_float, radius=wild_float)
def test_positions_velocities_and_region(positions, velocities, scale, radius):
    def build():
        p = np.asarray(positions, dtype=float) if isinstance(positions, np.ndarray) and positions.dtype == float else positions
        dim = np.shape(p)[-1] if np.ndim(p) == 2 and np.shape(p)[-1] in (2, 3) else 2
        motion = rt.Motion(scale=rt.Keyframes([0.0, 0.05], [[1.0] * dim, [scale] * dim]))
        return rt.Scenario(p, rt.Region([rt.Ball(radius)], motion), velocities=velocities)

    sc = outcome(build)
    if not isinstance(sc, BaseException):
        check_result(outcome(rt.simulate, sc, 0.1, 0.01))


@FUZZ
@given(kind=st.sampled_from(["Ball", "Ellipsoid", "Ring", "Halfspace", "Keyframes"]),
       a=st.one_of(wild_float, odd_value, any_array), b=st.one_of(wild_float, odd_value, any_array))
def test_shape_and_keyframe_constructors(kind, a, b):
    make = {"Ball": lambda: rt.Ball(a, b), "Ellipsoid": lambda: rt.Ellipsoid(a, b), "Ring": lambda: rt.Ring(a, b),
            "Halfspace": lambda: rt.Halfspace(a, b), "Keyframes": lambda: rt.Keyframes(a, b)}[kind]
    shape = outcome(make)
    if isinstance(shape, (rt.Ball, rt.Ellipsoid, rt.Ring, rt.Halfspace)):
        region = outcome(rt.Region, [shape])
        dim = outcome(region.dim)
        if dim in (None, 2, 3):
            sc = outcome(small_scenario, dim=dim or 2, region=region)
            if isinstance(sc, rt.Scenario):
                check_result(outcome(rt.simulate, sc, 0.03, 0.01))


# --- the compiled core, bypassing every Python check -----------------------------------------------

def core_kwargs(n=3):
    return core_arguments(small_scenario(n))


ARRAY_ARGS = {"positions": (3, 2), "velocities": (3, 2), "agent_params": (3, 10), "theta_hat": (3, 2),
              "beta_hat": (3,), "delta": (3,)}
core_value = {
    **{k: mostly(arrays_of(s), any_array) for k, s in ARRAY_ARGS.items()},
    "potential": st.one_of(st.sampled_from(["logcosh", "quadratic", "", "LOGCOSH"]), odd_value),
    "shapes": st.one_of(
        st.lists(st.tuples(st.sampled_from(["ball", "ellipsoid", "ring", "halfspace", "x"]),
                           st.lists(st.one_of(wild_float, st.floats(-3, 3)), max_size=5)), max_size=3),
        odd_value),
    "center": mostly(st.tuples(arrays_of((2,)), arrays_of((2, 2))), st.one_of(st.tuples(any_array, any_array), odd_value)),
    "scale": st.one_of(st.tuples(arrays_of((1,)), arrays_of((1, 2))), st.tuples(any_array, any_array), odd_value),
    "angle": st.one_of(st.tuples(arrays_of((2,)), arrays_of((2,))), st.tuples(any_array, any_array), odd_value),
    "k_p": mostly(wild_float, odd_value),
    "sensing_range": mostly(wild_float, odd_value),
    "min_distance": mostly(wild_float, odd_value),
}


@FUZZ
@given(data=st.data(), names=st.sets(st.sampled_from(sorted(core_value)), min_size=1, max_size=3))
def test_core_constructor(data, names):
    kwargs = core_kwargs()
    for name in sorted(names):
        kwargs[name] = data.draw(core_value[name], label=name)
    core = outcome(_core.Core, **kwargs)
    if isinstance(core, _core.Core):
        started = outcome(core.start, 0.05, 0.01, 1, ["x", "tau"])
        if not isinstance(started, BaseException):
            outcome(core.advance, 10)
        rec = core.recording()
        assert not any(np.isnan(a).any() for k, a in rec.items() if k in ("x", "tau", "t"))


METHOD_ARGS = {
    "t": st.one_of(wild_float, odd_value),
    "x": st.one_of(arrays_of((3, 2)), any_array), "v": st.one_of(arrays_of((3, 2)), any_array),
    "theta_hat": st.one_of(arrays_of((3, 2)), any_array), "beta_hat": st.one_of(arrays_of((3,)), any_array),
    "delta": st.one_of(arrays_of((3,)), any_array),
    "t_end": st.one_of(wild_float, odd_value), "dt": st.one_of(wild_float, odd_value),
    "record_every": st.one_of(st.integers(-3, 2**70), odd_value), "fields": st.one_of(st.lists(st.text(max_size=3)), odd_value),
    "steps": st.one_of(st.integers(-3, 2**70), odd_value), "restore_step": st.one_of(st.integers(-3, 2**70), odd_value),
}


@FUZZ
@given(data=st.data(), broken=st.sets(st.sampled_from(sorted(METHOD_ARGS)), max_size=2))
def test_core_methods(data, broken):
    """Every method of the core with one or two arguments broken and the rest valid."""
    core = _core.Core(**core_kwargs())
    a = dict(t=0.01, **core.state(), t_end=0.05, dt=0.01, record_every=1, fields=["x", "tau"], steps=10, restore_step=5)
    for name in sorted(broken):
        a[name] = data.draw(METHOD_ARGS[name], label=name)
    if isinstance(a["t_end"], float) and isinstance(a["dt"], float) and math.isfinite(a["t_end"]) and a["dt"] > 0:
        assume(a["t_end"] / a["dt"] <= 200)
    state = [a[k] for k in ("x", "v", "theta_hat", "beta_hat", "delta")]
    for terms in (outcome(core.evaluate, a["t"], *state), outcome(core.lyapunov, a["t"], *state)):
        if isinstance(terms, dict):
            assert all(np.isfinite(v).all() for v in terms.values())
        elif isinstance(terms, float):
            assert not math.isnan(terms)
    if not isinstance(outcome(core.start, a["t_end"], a["dt"], a["record_every"], a["fields"]), BaseException):
        outcome(core.advance, a["steps"])
    outcome(core.restore, a["dt"], a["restore_step"], *state)
    assert all(np.isfinite(v).all() for v in core.state().values())
    rec = core.recording()
    assert not any(np.isnan(v).any() for k, v in rec.items() if k in ("x", "tau", "t"))
    if core.total_steps is not None and not core.finished:
        outcome(core.advance, 5)


@FUZZ
@given(t_end=mostly(st.floats(0, 0.1), st.one_of(wild_float, odd_value)),
       dt=mostly(st.floats(1e-3, 0.1), st.one_of(wild_float, odd_value)),
       record_every=mostly(st.integers(-3, 5), st.one_of(st.integers(-3, 2**70), odd_value)),
       record=st.one_of(st.none(), st.lists(st.sampled_from([*rt.FIELDS, "q"]), max_size=3), odd_value))
def test_run_arguments(t_end, dt, record_every, record):
    if isinstance(t_end, float) and isinstance(dt, float) and math.isfinite(t_end) and dt > 0:
        assume(t_end / dt <= 200)
    sim = rt.Simulation(small_scenario())
    check_result(outcome(sim.run, t_end, dt, record_every=record_every, record=record))
