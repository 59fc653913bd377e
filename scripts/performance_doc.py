"""Writes docs/performance.md from one run of benches/compare.py (a JSON file in benches/results/) and,
when there is one, one run of benches/plants.py (a plants_*.json file there) and of
benches/plant_instructions.py (plant_instructions_*.json), and prints whether the compare.py run meets
each of issues 9 and 32's targets.

    python scripts/performance_doc.py                 # the newest full runs in benches/results/
    python scripts/performance_doc.py RUN.json        # a given compare.py run
    python scripts/performance_doc.py --plants P.json # a given benches/plants.py run
    python scripts/performance_doc.py --instructions I.json  # a given benches/plant_instructions.py run
    python scripts/performance_doc.py --loaded L.json # a given compare.py --busy run
    python scripts/performance_doc.py --other O.json  # a given run on another CPU path
    python scripts/performance_doc.py --check         # exit 1 if docs/performance.md is not what the runs give

Every number in docs/performance.md comes from the JSON file, so the page cannot drift from a run: to
change it, run `python benches/compare.py` and then this script, and commit both files. Needs only the
standard library.
"""
from __future__ import annotations

import argparse
import functools
import glob
import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "benches", "results")
DOC = os.path.join(ROOT, "docs", "performance.md")
#: The layout of benches/compare.py's JSON files that this script reads (its RESULTS_FORMAT).
FORMAT = 1
#: The layout of benches/plants.py's JSON files that this script reads (its RESULTS_FORMAT), and their kind.
PLANTS_FORMAT = 1
PLANTS_KIND = "plants"
#: The same of benches/plant_instructions.py's.
INSTRUCTIONS_FORMAT = 1
INSTRUCTIONS_KIND = "plant_instructions"

#: Issue 9's sizes and targets.
TARGET_N = 20_000
TARGET_LARGE_N = 320_000
TARGET_MEMORY_N = 1_000_000
NUMBA_TARGET = 2.0
NUMPY_TARGET = 40.0
SCALING_TARGET = 1.3
MEMORY_TARGET = 512.0

IMPLEMENTATIONS = ("regiontrack", "regiontrack, scalar path", "Numba peer", "NumPy peer")
#: benches/compare.py's name of its --baseline build (an earlier commit's), in a run that has one.
BEFORE = "regiontrack, before"


def other_paths(record: dict) -> tuple[str, ...]:
    """The rows of regiontrack forced onto a wide SIMD path below the one it picked (benches/compare.py
    times "regiontrack, avx2 path" on an AVX-512 machine)."""
    rates = record["side_by_side"][0]["rates"]
    return tuple(name for name in rates if name.startswith("regiontrack, ") and name.endswith(" path")
                 and name != "regiontrack, scalar path")


def implementations(record: dict) -> tuple[str, ...]:
    """The rows of the side-by-side tables: the earlier build's second, if the run has one, then the
    other wide SIMD paths."""
    return (IMPLEMENTATIONS[:1] + ((BEFORE,) if "baseline" in record else ()) + other_paths(record)
            + IMPLEMENTATIONS[1:])


def before_label(record: dict) -> str:
    """The earlier build's name in the tables: "regiontrack, before (`<commit>`)"."""
    return f"{BEFORE} (`{record['baseline']['commit'][:10]}`)"


