"""rt.sweep on concurrent.futures executors (process pool, threads, dask.distributed), pickling, the
convergence_time metric and the `regiontrack sweep` command."""
import concurrent.futures as cf
import csv
import pickle
import time

import numpy as np
import pytest

import regiontrack as rt
from regiontrack import _sweep
from regiontrack._sweep import convergence_time, default_executor, run_one, sweep
from regiontrack.summary import summarize

T_END, DT = 2.0, 0.01


def small_grid():
    base = rt.scenarios.paper_2d()
    return [base.replace(k_s=a, k_theta=b) for a in (0.5, 1.0) for b in (0.05, 0.2)]


def pair(**kw):
    """Two robots in Ball(4), 2 apart."""
    return rt.Scenario([[-1.0, 0.0], [1.0, 0.0]], rt.Region([rt.Ball(4.0)]), **kw)


def colliding():
    """No repulsion (k_p = 0) and heading at each other: a CollisionError at t ~ 0.6 s."""
    return pair(velocities=[[2.0, 0.0], [-2.0, 0.0]], k_p=0.0)


# Module-level metrics: the spawned workers import this module to unpickle them.
def finished_at(result):
    return time.time()


def final_speed(result):
    return float(np.abs(result.v[-1]).max())


def broken(result):
    raise RuntimeError("boom")


@pytest.fixture(scope="module")
def pool():
    with default_executor(2) as ex:
        yield ex


# ---------------------------------------------------------------------------------------------------
# Pickling: everything that travels to a worker.

def test_scenario_and_result_pickle():
    sc = rt.scenarios.paper_2d().replace(k_s=0.3)
    assert pickle.loads(pickle.dumps(sc)) == sc
    res = rt.simulate(sc, 0.5, DT, record_every=5)
    back = pickle.loads(pickle.dumps(res))
    assert back == res and back.complete == res.complete and summarize(back) == summarize(res)


def test_simulation_pickles_with_its_state():
    sc = rt.scenarios.paper_2d()
    fresh = pickle.loads(pickle.dumps(rt.Simulation(sc)))
    assert fresh.step == 0 and fresh.scenario == sc
    sim = rt.Simulation(sc)
    sim.run(0.5, DT, record_every=10)
    back = pickle.loads(pickle.dumps(sim))
    assert back.step == sim.step == 50 and back.time == sim.time
    for k, a in sim.state().items():
        np.testing.assert_array_equal(back.state()[k], a)
    # Both go on identically from the restored state (the recording itself does not travel).
    sim.run(1.0, DT, record_every=10)
    back.run(1.0, DT, record_every=10)
    for k, a in sim.state().items():
        np.testing.assert_array_equal(back.state()[k], a)
    np.testing.assert_array_equal(back.result().x[-1], sim.result().x[-1])


# ---------------------------------------------------------------------------------------------------
# Sweeps.

def test_dask_and_default_pool_agree():
    distributed = pytest.importorskip("dask.distributed")
    scenarios = small_grid()
    metrics = [convergence_time(0.1)]
    local = sweep(scenarios, t_end=T_END, dt=DT, metrics=metrics)  # its own spawned pool
    # Worker processes, so the scenarios and the worker function really are pickled across.
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        remote = sweep(scenarios, t_end=T_END, dt=DT, metrics=metrics, executor=client.get_executor())
    assert all(r["ok"] for r in local)
    assert [r["index"] for r in local] == [0, 1, 2, 3]
    assert remote == local
    # ... and both are the in-process numbers.
    direct = summarize(rt.simulate(scenarios[3], T_END, DT, record_every=10))
    assert {k: local[3][k] for k in direct} == direct


def test_one_bad_run_is_a_failed_row(pool):
    scenarios = [pair(), colliding(), pair(k_s=0.5), pair(k_s=2.0)]
    rows = sweep(scenarios, t_end=T_END, dt=DT, executor=pool)
    assert [r["index"] for r in rows] == [0, 1, 2, 3]
    assert [r["ok"] for r in rows] == [True, False, True, True]
    assert rows[1]["error"].startswith("CollisionError: collision at t = ")
    assert set(rows[1]) == {"index", "ok", "error"}
    assert all("error" not in rows[i] and rows[i]["n_agents"] == 2 for i in (0, 2, 3))


