"""regiontrack side by side with a NumPy and a Numba implementation of the same closed loop, in one
process (issue 9's targets).

    python benches/compare.py                # N = 2e4, 2-D and 3-D, then scaling and memory (minutes)
    python benches/compare.py --quick        # a smoke run at small sizes
    python benches/compare.py --check        # cross-check the peers; exit status 1 above 1e-9

The scenario is the "mission" of `mission()`: the seed's gains and shape of motion in a Ball of
radius D = 0.75 N^(1/n), slowed D/4-fold. The peers are in benches/peers/: `numpy_peer` (vectorised
NumPy, cKDTree pairs at every evaluation, like tests/reference.py's sparse path) and `numba_peer`
(fused parallel Numba passes over a Verlet list). All three run RK4 at dt = 0.01 from the
scenario's initial state; a rate is N * steps / wall time of the whole run (set-up included), the
best of --repeats runs interleaved across the implementations (a shared machine's noise only ever
slows a run down). Numba's compilation is done before any timing.

Also printed: regiontrack's cost per agent-step at 16 N (3.2e5) and 1e6 relative to N, and the peak memory
of a 1e6-agent 2-D run recording only the final x, above the interpreter and its imports, measured
in a child process.

With --baseline FOLDER (a folder that `bash scripts/baseline.sh COMMIT FOLDER` filled with an earlier
commit's build), that build runs the same mission beside the others, as "regiontrack, before": in the
side-by-side tables (its final x compared with regiontrack's), the scaling rows and the peak memory,
the before of a before/after pair measured in the same process and host state.

With --busy K, K other processes spin on the host's cores while the side-by-side tables are timed
(a shared machine's load, made on purpose); such a run times only those tables, and
docs/performance.md shows its newest one beside the quiet run's.

Every run also writes what it printed, with the machine, the CPU path and the versions, as one JSON
file in benches/results/ (--out; --no-save writes none). `python scripts/performance_doc.py` turns the
newest full run into docs/performance.md.
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import platform
import re
import subprocess
import sys
import time

import numpy as np
import results_io

import regiontrack as rt

HERE = os.path.dirname(os.path.abspath(__file__))
#: The layout of the JSON files in benches/results/ (scripts/performance_doc.py reads it).
RESULTS_FORMAT = 1
DT = 0.01
#: The NumPy peer runs steps // NUMPY_STEP_DIVISOR steps (at least 2): its cost per step is flat.
NUMPY_STEP_DIVISOR = 20
#: The name of --baseline's build in the tables and the JSON file.
BEFORE = "regiontrack, before"


def mission(n: int, dim: int) -> rt.Scenario:
    """Issue 9's benchmark scenario, which is the mission preset `rt.scenarios.swarm(n, dim)`: k_g =
    0.2 (4/D)^2 in a Ball of radius D = 0.75 n^(1/dim) whose motion is the seed's with its time axis
    stretched D/4-fold, so that no robot is asked for more than the seed's speeds."""
    return rt.scenarios.swarm(n, dim)


# ---- timing (the peers are imported where they are used, so that the memory child process
# imports only NumPy and regiontrack)

def regiontrack_run(sc: rt.Scenario, steps: int):
    """(agent-steps/s, final x) of rt.simulate recording x at the first and last step only."""
    began = time.perf_counter()
    result = rt.simulate(sc, steps * DT, DT, record_every=10**9, record=("x",))
    return sc.n_agents * steps / (time.perf_counter() - began), result.x[-1]


def path_runner(path: str):
    """regiontrack_run forced onto the CPU path `path`: "scalar" (no SIMD lanes, one robot at a time:
    the before-and-after of the lanes in one process), or a SIMD path below the one picked at run time
    (AVX2 on an AVX-512 machine)."""

    def run(sc: rt.Scenario, steps: int):
        best = rt.cpu_path()
        rt.set_cpu_path(path)
        try:
            return regiontrack_run(sc, steps)
        finally:
            rt.set_cpu_path(best)

    return run


def other_paths() -> list[str]:
    """The wide SIMD paths this CPU also runs below the one regiontrack picks: avx2 where it picks
    avx512 (both are issue 32's paths)."""
    return ["avx2"] if rt.cpu_path() == "avx512" and "avx2" in rt.cpu_paths() else []