def before_and_after(record: dict) -> list[str]:
    """The section comparing the earlier build with this one, if the run has one."""
    if "baseline" not in record:
        return []
    commit = record["baseline"]["commit"]
    lines = [
        "## Before and after",
        "",
        f"\"Before\" is the build of commit `{commit[:10]}`, made by",
        "`bash scripts/baseline.sh COMMIT FOLDER` and run by `compare.py --baseline FOLDER` beside this one in",
        "the same process (the same host state; its runs interleaved with this build's).",
        "",
        "| quantity | before | after | after / before |",
        "| --- | --- | --- | --- |",
    ]
    for table in record["side_by_side"]:
        rates = table["rates"]
        lines.append(f"| M agent-steps/s, N = {table['n']:,}, {table['dim']}-D | {sig(rates[BEFORE] / 1e6)} | "
                     f"{sig(rates['regiontrack'] / 1e6)} | {rates['regiontrack'] / rates[BEFORE]:.2f}x |")
    sizes = record["scaling"]["sizes"]
    befores = record["scaling"].get("ns_per_agent_step_before", {})
    for dim, costs in record["scaling"]["ns_per_agent_step"].items():
        if dim in befores:
            for k, size in enumerate(sizes):
                lines.append(f"| ns per agent-step, N = {size:,}, {dim}-D | {befores[dim][k]:.0f} | {costs[k]:.0f} | "
                             f"{costs[k] / befores[dim][k]:.2f}x |")
    memory = record["memory"]
    if "bytes_per_agent_before" in memory:
        lines.append(f"| peak B per robot, N = {memory['n']:,}, {memory['dim']}-D | "
                     f"{memory['bytes_per_agent_before']:.0f} | {memory['bytes_per_agent']:.0f} | "
                     f"{memory['bytes_per_agent'] / memory['bytes_per_agent_before']:.2f}x |")
    agreements = [f"{table['dim']}-D {table['agreement'][BEFORE]:.1e}" for table in record["side_by_side"]]
    lines += ["", "Final x of the earlier build against this one's (max |difference| / max |x|): "
              + ", ".join(agreements) + ".", ""]
    return lines


@functools.cache
def results_in(folder: str) -> tuple[tuple[str, dict], ...]:
    """(path, record) of every JSON file in `folder`, read once however many runs are looked up."""
    found = []
    for path in sorted(glob.glob(os.path.join(folder, "*.json"))):
        with open(path) as fh:
            found.append((path, json.load(fh)))
    return tuple(found)


def newest_run(folder: str, loaded: bool = False, other_than: str | None = None) -> str | None:
    """The full (not --quick) run of benches/compare.py with the latest date in `folder`: of the quiet
    runs, or with `loaded` of the --busy runs; with `other_than` (a CPU path), only runs on another
    CPU path (None if there is none)."""
    runs = []
    for path, record in results_in(folder):
        settings = record.get("settings", {})
        if ("kind" not in record and not settings.get("quick", True) and bool(settings.get("busy", 0)) == loaded
                and record.get("cpu_path") != other_than):
            runs.append((record["date"], path))
    return max(runs)[1] if runs else None


def newest_of_kind(folder: str, kind: str) -> str | None:
    """The run of the given kind (benches/plants.py's, benches/plant_instructions.py's) with the latest
    date in `folder`, or None."""
    runs = [(record["date"], path) for path, record in results_in(folder) if record.get("kind") == kind]
    return max(runs)[1] if runs else None


def load(path: str, fmt: int = FORMAT, kind: str | None = None) -> dict:
    with open(path) as fh:
        record = json.load(fh)
    if record.get("format") != fmt or record.get("kind") != kind:
        raise SystemExit(f"{path}: results format {record.get('format')!r} of kind {record.get('kind')!r}, this "
                         f"script reads format {fmt} of kind {kind!r} here")
    return record


def read(path: str, fmt: int = FORMAT, kind: str | None = None) -> tuple[dict, str]:
    """The run in the file `path` ([`load`]) and that file relative to the repository."""
    path = os.path.abspath(path)
    return load(path, fmt, kind), os.path.relpath(path, ROOT)


def optional(path: str | None, fmt: int = FORMAT, kind: str | None = None) -> tuple[dict | None, str | None]:
    """[`read`] of `path`, or (None, None) without one."""
    return (None, None) if path is None else read(path, fmt, kind)


def link(source: str, out_dir: str) -> str:
    """A Markdown link to `source` (relative to the repository) from a page in `out_dir`."""
    return f"[`{source}`]({os.path.relpath(os.path.join(ROOT, source), out_dir)})"


#: The clocks of benches/plants.py's rates, in words.
CLOCKS = {"wall": "wall-clock time", "cpu, one thread": "the process's CPU time on one thread (RAYON_NUM_THREADS=1)"}


def build_text(record: dict) -> str:
    """The build a run measured: its commit (and whether the tree had uncommitted changes), if recorded."""
    commit = record.get("commit")
    if commit is None:
        return f"regiontrack {record['versions']['regiontrack']}"
    return f"build `{commit[:10]}`" + (" with uncommitted changes" if "uncommitted" in commit else "")


