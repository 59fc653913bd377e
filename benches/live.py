"""How long one tick of the live controllers takes.

    python benches/live.py              # SwarmController of 1e3, 1e4 and 1e5 robots; RobotController
    python benches/live.py --quick      # 1e4 robots only

SwarmController: `command(t, x, v, out=...)` on `rt.scenarios.swarm(N)`, the robots drifting a little
from tick to tick as they would between measurements (the states are made before the clock starts),
and `update(dt)`. RobotController: one `command` with the robot's neighbours in range, and `update`.
Each figure is the best (and the median) over --repeats runs of --calls calls, after a warm-up call
(the first command starts the thread pool and builds the neighbour list).
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np
import results_io

import regiontrack as rt


def per_call(fn, calls: int, repeats: int):
    """(best, median) seconds per call over `repeats` runs of `calls` calls each."""
    runs = []
    for _ in range(repeats):
        began = time.perf_counter()
        for k in range(calls):
            fn(k)
        runs.append((time.perf_counter() - began) / calls)
    return min(runs), float(np.median(runs))


def bench_swarm(n: int, calls: int, repeats: int) -> None:
    sc = rt.scenarios.swarm(n)
    ctrl = rt.SwarmController(sc)
    rng = np.random.default_rng(0)
    # A tick's drift: 0.5 m/s for 10 ms at most, well inside the neighbour list's skin.
    drift = [sc.positions + 0.005 * rng.uniform(-1, 1, sc.positions.shape) for _ in range(calls)]
    v = 0.1 * rng.uniform(-1, 1, sc.positions.shape)
    out = np.empty_like(sc.positions)
    ctrl.command(0.0, drift[0], v, out=out)
    best, median = per_call(lambda k: ctrl.command(0.01 * k, drift[k], v, out=out), calls, repeats)
    fresh_best, _ = per_call(lambda k: ctrl.command(0.01 * k, drift[k], v), calls, repeats)

    def tick(k):
        ctrl.command(0.01 * k, drift[k], v, out=out)
        ctrl.update(0.01)

    tick_best, _ = per_call(tick, calls, repeats)
    print(f"SwarmController N = {n:>7}: command {1e3 * best:8.3f} ms best, {1e3 * median:8.3f} ms median "
          f"({1e3 * best / (n / 1000):6.3f} ms per 1,000 robots); without out= {1e3 * fresh_best:8.3f} ms; "
          f"command + update {1e3 * tick_best:8.3f} ms")


def bench_robot(calls: int, repeats: int) -> None:
    sc = rt.scenarios.swarm(10_000)
    i = sc.n_agents // 2
    x = sc.positions
    near = np.flatnonzero(np.linalg.norm(x - x[i], axis=1) < 1.3 * sc.sensing_range)
    near = near[near != i]
    robot = rt.RobotController(sc, i)
    v = np.zeros_like(x)
    nx, nv = np.ascontiguousarray(x[near]), np.ascontiguousarray(v[near])
    out = np.empty(sc.dim)
    robot.command(0.0, x[i], v[i], nx, nv, out=out)
    best, median = per_call(lambda k: robot.command(0.01 * k, x[i], v[i], nx, nv, out=out), calls, repeats)

    def tick(k):
        robot.command(0.01 * k, x[i], v[i], nx, nv, out=out)
        robot.update(0.01)

    tick_best, _ = per_call(tick, calls, repeats)
    print(f"RobotController ({len(near)} neighbours given): command {1e6 * best:7.2f} us best, "
          f"{1e6 * median:7.2f} us median; command + update {1e6 * tick_best:7.2f} us")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="1e4 robots only")
    parser.add_argument("--calls", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(f"{results_io.cpu_model()}, {os.cpu_count()} CPUs, regiontrack {rt.__version__}")
    for n in (10_000,) if args.quick else (1_000, 10_000, 100_000):
        bench_swarm(n, args.calls if n <= 10_000 else max(5, args.calls // 10), args.repeats)
    bench_robot(20 * args.calls, args.repeats)


if __name__ == "__main__":
    main()