def load_baseline(folder: str):
    """The `regiontrack` package in `folder` (an earlier build), imported as `regiontrack_before` beside
    the current one: each has its own compiled core, and the package imports itself only relatively."""
    init = os.path.join(folder, "regiontrack", "__init__.py")
    if not os.path.isfile(init):
        raise SystemExit(f"--baseline {folder}: no regiontrack/__init__.py in it (bash scripts/baseline.sh makes one)")
    spec = importlib.util.spec_from_file_location("regiontrack_before", init,
                                                  submodule_search_locations=[os.path.dirname(init)])
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def before_runner(before, n: int, dim: int):
    """A run of the mission on the earlier build `before`, with the signature of the runs above (its
    scenario is the earlier build's own object of the same preset)."""
    sc_before = before.scenarios.swarm(n, dim)

    def run(_sc: rt.Scenario, steps: int):
        began = time.perf_counter()
        result = before.simulate(sc_before, steps * DT, DT, record_every=10**9, record=("x",))
        return n * steps / (time.perf_counter() - began), result.x[-1]

    return run


def numpy_run(sc: rt.Scenario, steps: int):
    from peers.numpy_peer import NumPyPeer

    began = time.perf_counter()
    final = NumPyPeer(sc).simulate(steps, DT)
    return sc.n_agents * steps / (time.perf_counter() - began), final["x"]


def numba_run(sc: rt.Scenario, steps: int):
    from peers.numba_peer import NumbaPeer

    began = time.perf_counter()
    final = NumbaPeer(sc).simulate(steps, DT)
    return sc.n_agents * steps / (time.perf_counter() - began), final["x"]