def plants_section(record: dict | None, source: str | None, out_dir: str) -> list[str]:
    """The section of each plant's rate relative to the seed's plant, from a benches/plants.py run (and
    the same for its --before build, if the run has one)."""
    if record is None or source is None:
        return []
    settings = record["settings"]
    before = record.get("baseline")
    lines = [
        "## Plants",
        "",
        f"Each plant of `regiontrack.plants` on the mission preset `rt.scenarios.swarm(N, dim)`, N = "
        f"{settings['n']:,}, {settings['steps']} RK4 steps at dt = {settings['dt']:g}, best of "
        f"{settings['repeats']} interleaved runs, each in its own process, agent-steps per second of "
        f"{CLOCKS.get(settings.get('clock', 'wall'), settings.get('clock'))}: one run of `{record['command']}`",
        f"({link(source, out_dir)}, {build_text(record)}"
        f", CPU path `{record['cpu_path']}`, host load average (1, 5, 15 min) "
        f"{load_text(record['load_average'])}). p is the number of theta's parameters; the plants (d the "
        "dimension):",
        "",
        *[f"- {row['name']}: `{row['plant']}`" for row in record["tables"][0]["plants"]],
    ]
    if before:
        lines += ["", f"\"Before\" is the build of commit `{before['commit'][:10]}`, its runs interleaved with this "
                      "build's; the after / before of a plant whose code the two builds share shows how much the "
                      "host's noise moves a rate."]
    for table in record["tables"]:
        rows = {row["name"]: row for row in table["plants"]}
        seed = rows["seed"]
        head = "| plant | p | M agent-steps/s | x the seed's plant |"
        rule = "| --- | --- | --- | --- |"
        if before:
            head += " before: M agent-steps/s | before: x its seed's plant | after / before |"
            rule += " --- | --- | --- |"
        lines += ["", f"{table['dim']}-D:", "", head, rule]
        for row in table["plants"]:
            line = (f"| {row['name']} | {row['p']} | {sig(row['rate'] / 1e6)} | "
                    f"{row['rate'] / seed['rate']:.2f} |")
            if before:
                line += (f" {sig(row['rate_before'] / 1e6)} | {row['rate_before'] / seed['rate_before']:.2f} | "
                         f"{row['rate'] / row['rate_before']:.2f} |")
            lines.append(line)
    return lines + [""]


def instructions_section(record: dict | None, source: str | None, out_dir: str, plants: dict | None) -> list[str]:
    """Each plant's instructions per agent-step relative to the seed's plant, from a
    benches/plant_instructions.py run, beside the cost in time of the plants section (seed's rate / rate)."""
    if record is None or source is None:
        return []
    settings = record["settings"]
    short, long = settings["steps"]
    times = {(table["dim"], row["name"]): row["rate"] for table in (plants or {}).get("tables", [])
             for row in table["plants"]}
    lines = [
        "Instructions per agent-step in the engine's kernels (`engine::kernel::on_path::avx2`: the fused "
        "passes and evaluations with all they call; not the neighbour lists), counted by callgrind ("
        + settings["counter"].split(" --")[0] + ") on one "
        f"thread: the mission preset at N = {settings['n']:,}, the difference of a {long}-step and a "
        f"{short}-step RK4 run (set-up and the first evaluation left out), CPU path "
        f"`{record['cpu_path']}`, {build_text(record)}"
        f": one run of `{record['command'].strip()}` "
        f"({link(source, out_dir)}). "
        "Every plant starts from the same state, so the counts compare the plants' "
        "arithmetic; the rates above also hold their different motions (gravity and drag move the "
        "robots differently, with other neighbours and list rebuilds) and the host's noise.",
    ]
    for table in record["tables"]:
        seed = table["plants"][0]["instructions_per_agent_step"]
        lines += ["", f"{table['dim']}-D:", "", "| plant | p | instructions per agent-step | x the seed's plant | "
                  "time x the seed's plant (above) |", "| --- | --- | --- | --- | --- |"]
        for row in table["plants"]:
            per = row["instructions_per_agent_step"]
            rate, seed_rate = times.get((table["dim"], row["name"])), times.get((table["dim"], "seed"))
            cost = f"{seed_rate / rate:.2f}" if rate and seed_rate else "-"
            lines.append(f"| {row['name']} | {row['p']} | {per:,.0f} | {per / seed:.2f} | {cost} |")
    return lines + [""]


