"""Checkpoints (restart files): a whole `Simulation` in one file that `save` writes atomically and
`load` reads back, refusing every file that is not a well-formed checkpoint with a ValueError naming
the file and what is wrong. Nothing is ever unpickled. The layout is in docs/checkpoints.md.

A checkpoint is a zip archive of uncompressed members, each with its CRC-32 and explicit size:

    __meta__, step, t, ...      the records so far and the scenario, exactly as a saved Result holds
    scenario/...                them (`regiontrack._io`), read back with every check of `rt.load`
    checkpoint/meta.npy         uint8, the UTF-8 JSON {"format", "kind", "version", "fingerprint",
                                "dt", "layout", "step", "identity", "extra"}
    checkpoint/engine.bin       the core's state (`Core.write_checkpoint`: magic bytes, layout
                                version, explicit lengths), streamed a chunk at a time
    checkpoint/extra/<name>.npy arrays a command keeps beside the simulation (`regiontrack swarm`'s
                                reduced statistics)

The engine's part holds the step, the plan, the state, the run's extremes and counts, the
integrator's own state (Dormand-Prince's step-size controller and FSAL stage, the sampled-data loop's
held input, estimates' rates and latency queue) and the neighbour list's last build, so a loaded
Simulation's next `run(...)` continues bitwise as if never interrupted, its result holding the whole
run from t = 0.
"""
from __future__ import annotations

import errno
import hashlib
import json
import os
import struct
import sys
import tempfile
import time
import zipfile
import zlib
from collections.abc import Callable, Mapping, Sequence
from typing import Any, BinaryIO

import numpy as np

from . import _signals

__all__ = ["save", "load", "Loaded", "Checkpointer", "fingerprint", "FORMAT", "FILE_NAME", "DEFAULT_EVERY"]

#: Version of the layout `save` writes and `load` reads.
FORMAT = 1
_KIND = "regiontrack checkpoint"
_PREFIX = "checkpoint/"
_META = _PREFIX + "meta.npy"
_ENGINE = _PREFIX + "engine.bin"
_EXTRA = _PREFIX + "extra/"
#: Where `regiontrack run` and `regiontrack swarm` keep their checkpoint, in --out.
FILE_NAME = "checkpoint.rtck"
#: The CLI's default interval between checkpoints, wall-clock seconds (GROMACS's default, 15 min).
DEFAULT_EVERY = 900.0
#: Bytes written at a time: a checkpoint needs no copy of what it writes.
_CHUNK = 1 << 20


class _Malformed(Exception):
    """A reason the file is not a well-formed checkpoint; `load` turns it into a ValueError."""


# ---------------------------------------------------------------------------------------------------
# The scenario's fingerprint

