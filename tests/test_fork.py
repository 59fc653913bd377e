"""Processes forked after the parent ran the engine: multiprocessing's default start method on Linux
before Python 3.14. The child gets a fresh thread pool (the parent's threads do not exist in it) and
computes bitwise what the parent computes."""
import concurrent.futures as cf
import multiprocessing
import os
import warnings

import numpy as np
import pytest

import regiontrack as rt

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")

# A hung child fails the test after this long instead of hanging the suite.
HANG_GUARD_SECONDS = 120


def swarm():
    # More than one chunk of 512 robots, so every pass is split among the pool's workers.
    return rt.scenarios.swarm(1500)


def final_state(scenario):
    res = rt.simulate(scenario, 0.05, 0.01, record_every=5, record=("x", "v", "tau"))
    return res.x, res.v, res.tau, res.peak_tau, os.getpid()


def fork_context():
    # Python 3.12+ warns that forking a process with threads may deadlock: the point of these tests.
    warnings.filterwarnings("ignore", message=".*fork.*", category=DeprecationWarning)
    return multiprocessing.get_context("fork")


def test_a_fork_pool_after_the_parent_ran_the_engine_computes_the_same_bits():
    sc = swarm()
    expected = final_state(sc)  # the parent's pool exists from here on
    with warnings.catch_warnings():
        with fork_context().Pool(2) as pool:
            answers = pool.map_async(final_state, [sc, sc, sc]).get(timeout=HANG_GUARD_SECONDS)
    for x, v, tau, peak, pid in answers:
        assert pid != os.getpid()
        np.testing.assert_array_equal(x, expected[0])
        np.testing.assert_array_equal(v, expected[1])
        np.testing.assert_array_equal(tau, expected[2])
        assert peak == expected[3]


def test_rt_sweep_on_a_fork_process_pool_executor_matches_the_parent():
    scenarios = [rt.scenarios.paper_2d().replace(k_s=k) for k in (0.5, 1.0)] + [swarm()]
    with cf.ThreadPoolExecutor(1) as threads:  # the parent's own rows, on its own pool
        expected = rt.sweep(scenarios, t_end=0.05, dt=0.01, record_every=1, executor=threads)
    with warnings.catch_warnings():
        executor = cf.ProcessPoolExecutor(max_workers=2, mp_context=fork_context())
        try:
            # rt.sweep given the fork executor, and rt.sweep run inside one of its workers.
            nested = executor.submit(_sweep_on_threads, scenarios)
            rows = rt.sweep(scenarios, t_end=0.05, dt=0.01, record_every=1, executor=executor)
            nested = nested.result(timeout=HANG_GUARD_SECONDS)
        except BaseException:  # a hung worker is killed, so that the failure does not hang too
            for p in list((getattr(executor, "_processes", None) or {}).values()):
                p.kill()
            raise
        finally:
            executor.shutdown(wait=True, cancel_futures=True)
    assert all(r["ok"] for r in expected), expected
    assert rows == expected
    assert nested == expected


def test_a_forked_child_builds_scenarios_and_live_controllers():
    sc = swarm()
    rt.simulate(sc, 0.02, 0.01)
    ctrl = rt.SwarmController(sc)
    expected = ctrl.command(0.0, sc.positions, sc.velocities)
    with warnings.catch_warnings():
        with fork_context().Pool(1) as pool:
            got = pool.apply_async(_command_in_child, (sc,)).get(timeout=HANG_GUARD_SECONDS)
    np.testing.assert_array_equal(got, expected)


def _sweep_on_threads(scenarios):
    with cf.ThreadPoolExecutor(1) as threads:
        return rt.sweep(scenarios, t_end=0.05, dt=0.01, record_every=1, executor=threads)


def _command_in_child(sc):
    rt.scenarios.swarm(600)  # the lattice is built on the pool too
    return rt.SwarmController(sc).command(0.0, sc.positions, sc.velocities)


def test_a_forked_child_loads_and_continues_a_checkpoint(tmp_path):
    sc = swarm()
    sim = rt.Simulation(sc)
    sim.run(0.03, 0.01)
    path = sim.save(tmp_path / "c.rtck")  # the neighbour list is built again on loading
    expected = rt.simulate(sc, 0.06, 0.01)
    with warnings.catch_warnings():
        with fork_context().Pool(1) as pool:
            got = pool.apply_async(_continue, (path,)).get(timeout=HANG_GUARD_SECONDS)
    assert got == expected and got.info == expected.info


def _continue(path):
    return rt.Simulation.load(path).run(0.06, 0.01)