def relative_difference(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def side_by_side(n: int, dim: int, steps: int, repeats: int, before=None) -> dict:
    """The table at N = n: best of `repeats` interleaved runs of each implementation (and of the
    earlier build `before`, if given); returns what it printed (rates in agent-steps/s)."""
    from peers.numba_peer import NumbaPeer

    sc = mission(n, dim)
    numpy_steps = max(2, steps // NUMPY_STEP_DIVISOR)
    began = time.perf_counter()
    NumbaPeer(sc).simulate(1, DT)  # compiles the kernels for this dimension
    compile_seconds = time.perf_counter() - began
    rt.simulate(sc, DT, DT, record=("x",))  # starts regiontrack's thread pool
    runs = (("regiontrack", regiontrack_run, steps),
            *((f"regiontrack, {path} path", path_runner(path), steps) for path in other_paths()),
            ("regiontrack, scalar path", path_runner("scalar"), steps),
            ("Numba peer", numba_run, steps), ("NumPy peer", numpy_run, numpy_steps))
    if before is not None:
        runs = runs[:1] + ((BEFORE, before_runner(before, n, dim), steps),) + runs[1:]
        runs[1][1](sc, 1)  # starts the earlier build's thread pool
    best = {name: 0.0 for name, _, _ in runs}
    finals = {}
    for _ in range(repeats):
        for name, run, n_steps in runs:
            rate, finals[name] = run(sc, n_steps)
            best[name] = max(best[name], rate)
    # the same closed loop: final positions against regiontrack's after as many steps
    numba_agreement = relative_difference(finals["Numba peer"], finals["regiontrack"])
    numpy_agreement = relative_difference(finals["NumPy peer"], regiontrack_run(sc, numpy_steps)[1])
    agreement = {"Numba peer": numba_agreement, "NumPy peer": numpy_agreement}
    if before is not None:
        agreement[BEFORE] = relative_difference(finals[BEFORE], finals["regiontrack"])
    sim = rt.Simulation(sc)
    sim.run(steps * DT, DT, record_every=10**9, record=("x",))
    numba = NumbaPeer(sc)
    numba.simulate(steps, DT)

    print(f"\n### N = {n:,}, {dim}-D: {steps} RK4 steps of dt = {DT} (NumPy peer: {numpy_steps}), best of {repeats}\n")
    print("| implementation | M agent-steps/s | ratio vs NumPy | regiontrack / this |")
    print("|---|---|---|---|")
    for name, _, _ in runs:
        print(f"| {name} | {best[name] / 1e6:.3g} | {best[name] / best['NumPy peer']:.3g} | "
              f"{best['regiontrack'] / best[name]:.3g} |")
    print(f"\nfinal x against regiontrack's: Numba peer {numba_agreement:.1e}, NumPy peer {numpy_agreement:.1e}"
          + (f", the earlier build {agreement[BEFORE]:.1e}" if before is not None else "")
          + f" (max |difference| / max |x|); Verlet list builds in {steps} steps: regiontrack {sim.neighbour_builds}, "
          f"Numba peer {numba.builds}; Numba compilation {compile_seconds:.0f} s (not timed)")
    return {"n": n, "dim": dim, "steps": steps, "numpy_steps": numpy_steps, "repeats": repeats,
            "rates": best, "agreement": agreement,
            "neighbour_builds": {"regiontrack": sim.neighbour_builds, "Numba peer": numba.builds},
            "numba_compile_seconds": compile_seconds}


def scaling(dim: int, sizes, steps: int, repeats: int, before=None) -> tuple[list[float], list[float] | None]:
    """A row of regiontrack's cost per agent-step at each size (the same number of steps at each), in
    ns, and one of the earlier build `before` (its runs interleaved with these), else None."""
    costs, costs_before = [], []
    for size in sizes:
        sc = mission(size, dim)
        runs = [regiontrack_run] + ([before_runner(before, size, dim)] if before is not None else [])
        best = [0.0] * len(runs)
        for _ in range(repeats):
            for k, run in enumerate(runs):
                best[k] = max(best[k], run(sc, steps)[0])
        costs.append(1e9 / best[0])
        costs_before += [1e9 / rate for rate in best[1:]]
    for name, row in (("", costs), (" (before)", costs_before)):
        if row:
            print(f"| {dim}-D{name} | " + " | ".join(f"{cost:.0f}" for cost in row) + " | "
                  + " | ".join(f"{cost / row[0]:.2f}" for cost in row[1:]) + " |")
    return costs, (costs_before or None)


# VmHWM is the peak resident size of this process's own memory (ru_maxrss would carry the parent's
# peak over fork and exec). The baseline is taken after the imports.
PEAK_MEMORY_CHILD = r"""
import sys
sys.path.insert(0, {here!r})
sys.path[:0] = {package!r}
import numpy, regiontrack as rt
from compare import mission
def peak():
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmHWM:"))
base = peak()
rt.simulate(mission({n}, 2), {steps} * 0.01, 0.01, record_every=10**9, record=("x",))
print(base, peak())
"""


def peak_memory(n: int, steps: int, package: str | None = None):
    """(peak resident memory above the interpreter and its imports in bytes per agent, for the
    scenario, its simulation and the run; the whole process's peak in MiB), of the installed build or
    of the one in the folder `package` (--baseline's)."""
    child = PEAK_MEMORY_CHILD.format(here=HERE, package=[package] if package else [], n=n, steps=steps)
    out = subprocess.run([sys.executable, "-c", child],
                         check=True, capture_output=True, text=True).stdout.split()
    base, peak = (int(v) * 1024 for v in out)  # VmHWM is in KiB
    return (peak - base) / n, peak / 2**20


def check(n: int, dims) -> bool:
    """Both peers against tests/reference.py and regiontrack at a random state and over a short
    trajectory, both potentials; prints the largest error of each and returns whether all are
    within checking.TOLERANCE."""
    from peers import checking
    from peers.numba_peer import NumbaPeer
    from peers.numpy_peer import NumPyPeer

    print(f"max |a - b| / max |b| per term, the largest over the terms (N = {n}; trajectory: "
          f"{checking.STEPS} RK4 steps of {checking.DT})\n")
    print("| dim | potential | peer | check | vs tests/reference.py | vs regiontrack |")
    print("|---|---|---|---|---|---|")
    worst = 0.0
    for dim in dims:
        for seed, potential in enumerate(("logcosh", "quadratic")):
            sc = checking.scenario(n, dim, potential, seed)
            t, state = checking.random_state(sc, seed + 10)
            outside, pairs = checking.coverage(sc, t, state)
            for peer_class in (NumPyPeer, NumbaPeer):
                peer = peer_class(sc)
                evaluated = checking.evaluation_errors(peer, sc, t, state)
                trajectory = checking.trajectory_errors(peer, sc)
                builds = f", {peer.builds} list builds" if peer_class is NumbaPeer else ""
                evaluated_label = f"evaluate at t = {t:.2f} ({outside:.0%} outside, {pairs:.1f} pairs/agent)"
                for label, errors in ((evaluated_label, evaluated), (f"trajectory{builds}", trajectory)):
                    cells = []
                    for against in ("reference", "regiontrack"):
                        name = max(errors[against], key=errors[against].get)
                        worst = max(worst, errors[against][name])
                        cells.append(f"{errors[against][name]:.1e} ({name})")
                    print(f"| {dim} | {potential} | {peer_class.__name__} | {label} | {cells[0]} | {cells[1]} |")
    verdict = "within" if worst <= checking.TOLERANCE else "ABOVE"
    print(f"\nlargest error {worst:.1e}: {verdict} {checking.TOLERANCE:.0e}")
    return worst <= checking.TOLERANCE


def rustc_version() -> str:
    """The rustc that compiled the imported extension (rustc writes its version into the library's
    .comment section), else the one on PATH, marked as such."""
    try:
        with open(rt._core.__file__, "rb") as fh:
            found = re.search(rb"rustc version ([^\x00]+)", fh.read())
        if found:
            return found.group(1).decode(errors="replace")
    except OSError:
        pass
    try:
        out = subprocess.run(["rustc", "--version"], check=True, capture_output=True, text=True).stdout.strip()
        return f"{out.removeprefix('rustc ')} (on PATH; the extension's own not found)"
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


#: What each --busy process runs: a pure-Python loop, one core's worth of load, until it is killed.
SPIN = "while True: pass"


class Busy:
    """`count` processes that keep the host's cores busy while the block runs (`with Busy(k): ...`)."""

    def __init__(self, count: int):
        self.count = count
        self.processes: list[subprocess.Popen] = []

    def __enter__(self) -> Busy:
        self.processes = [subprocess.Popen([sys.executable, "-c", SPIN]) for _ in range(self.count)]
        return self

    def __exit__(self, *exc) -> None:
        for process in self.processes:
            process.kill()
        for process in self.processes:
            process.wait()


def environment() -> dict:
    """The machine, the CPU path and the versions a run is measured with."""
    import numba

    return {
        "machine": results_io.machine(details=True),
        "cpu_path": rt.cpu_path(),
        "cpu_paths": list(rt.cpu_paths()),
        "versions": {"python": platform.python_version(), "numpy": np.__version__, "numba": numba.__version__,
                     "regiontrack": rt.__version__, "rustc": rustc_version()},
        "threads": {"RAYON_NUM_THREADS": os.environ.get("RAYON_NUM_THREADS"),
                    "numba": numba.config.NUMBA_NUM_THREADS},
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="cross-check the peers and exit")
    parser.add_argument("--quick", action="store_true", help="a smoke run: N = 2000, scaling to 32000, memory at 1e5")
    parser.add_argument("--n", type=int, help="agents of the side-by-side table (default 20000)")
    parser.add_argument("--steps", type=int, help="RK4 steps of the compiled runs (default 100)")
    parser.add_argument("--repeats", type=int, default=5, help="interleaved runs; the best of each is kept")
    parser.add_argument("--dims", default="2,3", help="dimensions, e.g. 2 or 2,3")
    parser.add_argument("--out", default=results_io.RESULTS,
                        help="folder of the run's JSON file (default benches/results)")
    parser.add_argument("--no-save", action="store_true", help="print only; write no JSON file")
    parser.add_argument("--baseline", metavar="FOLDER",
                        help="an earlier build (made by scripts/baseline.sh) to run beside this one")
    parser.add_argument("--busy", type=int, default=0, metavar="K",
                        help="K processes spin on the cores while the side-by-side tables are timed (a loaded "
                             "host); times only those tables")
    args = parser.parse_args()
    if args.busy < 0:
        parser.error(f"--busy: expected 0 or more processes, got {args.busy}")
    dims = [int(d) for d in args.dims.split(",")]
    if any(d not in (2, 3) for d in dims):
        parser.error(f"--dims: expected 2, 3 or 2,3, got {args.dims}")
    if args.check:
        return 0 if check(300, dims) else 1
    n = args.n or (2_000 if args.quick else 20_000)
    steps = args.steps or (20 if args.quick else 100)
    memory_n = 100_000 if args.quick else 1_000_000
    before = load_baseline(os.path.abspath(args.baseline)) if args.baseline else None

    began = time.perf_counter()
    record = {"format": RESULTS_FORMAT,
              "date": results_io.utc_now(),
              "command": " ".join(["python benches/compare.py", *sys.argv[1:]]),
              "commit": results_io.commit_of(os.path.dirname(HERE)),
              **environment(),
              # The host's load (1, 5 and 15 minute averages) says how shared the cores were.
              "load_average": {"start": list(os.getloadavg())}}
    versions, threads = record["versions"], record["threads"]
    print(f"machine: {record['machine']['cpu']}, {os.cpu_count()} cores; Python "
          f"{versions['python']}, NumPy {versions['numpy']}, Numba {versions['numba']} "
          f"({threads['numba']} threads), regiontrack {versions['regiontrack']} (CPU path {rt.cpu_path()}) "
          f"(RAYON_NUM_THREADS={threads['RAYON_NUM_THREADS'] or 'unset: all cores'})")
    print("scenario: `mission(N, dim)` of benches/compare.py (Ball of radius D = 0.75 N^(1/dim), the seed's motion "
          "slowed D/4-fold)")
    if before is not None:
        record["baseline"] = {"commit": results_io.commit_of(args.baseline), "regiontrack": before.__version__,
                              "cpu_path": before.cpu_path()}
        print(f"before: {record['baseline']['commit']} (CPU path {before.cpu_path()})")
    record["settings"] = {"n": n, "steps": steps, "repeats": args.repeats, "dims": dims, "dt": DT,
                          "quick": args.quick, "busy": args.busy}
    if args.busy:
        print(f"loaded: {args.busy} other processes spin on the cores while the tables are timed")
    with Busy(args.busy):
        record["side_by_side"] = [side_by_side(n, dim, steps, args.repeats, before) for dim in dims]
    if args.busy:
        return finish(record, began, args)

    scaling_steps = min(steps, 20)
    sizes = [n, 16 * n] + ([] if args.quick or 16 * n >= 1_000_000 else [1_000_000])
    print(f"\n### regiontrack's cost per agent-step, ns ({scaling_steps} steps at each N, best of {args.repeats})\n")
    print("| dim | " + " | ".join(f"N = {size:,}" for size in sizes) + " | "
          + " | ".join(f"{size:,} vs {n:,}" for size in sizes[1:]) + " |")
    print("|---" * (2 * len(sizes)) + "|")
    rows = {str(dim): scaling(dim, sizes, scaling_steps, args.repeats, before) for dim in dims}
    record["scaling"] = {"steps": scaling_steps, "repeats": args.repeats, "sizes": sizes,
                         "ns_per_agent_step": {dim: row[0] for dim, row in rows.items()}}
    if before is not None:
        record["scaling"]["ns_per_agent_step_before"] = {dim: row[1] for dim, row in rows.items()}

    memory_steps = 5
    per_agent, total = peak_memory(memory_n, memory_steps)
    print(f"\npeak memory, N = {memory_n:,}, 2-D, {memory_steps} steps recording only the final x: {per_agent:.0f} "
          f"B/agent above the interpreter and its imports (scenario, simulation and run; {total:.0f} MiB for the "
          "whole process)")
    record["memory"] = {"n": memory_n, "dim": 2, "steps": memory_steps, "bytes_per_agent": per_agent,
                        "process_mib": total}
    if before is not None:
        per_agent_before, _ = peak_memory(memory_n, memory_steps, os.path.abspath(args.baseline))
        print(f"the earlier build: {per_agent_before:.0f} B/agent")
        record["memory"]["bytes_per_agent_before"] = per_agent_before
    return finish(record, began, args)


def finish(record: dict, began: float, args: argparse.Namespace) -> int:
    """Closes the run's record (the load at its end, its wall time) and writes it unless --no-save."""
    record["load_average"]["end"] = list(os.getloadavg())
    record["wall_seconds"] = time.perf_counter() - began
    if not args.no_save:
        print(f"\nwritten: {os.path.relpath(results_io.save(record, args.out))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
