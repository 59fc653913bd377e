"""Saved results: one .npz that `save_result` writes atomically and `load_result` reads back,
refusing every file that is not a well-formed result with a ValueError naming the file.

Layout (format 2). Every member is an uncompressed .npy:

    __meta__              uint8, the UTF-8 JSON {"format": 2, "dt", "complete", "info", "scenario"}
    step, t, lyapunov,    the recording (`_fields.RECORDED`; the per-agent fields only when recorded)
    min_distance, ...
    scenario/positions    (N, n) float64
    scenario/velocities   (N, n) float64
    scenario/<param>      (N,) float64, only for a per-agent parameter whose values differ

The JSON holds only the structure (region, potential, pair parameters) and each per-agent parameter
that is one value for all agents as that number; a per-agent parameter stored as a member appears
in the JSON as {"array": "scenario/<param>"}. A file is then its arrays plus a few kB. A scenario
with static obstacles adds "obstacles" (their `to_dict()` forms), "k_o", "obstacle_range" and
"clearance" to the JSON; a file without them has no obstacles.

Format 1 (until 0.1.0) held the whole scenario, every parameter expanded to N values, as JSON in a
unicode array; it still loads.
"""
from __future__ import annotations

import errno as errno_module
import io
import json
import math
import os
import stat
import struct
import tempfile
import zipfile
import zlib
from collections.abc import Callable
from typing import Any, BinaryIO, NamedTuple

import numpy as np

from . import _fields
from ._scenario import AGENT_PARAMETERS, OBSTACLE_PARAMETERS, PAIR_PARAMETERS, PLANT_PARAMETERS, Scenario
from ._validate import DocumentError, Place, describe, is_number, number_list
from .plants import MassDamper, Plant, plant_from_dict

__all__ = ["FORMAT", "ResultParts", "load_parts", "save_result"]

#: Version of the layout `save_result` writes; `load_result` reads this one and format 1.
FORMAT = 2
_KNOWN_FORMATS = (1, 2)

_META = "__meta__"
_SCENARIO_PREFIX = "scenario/"
_PER_AGENT = tuple(name for name, *_ in AGENT_PARAMETERS)
# Keys of the scenario's JSON: format 1 had every constructor argument, format 2 all but the two
# state arrays (members).
# The robustness gains came after format 1: such files have the seed's law (0).
_NEW_IN_2 = frozenset({"sigma_theta", "sigma_beta", "delta_min"})
# The plant (regiontrack.plants) and its drag came later still: written only for a plant other than
# Appendix C's, whose files are as before.
_PLANT_KEYS = frozenset({"plant", "drag", "drag_hat"})
_SCENARIO_KEYS_1 = (
    frozenset({"positions", "velocities", "region", "potential", *PAIR_PARAMETERS, *_PER_AGENT}) - _NEW_IN_2
    - _PLANT_KEYS
)
_SCENARIO_KEYS_2 = _SCENARIO_KEYS_1 - {"positions", "velocities"} | _NEW_IN_2
# The static obstacles and their potential's numbers: in format 2, written only for a scenario with
# obstacles (a file without them is a scenario without obstacles, as before they existed).
_OBSTACLE_KEYS = frozenset({"obstacles", *OBSTACLE_PARAMETERS})
_META_KEYS = {1: ({"format", "scenario", "dt"}, {"complete"}),
              2: ({"format", "scenario", "dt", "complete", "info"}, set())}

# A member compressed by a re-packing tool may expand at most this much in total (floating-point
# trajectories compress little, a zip bomb by orders of magnitude), unless the whole file stays below
# _SMALL_FILE bytes once expanded.
_MAX_EXPANSION = 50
_SMALL_FILE = 256 * 2**20
# The most bytes of a member read to parse its .npy header (numpy writes < 200; its own reader
# refuses headers over 10,000), so a header claiming gigabytes is refused after reading this much.
_MAX_NPY_HEADER = 10_000


# ---------------------------------------------------------------------------------------------------
# Saving

def _final_path(path: Any) -> str:
    """The path as a str, with ".npz" added when the name has no suffix (as np.savez does)."""
    if not isinstance(path, (str, bytes, os.PathLike)):
        raise TypeError(f"path: expected a str or os.PathLike, got {type(path).__name__}")
    path = os.fspath(path)
    if isinstance(path, bytes):
        path = os.fsdecode(path)
    if not path:
        raise ValueError("path: expected a file name, got ''")
    if os.path.isdir(path) or path.endswith(os.sep):
        raise IsADirectoryError(errno_module.EISDIR, "expected a file name, got a folder", path)
    if not os.path.splitext(os.path.basename(path))[1]:
        path += ".npz"
    return path