def test_input_order_survives_out_of_order_completion(pool):
    # The big run is first and finishes last; the rows still come back in input order.
    big = rt.scenarios.swarm(1000)
    scenarios = [big, pair(), pair(k_s=0.5), rt.scenarios.swarm(9), pair(k_s=2.0)]
    rows = sweep(scenarios, t_end=T_END, dt=DT, executor=pool, metrics=[finished_at])
    assert [r["index"] for r in rows] == list(range(5))
    assert [r["n_agents"] for r in rows] == [1000, 2, 2, 9, 2]
    # (Which run finishes first depends on the machine's load, so it is not asserted.)


def test_metrics_dict_list_and_errors(pool):
    sc = rt.scenarios.paper_2d()
    rows = sweep([sc, sc.replace(k_s=0.3)], t_end=T_END, dt=DT, executor=pool, record=("tau", "zeta", "v"),
                 metrics={"speed": final_speed, "settled": convergence_time(0.5)})
    res = rt.simulate(sc, T_END, DT, record_every=10)
    assert rows[0]["speed"] == final_speed(res)
    assert rows[0]["settled"] == convergence_time(0.5)(res) is not None
    assert rows[0]["mass_hat_mean"] is None  # theta_hat was not recorded this time
    rows = sweep([sc], t_end=T_END, dt=DT, executor=pool, metrics=[convergence_time(0.5), broken])
    assert rows[0]["ok"] is False and rows[0]["error"] == "metric 'broken': RuntimeError: boom"
    assert rows[0]["convergence_time"] == convergence_time(0.5)(res) and rows[0]["peak_tau"] is not None


def test_lambdas_and_other_executors():
    scenarios = [pair(), pair(k_s=0.5)]
    with pytest.raises(TypeError, match="cannot be pickled"):
        sweep(scenarios, t_end=T_END, dt=DT, metrics={"one": lambda r: 1})
    with pytest.raises(ValueError, match="__name__"):
        sweep(scenarios, t_end=T_END, dt=DT, metrics=[lambda r: 1])
    with cf.ThreadPoolExecutor(2) as ex:  # threads need no pickling
        rows = sweep(iter(scenarios), t_end=T_END, dt=DT, executor=ex, metrics={"one": lambda r: 1},
                     progress=True)
    assert [r["one"] for r in rows] == [1, 1]
    assert rows == [{"index": i, **run_one(sc, T_END, DT, 10, [("one", lambda r: 1)])} for i, sc in enumerate(scenarios)]
    assert sweep([], t_end=T_END, dt=DT) == []
    with pytest.raises(TypeError, match=r"scenarios\[1\]"):
        sweep([pair(), "nope"], t_end=T_END, dt=DT)


def test_convergence_time():
    sc = pair()
    t = np.arange(6) * 0.5
    zmax = np.array([3.0, 1.0, 0.2, 0.6, 0.1, 0.05])
    zeta = np.zeros((6, 2, 2))
    zeta[:, 1, 0] = zmax
    res = rt.Result(sc, 0.5, {"t": t, "zeta": zeta})
    assert convergence_time(0.5)(res) == 2.0
    assert convergence_time(0.7)(res) == 1.0
    assert convergence_time(5.0)(res) == 0.0
    assert convergence_time(0.01)(res) is None
    assert convergence_time(0.5, until=1.0)(res) == 1.0  # the rise to 0.6 at 1.5 s is ignored
    assert convergence_time(0.5, until=0.5)(res) is None
    assert pickle.loads(pickle.dumps(convergence_time(0.5))) == convergence_time(0.5)
    with pytest.raises(ValueError):
        convergence_time(0.0)


def test_cli_writes_csv_and_png(tmp_path, capsys):
    from regiontrack.cli import main

    out = tmp_path / "study"
    assert main(["sweep", "--out", str(out), "--k-s", "0.5,1", "--k-theta", "0.1", "--t-end", "5"]) == 0
    with open(out / "sweep.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["k_s"], r["k_theta"], r["ok"]) for r in rows] == [("0.5", "0.1", "True"), ("1.0", "0.1", "True")]
    assert list(rows[0])[:5] == list(_sweep.CSV_FIRST) and float(rows[1]["peak_tau"]) > 0
    assert (out / "tradeoff.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    printed = capsys.readouterr().out
    assert "peak |tau|" in printed and "sweep.csv" in printed
    assert main(["sweep", "--out", str(out), "--workers", "0"]) == 2