def _scenario_parts(scenario) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The scenario as a saved Result holds it: its JSON structure and its arrays."""
    from ._io import _members

    class _Bare:  # a result with no records, only its scenario
        dt, complete = 0.0, True
        info: dict[str, Any] = {}

        def __init__(self, sc):
            self.scenario = sc

        def arrays(self) -> dict[str, np.ndarray]:
            return {}

    meta, arrays = _members(_Bare(scenario))
    return meta, arrays


def fingerprint(scenario) -> str:
    """SHA-256 (hex) of the scenario: its structure's JSON (sorted keys) and every array's name,
    dtype, shape and bytes. Equal scenarios have equal fingerprints."""
    meta, arrays = _scenario_parts(scenario)
    h = hashlib.sha256(json.dumps(meta["scenario"], sort_keys=True, allow_nan=True).encode())
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"\0{name}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(_bytes_of(a))
    return h.hexdigest()


# ---------------------------------------------------------------------------------------------------
# Saving

def _bytes_of(a: np.ndarray) -> memoryview:
    """The bytes of a C-contiguous array, without a copy."""
    return memoryview(a.reshape(-1).view(np.uint8)) if a.size else memoryview(b"")  # type: ignore[arg-type]


def _write_npy(zf: zipfile.ZipFile, name: str, parts: Sequence[np.ndarray]) -> None:
    """One .npy member holding the parts joined along their first axis, streamed from them (no
    joined copy)."""
    parts = [np.ascontiguousarray(p) for p in parts]
    first = parts[0]
    shape = (sum(p.shape[0] for p in parts), *first.shape[1:]) if first.ndim else first.shape
    header = {"descr": np.lib.format.dtype_to_descr(first.dtype), "fortran_order": False, "shape": shape}
    with zf.open(name, "w", force_zip64=True) as fh:
        np.lib.format.write_array_header_2_0(fh, header)
        for p in parts:
            view = _bytes_of(p)
            for at in range(0, len(view), _CHUNK):
                fh.write(view[at:at + _CHUNK])


def _records(sim) -> list[dict[str, np.ndarray]]:
    """Every record so far, in parts (what `Simulation._result` would join), taken from the core."""
    fresh = sim._core.take_recording()
    if len(fresh["t"]):
        sim._records.append(fresh)
    return list(sim._records) or [fresh]


def save(sim, path: os.PathLike[str] | str, identity: Mapping[str, Any] | None = None,
         extra: Mapping[str, Any] | None = None, arrays: Mapping[str, np.ndarray] | None = None) -> str:
    """Writes `sim` (the caller holds its lock or runs inside its run) to `path` atomically: a
    temporary file in the same folder, flushed to disk, renamed over `path`. `identity` (JSON) is
    what a resume must match (the command); `extra` (JSON) and `arrays` are kept beside. Ctrl-C and
    termination signals wait until the file is written. Returns the path."""
    from ._io import _json_default, write_atomically

    if not isinstance(path, (str, bytes, os.PathLike)):
        raise TypeError(f"path: expected a str or os.PathLike, got {type(path).__name__}")
    target = os.fsdecode(os.fspath(path))
    if not target:
        raise ValueError("path: expected a file name, got ''")
    if os.path.isdir(target):
        raise IsADirectoryError(errno.EISDIR, "expected a file name, got a folder", target)
    with _signals.deferred():
        parts = _records(sim)
        scenario_meta, scenario_arrays = _scenario_parts(sim.scenario)
        result_meta = dict(scenario_meta, dt=float(sim._dt or 0.0), complete=bool(sim._core.finished),
                           info=dict(sim._core.run_info()))
        layout = None if sim._layout is None else [list(sim._layout[0]), sim._layout[1]]
        meta = {"format": FORMAT, "kind": _KIND, "version": _version(), "fingerprint": fingerprint(sim.scenario),
                "dt": sim._dt, "layout": layout, "step": int(sim._core.step), "identity": dict(identity or {}),
                "extra": dict(extra or {})}
        try:
            texts = [json.dumps(m, default=_json_default, allow_nan=True).encode() for m in (result_meta, meta)]
        except (TypeError, ValueError) as exc:
            raise TypeError(f"{target}: cannot save this checkpoint: {exc}") from None

        def write(fh: BinaryIO) -> None:
            with zipfile.ZipFile(fh, "w", zipfile.ZIP_STORED, allowZip64=True) as zf:
                _write_npy(zf, "__meta__.npy", [np.frombuffer(texts[0], np.uint8)])
                for name in parts[0]:
                    _write_npy(zf, name + ".npy", [p[name] for p in parts])
                for name, a in scenario_arrays.items():
                    _write_npy(zf, name + ".npy", [a])
                _write_npy(zf, _META, [np.frombuffer(texts[1], np.uint8)])
                for name, a in (arrays or {}).items():
                    _write_npy(zf, f"{_EXTRA}{name}.npy", [np.asarray(a)])
                with zf.open(_ENGINE, "w", force_zip64=True) as engine:
                    sim._core.write_checkpoint(engine)

        write_atomically(target, ".rtck.tmp", write)
    return target


def _version() -> str:
    from ._core import __version__

    return __version__


# ---------------------------------------------------------------------------------------------------
# Loading

class Loaded:
    """What `load` read: the `simulation`, its checkpoint's `identity` and `extra` (JSON) and
    `arrays` (the extra arrays)."""

    def __init__(self, simulation, identity: dict[str, Any], extra: dict[str, Any], arrays: dict[str, np.ndarray]):
        self.simulation, self.identity, self.extra, self.arrays = simulation, identity, extra, arrays


class _ResultMembers:
    """The archive as `regiontrack._io` reads a saved Result: the checkpoint's own members hidden."""

    def __init__(self, zf: zipfile.ZipFile):
        self._zf = zf

    def infolist(self) -> list[zipfile.ZipInfo]:
        return [i for i in self._zf.infolist() if not i.filename.startswith(_PREFIX)]

    def open(self, *args: Any, **kwargs: Any):
        return self._zf.open(*args, **kwargs)


