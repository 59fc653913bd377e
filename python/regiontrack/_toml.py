"""Scenarios described in TOML, for `regiontrack run SCENARIO.toml`.

Schema (every table but [agents] and [[region.shapes]] is optional):

    [scenario]                    # any Scenario keyword; scalars or one value per agent
    potential = "logcosh"         # or "quadratic"
    gains = "default"             # "default" (the seed's) or "low" (k_s 0.1, k_beta 0.05, k_delta 0.2,
                                  #  k_theta 0.05); keys below override it
    k_g = 0.2                     # also k_p, sensing_range, min_distance, k_s, k_theta, k_beta, k_delta,
                                  # alpha, mass, damping, mass_hat, damping_hat, beta_hat, delta,
                                  # disturbance_amplitude, disturbance_frequency, the obstacle
                                  # potential's k_o, obstacle_range, clearance, and
                                  # drag, drag_hat (a plant with drag); with per_axis, mass, damping,
                                  # drag and their _hat may be per axis: [m_x, m_y(, m_z)]
    [scenario.plant]              # the robots' plant (regiontrack.plants); default Appendix C's
    kind = "mass_damper"          # per_axis = false, drag = false, gravity = [0, 0, -9.81] (n values)
    # kind = "terrain"            # 2-D: hills = [[0.6, [4, 1], 3.0]] (height, centre, width), gravity = 9.81

    [agents]                      # exactly one of grid / positions
    grid = { shape = [7, 7], spacing = 1.5, center = [-4, 0] }
    # positions = [[-1, 0], [1, 0]]
    # velocities = [[0, 0], [0, 0]]   (default: at rest)

    [[region.shapes]]             # one table per shape; the region is their intersection
    kind = "ball"                 # ball: radius, center | ellipsoid: semi_axes, center
    radius = 4.0                  # ring: inner, outer, center | halfspace: normal, offset
                                  # crescent: radius, center, hole_radius, hole_center

    [[obstacles]]                 # optional, one table per static obstacle (world frame, m)
    kind = "capsule"              # sphere: radius, center | box: half_extents, center, angle (2-D)
    a = [6, 2.15]                 # capsule: a, b, radius | convex_polygon: vertices (2-D)
    b = [6, 12]                   # convex_hull: points (3-D)
    radius = 0.15

    [region.motion.center]        # keyframes; each part optional
    times = [0, 40]
    values = [[-4, 0], [36, 0]]
    # interpolation = "cubic"     # "linear" (default) or "cubic" (natural spline), in any part
    [region.motion.scale]
    times = [0, 15]
    values = [[1, 1], [2, 0.5]]
    [region.motion.angle]         # about z; radians, or degrees = true
    times = [15, 30]
    values = [0, 90]
    degrees = true
    # [region.motion.rotation]    # 3-D only, instead of angle: rotation vectors (axis times angle)
    # times = [0, 10]             # in radians, or degrees = true
    # values = [[0, 0, 0], [0.3, 0, 0]]

    [run]
    t_end = 40.0                  # s
    dt = 0.01                     # s
    record_every = 1
"""
from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from . import _validate as v
from . import scenarios
from ._scenario import KEYWORDS, Scenario

#: The keys of [scenario]: the Scenario keywords other than the agents and the region, and gains.
SCENARIO_KEYS = {*KEYWORDS, "gains"} - {"positions", "velocities", "region", "obstacles"}
RUN_DEFAULTS = {"t_end": 40.0, "dt": 0.01, "record_every": 1}
# Bytes per robot a scenario needs beyond its positions and velocities (the per-agent parameters,
# copies while building): a grid needing more than the available memory is refused up front.
_BYTES_PER_ROBOT_AND_AXIS = 8 * 4


class ScenarioFileError(ValueError):
    """A scenario file that cannot be read or does not follow the schema; the message says where."""


def _tomllib():
    try:
        import tomllib  # Python 3.11+
        return tomllib
    except ImportError:
        pass
    try:
        import tomli  # the same parser, for Python 3.9 and 3.10
        return tomli
    except ImportError:
        raise ScenarioFileError("reading TOML needs Python 3.11+ or the 'tomli' package (pip install tomli)") from None


def load(path: os.PathLike[str] | str) -> dict[str, Any]:
    """The parsed TOML document at `path`."""
    toml = _tomllib()
    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            return toml.load(fh)
    except OSError as exc:
        raise ScenarioFileError(f"{path}: cannot read it: {exc.strerror or exc}") from None
    except toml.TOMLDecodeError as exc:
        raise ScenarioFileError(f"{path}: not valid TOML: {exc}") from None
    except (RecursionError, UnicodeDecodeError) as exc:  # nesting deeper than the parser allows; not UTF-8
        raise ScenarioFileError(f"{path}: not valid TOML: {type(exc).__name__}: {str(exc)[:200]}") from None


def _keys(path: Sequence[str | int]) -> str:
    """Keys and list indices after a table's name: `radius`, `values[1]`, `grid shape[0]`."""
    out = ""
    for key in path:
        out += f"[{key}]" if isinstance(key, int) else (f" {key}" if out else str(key))
    return out


