"""Scenarios described in TOML, for `regiontrack run SCENARIO.toml`.

Schema (every table but [agents] and [[region.shapes]] is optional):

    [scenario]                    # any Scenario keyword; scalars or one value per agent
    potential = "logcosh"         # or "quadratic"
    gains = "default"             # "default" (the seed's) or "low" (k_s 0.1, k_beta 0.05, k_delta 0.2,
                                  #  k_theta 0.05); keys below override it
    k_g = 0.2                     # also k_p, sensing_range, min_distance, k_s, k_theta, k_beta, k_delta,
                                  # alpha, mass, damping, mass_hat, damping_hat, beta_hat, delta,
                                  # disturbance_amplitude, disturbance_frequency

    [agents]                      # exactly one of grid / positions
    grid = { shape = [7, 7], spacing = 1.5, center = [-4, 0] }
    # positions = [[-1, 0], [1, 0]]
    # velocities = [[0, 0], [0, 0]]   (default: at rest)

    [[region.shapes]]             # one table per shape; the region is their intersection
    kind = "ball"                 # ball: radius, center | ellipsoid: semi_axes, center
    radius = 4.0                  # ring: inner, outer, center | halfspace: normal, offset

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
import numbers
import os
from typing import Any

import numpy as np

from . import _core
from ._scenario import AGENT_PARAMETERS, SHAPES, Keyframes, Motion, Region, Scenario

SCENARIO_KEYS = {"potential", "gains", "k_p", "sensing_range", "min_distance"} | {p[0] for p in AGENT_PARAMETERS}
RUN_DEFAULTS = {"t_end": 40.0, "dt": 0.01, "record_every": 1}
# Each shape kind's keys, and the keys that hold one number per dimension: the core's layouts.
SHAPE_KEYS = {kind: {name for name, _ in layout} for kind, layout in _core.SHAPE_LAYOUTS.items()}
_VECTOR_KEYS = {name for layout in _core.SHAPE_LAYOUTS.values() for name, width in layout if width == 0}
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


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) < 60 else text[:57] + "..."


def _unknown(where: str, table: dict[str, Any], allowed) -> None:
    extra = sorted(set(table) - set(allowed))
    if extra:
        raise ScenarioFileError(f"{where}: unknown key(s) {extra}; expected some of {sorted(allowed)}")


def _table(parent: dict[str, Any], key: str, where: str) -> dict[str, Any]:
    value = parent.get(key, {})
    if not isinstance(value, dict):
        raise ScenarioFileError(f"{where}: expected a table, got {_show(value)}")
    return value


def _is_number(value: Any) -> bool:
    """A TOML integer or float (TOML booleans are Python bools: not numbers here)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _number(where: str, value: Any, *, minimum: float | None = None, strict: bool = False) -> float:
    if not _is_number(value):
        raise ScenarioFileError(f"{where}: expected a number, got {_show(value)}")
    value = float(value)
    if not math.isfinite(value):
        raise ScenarioFileError(f"{where}: expected a finite number, got {value}")
    if minimum is not None and (value <= minimum if strict else value < minimum):
        raise ScenarioFileError(f"{where}: expected a number {'>' if strict else '>='} {minimum:g}, got {value:g}")
    return value


def _count(where: str, value: Any, minimum: int = 1) -> int:
    """A whole number >= minimum: a TOML integer, or a float with an integral value (1e9)."""
    if isinstance(value, float) and math.isfinite(value) and value == int(value):
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ScenarioFileError(f"{where}: expected a whole number >= {minimum}, got {_show(value)}")
    if value < minimum:
        raise ScenarioFileError(f"{where}: expected a whole number >= {minimum}, got {value}")
    return value


def _numbers(where: str, value: Any, length: int | None = None) -> list[float]:
    """A flat list of finite numbers (of `length` when given)."""
    if not isinstance(value, list):
        raise ScenarioFileError(f"{where}: expected a list of numbers, got {_show(value)}")
    out = [_number(f"{where}[{k}]", x) for k, x in enumerate(value)]
    if length is not None and len(out) != length:
        raise ScenarioFileError(f"{where}: expected {length} numbers, got {len(out)}")
    return out