def _read_json(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> dict[str, Any]:
    from ._io import _check_member, _meta_json, _npy_header, _read_member

    shape, _, dtype, header = _npy_header(zf, info)
    _check_member(info.filename, shape, dtype, header, info, None, "meta")
    return _meta_json(_read_member(zf, info))


def _check_meta(meta: dict[str, Any]) -> None:
    if meta.get("kind") != _KIND:
        raise _Malformed(f"kind: expected {_KIND!r}, got {meta.get('kind')!r}")
    if meta.get("format") != FORMAT:
        raise _Malformed(f"format: expected {FORMAT} (this version reads that one), got {meta.get('format')!r}")
    want = {"format", "kind", "version", "fingerprint", "dt", "layout", "step", "identity", "extra"}
    if set(meta) != want:
        raise _Malformed(f"metadata: expected keys {sorted(want)}, got {sorted(meta)}")
    dt, layout = meta["dt"], meta["layout"]
    if dt is not None and not (isinstance(dt, float) and dt > 0):
        raise _Malformed(f"dt: expected a number > 0 or null, got {dt!r}")
    if layout is not None and not (isinstance(layout, list) and len(layout) == 2 and isinstance(layout[0], list)
                                   and all(isinstance(f, str) for f in layout[0]) and isinstance(layout[1], int)):
        raise _Malformed(f"layout: expected [[field, ...], record_every] or null, got {layout!r}")
    for key in ("identity", "extra"):
        if not isinstance(meta[key], dict):
            raise _Malformed(f"{key}: expected a JSON object, got {type(meta[key]).__name__}")
    if not isinstance(meta["fingerprint"], str):
        raise _Malformed("fingerprint: expected a string")


def _load(zf: zipfile.ZipFile, size: int, simulation: type) -> Loaded:
    from ._io import _load as load_result_members
    from ._io import _Malformed as ResultMalformed
    from ._io import _read_member

    by_name = {i.filename: i for i in zf.infolist()}
    for name in (_META, _ENGINE):
        if name not in by_name:
            raise _Malformed(f"expected a regiontrack checkpoint (a member {name!r}), got members "
                             f"{sorted(by_name)[:10]}")
    meta = _read_json(zf, by_name[_META])
    _check_meta(meta)
    try:
        result = load_result_members(_ResultMembers(zf), size)  # type: ignore[arg-type]
    except ResultMalformed as exc:
        raise _Malformed(str(exc)) from None
    if fingerprint(result.scenario) != meta["fingerprint"]:
        raise _Malformed("the scenario does not match its fingerprint")
    arrays = {}
    for name, info in by_name.items():
        if name.startswith(_PREFIX) and name not in (_META, _ENGINE):
            if not (name.startswith(_EXTRA) and name.endswith(".npy")):
                raise _Malformed(f"unexpected member {name!r}")
            arrays[name[len(_EXTRA):-4]] = _read_member(zf, info)
    sim = simulation(result.scenario)
    with zf.open(by_name[_ENGINE]) as engine:
        try:
            sim._core.read_checkpoint(engine)
        except ValueError as exc:
            raise _Malformed(str(exc)) from None
    if sim._core.step != meta["step"]:
        raise _Malformed(f"step: the metadata says {meta['step']}, the engine's part {sim._core.step}")
    records = result.arrays
    if len(records["t"]):
        if records["step"][-1] > sim._core.step:
            raise _Malformed(f"records: a record at step {records['step'][-1]} after the state's step {sim._core.step}")
        for a in records.values():
            a.flags.writeable = False
        sim._records = [records]
    sim._dt = meta["dt"]
    sim._layout = None if meta["layout"] is None else (tuple(meta["layout"][0]), meta["layout"][1])
    return Loaded(sim, meta["identity"], meta["extra"], arrays)


def load(path: os.PathLike[str] | str, simulation: type) -> Loaded:
    """Reads a checkpoint `save` wrote into a new `simulation` (the `Simulation` class, passed in so
    that this module needs no import of it). Everything is checked before it is used (the archive's
    members, sizes and CRC-32s, the records and the scenario as `rt.load` checks them, the
    scenario's fingerprint, the engine's part field by field); a file that is not a well-formed
    checkpoint is a ValueError naming the file and what is wrong; a missing file a FileNotFoundError."""
    if not isinstance(path, (str, bytes, os.PathLike)):
        raise TypeError(f"path: expected a str or os.PathLike, got {type(path).__name__}")
    shown = os.fsdecode(os.fspath(path))
    with open(path, "rb") as fh:
        try:
            size = os.fstat(fh.fileno()).st_size
            with zipfile.ZipFile(fh) as zf:
                return _load(zf, size, simulation)
        except _Malformed as exc:
            raise ValueError(f"{shown!r}: not a valid regiontrack checkpoint: {exc}") from None
        except (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError, struct.error, OverflowError,
                NotImplementedError, RuntimeError, RecursionError, KeyError) as exc:
            # A truncated file (no central directory), a bad CRC-32, a damaged member, ...
            raise ValueError(f"{shown!r}: not a valid regiontrack checkpoint (truncated or corrupted?): "
                             f"{type(exc).__name__}: {str(exc)[:300]}") from None


# ---------------------------------------------------------------------------------------------------
# Periodic checkpoints of a running simulation (the CLI)

class Checkpointer:
    """Writes `sim`'s checkpoint to `path` every `every` wall-clock seconds between two chunks of
    its runs (`Simulation._on_chunk`), and on `write()`. `identity` is what a resume must match;
    `extra()` returns (JSON, arrays) kept beside (called at each write)."""

    def __init__(self, sim, path: str, every: float | None, identity: Mapping[str, Any],
                 extra: Callable[[], tuple[dict[str, Any], dict[str, np.ndarray]]] | None = None):
        self.sim, self.path, self.every, self.identity, self.extra = sim, path, every, dict(identity), extra
        self.last = time.monotonic()
        self.written = 0
        self.resumed = False  # continuing from a checkpoint: the finished run replaces it
        sim._on_chunk = self._between_chunks

    def _between_chunks(self) -> None:
        if self.every is not None and time.monotonic() - self.last >= self.every:
            try:
                self.write()
            except OSError as exc:  # a full disk loses a checkpoint, not the run: tried again next interval
                self.last = time.monotonic()
                print(f"regiontrack: could not write the checkpoint {self.path}: {exc}", file=sys.stderr)

    def write(self) -> str:
        extra, arrays = self.extra() if self.extra is not None else ({}, {})
        save(self.sim, self.path, self.identity, extra, arrays)
        self.last = time.monotonic()
        self.written += 1
        return self.path

    def finish(self, prog: str, stopped: BaseException | None) -> None:
        """After the run: the checkpoint of a stopped run, or of a finished one that wrote or resumed
        from one (so that `--resume --t-end LATER` extends it); says so, or why it could not be written."""
        if stopped is None and not self.written and not self.resumed:
            return
        try:
            self.write()
        except OSError as exc:
            print(f"{prog}: could not write the checkpoint {self.path}: {exc}", file=sys.stderr)
            return
        print(f"{prog}: wrote the checkpoint {self.path} (--resume continues from it)", file=sys.stderr)

    def close(self) -> None:
        self.sim._on_chunk = None


# ---------------------------------------------------------------------------------------------------
# `rt.sweep(..., checkpoint=path)`: the finished rows, kept as they complete

_ROWS_KIND = "regiontrack sweep rows"


def _run_key(scenario_print: str, run: Sequence[Any]) -> str:
    return hashlib.sha256(json.dumps([scenario_print, *run, _version()], default=repr).encode()).hexdigest()


def _metrics_print(named: Sequence[tuple[str, Any]]) -> str:
    """What identifies the metrics: their names and pickled form (a function pickles as its module
    and name, a `convergence_time` with its threshold), else their names and types."""
    import pickle

    try:
        return hashlib.sha256(pickle.dumps(list(named))).hexdigest()
    except Exception:  # noqa: BLE001 - e.g. lambdas on a thread pool
        return json.dumps([[name, type(f).__qualname__, getattr(f, "__qualname__", None)] for name, f in named])


class RowJournal:
    """A sweep's finished rows in a JSON-lines file, one line per row written (flushed and synced) as
    it completes; a rerun with the same arguments reuses every row whose scenario and run (t_end,
    dt, record_every, record, metrics, regiontrack's version) are the same and runs the rest. A line
    cut short by a kill is dropped; a file that is not such a journal is a ValueError naming it."""

    def __init__(self, path: os.PathLike[str] | str, scenarios: Sequence[Any], run: Sequence[Any],
                 named: Sequence[tuple[str, Any]]):
        if not isinstance(path, (str, bytes, os.PathLike)):
            raise TypeError(f"checkpoint: expected a str or os.PathLike, got {type(path).__name__}")
        self.path = os.fsdecode(os.fspath(path))
        run = [*run, _metrics_print(named)]
        self.keys = [_run_key(fingerprint(sc), run) for sc in scenarios]
        self.done: dict[int, dict[str, Any]] = {}
        found = self._read()
        for i, key in enumerate(self.keys):
            if key in found:
                self.done[i] = dict(found[key])
        self._rewrite(found)

    def _read(self) -> dict[str, dict[str, Any]]:
        try:
            with open(self.path, "rb") as fh:
                data = fh.read()
        except FileNotFoundError:
            return {}
        lines = data.split(b"\n")
        if lines and lines[-1] != b"":
            lines = lines[:-1]  # the last line was cut short (a kill while it was written)
        found: dict[str, dict[str, Any]] = {}
        for k, line in enumerate(x for x in lines if x):
            try:
                entry = json.loads(line)
            except (ValueError, RecursionError):
                raise ValueError(f"{self.path!r}: not a sweep's rows (line {k + 1} is not JSON)") from None
            if k == 0:
                if not (isinstance(entry, dict) and entry.get("kind") == _ROWS_KIND and entry.get("format") == FORMAT):
                    raise ValueError(f"{self.path!r}: not a sweep's rows (expected a first line "
                                     f"{{'kind': {_ROWS_KIND!r}, 'format': {FORMAT}}})")
                continue
            if not (isinstance(entry, dict) and isinstance(entry.get("key"), str)
                    and isinstance(entry.get("row"), dict)):
                raise ValueError(f"{self.path!r}: not a sweep's rows (line {k + 1}: expected {{'key', 'row'}})")
            found[entry["key"]] = entry["row"]
        return found

    def _rewrite(self, found: Mapping[str, dict[str, Any]]) -> None:
        """The journal as it is found (a cut line dropped), atomically, so that rows append to whole lines."""
        folder = os.path.dirname(os.path.abspath(self.path))
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".regiontrack-", suffix=".jsonl.tmp")
        try:
            with os.fdopen(fd, "w") as fh:
                fh.write(json.dumps({"kind": _ROWS_KIND, "format": FORMAT}) + "\n")
                for key, row in found.items():
                    fh.write(json.dumps({"key": key, "row": row}, allow_nan=True) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self.path)
        except BaseException:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
            raise

    def add(self, i: int, row: Mapping[str, Any]) -> None:
        """Keeps row i (without its index); a row that is not JSON is not kept (it runs again)."""
        from ._io import _json_default

        try:
            line = json.dumps({"key": self.keys[i], "row": {k: v for k, v in row.items() if k != "index"}},
                              default=_json_default, allow_nan=True)
        except (TypeError, ValueError):
            return
        with _signals.deferred(), open(self.path, "a") as fh:
            fh.write(line + "\n")
            fh.flush()
            os.fsync(fh.fileno())