def _json_default(value: Any) -> Any:
    """NumPy scalars in `info` become Python numbers; anything else is not a JSON scalar."""
    if isinstance(value, (np.bool_, np.integer, np.floating)):
        return value.item()
    raise TypeError(f"info: expected JSON scalars (str, int, float, bool, None), got {type(value).__name__}")


def _is_one_value(array: np.ndarray) -> bool:
    # A scalar given to Scenario is a read-only broadcast view (stride 0); an explicit array can hold
    # one value too. Either is stored as that number.
    return array.strides == (0,) or bool(np.all(array == array[0]))


def _members(result) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(the JSON metadata, the .npz members other than __meta__) of a result."""
    sc = result.scenario
    scenario_json: dict[str, Any] = {"region": sc.region.to_dict(), "potential": sc.potential}
    scenario_json.update({name: float(getattr(sc, name)) for name in PAIR_PARAMETERS})
    if getattr(sc, "obstacles", ()):
        scenario_json["obstacles"] = [o.to_dict() for o in sc.obstacles]
        scenario_json.update({name: float(getattr(sc, name)) for name in OBSTACLE_PARAMETERS})
    arrays: dict[str, np.ndarray] = dict(result.arrays())
    arrays[_SCENARIO_PREFIX + "positions"] = sc.positions
    arrays[_SCENARIO_PREFIX + "velocities"] = sc.velocities
    if not sc.plant.is_seed():
        scenario_json["plant"] = sc.plant.to_dict()
    for name in _PER_AGENT:
        values = getattr(sc, name)
        if name in _PLANT_KEYS and sc.plant.is_seed():
            continue
        if values.ndim == 2 and values.strides[0] == 0 and np.all(values == values[0, 0]):
            scenario_json[name] = float(values[0, 0])
        elif values.ndim == 2 and values.strides[0] == 0:
            scenario_json[name] = [float(x) for x in values[0]]  # one row for every agent
        elif values.ndim == 1 and _is_one_value(values):
            scenario_json[name] = float(values[0])
        else:
            scenario_json[name] = {"array": _SCENARIO_PREFIX + name}
            arrays[_SCENARIO_PREFIX + name] = np.ascontiguousarray(values)
    info = getattr(result, "info", None) or {}
    if not isinstance(info, dict) or not all(isinstance(k, str) for k in info):
        raise TypeError(f"info: expected a dict with str keys, got {type(info).__name__}")
    meta = {"format": FORMAT, "dt": float(result.dt), "complete": bool(result.complete), "info": info,
            "scenario": scenario_json}
    return meta, arrays


def _umask() -> int:
    """The process umask, read without changing it where /proc allows (os.umask sets it)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _fsync_folder(folder: str) -> None:
    """Makes the rename durable where the platform allows it (not on Windows)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _naming(exc: OSError, target: str) -> OSError:
    """The same error (its subclass kept through errno), about `target` instead of a temporary file."""
    if exc.errno is not None:
        return OSError(exc.errno, exc.strerror or os.strerror(exc.errno), target)
    return type(exc)(f"{target}: {exc}")


def write_atomically(target: str, suffix: str, write: Callable[[BinaryIO], object]) -> str:
    """Writes a file through `write(fh)` atomically and returns `target`: a temporary file (`suffix`)
    in the target's folder, flushed to disk, then renamed over the target, so a reader never sees
    half a file and an existing file is either kept whole or replaced whole. An existing file keeps
    its permission bits (a new one gets those of a plain open()); a symbolic link is followed and its
    target replaced (the link stays). Errors name the target, and the temporary file never outlives
    a failed write."""
    # Follow symlinks (chains too) to the file that is really replaced.
    real = os.path.realpath(target)
    if os.path.isdir(real):
        raise IsADirectoryError(errno_module.EISDIR, "expected a file name, got a folder", target)
    try:
        mode = stat.S_IMODE(os.stat(real).st_mode)
    except FileNotFoundError:
        mode = 0o666 & ~_umask()
    except OSError as exc:
        raise _naming(exc, target) from None
    folder = os.path.dirname(real)
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".regiontrack-", suffix=suffix)
    except OSError as exc:
        raise _naming(exc, target) from None
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)  # mkstemp made it 0600
        os.replace(tmp, real)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError):
            raise _naming(exc, target) from exc
        raise
    _fsync_folder(folder)
    return target


def save_result(result, path: os.PathLike[str] | str) -> str:
    """Writes `result` to one .npz and returns the path written.

    ".npz" is added when the file name has no suffix (as np.savez does); a name with another
    suffix is used as given. The write is atomic: a temporary file in the target's folder, flushed
    to disk, then renamed over the target, so a reader never sees half a file and an existing file
    is either kept whole or replaced whole. An existing file keeps its permission bits (a new one
    gets those of a plain open()); a symbolic link is followed and its target replaced (the link
    stays). Errors name the target, and the temporary file never outlives a failed write.
    """
    target = _final_path(path)
    meta, arrays = _members(result)
    try:
        text = json.dumps(meta, default=_json_default, allow_nan=True)  # info may hold inf (no pair near)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{target}: cannot save this result: {exc}") from None
    members = {_META: np.frombuffer(text.encode("utf-8"), dtype=np.uint8), **arrays}
    # (names, not savez's options)
    return write_atomically(target, ".npz.tmp", lambda fh: np.savez(fh, **members))  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------------
# Loading

class _Malformed(Exception):
    """A reason the file is not a well-formed result; load_result turns it into a ValueError."""


def _npy_header(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> tuple[tuple[int, ...], bool, np.dtype, int]:
    """(shape, fortran_order, dtype, header length) of a member, reading only its first bytes."""
    name = info.filename[:-4]
    with zf.open(info) as fh:
        head = fh.read(min(info.file_size, 12 + _MAX_NPY_HEADER + 64))
    buf = io.BytesIO(head)
    try:
        version = np.lib.format.read_magic(buf)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(buf)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(buf)
        else:
            raise ValueError(f"unsupported .npy version {version}")
    except (ValueError, SyntaxError, RecursionError, MemoryError, struct.error, TypeError) as exc:
        raise _Malformed(f"member {name!r}: not a valid .npy header ({str(exc)[:200]})") from None
    if any(d < 0 for d in shape):
        raise _Malformed(f"member {name!r}: negative dimension in shape {shape}")
    return tuple(shape), fortran, dtype, buf.tell()


def _check_member(name: str, shape: tuple[int, ...], dtype: np.dtype, header: int, info: zipfile.ZipInfo,
                  expected_shape: tuple[int, ...] | None, kind: str) -> None:
    """The header agrees with what N, n and K imply, and with the member's declared size."""
    if kind == "int":
        good = dtype.kind in "iu" and dtype.itemsize == 8
        want = "int64"
    elif kind == "float":
        good = dtype.kind == "f" and dtype.itemsize == 8
        want = "float64"
    else:  # the metadata
        good = (dtype.kind == "u" and dtype.itemsize == 1) or dtype.kind == "U"
        want = "uint8 (UTF-8 JSON)"
    if not good or dtype.hasobject or dtype.fields is not None:
        raise _Malformed(f"member {name!r}: expected dtype {want}, got {dtype}")
    if expected_shape is not None and shape != expected_shape:
        raise _Malformed(f"member {name!r}: expected shape {expected_shape}, got {shape}")
    if header + math.prod(shape) * dtype.itemsize != info.file_size:
        raise _Malformed(f"member {name!r}: its size ({info.file_size} bytes) does not match its header "
                         f"(shape {shape}, dtype {dtype})")


