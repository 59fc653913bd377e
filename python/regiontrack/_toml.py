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

    [region.motion.center]        # piecewise-linear keyframes; each part optional
    times = [0, 40]
    values = [[-4, 0], [36, 0]]
    [region.motion.scale]
    times = [0, 15]
    values = [[1, 1], [2, 0.5]]
    [region.motion.angle]         # radians, or degrees = true
    times = [15, 30]
    values = [0, 90]
    degrees = true

    [run]
    t_end = 40.0                  # s
    dt = 0.01                     # s
    record_every = 1
"""
from __future__ import annotations

import math
import os
from typing import Any, Dict, Tuple

import numpy as np

from ._scenario import AGENT_PARAMETERS, Keyframes, Motion, Region, Scenario, SHAPES, shape_from_dict

SCENARIO_KEYS = {"potential", "gains", "k_p", "sensing_range", "min_distance"} | {p[0] for p in AGENT_PARAMETERS}
RUN_DEFAULTS = {"t_end": 40.0, "dt": 0.01, "record_every": 1}
SHAPE_KEYS = {"ball": {"radius", "center"}, "ellipsoid": {"semi_axes", "center"}, "ring": {"inner", "outer", "center"},
              "halfspace": {"normal", "offset"}}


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


def load(path: "os.PathLike[str] | str") -> Dict[str, Any]:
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


def _unknown(where: str, table: Dict[str, Any], allowed) -> None:
    extra = sorted(set(table) - set(allowed))
    if extra:
        raise ScenarioFileError(f"{where}: unknown key(s) {extra}; expected some of {sorted(allowed)}")


def _table(doc: Dict[str, Any], key: str, where: str) -> Dict[str, Any]:
    value = doc.get(key, {})
    if not isinstance(value, dict):
        raise ScenarioFileError(f"{where}{key}: expected a table, got {type(value).__name__}")
    return value


def _keyframes(name: str, d: Dict[str, Any]) -> Keyframes:
    if not isinstance(d, dict):
        raise ScenarioFileError(f"[region.motion.{name}]: expected a table with times and values")
    _unknown(f"[region.motion.{name}]", d, {"times", "values"} | ({"degrees"} if name == "angle" else set()))
    for key in ("times", "values"):
        if key not in d:
            raise ScenarioFileError(f"[region.motion.{name}]: missing '{key}'")
    values = np.asarray(d["values"], dtype=float) if name == "angle" else d["values"]
    if name == "angle" and d.get("degrees", False):
        values = values * (math.pi / 180.0)
    return Keyframes(d["times"], values, name=f"region.motion.{name}")


def scenario_from_dict(doc: Dict[str, Any]) -> Tuple[Scenario, Dict[str, Any]]:
    """(Scenario, run options {t_end, dt, record_every}) from a parsed scenario document."""
    from . import scenarios

    _unknown("scenario file", doc, {"scenario", "agents", "region", "run"})
    sc_table = dict(_table(doc, "scenario", "["))
    _unknown("[scenario]", sc_table, SCENARIO_KEYS)
    gains = sc_table.pop("gains", "default")
    if gains not in ("default", "low"):
        raise ScenarioFileError(f"[scenario] gains: expected 'default' or 'low', got {gains!r}")
    params: Dict[str, Any] = dict(scenarios.SEED_PARAMETERS)
    if gains == "low":
        params.update(scenarios.LOW_GAINS)
    params.update(sc_table)

    agents = _table(doc, "agents", "[")
    _unknown("[agents]", agents, {"grid", "positions", "velocities"})
    if ("grid" in agents) == ("positions" in agents):
        raise ScenarioFileError("[agents]: expected exactly one of 'grid' or 'positions'")
    if "grid" in agents:
        g = agents["grid"]
        if not isinstance(g, dict):
            raise ScenarioFileError("[agents] grid: expected a table {shape = [...], spacing = ..., center = [...]}")
        _unknown("[agents] grid", g, {"shape", "spacing", "center"})
        if "shape" not in g:
            raise ScenarioFileError("[agents] grid: missing 'shape'")
        shape = [int(k) for k in g["shape"]]
        positions = scenarios.grid(shape, float(g.get("spacing", 1.5)), g.get("center", [0.0] * len(shape)))
    else:
        positions = agents["positions"]

    region_t = _table(doc, "region", "[")
    _unknown("[region]", region_t, {"shapes", "motion"})
    shape_list = region_t.get("shapes")
    if not shape_list or not isinstance(shape_list, list):
        raise ScenarioFileError("[[region.shapes]]: expected at least one shape table, e.g. kind = \"ball\", radius = 4")
    shapes = []
    for k, s in enumerate(shape_list):
        kind = s.get("kind") if isinstance(s, dict) else None
        if kind not in SHAPES:
            raise ScenarioFileError(f"[[region.shapes]] #{k + 1}: kind: expected one of {sorted(SHAPES)}, got {kind!r}")
        _unknown(f"[[region.shapes]] #{k + 1} ({kind})", s, SHAPE_KEYS[kind] | {"kind"})
        try:
            shapes.append(shape_from_dict(s))
        except TypeError as exc:
            raise ScenarioFileError(f"[[region.shapes]] #{k + 1} ({kind}): {exc}") from None
    motion_t = region_t.get("motion", {})
    _unknown("[region.motion]", motion_t, {"center", "scale", "angle"})
    motion = Motion(**{name: _keyframes(name, motion_t[name]) for name in ("center", "scale", "angle") if name in motion_t})

    run = dict(RUN_DEFAULTS)
    run_t = _table(doc, "run", "[")
    _unknown("[run]", run_t, set(RUN_DEFAULTS))
    run.update(run_t)
    if "velocities" in agents:
        params["velocities"] = agents["velocities"]
    scenario = Scenario(positions, Region(shapes, motion), **params)
    return scenario, run


def load_scenario(path: "os.PathLike[str] | str") -> Tuple[Scenario, Dict[str, Any]]:
    """(Scenario, run options) from a TOML file; errors name the file and the table."""
    doc = load(path)
    try:
        return scenario_from_dict(doc)
    except ScenarioFileError as exc:
        raise ScenarioFileError(f"{os.fspath(path)}: {exc}") from None
    except (ValueError, TypeError) as exc:
        raise ScenarioFileError(f"{os.fspath(path)}: {exc}") from None
