"""The plants' cost in instructions (regiontrack.plants): for each plant of benches/plants.py, the
instructions per agent-step that the engine's kernels execute (`engine::kernel::on_path::avx2`, the
fused RK4 passes and the evaluations, with everything they call) on the mission preset
`rt.scenarios.swarm(n, dim)`, counted by valgrind's callgrind on one thread, from two runs of --steps
and 3 x --steps RK4 steps (their difference leaves out the set-up and the first evaluation).

    python benches/plant_instructions.py                  # N = 4000, 4 and 12 steps, 2-D and 3-D

An instruction count does not move with the host's load; counted inside the kernels it also leaves
out the pool's idle spinning (whose count depends on how valgrind schedules the threads) and the
neighbour lists; and every plant starts from the same state, so the counts compare the plants'
arithmetic, where benches/plants.py's rates also hold their different motions (other neighbours, other
list rebuilds) and the host's noise. valgrind's CPU has no AVX-512, so the engine takes its avx2 path
there; a CPU without AVX2 cannot be counted. Each run is saved as JSON in
benches/results/ (plant_instructions_*.json), which `python scripts/performance_doc.py` renders in
docs/performance.md's plants section.
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time

import results_io
from plants import PLANTS, ROOT, python_path

#: The layout of this script's JSON files (scripts/performance_doc.py reads it).
RESULTS_FORMAT = 1
#: The "kind" of this script's JSON files in benches/results/.
KIND = "plant_instructions"
#: The functions whose instructions (with their callees') are counted: the avx2 path's kernels.
KERNELS = "*engine::kernel::on_path::avx2*"

CHILD = r"""
import sys
import regiontrack as rt
from regiontrack.plants import MassDamper, Terrain
n, d, steps, plant = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
sc = rt.scenarios.swarm(n, d).replace(plant=eval(plant))
rt.simulate(sc, steps * 0.01, 0.01, record_every=10**9, record=("x",))
print(len(sc.parameter_names), rt.cpu_path())
"""


def instructions(path: str, n: int, dim: int, steps: int, plant: str) -> tuple[int, int, str]:
    """(instructions, p, CPU path) of one run under callgrind in a child importing regiontrack from
    `path`, on one thread."""
    env = dict(os.environ, PYTHONPATH=path, PYTHONDONTWRITEBYTECODE="1", RAYON_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as tmp:
        out_file = os.path.join(tmp, "callgrind.out")
        run = subprocess.run(["valgrind", "--tool=callgrind", f"--toggle-collect={KERNELS}",
                              f"--callgrind-out-file={out_file}", sys.executable, "-c", CHILD, str(n), str(dim),
                              str(steps), plant],
                             env=env, capture_output=True, text=True)
        if run.returncode != 0:
            raise SystemExit(f"valgrind failed ({run.returncode}) on {plant} in {dim}-D:\n{run.stderr[-2000:]}")
        with open(out_file) as fh:
            total = next(int(m.group(1)) for line in fh if (m := re.match(r"(?:summary|totals): (\d+)", line)))
    p, cpu_path = run.stdout.split()[-2:]
    if cpu_path != "avx2":
        raise SystemExit(f"under valgrind the engine took its {cpu_path} path: only the avx2 path's kernels are "
                         "counted")
    return total, int(p), cpu_path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=4000)
    parser.add_argument("--steps", type=int, default=4, help="the shorter run's RK4 steps (the longer: 3x)")
    parser.add_argument("--dims", default="2,3")
    parser.add_argument("--out", default=results_io.RESULTS,
                        help="folder of the run's JSON file (default benches/results)")
    parser.add_argument("--no-save", action="store_true", help="write no JSON file")
    args = parser.parse_args()
    version = subprocess.run(["valgrind", "--version"], capture_output=True, text=True, check=True).stdout.strip()
    path = python_path(ROOT)
    short, long = args.steps, 3 * args.steps
    record: dict = {
        "format": RESULTS_FORMAT, "kind": KIND,
        "date": results_io.utc_now(),
        "command": " ".join(["python benches/plant_instructions.py", *sys.argv[1:]]),
        "machine": results_io.machine(),
        "commit": results_io.commit_of(ROOT),
        "settings": {"n": args.n, "steps": [short, long], "dt": 0.01,
                     "counter": f"{version} --tool=callgrind --toggle-collect={KERNELS}"},
        "tables": [],
    }
    began = time.perf_counter()
    for dim in (int(d) for d in args.dims.split(",")):
        rows = []
        for name in (name for name in PLANTS if not (name == "terrain" and dim != 2)):
            code = PLANTS[name].replace("d - 1", str(dim - 1))
            first, p, record["cpu_path"] = instructions(path, args.n, dim, short, code)
            second, _, _ = instructions(path, args.n, dim, long, code)
            rows.append({"name": name, "plant": PLANTS[name], "p": p,
                         "instructions_per_agent_step": (second - first) / (args.n * (long - short))})
        record["tables"].append({"dim": dim, "plants": rows})
        seed = rows[0]["instructions_per_agent_step"]
        print(f"{dim}-D, N = {args.n}, RK4 steps {short} -> {long} (instructions per agent-step, callgrind):")
        for row in rows:
            per = row["instructions_per_agent_step"]
            print(f"  {row['name']:24s} p = {row['p']}  {per:8.0f}   {per / seed:6.3f} x the seed's plant")
    record["wall_seconds"] = time.perf_counter() - began
    if not args.no_save:
        print(f"wrote {os.path.relpath(results_io.save(record, args.out), ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
