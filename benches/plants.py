"""The plants' cost (regiontrack.plants): agent-steps/s of the mission preset `rt.scenarios.swarm(n,
dim)` (compare.py's scenario) with each plant, RK4 at dt = 0.01, the best of --repeats interleaved
runs; and, with --before PATH (a source tree whose python/ holds an older build), the seed's plant
before and after in one run, each timed in its own child process importing that tree.

    python benches/plants.py                               # N = 2e4, 2-D and 3-D
    python benches/plants.py --before /path/to/tree        # plus the seed's plant with that build

A rate is N * steps / wall time of the whole run (set-up included); a shared machine's noise only
ever slows a run down, so the best run is kept.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
DT = 0.01

#: name -> the plant's constructor code in dimension d (the child evaluates it).
PLANTS = {
    "seed": "MassDamper()",
    "per_axis": "MassDamper(per_axis=True)",
    "drag": "MassDamper(drag=True)",
    "gravity": "MassDamper(gravity=[0.0] * (d - 1) + [-9.81])",
    "per_axis+drag+gravity": "MassDamper(per_axis=True, drag=True, gravity=[0.0] * (d - 1) + [-9.81])",
    "terrain": "Terrain([(0.5, (0.0, 0.0), 20.0), (-0.3, (40.0, 10.0), 15.0)])",
}

CHILD = r"""
import json, sys, time
import regiontrack as rt
n, d, steps, plant = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
sc = rt.scenarios.swarm(n, d)
if plant != "-":
    from regiontrack.plants import MassDamper, Terrain
    sc = sc.replace(plant=eval(plant))
rt.simulate(sc, 0.01, 0.01, record=("x",))  # the thread pool
began = time.perf_counter()
rt.simulate(sc, steps * 0.01, 0.01, record_every=10**9, record=("x",))
print(json.dumps(n * steps / (time.perf_counter() - began)))
"""


def rate(python_path: str, n: int, dim: int, steps: int, plant: str) -> float:
    env = dict(os.environ, PYTHONPATH=python_path, PYTHONDONTWRITEBYTECODE="1")
    out = subprocess.run([sys.executable, "-c", CHILD, str(n), str(dim), str(steps), plant], env=env,
                         capture_output=True, text=True, check=True)
    return float(json.loads(out.stdout.strip().splitlines()[-1]))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=20000)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--dims", default="2,3")
    parser.add_argument("--before", help="a source tree whose python/ holds the build to compare with")
    args = parser.parse_args()
    here = os.path.join(os.path.dirname(HERE), "python")
    for dim in (int(d) for d in args.dims.split(",")):
        runs = [(name, here, code) for name, code in PLANTS.items() if not (name == "terrain" and dim == 3)]
        if args.before:
            runs.insert(0, ("seed, before", os.path.join(args.before, "python"), "-"))
        best = {name: 0.0 for name, _, _ in runs}
        for _ in range(args.repeats):
            for name, path, code in runs:
                best[name] = max(best[name], rate(path, args.n, dim, args.steps, code.replace("d - 1", str(dim - 1))))
        seed = best["seed"]
        print(f"{dim}-D, N = {args.n}, {args.steps} RK4 steps (agent-steps/s, best of {args.repeats}):")
        for name, value in best.items():
            print(f"  {name:24s} {value:12.4g}   {value / seed:6.3f} x the seed's plant")
    return 0


if __name__ == "__main__":
    sys.exit(main())