def rates_table(record: dict) -> list[str]:
    """Each side-by-side table of `record` as one row: every implementation's best rate, M
    agent-steps/s, and regiontrack's multiple of it."""
    lines = ["| N, dim | " + " | ".join(implementations(record)) + " |",
             "| --- " * (1 + len(implementations(record))) + "|"]
    for table in record["side_by_side"]:
        rates = table["rates"]
        lines.append(f"| {table['n']:,}, {table['dim']}-D | " + " | ".join(
            sig(rates[name] / 1e6) + ("" if name == "regiontrack" else f" ({sig(rates['regiontrack'] / rates[name])}x)")
            for name in implementations(record)) + " |")
    return lines


def run_text(record: dict, source: str, out_dir: str) -> str:
    """`record`'s command, file, build, machine and host load, for a section that shows another run."""
    return (f"`{record['command']}` ({link(source, out_dir)}, "
            f"{build_text(record)}, {record['machine']['cpu']}, CPU path `{record['cpu_path']}`, "
            f"{record['machine']['cores']} cores, host load average (1, 5, 15 min) "
            f"{load_text(record['load_average'])})")


def loaded_section(record: dict | None, source: str | None, out_dir: str) -> list[str]:
    """The side-by-side tables of a `benches/compare.py --busy K` run (nothing without one)."""
    if record is None or source is None:
        return []
    busy = record["settings"]["busy"]
    return [
        "## On a loaded host",
        "",
        f"{run_text(record, source, out_dir)}: the same tables while {busy} other "
        f"process{'es spin' if busy > 1 else ' spins'} on the cores (`while True: pass`). Each "
        "implementation's best rate of the interleaved repeats, M agent-steps/s, and regiontrack's multiple "
        "of it.",
        "",
        *rates_table(record),
        "",
    ]


def other_path_section(record: dict | None, source: str | None, out_dir: str) -> list[str]:
    """The side-by-side tables of the newest quiet run on another CPU path (nothing without one)."""
    if record is None or source is None:
        return []
    return [
        f"## On the {record['cpu_path']} path",
        "",
        f"{run_text(record, source, out_dir)}: the same tables on a machine whose CPU path is "
        f"`{record['cpu_path']}`. Each implementation's best rate of the interleaved repeats, M "
        "agent-steps/s, and regiontrack's multiple of it; its targets are below.",
        "",
        *rates_table(record),
        "",
    ]


def targets_table(record: dict) -> list[str]:
    lines = ["| quantity | target | this run | |", "| --- | --- | --- | --- |"]
    return lines + [f"| {what} | {target} | {value} | {verdict(met)} |" for what, target, value, met in targets(record)]


def sig(value: float, digits: int = 3) -> str:
    """`value` to `digits` significant figures, without an exponent for the magnitudes shown here."""
    text = f"{value:.{digits}g}"
    if "e" in text:
        text = f"{value:.0f}"
    return text