def _numeric_tree(where: str, value: Any, depth: int) -> None:
    """Numbers, or lists of them nested at most `depth` deep (NumPy then checks the shape)."""
    if isinstance(value, list):
        if depth == 0:
            raise ScenarioFileError(f"{where}: expected a number here, got a list")
        for k, x in enumerate(value):
            _numeric_tree(f"{where}[{k}]", x, depth - 1)
    elif not _is_number(value):
        raise ScenarioFileError(f"{where}: expected numbers, got {_show(value)}")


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
    from . import scenarios

    where = "[agents] grid"
    if not isinstance(g, dict):
        raise ScenarioFileError(
            f"{where}: expected a table {{shape = [...], spacing = ..., center = [...]}}, got {_show(g)}"
        )
    _unknown(where, g, {"shape", "spacing", "center"})
    if "shape" not in g:
        raise ScenarioFileError(f"{where}: missing 'shape'")
    shape = g["shape"]
    if not isinstance(shape, list) or len(shape) not in (2, 3):
        raise ScenarioFileError(f"{where} shape: expected a list of 2 or 3 whole numbers (robots per axis), "
                                f"got {_show(shape)}")
    shape = [_count(f"{where} shape[{k}]", s) for k, s in enumerate(shape)]
    spacing = _number(f"{where} spacing", g.get("spacing", 1.5), minimum=0.0, strict=True)
    center = _numbers(f"{where} center", g.get("center", [0.0] * len(shape)), length=len(shape))
    robots = math.prod(shape)
    needed = robots * len(shape) * _BYTES_PER_ROBOT_AND_AXIS
    memory = _available_memory()
    if memory is not None and needed > memory:
        raise MemoryError(f"{where} shape = {shape}: {robots:.3g} robots need at least {needed / 1e9:.3g} GB "
                          f"for their state, more than the {memory / 1e9:.3g} GB of memory available")
    try:
        return scenarios.grid(shape, spacing, center)
    except MemoryError:
        raise MemoryError(f"{where} shape = {shape}: not enough memory for {robots:.3g} robots") from None


def _keyframes(name: str, d: Any, dim: int) -> Keyframes:
    where = f"[region.motion.{name}]"
    if not isinstance(d, dict):
        raise ScenarioFileError(f"{where}: expected a table with times and values, got {_show(d)}")
    turns = name in ("angle", "rotation")
    _unknown(where, d, {"times", "values", "interpolation"} | ({"degrees"} if turns else set()))
    for key in ("times", "values"):
        if key not in d:
            raise ScenarioFileError(f"{where}: missing '{key}'")
    interpolation = d.get("interpolation", "linear")
    if interpolation not in ("linear", "cubic"):
        raise ScenarioFileError(f"{where} interpolation: expected \"linear\" or \"cubic\", got {_show(interpolation)}")
    times = _numbers(f"{where} times", d["times"])
    width = 3 if name == "rotation" else dim
    if name == "angle":
        values: Any = _numbers(f"{where} values", d["values"], length=len(times))
    else:
        rows = d["values"]
        if not isinstance(rows, list):
            raise ScenarioFileError(
                f"{where} values: expected a list of [{', '.join(['x'] * width)}] rows, got {_show(rows)}"
            )
        values = [_numbers(f"{where} values[{k}]", row, length=width) for k, row in enumerate(rows)]
    if turns:
        degrees = d.get("degrees", False)
        if not isinstance(degrees, bool):
            raise ScenarioFileError(f"{where} degrees: expected true or false, got {_show(degrees)}")
        if degrees:
            values = np.multiply(values, math.pi / 180.0).tolist()
    try:
        return Keyframes(times, values, interpolation, name=f"region.motion.{name}")
    except (TypeError, ValueError) as exc:
        raise ScenarioFileError(f"{where}: {exc}") from None


def _shapes(shape_list: Any, dim: int) -> list:
    if not isinstance(shape_list, list) or not shape_list:
        raise ScenarioFileError(
            "[[region.shapes]]: expected at least one shape table, e.g. kind = \"ball\", radius = 4"
        )
    shapes = []
    for k, s in enumerate(shape_list):
        kind = s.get("kind") if isinstance(s, dict) else None
        if not isinstance(kind, str) or kind not in SHAPES:
            raise ScenarioFileError(
                f"[[region.shapes]] #{k + 1}: kind: expected one of {sorted(SHAPES)}, got {_show(kind)}"
            )
        where = f"[[region.shapes]] #{k + 1} ({kind})"
        _unknown(where, s, SHAPE_KEYS[kind] | {"kind"})
        args: dict[str, Any] = {}
        for key, value in s.items():
            if key == "kind":
                continue
            if key in _VECTOR_KEYS:
                args[key] = _numbers(f"{where} {key}", value, length=dim)
            else:
                args[key] = _number(f"{where} {key}", value)
        try:
            shapes.append(SHAPES[kind](**args))
        except (TypeError, ValueError) as exc:
            raise ScenarioFileError(f"{where}: {exc}") from None
    return shapes


def _run_options(run_t: dict[str, Any]) -> dict[str, Any]:
    _unknown("[run]", run_t, set(RUN_DEFAULTS))
    run = dict(RUN_DEFAULTS)
    if "t_end" in run_t:
        run["t_end"] = _number("[run] t_end", run_t["t_end"], minimum=0.0)
    if "dt" in run_t:
        run["dt"] = _number("[run] dt", run_t["dt"], minimum=0.0, strict=True)
    if "record_every" in run_t:
        run["record_every"] = _count("[run] record_every", run_t["record_every"])
    return run


