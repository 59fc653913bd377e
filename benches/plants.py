"""The plants' cost (regiontrack.plants): agent-steps/s of the mission preset `rt.scenarios.swarm(n,
dim)` (compare.py's scenario) with each plant, RK4 at dt = 0.01, the best of --repeats interleaved
runs, each timed in its own child process; with --before FOLDER (an earlier build, as
`bash scripts/baseline.sh COMMIT FOLDER` writes it, or a source tree whose python/ holds one), every
plant also on that build, its runs interleaved with this build's.

    python benches/plants.py                               # N = 2e4, 2-D and 3-D
    python benches/plants.py --before /path/to/folder      # every plant before and after

A rate is N * steps / wall time of the whole run (set-up included), or with --cpu-time on one thread
per second of the process's CPU time; a shared machine's noise only ever slows a run down, so the
best run is kept. Each run is saved as JSON in benches/results/
(plants_*.json; --no-save writes none), which `python scripts/performance_doc.py` renders as
docs/performance.md's plants section.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import results_io

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
#: The layout of this script's JSON files (scripts/performance_doc.py reads it).
RESULTS_FORMAT = 1
#: The "kind" of this script's JSON files in benches/results/ (compare.py's have none).
KIND = "plants"
DT = 0.01

#: name -> the plant's constructor code in dimension d (the child evaluates it): p = 2 (the seed,
#: gravity, the terrain), 3 (drag), 2n (per axis) and 3n (per axis with drag).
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
from regiontrack.plants import MassDamper, Terrain
sc = sc.replace(plant=eval(plant))
rt.simulate(sc, 0.01, 0.01, record=("x",))  # the thread pool
began, cpu = time.perf_counter(), time.process_time()
rt.simulate(sc, steps * 0.01, 0.01, record_every=10**9, record=("x",))
wall, cpu = time.perf_counter() - began, time.process_time() - cpu
print(json.dumps([n * steps / wall, n * steps / cpu, len(sc.parameter_names), rt.cpu_path()]))
"""


def python_path(folder: str) -> str:
    """The folder holding the `regiontrack` package of `folder`: itself (scripts/baseline.sh's layout)
    or its python/ (a source tree)."""
    for candidate in (folder, os.path.join(folder, "python")):
        if os.path.isdir(os.path.join(candidate, "regiontrack")):
            return os.path.abspath(candidate)
    raise SystemExit(f"{folder}: holds no regiontrack package (neither regiontrack/ nor python/regiontrack/)")


def rate(path: str, n: int, dim: int, steps: int, plant: str, cpu_time: bool) -> tuple[float, int, str]:
    """(agent-steps/s, p, CPU path) of one run in a child process importing regiontrack from `path`:
    per second of wall time, or with `cpu_time` on one thread per second of the process's CPU time."""
    env = dict(os.environ, PYTHONPATH=path, PYTHONDONTWRITEBYTECODE="1")
    if cpu_time:
        env["RAYON_NUM_THREADS"] = "1"
    out = subprocess.run([sys.executable, "-c", CHILD, str(n), str(dim), str(steps), plant], env=env,
                         capture_output=True, text=True, check=True)
    wall, cpu, p, path_name = json.loads(out.stdout.strip().splitlines()[-1])
    return float(cpu if cpu_time else wall), int(p), str(path_name)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=20000)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--dims", default="2,3")
    parser.add_argument("--before",
                        help="a folder holding an earlier build (scripts/baseline.sh's, or a tree's python/)")
    parser.add_argument("--cpu-time", action="store_true",
                        help="one thread (RAYON_NUM_THREADS=1) and rates per second of the process's CPU time, "
                             "which a shared host's other work disturbs less than the wall time")
    parser.add_argument("--out", default=results_io.RESULTS,
                        help="folder of the run's JSON file (default benches/results)")
    parser.add_argument("--no-save", action="store_true", help="write no JSON file")
    args = parser.parse_args()
    builds = {"after": python_path(ROOT)}
    if args.before:
        builds["before"] = python_path(args.before)
    record: dict = {
        "format": RESULTS_FORMAT, "kind": KIND,
        "date": results_io.utc_now(),
        "command": "python benches/plants.py " + " ".join(sys.argv[1:]),
        "machine": results_io.machine(),
        "commit": results_io.commit_of(ROOT),
        "settings": {"n": args.n, "steps": args.steps, "repeats": args.repeats, "dt": DT,
                     "clock": "cpu, one thread" if args.cpu_time else "wall"},
        # The host's load (1, 5 and 15 minute averages) says how shared the cores were.
        "load_average": {"start": list(os.getloadavg())},
        "tables": [],
    }
    if args.before:
        record["baseline"] = {"commit": results_io.commit_of(args.before)}
        print(f"before: {record['baseline']['commit']}")
    began = time.perf_counter()
    for dim in (int(d) for d in args.dims.split(",")):
        names = [name for name in PLANTS if not (name == "terrain" and dim != 2)]
        best = {(name, build): 0.0 for name in names for build in builds}
        counts: dict[str, int] = {}
        for _ in range(args.repeats):
            for name in names:
                code = PLANTS[name].replace("d - 1", str(dim - 1))
                for build, path in builds.items():
                    value, counts[name], record["cpu_path"] = rate(path, args.n, dim, args.steps, code, args.cpu_time)
                    best[name, build] = max(best[name, build], value)
        rows = []
        for name in names:
            row = {"name": name, "plant": PLANTS[name], "p": counts[name], "rate": best[name, "after"]}
            if "before" in builds:
                row["rate_before"] = best[name, "before"]
            rows.append(row)
        record["tables"].append({"dim": dim, "plants": rows})
        seed = best["seed", "after"]
        clock = record["settings"]["clock"]
        print(f"{dim}-D, N = {args.n}, {args.steps} RK4 steps (agent-steps/s of {clock} time, best of {args.repeats}):")
        for row in rows:
            line = (f"  {row['name']:24s} p = {row['p']}  {row['rate']:12.4g}   {row['rate'] / seed:6.3f} x the seed's "
                    "plant")
            if "rate_before" in row:
                seed_before = best["seed", "before"]
                line += (f";  before {row['rate_before']:12.4g}   {row['rate_before'] / seed_before:6.3f} x its seed's"
                         f";  after / before {row['rate'] / row['rate_before']:5.3f}")
            print(line)
    record["load_average"]["end"] = list(os.getloadavg())
    record["wall_seconds"] = time.perf_counter() - began
    print(f"load average (1, 5, 15 min): start {record['load_average']['start']}, end {record['load_average']['end']}")
    if not args.no_save:
        print(f"wrote {os.path.relpath(results_io.save(record, args.out), ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