def targets(record: dict) -> list[tuple[str, str, str, bool | None]]:
    """(what, target, value, met) for each target and dimension; met is None if the run did not
    measure it at issue 9's sizes."""
    rows: list[tuple[str, str, str, bool | None]] = []
    others = other_paths(record)
    # The picked path's row is named by its path only beside another path's ("regiontrack, avx2 path").
    labels = {"regiontrack": f"regiontrack ({record['cpu_path']} path)" if others else "regiontrack",
              **{ours: f"regiontrack ({ours.split(', ')[1]})" for ours in others}}
    for table in record["side_by_side"]:
        rates, dim = table["rates"], table["dim"]
        at_size = table["n"] == TARGET_N
        for ours, label in labels.items():
            for peer, target in (("Numba peer", NUMBA_TARGET), ("NumPy peer", NUMPY_TARGET)):
                ratio = rates[ours] / rates[peer]
                rows.append((f"{label} / {peer}, {dim}-D, N = {table['n']:,}", f">= {target:g}x",
                             f"{sig(ratio)}x", ratio >= target if at_size else None))
    sizes = record["scaling"]["sizes"]
    for dim, costs in record["scaling"]["ns_per_agent_step"].items():
        if len(sizes) > 1:
            ratio = costs[1] / costs[0]
            at_size = sizes[0] == TARGET_N and sizes[1] == TARGET_LARGE_N
            rows.append((f"cost per agent-step at N = {sizes[1]:,} / at {sizes[0]:,}, {dim}-D",
                         f"<= {SCALING_TARGET:g}x", f"{ratio:.2f}x", ratio <= SCALING_TARGET if at_size else None))
    memory = record["memory"]
    rows.append((f"peak memory per robot, N = {memory['n']:,}, {memory['dim']}-D", f"<= {MEMORY_TARGET:g} B",
                 f"{memory['bytes_per_agent']:.0f} B",
                 memory["bytes_per_agent"] <= MEMORY_TARGET if memory["n"] == TARGET_MEMORY_N else None))
    return rows


def load_text(load: dict) -> str:
    parts = [f"{when} of the run {', '.join(f'{v:.1f}' for v in load[when])}" for when in ("start", "end")
             if when in load]
    return "; ".join(parts)


def verdict(met: bool | None) -> str:
    return {True: "met", False: "**not met**", None: "not measured at the issues' size"}[met]


