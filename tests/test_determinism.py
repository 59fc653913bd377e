"""The same scenario gives bitwise the same result on every run, in one piece or several, and for
every thread count (each agent sums over its neighbours in one fixed order)."""
import os
import subprocess
import sys
import textwrap

import numpy as np

import regiontrack as rt


def assert_identical(a, b):
    assert a.arrays().keys() == b.arrays().keys()
    for name, x in a.arrays().items():
        assert np.array_equal(x, getattr(b, name)), name
    assert a == b
    assert a.info == b.info  # the run-wide extremes and counts too


def test_repeated_runs_are_bitwise_identical():
    sc = rt.scenarios.paper_2d()
    assert_identical(rt.simulate(sc, 0.5, 0.01), rt.simulate(sc, 0.5, 0.01))
    sim = rt.Simulation(sc)
    first = sim.run(0.5, 0.01)
    sim.reset()
    assert_identical(first, sim.run(0.5, 0.01))


def test_a_run_in_pieces_equals_a_run_in_one():
    sc = rt.scenarios.paper_3d()
    whole = rt.simulate(sc, 0.2, 0.01)
    sim = rt.Simulation(sc)
    sim.run(0.07, 0.01)
    sim.run(0.13, 0.01)
    assert_identical(whole, sim.run(0.2, 0.01))


def test_a_pickled_simulation_continues_identically():
    import pickle

    sc = rt.scenarios.paper_2d()
    whole = rt.Simulation(sc)
    whole.run(0.2, 0.01)
    sim = rt.Simulation(sc)
    sim.run(0.1, 0.01)
    copy = pickle.loads(pickle.dumps(sim))
    copy.run(0.2, 0.01)
    for name, a in whole.state().items():
        assert np.array_equal(a, copy.state()[name]), name


CHILD = textwrap.dedent("""
    import sys
    import regiontrack as rt
    out = sys.argv[1]
    rt.simulate(rt.scenarios.swarm(5000), 0.2, 0.01, record_every=4).save(out + "-2d.npz")
    rt.simulate(rt.scenarios.swarm(4000, dim=3), 0.1, 0.01, record_every=5).save(out + "-3d.npz")
    rt.simulate(rt.scenarios.swarm(5000), 0.2, 0.01, record_every=4, method="dopri5").save(out + "-dopri5.npz")
    rt.simulate(rt.scenarios.swarm(5000), 0.2, 0.005, record_every=4, control_period=0.01, measurement_noise=0.01,
                latency=1).save(out + "-sampled.npz")
""")


def run_with_threads(threads, out):
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    # The timeout guards against a hang, not a speed limit: a loaded host runs the child many times slower.
    subprocess.run([sys.executable, "-c", CHILD, str(out)], env=env, check=True, timeout=900)


def test_results_do_not_depend_on_the_thread_count(tmp_path):
    run_with_threads(1, tmp_path / "one")
    run_with_threads(2, tmp_path / "two")
    for dim in ("2d", "3d", "dopri5", "sampled"):
        one, two = rt.load(tmp_path / f"one-{dim}.npz"), rt.load(tmp_path / f"two-{dim}.npz")
        assert one.complete and two.complete
        assert_identical(one, two)
    # ... and on the thread count of this process (whatever it is).
    here = rt.simulate(rt.scenarios.swarm(5000), 0.2, 0.01, record_every=4)
    assert_identical(here, rt.load(tmp_path / "one-2d.npz"))


def _bits(result):
    """Every recorded array as its raw 64-bit patterns (so -0.0 != 0.0 and NaN == NaN)."""
    return {name: np.ascontiguousarray(x).view(np.uint64) for name, x in result.arrays().items()}


def test_every_cpu_path_gives_bitwise_the_same_results():
    # The engine runs blocks of 8 robots in SIMD lanes (plain SSE2, AVX2 or AVX-512 code) or one
    # robot at a time ("scalar"); each lane does the scalar path's operations in its order, so the
    # results agree to the last bit, here for a 2-D swarm that is not a whole number of blocks, the
    # paper's 3-D run (robots outside the region) and per-robot gains.
    before = rt.cpu_path()
    paths = rt.cpu_paths()
    assert paths[0] == "scalar" and "baseline" in paths and before == paths[-1]
    gains = np.linspace(0.5, 1.5, 49)
    cases = [
        (rt.scenarios.swarm(1001), 0.3),
        (rt.scenarios.paper_3d(), 1.0),
        (rt.scenarios.paper_2d(k_s=gains, sigma_theta=0.01, sigma_beta=0.1, delta_min=1e-3), 1.0),
    ]
    try:
        for sc, t_end in cases:
            runs = {}
            for path in paths:
                rt.set_cpu_path(path)
                assert rt.cpu_path() == path
                runs[path] = rt.simulate(sc, t_end, 0.01, record_every=5)
            scalar = _bits(runs["scalar"])
            for path, result in runs.items():
                got = _bits(result)
                for name in scalar:
                    assert np.array_equal(scalar[name], got[name]), (path, name)
                assert result.info == runs["scalar"].info, path
    finally:
        rt.set_cpu_path(before)


def test_an_unknown_cpu_path_is_refused_and_changes_nothing():
    import pytest

    before = rt.cpu_path()
    with pytest.raises(ValueError, match="cpu_path"):
        rt.set_cpu_path("neon")
    assert rt.cpu_path() == before