def _read_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> np.ndarray:
    with zf.open(info) as fh:
        array = np.lib.format.read_array(fh, allow_pickle=False)
    return array.astype(array.dtype.newbyteorder("="), copy=False)


def _meta_json(raw: np.ndarray) -> dict[str, Any]:
    if raw.dtype.kind == "U":
        if raw.shape != ():
            raise _Malformed(f"member '__meta__': expected a single string, got shape {raw.shape}")
        text = str(raw)
    else:
        if raw.ndim != 1:
            raise _Malformed(f"member '__meta__': expected a 1-D byte array, got shape {raw.shape}")
        try:
            text = raw.tobytes().decode("utf-8")
        except UnicodeDecodeError as exc:
            raise _Malformed(f"member '__meta__': not UTF-8 ({exc})") from None
    try:
        # Infinity and NaN parse (info may hold them, e.g. no pair ever near); dt and the scenario
        # are checked for finiteness below.
        meta = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise _Malformed(f"member '__meta__': not valid JSON ({str(exc)[:200]})") from None
    if not isinstance(meta, dict):
        raise _Malformed(f"metadata: expected a JSON object, got {type(meta).__name__}")
    return meta


def _check_meta(meta: dict[str, Any]) -> int:
    """The format version, after checking the metadata's keys and scalar values."""
    fmt = meta.get("format")
    if not isinstance(fmt, int) or isinstance(fmt, bool) or fmt not in _KNOWN_FORMATS:
        raise _Malformed(f"format: expected one of {list(_KNOWN_FORMATS)} (this version reads those), got {fmt!r}")
    required, optional = _META_KEYS[fmt]
    missing, extra = sorted(required - set(meta)), sorted(set(meta) - required - optional)
    if missing or extra:
        raise _Malformed(f"metadata (format {fmt}): expected keys {sorted(required | optional)}, "
                         + (f"missing {missing}" if missing else "") + (" and " if missing and extra else "")
                         + (f"unexpected {extra}" if extra else ""))
    dt = meta["dt"]
    if not is_number(dt) or not math.isfinite(dt) or dt < 0:
        raise _Malformed(f"dt: expected a finite number > 0, got {dt!r}")
    if not isinstance(meta.get("complete", True), bool):
        raise _Malformed(f"complete: expected true or false, got {meta['complete']!r}")
    info = meta.get("info", {})
    if not isinstance(info, dict):
        raise _Malformed(f"info: expected a JSON object, got {type(info).__name__}")
    for key, value in info.items():
        scalars = (str, int, float, bool, type(None))
        if not (isinstance(value, scalars) or (isinstance(value, list) and all(isinstance(x, scalars) for x in value))):
            raise _Malformed(f"info[{key!r}]: expected a JSON scalar or a list of them, got {type(value).__name__}")
    if not isinstance(meta["scenario"], dict):
        raise _Malformed(f"scenario: expected a JSON object, got {type(meta['scenario']).__name__}")
    return fmt