def _place_text(path: Sequence[str | int]) -> str:
    """A place in the scenario's structure as the file writes it: the table, then the keys, e.g.
    ("region", "shapes", 0, "radius") -> "[[region.shapes]] #1 radius"; ("k_g",) -> "[scenario] k_g"."""
    if not path:
        return "scenario file"
    head = path[0]
    if head in ("scenario", "agents", "run"):  # the tables themselves
        table, rest = f"[{head}]", path[1:]
    elif head in ("positions", "velocities"):
        table, rest = "[agents]", path
    elif head == "obstacles":
        number = f" #{int(path[1]) + 1}" if len(path) > 1 else ""  # counted from 1, as the file's tables
        table, rest = f"[[obstacles]]{number}", path[2:]
    elif head != "region":
        table, rest = "[scenario]", path
    elif path[1:2] == ("shapes",):
        number = f" #{int(path[2]) + 1}" if len(path) > 2 else ""  # counted from 1, as the file's tables
        table, rest = f"[[region.shapes]]{number}", path[3:]
    elif path[1:2] == ("motion",):
        table, rest = "[region.motion" + (f".{path[2]}]" if len(path) > 2 else "]"), path[3:]
    else:
        table, rest = "[region]", path[1:]
    return f"{table} {_keys(rest)}" if rest else table


#: The scenario file's root: its places read as the file writes them.
_FILE = v.Place(show=_place_text)


def _available_memory() -> int | None:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, OSError, ValueError):
        return None


def _grid_positions(g: Any) -> np.ndarray:
    where = _FILE / "agents" / "grid"
    g = v.table(where, g, ("shape", "spacing", "center"), required=("shape",))
    shape = g["shape"]
    if not isinstance(shape, list) or len(shape) not in (2, 3):
        raise (where / "shape").error(f"expected a list of 2 or 3 whole numbers (robots per axis), "
                                      f"got {v.describe(shape)}")
    shape = [v.whole(where / "shape" / k, s) for k, s in enumerate(shape)]
    spacing = v.number(where / "spacing", g.get("spacing", 1.5), minimum=0.0, strict=True)
    center = v.number_list(where / "center", g.get("center", [0.0] * len(shape)), length=len(shape))
    robots = math.prod(shape)
    needed = robots * len(shape) * _BYTES_PER_ROBOT_AND_AXIS
    memory = _available_memory()
    if memory is not None and needed > memory:
        raise MemoryError(f"{where / 'shape'} = {shape}: {robots:.3g} robots need at least {needed / 1e9:.3g} GB "
                          f"for their state, more than the {memory / 1e9:.3g} GB of memory available")
    try:
        return scenarios.grid(shape, spacing, center)
    except MemoryError:
        raise MemoryError(f"{where / 'shape'} = {shape}: not enough memory for {robots:.3g} robots") from None


def _run_options(run_t: Any) -> dict[str, Any]:
    where = _FILE / "run"
    v.table(where, run_t, RUN_DEFAULTS)
    run = dict(RUN_DEFAULTS)
    if "t_end" in run_t:
        run["t_end"] = v.number(where / "t_end", run_t["t_end"], minimum=0.0)
    if "dt" in run_t:
        run["dt"] = v.number(where / "dt", run_t["dt"], minimum=0.0, strict=True)
    if "record_every" in run_t:
        run["record_every"] = v.whole(where / "record_every", run_t["record_every"])
    return run


def scenario_from_dict(doc: dict[str, Any]) -> tuple[Scenario, dict[str, Any]]:
    """(Scenario, run options {t_end, dt, record_every}) from a parsed scenario document.

    The tables become `Scenario.from_dict`'s document (the one strict decoder `rt.load` uses too):
    [scenario] over the seed's values (and its low gains with gains = "low"), the agents' positions
    (or their grid) and velocities, and the region. Every value is checked for its type before use
    (no silent coercion: a boolean is not a number, 2.5 is not a count, "1.5" is not a spacing);
    errors name the table and the key. A grid too large for the available memory is a MemoryError
    naming it."""
    v.table(_FILE, doc, ("scenario", "agents", "region", "obstacles", "run"))
    sc_table = dict(v.table(_FILE / "scenario", doc.get("scenario", {}), SCENARIO_KEYS))
    gains = sc_table.pop("gains", "default")
    if gains not in ("default", "low"):
        raise (_FILE / "gains").error(f"expected 'default' or 'low', got {v.describe(gains)}")
    run = _run_options(doc.get("run", {}))
    agents = v.table(_FILE / "agents", doc.get("agents", {}), ("grid", "positions", "velocities"))
    if ("grid" in agents) == ("positions" in agents):
        raise (_FILE / "agents").error("expected exactly one of 'grid' or 'positions'")
    described: dict[str, Any] = dict(scenarios.SEED_PARAMETERS)
    if gains == "low":
        described.update(scenarios.LOW_GAINS)
    described.update(sc_table)
    described["positions"] = _grid_positions(agents["grid"]) if "grid" in agents else agents["positions"]
    if "velocities" in agents:
        described["velocities"] = agents["velocities"]
    described["region"] = doc.get("region", {})
    if "obstacles" in doc:
        described["obstacles"] = doc["obstacles"]
    return Scenario.from_dict(described, _FILE), run


def load_scenario(path: os.PathLike[str] | str) -> tuple[Scenario, dict[str, Any]]:
    """(Scenario, run options) from a TOML file; errors name the file, the table and the key."""
    doc = load(path)
    try:
        return scenario_from_dict(doc)
    except MemoryError as exc:
        raise MemoryError(f"{os.fspath(path)}: {exc}") from None
    except (ValueError, TypeError) as exc:  # a DocumentError, or a check this reader lacks
        raise ScenarioFileError(f"{os.fspath(path)}: {exc}") from None