def scenario_from_dict(doc: dict[str, Any]) -> tuple[Scenario, dict[str, Any]]:
    """(Scenario, run options {t_end, dt, record_every}) from a parsed scenario document.

    Every value is checked for its type before use (no silent coercion: a boolean is not a number,
    2.5 is not a count, "1.5" is not a spacing); errors name the table and the key. A grid too large
    for the available memory is a MemoryError naming it."""
    from . import scenarios

    if not isinstance(doc, dict):
        raise ScenarioFileError(f"scenario file: expected a TOML document (a table), got {_show(doc)}")
    _unknown("scenario file", doc, {"scenario", "agents", "region", "run"})
    sc_table = dict(_table(doc, "scenario", "[scenario]"))
    _unknown("[scenario]", sc_table, SCENARIO_KEYS)
    gains = sc_table.pop("gains", "default")
    if gains not in ("default", "low"):
        raise ScenarioFileError(f"[scenario] gains: expected 'default' or 'low', got {_show(gains)}")
    if "potential" in sc_table and not isinstance(sc_table["potential"], str):
        raise ScenarioFileError(
            f"[scenario] potential: expected \"logcosh\" or \"quadratic\", got {_show(sc_table['potential'])}"
        )
    for key, value in sc_table.items():
        if key != "potential":
            _numeric_tree(f"[scenario] {key}", value, depth=1)
    params: dict[str, Any] = dict(scenarios.SEED_PARAMETERS)
    if gains == "low":
        params.update(scenarios.LOW_GAINS)
    params.update(sc_table)
    run = _run_options(_table(doc, "run", "[run]"))

    agents = _table(doc, "agents", "[agents]")
    _unknown("[agents]", agents, {"grid", "positions", "velocities"})
    if ("grid" in agents) == ("positions" in agents):
        raise ScenarioFileError("[agents]: expected exactly one of 'grid' or 'positions'")
    if "grid" in agents:
        positions = _grid_positions(agents["grid"])
    else:
        _numeric_tree("[agents] positions", agents["positions"], depth=2)
        positions = agents["positions"]
    if isinstance(positions, np.ndarray):  # from the grid
        dim = positions.shape[1]
    else:
        rows = positions if isinstance(positions, list) and all(isinstance(r, list) for r in positions) else []
        lengths = {len(r) for r in rows}
        dim = lengths.pop() if len(lengths) == 1 else None
    if dim not in (2, 3):
        raise ScenarioFileError(
            f"[agents] positions: expected a list of [x, y] or [x, y, z] rows, got {_show(positions)}"
        )
    if "velocities" in agents:
        _numeric_tree("[agents] velocities", agents["velocities"], depth=2)
        params["velocities"] = agents["velocities"]

    region_t = _table(doc, "region", "[region]")
    _unknown("[region]", region_t, {"shapes", "motion"})
    shapes = _shapes(region_t.get("shapes"), dim)
    motion_t = _table(region_t, "motion", "[region.motion]")
    _unknown("[region.motion]", motion_t, {"center", "scale", "angle", "rotation"})
    if "rotation" in motion_t:
        if "angle" in motion_t:
            raise ScenarioFileError("[region.motion]: expected angle (about z) or rotation (3-D rotation vectors), "
                                    "not both")
        if dim != 3:
            raise ScenarioFileError(f"[region.motion.rotation]: rotation vectors turn a 3-D region, the agents are "
                                    f"{dim}-D (a 2-D region turns by [region.motion.angle])")
    motion_parts = {name: _keyframes(name, motion_t[name], dim)
                    for name in ("center", "scale", "angle", "rotation") if name in motion_t}
    try:
        region = Region(shapes, Motion(**motion_parts))
    except (TypeError, ValueError) as exc:
        raise ScenarioFileError(f"[region]: {exc}") from None
    try:
        scenario = Scenario(positions, region, **params)
    except (TypeError, ValueError) as exc:
        name = str(exc).split(":", 1)[0]
        if name in ("positions", "velocities"):
            table = "[agents]"
        else:
            table = "[scenario]" if name in SCENARIO_KEYS else "[region]"
        raise ScenarioFileError(f"{table} {exc}") from None
    return scenario, run


def load_scenario(path: os.PathLike[str] | str) -> tuple[Scenario, dict[str, Any]]:
    """(Scenario, run options) from a TOML file; errors name the file, the table and the key."""
    doc = load(path)
    try:
        return scenario_from_dict(doc)
    except ScenarioFileError as exc:
        raise ScenarioFileError(f"{os.fspath(path)}: {exc}") from None
    except MemoryError as exc:
        raise MemoryError(f"{os.fspath(path)}: {exc}") from None
    except (ValueError, TypeError) as exc:  # a check this reader lacks, caught by the constructors'
        raise ScenarioFileError(f"{os.fspath(path)}: {exc}") from None
