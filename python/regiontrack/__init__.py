"""regiontrack: robust adaptive time-varying region tracking control of robot swarms.

A `Scenario` holds the robots, the moving `Region` they track (`Ball`, `Ellipsoid`, `Ring`,
`Halfspace` and `Crescent` shapes carried by a `Motion` of `Keyframes`), the static obstacles of the
room (`obstacles`: spheres, boxes, capsules, convex polygons and hulls) and the controller's gains; `simulate` (or a
`Simulation`, which can be continued) runs it in the Rust core and returns a `Result`::

    import regiontrack as rt
    res = rt.simulate(rt.scenarios.paper_2d(), t_end=40.0, dt=0.01)
    print(rt.summary.summarize(res))          # the numbers the run is judged by
    rt.plot.save_all(res, "figures")          # the paper's figures
    rt.viewer.to_html(res, "view.html")       # an interactive page

`scenarios` builds the seed's experiments (the paper's Appendix C), `sweep` runs many scenarios in
parallel, `convergence_study` measures the integration error against dt, and `SwarmController` and
`RobotController` run the same law on measured states at a fixed rate. `plot`, `viewer`, `summary`,
`sweep`, `convergence_time` and `convergence_study` are imported on first use (matplotlib only with
`plot`). The equations are in docs/theory.md; every Scenario keyword is documented in `help(Scenario)`.
The engine runs the law eight robots at a time in SIMD lanes on the best CPU path it finds (`cpu_path`,
`cpu_paths`, `set_cpu_path`); every path gives bitwise the same results.
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from . import obstacles, plants, scenarios
from ._core import CollisionError, SimulationError, __version__, cpu_path, cpu_paths, set_cpu_path
from ._live import RobotController, SwarmController
from ._motion import Keyframes, Motion
from ._scenario import Scenario
from ._shapes import Ball, Crescent, Ellipsoid, Halfspace, Region, Ring
from ._simulation import DIAGNOSTICS, FIELDS, Result, Simulation, Terms, load, simulate

if TYPE_CHECKING:  # the lazy names below, for type checkers and editors
    from . import plot, summary, viewer
    from ._study import convergence_study
    from ._sweep import convergence_time, sweep

# Tracebacks then read `regiontrack.CollisionError: ...`, where users catch them.
SimulationError.__module__ = CollisionError.__module__ = __name__

# Public names imported on first use: name -> (module, attribute; None for the module itself).
_LAZY: dict[str, tuple[str, str | None]] = {
    "plot": (".plot", None),
    "summary": (".summary", None),
    "viewer": (".viewer", None),
    "sweep": ("._sweep", "sweep"),
    "convergence_time": ("._sweep", "convergence_time"),
    "convergence_study": ("._study", "convergence_study"),
}

__all__ = [
    "Ball", "CollisionError", "Crescent", "DIAGNOSTICS", "Ellipsoid", "FIELDS", "Halfspace", "Keyframes", "Motion",
    "Region", "Result", "Ring", "RobotController", "Scenario", "Simulation", "SimulationError", "SwarmController",
    "Terms", "__version__", "convergence_study", "convergence_time", "cpu_path", "cpu_paths", "load", "obstacles",
    "plants", "plot", "scenarios", "set_cpu_path", "simulate", "summary", "sweep", "viewer",
]


def __getattr__(name: str) -> Any:
    # Called only for names not yet in the module: imports a lazy one and keeps it. (`from . import
    # plot` at the top would import matplotlib with the package.)
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module_name, attribute = _LAZY[name]
    module = importlib.import_module(module_name, __name__)
    value = module if attribute is None else getattr(module, attribute)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The public names, the lazy ones included (not the submodules and imports behind them)."""
    return list(__all__)
