"""The obstacle term's cost among many obstacles: agent-steps/s of the mission preset
`rt.scenarios.swarm(n, 2)` (compare.py's scenario) in a room of K pillars (discs and boxes alternately)
scattered among the robots, RK4 at dt = 0.01, the best of --repeats interleaved runs; with --before
PATH (a source tree whose python/ holds an older build, e.g. one without the obstacle broadphase) the
same runs with that build beside this tree's, each timed in its own child process.

    python benches/obstacles.py                             # N = 2e4, K = 0, 10, 100, 1000
    python benches/obstacles.py --before /path/to/tree      # plus that build's rates

The pillars sit at the centres of the robots' lattice cells (spacing 1), radius 0.1 m, so that every
robot starts between 0.45 and 0.7 m from its nearest pillars (obstacle_range 0.6, clearance 0.1: most
robots next to a pillar feel it). With --before, each row also says whether both builds gave bitwise
the same final x and closest approach. A rate is N * steps / wall time of the whole rt.simulate call (the
BVH's build included); a shared machine's noise only ever slows a run down, so the best run is kept.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))

CHILD = r"""
import json, sys, time
import numpy as np
import regiontrack as rt
n, k, steps = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
sc = rt.scenarios.swarm(n, 2)
x = sc.positions
rng = np.random.default_rng(k)
pillars, centres = [], []
for i in rng.permutation(n):
    if len(pillars) == k:
        break
    c = x[i] + 0.5
    crowded = centres and np.min(np.linalg.norm(np.array(centres) - c, axis=1)) < 0.9
    if np.min(np.linalg.norm(x - c, axis=1)) < 0.55 or crowded:
        continue
    centres.append(c)
    box = rt.obstacles.Box([0.08, 0.06], c, angle=0.1 * len(pillars))
    pillars.append(rt.obstacles.Sphere(0.1, c) if len(pillars) % 2 else box)
assert len(pillars) == k, (len(pillars), k)
if k:
    sc = sc.replace(obstacles=pillars, k_o=0.5, obstacle_range=0.6, clearance=0.1)
rt.simulate(sc, 0.01, 0.01, record=("x",))  # the thread pool
began = time.perf_counter()
result = rt.simulate(sc, steps * 0.01, 0.01, record_every=10**9, record=("x",))
rate = n * steps / (time.perf_counter() - began)
print(json.dumps([rate, [result.closest_obstacle_distance, result.x[-1].tobytes().hex()]]))
"""


def run(python_path: str, n: int, k: int, steps: int) -> tuple[float, list]:
    env = dict(os.environ, PYTHONPATH=python_path, PYTHONDONTWRITEBYTECODE="1")
    out = subprocess.run([sys.executable, "-c", CHILD, str(n), str(k), str(steps)], env=env,
                         capture_output=True, text=True, check=True)
    rate, outcome = json.loads(out.stdout.strip().splitlines()[-1])
    return float(rate), outcome


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=20000)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--obstacles", default="0,10,100,1000", help="the values of K, comma-separated")
    parser.add_argument("--before", help="a source tree whose python/ holds the build to compare with")
    args = parser.parse_args()
    builds = [("this tree", os.path.join(os.path.dirname(HERE), "python"))]
    if args.before:
        builds.append(("before", os.path.join(args.before, "python")))
    counts = [int(k) for k in args.obstacles.split(",")]
    best = {(name, k): 0.0 for name, _ in builds for k in counts}
    outcome = {}
    for _ in range(args.repeats):
        for k in counts:
            for name, path in builds:
                rate, outcome[name, k] = run(path, args.n, k, args.steps)
                best[name, k] = max(best[name, k], rate)
    print(f"2-D, N = {args.n}, {args.steps} RK4 steps (agent-steps/s, best of {args.repeats}):")
    header = "  K      " + "".join(f"{name:>14s}" for name, _ in builds)
    print(header + ("   this / before   closest approach (final x and it bitwise the same in both?)"
                    if args.before else ""))
    for k in counts:
        row = f"  {k:<7d}" + "".join(f"{best[name, k]:14.4g}" for name, _ in builds)
        if args.before:
            same = outcome["this tree", k] == outcome["before", k]
            ratio = best["this tree", k] / best["before", k]
            row += f"   {ratio:13.3f}   {outcome['this tree', k][0]} ({'same' if same else 'DIFFERS'})"
        print(row)
    return 0


if __name__ == "__main__":
    sys.exit(main())
