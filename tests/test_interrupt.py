"""Runs that stop early: Ctrl-C, a diverging integration, a collision. The exception says what
happened, carries everything recorded up to the last good step (`exc.result`), and the Simulation
keeps its last good state, so the user can inspect it or go on."""
import queue
import signal
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

import regiontrack as rt

PER_AGENT = ("x", "v", "tau", "zeta", "theta_hat", "beta_hat", "delta")


def assert_finite_result(res):
    """No NaN anywhere; every per-agent field, time and V finite (nearest_distance may be inf: no pair near)."""
    assert len(res.t) >= 1
    for name, a in res.arrays().items():
        assert not np.isnan(a).any(), name
        if name != "nearest_distance":
            assert np.all(np.isfinite(a)), name
    assert np.all(np.diff(res.step) > 0)


def assert_finite_state(sim):
    for name, a in sim.state().items():
        assert np.all(np.isfinite(a)), name


# --- Ctrl-C ------------------------------------------------------------------------------------------

# The child says "running" from inside the run loop, once a record beyond the first exists: the
# signal then always lands in Simulation.run's chunk loop. (Signalling on a timer was flaky: a
# SIGINT landing before the loop, e.g. while start() reserves the recording, is a KeyboardInterrupt
# without .result; on a loaded machine the timer can fire before the run has begun.) Python's
# default SIGINT handler is installed (it may be inherited as ignored) before the marker is printed.
CHILD = textwrap.dedent("""
    import signal, sys
    import regiontrack as rt
    import regiontrack._simulation as simulation_module

    RECORD_EVERY = 50
    # A process started from a background job of a non-interactive shell (as CI may run this suite)
    # inherits SIGINT ignored, and Python then installs no handler: Ctrl-C would be lost. Install it.
    signal.signal(signal.SIGINT, signal.default_int_handler)

    class RunningMarker:
        # Stands in for the progress bar: Simulation.run calls update() after every chunk.
        def __init__(self, total, **kwargs):
            self.total, self.done, self.said = total, kwargs.get("initial", 0), False

        def update(self, n):
            self.done += n
            if not self.said and self.done > RECORD_EVERY:
                self.said = True
                print("running", self.total, flush=True)

        def close(self):
            pass

    simulation_module.progress_bar = RunningMarker
    sim = rt.Simulation(rt.scenarios.swarm(20000))
    print("built", flush=True)
    try:
        sim.run(1000.0, 0.01, record_every=RECORD_EVERY, record=["beta_hat"], progress=True)
    except KeyboardInterrupt as exc:
        res = exc.result
        print("interrupted", len(res.t), res.beta_hat.shape[0], res.complete, sim.step, flush=True)
        sys.exit(3)
    print("finished", flush=True)
""")

# Guards against a hang only; nothing here asserts how long anything took. The run itself would
# take far longer than the guard, so a run that ignored Ctrl-C would end here, failing.
HANG_GUARD_SECONDS = 120


def _lines(stream):
    """The stream's lines, read by a thread into a queue, so the test can wait with a timeout."""
    lines = queue.Queue()

    def pump():
        for line in stream:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=pump, daemon=True).start()
    return lines


def _next_line(lines, what, child=None):
    try:
        line = lines.get(timeout=HANG_GUARD_SECONDS)
    except queue.Empty:
        pytest.fail(f"the child printed no {what!r} line")
    if line is None:
        # Say why: the child's exit status and what it wrote to stderr.
        err = child.stderr.read() if child is not None else ""
        status = child.wait(timeout=HANG_GUARD_SECONDS) if child is not None else None
        pytest.fail(f"the child ended (status {status}) before printing {what!r}: {err[-3000:]}")
    return line.split()


def test_sigint_stops_a_long_run_and_keeps_the_partial_result():
    child = subprocess.Popen([sys.executable, "-c", CHILD], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = _lines(child.stdout)
        assert _next_line(lines, "built", child) == ["built"]
        word, total_steps = _next_line(lines, "running", child)
        assert word == "running"
        child.send_signal(signal.SIGINT)
        answer = _next_line(lines, "interrupted", child)
        child.wait(timeout=HANG_GUARD_SECONDS)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    err = child.stderr.read()
    assert child.returncode == 3, (answer, err)
    word, records, beta_records, complete, steps = answer
    assert word == "interrupted"
    # Stopped mid-run with what it had recorded: step 0 and at least one more record.
    assert int(records) >= 2 and int(beta_records) == int(records)
    assert complete == "False" and 50 < int(steps) < int(total_steps)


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
    message = r"collision at t = 0\.\d+: agents 0 and 1 are .* apart in T-space"
    with pytest.raises(rt.CollisionError, match=message) as info:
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