def _allowed_member(name: str) -> bool:
    if name == _META or name in _fields.BY_NAME or name == _LEGACY_NEAREST:
        return True
    rest = name[len(_SCENARIO_PREFIX):] if name.startswith(_SCENARIO_PREFIX) else None
    return rest in ("positions", "velocities", *_PER_AGENT)


def _expected_shapes(n_agents: int, dim: int, records: int, plant: Plant) -> dict[str, tuple[tuple[int, ...], str]]:
    """Member name -> (shape, kind) that N agents in dimension n with K records of `plant` imply."""
    N, n = n_agents, dim
    p = len(plant.parameter_names(dim))
    shapes = {r.name: (_fields.shape(r.name, records, N, n, p), r.kind) for r in _fields.RECORDED}
    shapes[_LEGACY_NEAREST] = shapes["nearest_distance"]
    shapes[_SCENARIO_PREFIX + "positions"] = ((N, n), "float")
    shapes[_SCENARIO_PREFIX + "velocities"] = ((N, n), "float")
    for name in _PER_AGENT:
        shapes[_SCENARIO_PREFIX + name] = ((N, n) if plant.per_axis and name in PLANT_PARAMETERS else (N,), "float")
    return shapes


#: What format-1 files called the recorded nearest distance.
_LEGACY_NEAREST = "min_distance"


def _check_values(arrays: dict[str, np.ndarray]) -> None:
    """What the core guarantees of a recording (`_fields.RECORDED`): strictly increasing steps and
    times, every value finite (or, where the table allows it, +inf, never NaN) and within its bounds."""
    for name in ("step", "t"):
        if np.any(np.diff(arrays[name]) <= 0):
            raise _Malformed(f"{name}: expected strictly increasing values")
    for name, values in arrays.items():
        r = _fields.BY_NAME[name]
        if r.finite and not np.all(np.isfinite(values)):
            raise _Malformed(f"{name}: expected finite values")
        if np.any(np.isnan(values)) or np.any(values == -np.inf):
            raise _Malformed(f"{name}: expected no NaN and no -inf")
        low, high = r.bounds
        if (low is not None and np.any(values < low)) or (high is not None and np.any(values > high)):
            raise _Malformed(f"{name}: expected values in [{low}, {high}]".replace("None", "inf"))


