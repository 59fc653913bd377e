"""What a run records: one table, `RECORDED`, describing every array of a recording (its name, shape,
unit and what its values may be); `FIELDS`, `DIAGNOSTICS`, the `Result` attributes, the saved file's
member checks and the docs of `Result` are all read from it.

Shapes are written in the symbols K (records), N (agents) and n (the dimension, 2 or 3); a number is
that many columns. The names are the compiled core's (`_core.FIELDS`, `_core.DIAGNOSTICS`: what
`Core.take_recording` returns); tests/test_api.py checks that this table lists exactly those.
"""
from __future__ import annotations

from typing import NamedTuple


class Recorded(NamedTuple):
    """One recorded array."""

    name: str
    #: Its shape in the symbols K, N, n (a number: that many columns).
    shape: tuple[str | int, ...]
    #: SI unit ("" when dimensionless or when it depends on the shapes).
    unit: str
    #: What it is, in the paper's symbols.
    about: str
    #: "time": step and t, always recorded; "field": per agent, recorded when asked for
    #: (`Simulation.run(record=...)`); "diagnostic": one number per record, always recorded.
    role: str
    #: The element type of the array: "int" (int64) or "float" (float64).
    kind: str = "float"
    #: Whether every value is finite; False: it may be +inf (never NaN).
    finite: bool = True
    #: The closed interval its values lie in ((None, None): any value).
    bounds: tuple[float | None, float | None] = (None, None)


RECORDED: tuple[Recorded, ...] = (
    Recorded("step", ("K",), "", "the step number of each record", "time", kind="int", bounds=(0, None)),
    Recorded("t", ("K",), "s", "the time of each record, strictly increasing", "time"),
    Recorded("x", ("K", "N", "n"), "m", "positions x_i", "field"),
    Recorded("v", ("K", "N", "n"), "m/s", "velocities x_i'", "field"),
    Recorded("tau", ("K", "N", "n"), "N", "control inputs tau_i", "field"),
    Recorded("zeta", ("K", "N", "n"), "m/s", "zeta_i = alpha_i xi_i + rho_i, the T-space velocity the law asks for",
             "field"),
    Recorded("theta_hat", ("K", "N", "p"), "kg, N s/m, kg/m",
             "the estimates theta_hat_i in the plant's layout (Scenario.parameter_names; [M_hat_i, eta_hat_i] "
             "for Appendix C's plant)", "field"),
    Recorded("beta_hat", ("K", "N"), "N", "beta_hat_i, the estimate of the disturbance bound", "field"),
    Recorded("delta", ("K", "N"), "W", "delta_i, the robust term's smoothing", "field"),
    Recorded("lyapunov", ("K",), "", "the Lyapunov function V (B5); +inf where it overflows", "diagnostic",
             finite=False),
    Recorded("nearest_distance", ("K",), "m",
             "the smallest pairwise T-distance; +inf when no pair is within the sensing range plus the "
             "neighbour skin", "diagnostic", finite=False, bounds=(0.0, None)),
    Recorded("inside_fraction", ("K",), "", "the fraction of agents inside the region (every f_l(T_i) <= 0)",
             "diagnostic", bounds=(0.0, 1.0)),
    Recorded("max_violation", ("K",), "",
             "the largest f_l(T_i) over agents and constraints (<= 0 when all are inside; its unit is the "
             "constraints')", "diagnostic", finite=False),
)

#: By name.
BY_NAME = {r.name: r for r in RECORDED}
#: Every array of a recording, in the table's order.
ARRAYS = tuple(r.name for r in RECORDED)
#: The per-agent fields a run can record (all of them by default).
FIELDS = tuple(r.name for r in RECORDED if r.role == "field")
#: The diagnostics every run records at each recorded step.
DIAGNOSTICS = tuple(r.name for r in RECORDED if r.role == "diagnostic")
#: The arrays every recording has (time and the diagnostics).
REQUIRED = tuple(r.name for r in RECORDED if r.role != "field")


def shape(name: str, records: int, n_agents: int, dim: int, parameters: int = 2) -> tuple[int, ...]:
    """The shape of the array `name` in a recording of `records` records of `n_agents` agents in
    dimension `dim` whose plant has `parameters` parameters (p)."""
    sizes = {"K": records, "N": n_agents, "n": dim, "p": parameters}
    return tuple(sizes[s] if isinstance(s, str) else s for s in BY_NAME[name].shape)


def describe() -> str:
    """The table as text, a line per array: name, shape, unit and what it is (for docstrings)."""
    lines = []
    for r in RECORDED:
        dims = "(" + ", ".join(str(s) for s in r.shape) + ("," if len(r.shape) == 1 else "") + ")"
        unit = f" [{r.unit}]" if r.unit else ""
        lines.append(f"    {r.name} {dims}{unit}: {r.about}")
    return "\n".join(lines)
