"""`regiontrack sweep`: the seed's trade-off study, a k_s x k_theta grid of the 2-D experiment run by
`regiontrack.sweep`, with peak |tau| against the time |zeta| takes to settle below a threshold."""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

from .._sweep import convergence_time, gain_grid, sweep, tradeoff_plot, write_csv
from .options import add_progress_flags, nonnegative_float, positive_float, positive_int, want_progress


def _floats(text: str) -> list[float]:
    try:
        values = [float(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("expected at least one number")
    return values


def _cli_sweep(args: argparse.Namespace) -> int:
    try:
        grid = gain_grid(args.k_s, args.k_theta)
        metric = convergence_time(args.threshold, until=args.until)
    except ValueError as exc:  # e.g. a negative gain
        print(f"regiontrack sweep: error: {exc}", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    workers = min(args.workers or os.cpu_count() or 1, len(grid))
    began = time.perf_counter()
    # Rows are kept in DIR/sweep-rows.jsonl as they finish: a rerun runs only what is missing.
    rows = sweep([sc for _, _, sc in grid], t_end=args.t_end, dt=args.dt, record_every=args.record_every,
                 workers=workers, metrics=[metric], progress=want_progress(args),
                 checkpoint=os.path.join(args.out, "sweep-rows.jsonl"))
    elapsed = time.perf_counter() - began
    rows = [{"k_s": a, "k_theta": b, **row} for (a, b, _), row in zip(grid, rows)]
    csv_path = os.path.join(args.out, "sweep.csv")
    json_path = os.path.join(args.out, "sweep.json")
    png_path = os.path.join(args.out, "tradeoff.png")
    write_csv(csv_path, rows)
    with open(json_path, "w") as fh:  # the exact numbers; the CSV rounds them for reading
        json.dump({"command": "regiontrack " + " ".join(args.argv), "t_end": args.t_end, "dt": args.dt,
                   "record_every": args.record_every, "threshold": args.threshold, "rows": rows}, fh, indent=2)
        fh.write("\n")
    tradeoff_plot(png_path, rows, args.threshold, min(args.t_end, args.until))

    def cell(x: Any) -> str:
        return "never" if x is None else f"{x:.4g}"

    print(f"2-D seed experiment, {grid[0][2].n_agents} agents, {len(grid)} runs, t_end = {args.t_end:g} s, "
          f"dt = {args.dt:g} s, threshold {args.threshold:g} m/s: {elapsed:.1f} s on {workers} worker process(es)")
    print(f"{'k_s':>8} {'k_theta':>8} {'peak |tau| (N)':>15} {'converged at (s)':>17}")
    for r in rows:
        if r["ok"]:
            print(f"{r['k_s']:>8g} {r['k_theta']:>8g} {r['peak_tau']:>15.4g} {cell(r['convergence_time']):>17}")
        else:
            print(f"{r['k_s']:>8g} {r['k_theta']:>8g}  failed: {r['error']}")
    print(f"wrote {csv_path}, {json_path} and {png_path}")
    return 0 if all(r["ok"] for r in rows) else 1


def register(subparsers) -> None:
    """Adds `regiontrack sweep`."""
    p = subparsers.add_parser(
        "sweep", help="the gain trade-off study: a k_s x k_theta grid of the 2-D experiment",
        description=("Runs the seed's 2-D experiment for every (k_s, k_theta) pair on a local process pool and writes "
                     "DIR/sweep.csv (a row per run, numbers rounded to 6 digits), DIR/sweep.json (the same "
                     "rows, exact) and DIR/tradeoff.png (peak |tau| against the time after which max |zeta| "
                     "stays below the threshold). If a worker process dies, the other runs still complete. "
                     "Finished rows are kept in DIR/sweep-rows.jsonl as they complete: rerunning the same "
                     "command (after a kill, say) runs only what is missing."))
    p.add_argument("--out", required=True, metavar="DIR", help="folder for sweep.csv, sweep.json and tradeoff.png")
    p.add_argument("--k-s", type=_floats, default=[0.1, 0.3, 1.0, 3.0], metavar="LIST",
                   help="comma-separated k_s values (default: 0.1,0.3,1,3)")
    p.add_argument("--k-theta", type=_floats, default=[0.05, 0.1, 0.2], metavar="LIST",
                   help="comma-separated k_theta values (default: 0.05,0.1,0.2)")
    p.add_argument("--t-end", type=nonnegative_float, default=40.0, help="run length (s)")
    p.add_argument("--dt", type=positive_float, default=0.01, help="RK4 step (s)")
    p.add_argument("--record-every", type=positive_int, default=10, help="record every k-th step")
    p.add_argument("--threshold", type=positive_float, default=0.1,
                   help="the |zeta| level (m/s) for the convergence time")
    # The seed's early phase: until its first knot (T1 = 15 s) the gains set how fast |zeta| falls;
    # over the whole run the stop of the rotation at 30 s dominates every convergence time.
    p.add_argument("--until", type=positive_float, default=15.0,
                   help="only records at t <= UNTIL (s) count for the convergence time (the seed's stretching phase)")
    p.add_argument("--workers", type=positive_int, default=None, help="worker processes (default: one per core)")
    add_progress_flags(p)
    p.set_defaults(run=_cli_sweep)