def _load(zf: zipfile.ZipFile, file_size: int) -> ResultParts:
    infos = zf.infolist()
    names = [i.filename for i in infos]
    if len(set(names)) != len(names):
        raise _Malformed("the archive holds a member twice")
    by_name: dict[str, zipfile.ZipInfo] = {}
    for info in infos:
        if not info.filename.endswith(".npy"):
            raise _Malformed(f"expected .npy members only, got {info.filename!r}")
        name = info.filename[:-4]
        if not _allowed_member(name):
            raise _Malformed(f"unexpected member {name!r}")
        if info.flag_bits & 0x1:
            raise _Malformed(f"member {name!r} is encrypted")
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            raise _Malformed(f"member {name!r}: unsupported compression (method {info.compress_type})")
        if info.compress_type == zipfile.ZIP_STORED and info.file_size != info.compress_size:
            raise _Malformed(f"member {name!r}: stored uncompressed, yet its sizes differ")
        by_name[name] = info
    if _META not in by_name:
        raise _Malformed(f"expected a regiontrack result (a __meta__ member), got members {sorted(by_name)}")
    # A zip bomb is refused here, from the central directory alone, before anything is expanded.
    expanded = sum(i.file_size for i in infos)
    if expanded > max(_SMALL_FILE, _MAX_EXPANSION * file_size):
        raise _Malformed(f"its members would expand to {expanded} bytes from a {file_size}-byte file "
                         f"(more than {_MAX_EXPANSION}x): refused as a possible zip bomb")
    if _LEGACY_NEAREST in by_name and "nearest_distance" not in by_name:
        by_name["nearest_distance"] = by_name.pop(_LEGACY_NEAREST)
    headers = {name: _npy_header(zf, info) for name, info in by_name.items()}

    shape, _, dtype, header = headers[_META]
    _check_member(_META, shape, dtype, header, by_name[_META], None, "meta")
    meta = _meta_json(_read_member(zf, by_name[_META]))
    fmt = _check_meta(meta)
    scenario_json = meta["scenario"]
    keys = _SCENARIO_KEYS_1 if fmt == 1 else _SCENARIO_KEYS_2
    # format 1 may hold the robustness gains or not; format 2 the obstacles and the plant
    given = set(scenario_json) - (_NEW_IN_2 if fmt == 1 else _OBSTACLE_KEYS | _PLANT_KEYS)
    if given != keys:
        raise _Malformed(f"scenario (format {fmt}): missing keys {sorted(keys - set(scenario_json))}, "
                         f"unexpected {sorted(set(scenario_json) - keys)}")
    if fmt == 1 and any(n.startswith(_SCENARIO_PREFIX) for n in by_name):
        raise _Malformed("format 1 holds no scenario/ members")

    # N and n: from the positions (JSON in format 1, a member in format 2); K from t.
    if fmt == 1:
        try:
            positions = np.asarray(scenario_json["positions"], dtype=np.float64)
        except (ValueError, TypeError, OverflowError, RecursionError) as exc:
            raise _Malformed(f"scenario.positions: expected an (N, n) array of numbers ({str(exc)[:200]})") from None
        if positions.ndim != 2 or positions.shape[1] not in (2, 3) or positions.shape[0] < 1:
            raise _Malformed(f"scenario.positions: expected shape (N, 2) or (N, 3), got {positions.shape}")
        n_agents, dim = positions.shape
    else:
        pos = _SCENARIO_PREFIX + "positions"
        if pos not in headers or _SCENARIO_PREFIX + "velocities" not in headers:
            raise _Malformed("expected the members scenario/positions and scenario/velocities")
        pshape = headers[pos][0]
        if len(pshape) != 2 or pshape[1] not in (2, 3) or pshape[0] < 1:
            raise _Malformed(f"member {pos!r}: expected shape (N, 2) or (N, 3), got {pshape}")
        n_agents, dim = pshape
    missing = [name for name in _fields.REQUIRED if name not in by_name]
    if missing:
        raise _Malformed(f"missing recorded arrays {missing}")
    tshape = headers["t"][0]
    if len(tshape) != 1:
        raise _Malformed(f"member 't': expected shape (K,), got {tshape}")
    records = tshape[0]
    try:
        plant = MassDamper() if "plant" not in scenario_json else \
            plant_from_dict(scenario_json["plant"], Place("scenario") / "plant")
        plant.parameter_names(dim)
    except (DocumentError, TypeError, ValueError) as exc:
        raise _Malformed(str(exc)) from None
    expected = _expected_shapes(n_agents, dim, records, plant)
    for name, (shape, _, dtype, header) in headers.items():
        if name != _META:
            _check_member(name, shape, dtype, header, by_name[name], *expected[name])
    if meta["dt"] == 0 and records:
        raise _Malformed("dt: expected a finite number > 0, got 0 (only a result without records has dt 0)")

    # Every header agrees with N, n and K: the members are as large as the data they describe.
    arrays = {name: _read_member(zf, by_name[name]) for name in by_name
              if name != _META and not name.startswith(_SCENARIO_PREFIX)}
    _check_values(arrays)

    args: dict[str, Any] = {}
    for name in _PER_AGENT:
        value = scenario_json[name] if name in scenario_json else 0.0  # _NEW_IN_2 in format 1, drag
        if fmt == 2 and isinstance(value, dict):
            member = _SCENARIO_PREFIX + name
            if value != {"array": member} or member not in by_name:
                raise _Malformed(f"scenario.{name}: expected a number or {{'array': {member!r}}} naming a member, "
                                 f"got {describe(value)}")
            value = _read_member(zf, by_name[member])
        elif fmt == 2 and name in PLANT_PARAMETERS and plant.per_axis and isinstance(value, list):
            value = number_list(Place("scenario") / name, value, dim)
        elif fmt == 2 and not is_number(value):
            raise _Malformed(f"scenario.{name}: expected a number or {{'array': ...}}, got {describe(value)}")
        args[name] = value
    stray = [n for n in by_name if n.startswith(_SCENARIO_PREFIX) and n[len(_SCENARIO_PREFIX):] in _PER_AGENT
             and not isinstance(scenario_json[n[len(_SCENARIO_PREFIX):]], dict)]
    if stray:
        raise _Malformed(f"members {stray} are not referenced by the scenario")
    if fmt == 1:
        args["positions"], args["velocities"] = positions, scenario_json["velocities"]
    else:
        args["positions"] = _read_member(zf, by_name[_SCENARIO_PREFIX + "positions"])
        args["velocities"] = _read_member(zf, by_name[_SCENARIO_PREFIX + "velocities"])
    for name in ("region", "potential", *PAIR_PARAMETERS):
        args[name] = scenario_json[name]
    if fmt == 2:
        args.update({name: scenario_json[name] for name in _OBSTACLE_KEYS if name in scenario_json})
    if "plant" in scenario_json:
        args["plant"] = scenario_json["plant"]
    try:
        scenario = Scenario.from_dict(args, Place("scenario"))
    except DocumentError as exc:
        raise _Malformed(str(exc)) from None
    if scenario.n_agents != n_agents:  # format 1: velocities or parameters of another length are caught above
        raise _Malformed(f"scenario: expected {n_agents} agents, got {scenario.n_agents}")
    return ResultParts(scenario, float(meta["dt"]), arrays, meta.get("complete", True), meta.get("info", {}))


