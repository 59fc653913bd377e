"""Runs that stop early: Ctrl-C, a diverging integration, a collision. The exception says what
happened, carries everything recorded up to the last good step (`exc.result`), and the Simulation
keeps its last good state, so the user can inspect it or go on."""
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import regiontrack as rt

PER_AGENT = ("x", "v", "tau", "zeta", "theta_hat", "beta_hat", "delta")


def assert_finite_result(res):
    """No NaN anywhere; every per-agent field, time and V finite (min_distance may be inf: no pair near)."""
    assert len(res.t) >= 1
    for name, a in res.arrays().items():
        assert not np.isnan(a).any(), name
        if name != "min_distance":
            assert np.all(np.isfinite(a)), name
    assert np.all(np.diff(res.step) > 0)


def assert_finite_state(sim):
    for name, a in sim.state().items():
        assert np.all(np.isfinite(a)), name


# --- Ctrl-C ------------------------------------------------------------------------------------------

CHILD = textwrap.dedent("""
    import sys, time
    import regiontrack as rt
    sim = rt.Simulation(rt.scenarios.swarm(20000))
    print("built", flush=True)
    try:
        sim.run(1000.0, 0.01, record_every=10, record=["x"])
    except KeyboardInterrupt as exc:
        res = exc.result
        print("interrupted", time.monotonic(), len(res.t), res.x.shape[0], res.complete, sim.step, flush=True)
        sys.exit(3)
    print("finished", flush=True)
""")


def test_sigint_stops_a_long_run_within_a_second_and_keeps_the_partial_result():
    child = subprocess.Popen([sys.executable, "-c", CHILD], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "built"
        time.sleep(1.0)
        assert child.poll() is None, child.stderr.read()
        sent = time.monotonic()
        child.send_signal(signal.SIGINT)
        out, err = child.communicate(timeout=10)
        ended = time.monotonic()
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == 3, (out, err)
    word, caught_at, records, x_records, complete, steps = out.split()
    assert word == "interrupted"
    # Answered within a second of the signal (the chunks are ~0.1 s), the process gone within two.
    assert float(caught_at) - sent < 1.0, float(caught_at) - sent
    assert ended - sent < 2.0, ended - sent
    assert int(records) >= 2 and int(x_records) == int(records)
    assert complete == "False" and int(steps) > 0


# --- a simulated Ctrl-C in process, then carrying on ---------------------------------------------------

class InterruptingCore:
    """The real core, with a KeyboardInterrupt raised instead of the `after`-th advance()."""

    def __init__(self, core, after):
        self._core, self.calls, self.after = core, 0, after

    def advance(self, n):
        self.calls += 1
        if self.calls == self.after:
            raise KeyboardInterrupt
        return self._core.advance(min(n, 3))

    def __getattr__(self, name):
        return getattr(self._core, name)


def test_an_interrupted_simulation_continues_to_the_same_result():
    sc = rt.scenarios.paper_2d()
    whole = rt.simulate(sc, 0.5, 0.01)
    sim = rt.Simulation(sc)
    real = sim._core
    sim._core = InterruptingCore(real, after=5)
    with pytest.raises(KeyboardInterrupt) as info:
        sim.run(0.5, 0.01)
    partial = info.value.result
    assert not partial.complete and 1 < len(partial.t) < len(whole.t)
    assert_finite_result(partial)
    assert_finite_state(sim)
    np.testing.assert_array_equal(partial.x, whole.x[: len(partial.t)])
    assert sim.step == partial.step[-1]
    sim._core = real
    assert sim.run(0.5, 0.01) == whole


# --- diverging runs and collisions ----------------------------------------------------------------------

@pytest.mark.parametrize("change, dt, t_end", [
    (dict(), 0.5, 40.0),             # dt far too large
    (dict(k_g=1e6), 0.01, 2.0),      # a huge region gain
    (dict(k_s=1e9), 0.05, 2.0),      # a huge feedback gain
])
def test_a_diverging_run_ends_in_a_clear_error_not_nan(change, dt, t_end):
    sc = rt.scenarios.paper_2d().replace(**change)
    sim = rt.Simulation(sc)
    with pytest.raises(rt.SimulationError) as info:
        sim.run(t_end, dt)
    exc = info.value
    text = str(exc)
    assert "t = " in text and "smaller dt or gentler gains" in text
    if isinstance(exc, rt.CollisionError):
        assert "agents" in text and "min_distance" in text
    else:
        assert "agent" in text and "non-finite" in text
    assert_finite_result(exc.result)
    assert not exc.result.complete
    assert_finite_state(sim)
    # Going on with the same dt fails again, the same way, from the same state.
    with pytest.raises(type(exc)) as again:
        sim.run(t_end, dt)
    assert str(again.value) == text
    assert again.value.result == exc.result
    # A reset goes back to the start; for the too-large dt, a sensible one then works.
    sim.reset()
    assert sim.step == 0 and np.array_equal(sim.state()["x"], sc.positions)
    if not change:
        assert_finite_result(sim.run(0.05, 0.01))


def test_collision_error_names_both_agents_and_the_time():
    # Two agents driven head-on with no repulsion (k_p = 0) must meet inside min_distance.
    sc = rt.Scenario([[-1.0, 0.0], [1.0, 0.0]], rt.Region([rt.Ball(5.0)]), velocities=[[3.0, 0.0], [-3.0, 0.0]],
                     k_p=0.0, k_s=0.0, k_g=0.0, k_theta=0.0, k_beta=0.0, damping=0.0, disturbance_amplitude=0.0)
    sim = rt.Simulation(sc)
    with pytest.raises(rt.CollisionError, match=r"collision at t = 0\.\d+: agents 0 and 1 are .* apart in T-space") as info:
        sim.run(1.0, 0.01)
    assert "smaller dt or gentler gains" in str(info.value)
    res = info.value.result
    assert_finite_result(res)
    assert np.all(res.min_distance > 0.4)
    assert_finite_state(sim)
    with pytest.raises(rt.CollisionError):
        sim.run(1.0, 0.01)


def test_non_finite_error_names_the_agent_and_the_time():
    sc = rt.scenarios.paper_2d().replace(k_g=1e6)
    with pytest.raises(rt.SimulationError, match=r"non-finite .* of agent \d+ at t = \d") as info:
        rt.simulate(sc, 2.0, 0.01)
    assert not isinstance(info.value, rt.CollisionError)


def test_error_classes():
    assert issubclass(rt.CollisionError, rt.SimulationError)
    assert issubclass(rt.SimulationError, RuntimeError)