def render(record: dict, source: str, out_dir: str, plants: dict | None = None,
           plants_source: str | None = None, instructions: dict | None = None,
           instructions_source: str | None = None, loaded: dict | None = None,
           loaded_source: str | None = None, other: dict | None = None,
           other_source: str | None = None) -> str:
    machine, versions, threads = record["machine"], record["versions"], record["threads"]
    rayon = threads["RAYON_NUM_THREADS"] or "unset (one worker per core)"
    memory_text = f", {machine['memory_gib']:g} GiB of memory" if machine.get("memory_gib") else ""
    lines = [
        "# Performance",
        "",
        "<!-- Generated by scripts/performance_doc.py from the JSON file named below; do not edit by hand.",
        "     To update: python benches/compare.py (and benches/plants.py, benches/plant_instructions.py), then",
        "     python scripts/performance_doc.py, and commit them. -->",
        "",
        f"The numbers on this page are one run of `{record['command']}`, read from",
        f"{link(source, out_dir)} by",
        "`scripts/performance_doc.py`" + (f"; the command took {record['wall_seconds'] / 60:.1f} min"
                                           if "wall_seconds" in record else "")
        + ". How the engine reaches them is in [engine.md](engine.md).",
        "",
        "## The machine",
        "",
        "| | |",
        "| --- | --- |",
        f"| CPU | {machine['cpu']} ({machine['arch']}), {machine['cores']} cores{memory_text} |",
        f"| CPU path | `{record['cpu_path']}` (available: {', '.join(record['cpu_paths'])}) |",
        f"| operating system | {machine['os']} |",
        f"| threads | regiontrack: RAYON_NUM_THREADS {rayon}; Numba: {threads['numba']} |",
        *([f"| host load average (1, 5, 15 min) | {load_text(record['load_average'])} |"]
          if "load_average" in record else []),
        f"| Python, NumPy, Numba | {versions['python']}, {versions['numpy']}, {versions['numba']} |",
        f"| regiontrack, built with rustc | {versions['regiontrack']}, {versions['rustc']} |",
        "",
        "## The method",
        "",
        "`benches/compare.py` runs the mission preset `rt.scenarios.swarm(N, dim)` (the seed's gains and",
        "motion in a Ball of radius D = 0.75 N^(1/dim), slowed max(1, D/4)-fold) with RK4 at dt = 0.01 from",
        "its initial state, in one process, with four implementations of the same closed loop:",
        "",
        "- **regiontrack** on the CPU path it picks at run time, and forced onto its **scalar path** (the same",
        "  engine, one robot at a time, no SIMD lanes)"
        + ("; on this AVX-512 machine also onto its **avx2 path**;" if other_paths(record) else ";"),
        "- the **Numba peer** (`benches/peers/numba_peer.py`): one compiled driver for every step, a fused",
        "  parallel pass per RK4 stage over chunks of 64 robots (helpers inlined at Numba-IR level, each",
        "  robot's data in one row, per-chunk partials instead of reductions), over a Verlet list with rows",
        "  sorted by distance, robots renumbered into cell order at rebuilds;",
        "- the **NumPy peer** (`benches/peers/numpy_peer.py`): vectorised NumPy with cKDTree pairs at every",
        "  evaluation, like the sparse path of `tests/reference.py`; it runs a twentieth of the steps (its",
        "  cost per step is flat).",
        "",
        "A rate is N x steps / wall time of the whole run, set-up included, in millions of agent-steps per",
        "second; each is the best of the interleaved repeats (a busy host only ever slows a run down), and",
        "Numba compiles before any timing. The ratios are taken within the one process, so they say more than",
        "the rates do when the host is shared. The peers' final positions are compared with regiontrack's",
        "after as many steps; `python benches/compare.py --check` cross-checks both peers against",
        "`tests/reference.py` term by term. The scaling rows time regiontrack alone for the same number of",
        "steps at each size, set-up included. The peak memory is the growth of the resident size (VmHWM) of",
        "a child process that builds the scenario and runs it recording only the final x, above the",
        "interpreter and its imports.",
        "",
    ]
    for table in record["side_by_side"]:
        rates = table["rates"]
        lines += [
            f"## N = {table['n']:,}, {table['dim']}-D",
            "",
            f"{table['steps']} RK4 steps (NumPy peer: {table['numpy_steps']}), best of {table['repeats']}.",
            "",
            "| implementation | M agent-steps/s | x NumPy peer | regiontrack / this |",
            "| --- | --- | --- | --- |",
        ]
        for name in implementations(record):
            label = before_label(record) if name == BEFORE else name
            lines.append(f"| {label} | {sig(rates[name] / 1e6)} | {sig(rates[name] / rates['NumPy peer'])} | "
                         f"{sig(rates['regiontrack'] / rates[name])} |")
        agreement, builds = table["agreement"], table["neighbour_builds"]
        lines += [
            "",
            f"Final x against regiontrack's (max |difference| / max |x|): Numba peer "
            f"{agreement['Numba peer']:.1e}, NumPy peer {agreement['NumPy peer']:.1e}"
            + (f", the earlier build {agreement[BEFORE]:.1e}" if BEFORE in agreement else "")
            + ". Verlet list builds in "
            f"{table['steps']} steps: regiontrack {builds['regiontrack']}, Numba peer {builds['Numba peer']}.",
            "",
        ]
    scaling = record["scaling"]
    sizes = scaling["sizes"]
    lines += [
        "## Cost per agent-step against N",
        "",
        f"regiontrack alone, {scaling['steps']} steps at each N (set-up included), best of {scaling['repeats']}; "
        "nanoseconds per agent-step, and relative to the smallest N.",
        "",
        "| dim | " + " | ".join(f"N = {size:,}" for size in sizes) + " | "
        + " | ".join(f"{size:,} / {sizes[0]:,}" for size in sizes[1:]) + " |",
        "| --- " * (2 * len(sizes)) + "|",
    ]
    rows = [(f"{dim}-D", costs) for dim, costs in scaling["ns_per_agent_step"].items()]
    rows += [(f"{dim}-D, before", costs) for dim, costs in scaling.get("ns_per_agent_step_before", {}).items()]
    for label, costs in rows:
        lines.append(f"| {label} | " + " | ".join(f"{cost:.0f}" for cost in costs) + " | "
                     + " | ".join(f"{cost / costs[0]:.2f}x" for cost in costs[1:]) + " |")
    memory = record["memory"]
    lines += [
        "",
        "## Memory",
        "",
        f"N = {memory['n']:,} in {memory['dim']}-D, {memory['steps']} steps recording only the final x: "
        f"**{memory['bytes_per_agent']:.0f} B per robot** above the interpreter and its imports (scenario, "
        f"simulation and run), {memory['process_mib']:.0f} MiB for the whole process.",
        "",
        *other_path_section(other, other_source, out_dir),
        *loaded_section(loaded, loaded_source, out_dir),
        *before_and_after(record),
        *plants_section(plants, plants_source, out_dir),
        *instructions_section(instructions, instructions_source, out_dir, plants),
        "## Issues 9 and 32's targets",
        "",
        *([f"The run above ({machine['cpu']}, CPU path `{record['cpu_path']}`):", ""] if other else []),
        *targets_table(record),
        "",
        *([f"The run on the {other['cpu_path']} path ({other['machine']['cpu']}):", "", *targets_table(other), ""]
          if other else []),
        "The rates of a shared host move from run to run, and the scaling rows (their sizes are timed one",
        "after the other, not interleaved) move the most; a target near its edge can be met in one run and",
        "missed in the next.",
        "",
        "## Other measurements",
        "",
        "These commands measure what this page does not; their output is not recorded here.",
        "",
        "- `cargo bench --bench step` (criterion, `benches/step.rs`): one evaluation, one RK4 step and a",
        "  20-step mission at N = 1e3 ... 1e6, in 2-D and 3-D.",
        "- `python benches/million.py`: the mission at 10^6 robots, in 2-D and 3-D.",
        "- `python benches/live.py`: the live controllers' command time.",
        "- `cargo run --release --example profile_step -- N STEPS DIM [PATH]`: a run of the engine alone, for",
        "  profilers (`perf`, `valgrind --tool=callgrind` on the AVX2 or baseline path).",
        "",
    ]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", nargs="?", help="a JSON file of benches/compare.py (default: the newest full run)")
    parser.add_argument("--plants", help="a JSON file of benches/plants.py (default: the newest one, if any)")
    parser.add_argument("--instructions",
                        help="a JSON file of benches/plant_instructions.py (default: the newest one, if any)")
    parser.add_argument("--loaded", help="a JSON file of benches/compare.py --busy (default: the newest one, if any)")
    parser.add_argument("--other", help="a JSON file of benches/compare.py on another CPU path "
                        "(default: the newest quiet one, if any)")
    parser.add_argument("--out", default=DOC, help="the page to write (default docs/performance.md)")
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 if the page differs")
    args = parser.parse_args()
    run = args.run or newest_run(RESULTS)
    if run is None:
        raise SystemExit(f"{os.path.relpath(RESULTS)}: no full run of benches/compare.py (run it without --quick)")
    record, source = read(run)
    plants, plants_source = optional(args.plants or newest_of_kind(RESULTS, PLANTS_KIND), PLANTS_FORMAT, PLANTS_KIND)
    counts, counts_source = optional(args.instructions or newest_of_kind(RESULTS, INSTRUCTIONS_KIND),
                                     INSTRUCTIONS_FORMAT, INSTRUCTIONS_KIND)
    loaded, loaded_source = optional(args.loaded or newest_run(RESULTS, loaded=True))
    other, other_source = optional(args.other or newest_run(RESULTS, other_than=record["cpu_path"]))
    text = render(record, source, os.path.dirname(os.path.abspath(args.out)), plants, plants_source, counts,
                  counts_source, loaded, loaded_source, other, other_source)

    for shown, shown_source in ((record, source), (other, other_source)):
        if shown is not None:
            print(f"{shown_source}: {shown['machine']['cpu']}, CPU path {shown['cpu_path']}")
            for what, target, value, met in targets(shown):
                print(f"  {what}: {value} (target {target}): {verdict(met).strip('*')}")
    if args.check:
        try:
            with open(args.out) as fh:
                current = fh.read()
        except FileNotFoundError:
            current = None
        if current != text:
            print(f"{os.path.relpath(args.out)} is not what {source} gives: run python scripts/performance_doc.py")
            return 1
        print(f"{os.path.relpath(args.out)} is up to date")
        return 0
    with open(args.out, "w") as fh:
        fh.write(text)
    print(f"written: {os.path.relpath(args.out)} ({text.count(chr(10))} lines)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