class ResultParts(NamedTuple):
    """What a saved result holds: `Result(*parts)` rebuilds it."""

    scenario: Scenario
    dt: float
    arrays: dict[str, np.ndarray]
    complete: bool
    info: dict[str, Any]


def load_parts(path: os.PathLike[str] | str) -> ResultParts:
    """Reads a file `save_result` (or `Result.save`) wrote, in format 2 or 1: `Result(*parts)` is the
    result saved.

    Everything is checked before it is used: the members and their .npy headers (shape and dtype
    against the N agents, dimension n and K records they imply, sizes against the headers, so a
    zip bomb is refused before any expansion), the metadata's keys and types, the recorded values
    (increasing steps and times, finite states) and the scenario, decoded by `Scenario.from_dict`
    (the decoder the TOML reader uses too). A file that is not a well-formed result is a ValueError
    naming the file and what is wrong; a missing file is a FileNotFoundError.
    """
    if not isinstance(path, (str, bytes, os.PathLike)):
        raise TypeError(f"path: expected a str or os.PathLike, got {type(path).__name__}")
    path = os.fspath(path)
    shown = os.fsdecode(path)
    with open(path, "rb") as fh:  # a missing file, a folder, no permission: the OSError as it is
        try:
            size = os.fstat(fh.fileno()).st_size
            with zipfile.ZipFile(fh) as zf:
                return _load(zf, size)
        except _Malformed as exc:
            raise ValueError(f"{shown!r}: not a valid regiontrack result: {exc}") from None
        except (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError, struct.error, OverflowError,
                NotImplementedError, RuntimeError, RecursionError) as exc:
            # zipfile and the .npy reader on damaged bytes: a bad CRC, a truncated member, ...
            raise ValueError(f"{shown!r}: expected a regiontrack result (.npz), could not read it: "
                             f"{type(exc).__name__}: {str(exc)[:300]}") from None
