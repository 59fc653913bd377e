"""The seed's gain trade-off as a study: the 2-D experiment over a k_s x k_theta grid.

Lower gains give smaller control inputs but slower convergence. Each (k_s, k_theta) pair is one run;
rt.sweep runs them on any concurrent.futures.Executor and returns one summary row per run, in input
order. This script writes gain_study.csv and gain_study.png (peak |tau| against the time after which
max |zeta| stays below the threshold), the same as `regiontrack sweep --out DIR`.

    python examples/gain_study.py                       # a local process pool, one worker per core
    python examples/gain_study.py --dask                # a dask LocalCluster on this machine
    python examples/gain_study.py --dask tcp://host:8786  # an existing dask cluster (its scheduler)

The dask workers need regiontrack installed (the same version); nothing else changes.
"""
import argparse
import time

import regiontrack as rt
from regiontrack._sweep import convergence_time, gain_grid, tradeoff_plot, write_csv

K_S = [0.1, 0.3, 1.0, 3.0]
K_THETA = [0.05, 0.1, 0.2]
T_END, DT, THRESHOLD = 40.0, 0.01, 0.05


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dask", nargs="?", const="local", default=None, metavar="SCHEDULER",
                        help="run on dask: a LocalCluster, or the scheduler address given")
    args = parser.parse_args()

    # One scenario per gain pair: the seed's 2-D experiment with k_s and k_theta replaced.
    # Any iterable of Scenarios works; add seeds, disturbances or swarm sizes the same way, e.g.
    # [rt.scenarios.swarm(n, seed=s) for n in (100, 400) for s in range(5)].
    grid = gain_grid(K_S, K_THETA)
    scenarios = [sc for _, _, sc in grid]

    # Extra columns: each metric is called on the worker with the run's Result. It must pickle
    # (a module-level function or an object like convergence_time), since it travels to the workers.
    metrics = [convergence_time(THRESHOLD)]

    began = time.perf_counter()
    if args.dask is None:
        # executor=None: rt.sweep starts a process pool (spawned, one worker per core) and stops it.
        rows = rt.sweep(scenarios, t_end=T_END, dt=DT, metrics=metrics, progress=True)
    else:
        # The dask swap: any concurrent.futures.Executor will do, and dask gives one.
        from dask.distributed import Client, LocalCluster

        cluster = LocalCluster(n_workers=2, threads_per_worker=1) if args.dask == "local" else None
        with Client(cluster if cluster is not None else args.dask) as client:
            rows = rt.sweep(scenarios, t_end=T_END, dt=DT, metrics=metrics, progress=True,
                            executor=client.get_executor())
        if cluster is not None:
            cluster.close()
    print(f"{len(rows)} runs in {time.perf_counter() - began:.1f} s")

    # A failed run (a collision, a divergence) is a row {"index", "ok": False, "error"}; the rest are kept.
    rows = [{"k_s": a, "k_theta": b, **row} for (a, b, _), row in zip(grid, rows)]
    for r in rows:
        if r["ok"]:
            settled = r["convergence_time"]
            print(f"k_s = {r['k_s']:<4g} k_theta = {r['k_theta']:<5g} peak |tau| = {r['peak_tau']:6.3f}   "
                  f"max |zeta| < {THRESHOLD:g} from {'never' if settled is None else f'{settled:.1f} s'}")
        else:
            print(f"k_s = {r['k_s']:<4g} k_theta = {r['k_theta']:<5g} failed: {r['error']}")

    write_csv("gain_study.csv", rows)
    tradeoff_plot("gain_study.png", rows, THRESHOLD, T_END)
    print("wrote gain_study.csv and gain_study.png")


if __name__ == "__main__":  # required: the default pool spawns workers that import this file
    main()
