"""Argument checks at the Python boundary: each error names the argument, what was expected and
what was given. Rust checks everything again; these make the messages speak Python. The same for
documents (a saved result's JSON, a TOML scenario): each error names its place in the document."""
from __future__ import annotations

import numbers
from collections.abc import Collection, Sequence
from typing import Any, Callable

import numpy as np


def describe(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape} and dtype {value.dtype}"
    text = repr(value)
    return text if len(text) < 60 else text[:57] + "..."


def float_array(name: str, value: Any, shape: Sequence[int | None]) -> np.ndarray:
    """`value` as a finite C-contiguous float64 array of `shape` (None = any length there).

    Real numbers only: strings, bytes, None, booleans, complex numbers and objects that are not real
    numbers are a TypeError (NumPy would quietly parse "1.5", map True to 1.0 or drop an imaginary
    part); a ragged nesting, a wrong shape, a value too large for a float or a non-finite value is a
    ValueError."""
    expected = f"a numeric array of shape {_shape_text(shape)}"
    if isinstance(value, (str, bytes)) or value is None:
        raise TypeError(f"{name}: expected {expected}, got {describe(value)}")
    try:
        raw = value if isinstance(value, np.ndarray) else np.asarray(value)
    except (ValueError, OverflowError) as exc:  # ragged nested sequences
        raise ValueError(f"{name}: expected {expected}, got a ragged or invalid sequence ({exc})") from exc
    except TypeError as exc:
        raise TypeError(f"{name}: expected {expected}, got {describe(value)}") from exc
    kind = raw.dtype.kind
    if kind == "O":
        bad = next((x for x in raw.flat if isinstance(x, (bool, np.bool_)) or not isinstance(x, numbers.Real)),
                   _NOTHING)
        if bad is not _NOTHING:
            raise TypeError(f"{name}: expected {expected} of real numbers, got an element {describe(bad)}")
    elif kind not in "iuf":
        what = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "bytes"}.get(kind, f"dtype {raw.dtype}")
        raise TypeError(f"{name}: expected {expected} of real numbers, got {what}")
    try:
        with np.errstate(over="raise", invalid="raise"):
            array = np.array(raw, dtype=np.float64, copy=True)
    except (OverflowError, FloatingPointError) as exc:
        raise ValueError(f"{name}: expected finite values, got a number too large for a float64") from exc
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name}: expected {expected}, got {describe(value)}") from exc
    if array.ndim != len(shape) or any(w is not None and g != w for g, w in zip(array.shape, shape)):
        raise ValueError(f"{name}: expected an array of shape {_shape_text(shape)}, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        bad = np.argwhere(~np.isfinite(array))[0]
        raise ValueError(
            f"{name}: expected finite values, got {array[tuple(bad)]} at index {tuple(int(b) for b in bad)}"
        )
    return np.ascontiguousarray(array)


_NOTHING = object()


def _shape_text(shape: Sequence[int | None]) -> str:
    inner = ", ".join("K" if s is None else str(s) for s in shape)
    return f"({inner},)" if len(shape) == 1 else f"({inner})"


def scalar(name: str, value: Any, *, minimum: float | None = None, strict: bool = False) -> float:
    """A finite real number, optionally > (strict) or >= `minimum`. Booleans are not numbers here."""
    if isinstance(value, np.ndarray) and value.shape == () and value.dtype.kind in "iuf":
        value = value.item()
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise TypeError(f"{name}: expected a real number, got {describe(value)}")
    try:
        value = float(value)
    except OverflowError as exc:  # an int beyond the float range
        raise ValueError(
            f"{name}: expected a finite number, got an integer too large for a float ({describe(value)})"
        ) from exc
    if not np.isfinite(value):
        raise ValueError(f"{name}: expected a finite number, got {value}")
    if minimum is not None and (value <= minimum if strict else value < minimum):
        raise ValueError(f"{name}: expected a number {'>' if strict else '>='} {minimum}, got {value}")
    return value


def per_agent(name: str, value: Any, n: int, *, minimum: float | None = None, strict: bool = False) -> np.ndarray:
    """A scalar or an (n,) array, broadcast to (n,), finite and bounded below."""
    try:
        nd = np.ndim(value)
    except (ValueError, TypeError, OverflowError) as exc:  # ragged nested sequences
        raise ValueError(
            f"{name}: expected a number or an array of shape ({n},), got a ragged or invalid sequence"
        ) from exc
    if nd == 0 and not isinstance(value, (str, bytes)):
        # A read-only broadcast view: a million agents sharing one gain cost 8 bytes, not 8 MB.
        return np.broadcast_to(np.float64(scalar(name, value, minimum=minimum, strict=strict)), (n,))
    array = float_array(name, value, (n,))
    if minimum is not None:
        bad = array <= minimum if strict else array < minimum
        if bad.any():
            k = int(np.argmax(bad))
            raise ValueError(
                f"{name}: expected every value {'>' if strict else '>='} {minimum}, got {array[k]} at agent {k}"
            )
    return array


def uniform(name: str, value: Any, n: int, *, minimum: float | None = None, strict: bool = False) -> float:
    """A scalar, or an (n,) array whose entries are all equal: a pair parameter must be one number."""
    array = per_agent(name, value, n, minimum=minimum, strict=strict)
    if not np.all(array == array[0]):
        raise ValueError(
            f"{name}: expected one value for all agents (it parametrises the symmetric pair potential), "
            f"got values from {array.min()} to {array.max()}"
        )
    return float(array[0])


def choice(name: str, value: Any, options: Sequence[str]) -> str:
    if not isinstance(value, str) or value not in options:
        raise ValueError(f"{name}: expected one of {', '.join(repr(o) for o in options)}, got {describe(value)}")
    return value


def count(name: str, value: Any, *, minimum: int = 1, maximum: int | None = None) -> int:
    """An integer in [minimum, maximum] (booleans are not integers here)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Integral, np.integer)):
        bound = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
        raise TypeError(f"{name}: expected an integer {bound}, got {describe(value)}")
    if int(value) < minimum or (maximum is not None and int(value) > maximum):
        bound = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
        raise ValueError(f"{name}: expected an integer {bound}, got {int(value)}")
    return int(value)


def is_number(value: Any) -> bool:
    """A real number as a parsed document holds it (JSON, TOML): int or float, never a bool (which
    Python counts as an int)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


# ---------------------------------------------------------------------------------------------------
# Documents: a scenario's structure as parsed JSON or TOML holds it (dicts, lists, numbers, strings).
# `Scenario.from_dict` and the `from_dict` of its parts decode it with these (the one decoder that
# `rt.load` and the TOML reader share), and every error names its place in the document the way
# that document's reader writes places.

class DocumentError(ValueError):
    """A document whose structure is not what it describes; the message names the place."""


def dotted(path: Sequence[str | int]) -> str:
    """A path as dotted keys and list indices: region.shapes[0].radius."""
    out = ""
    for key in path:
        out += f"[{key}]" if isinstance(key, int) else (f".{key}" if out else str(key))
    return out


class Place:
    """A place in a document being decoded (the keys and list indices that lead to it), as messages
    name it: `str(place)` is `show(path)`, dotted keys by default."""

    __slots__ = ("path", "show")

    def __init__(self, *path: str | int, show: Callable[[Sequence[str | int]], str] = dotted):
        self.path = path
        self.show = show

    def __truediv__(self, key: str | int) -> Place:
        return Place(*self.path, key, show=self.show)

    def __str__(self) -> str:
        return self.show(self.path)

    def error(self, message: str) -> DocumentError:
        return DocumentError(f"{self}: {message}")

    def wrap(self, exc: Exception, keys: Collection[str] = ()) -> DocumentError:
        """A constructor's error about the value here, placed; a message that starts with one of
        `keys` ("k_s: expected ...", the constructors' way) is placed at that key."""
        text = str(exc)
        key, sep, rest = text.partition(":")
        if sep and key in keys:
            return DocumentError(f"{self / key}:{rest}")
        return self.error(text)


def table(place: Place, value: Any, allowed: Collection[str], required: Sequence[str] = ()) -> dict[str, Any]:
    """A dict (a JSON object, a TOML table) with only `allowed` keys and every `required` one."""
    if not isinstance(value, dict):
        raise place.error(f"expected a table, got {describe(value)}")
    unknown = sorted(str(k) for k in value if k not in allowed)
    if unknown:
        raise place.error(f"unknown key(s) {unknown}; expected some of {sorted(allowed)}")
    missing = [k for k in required if k not in value]
    if missing:
        raise place.error(f"missing {', '.join(repr(k) for k in missing)}")
    return value


def number(place: Place, value: Any, *, minimum: float | None = None, strict: bool = False) -> float:
    """A finite real number (a bool is none), > (strict) or >= `minimum` when given."""
    if not is_number(value):
        raise place.error(f"expected a number, got {describe(value)}")
    if not np.isfinite(float(value)):
        raise place.error(f"expected a finite number, got {value}")
    if minimum is not None and (value <= minimum if strict else value < minimum):
        raise place.error(f"expected a number {'>' if strict else '>='} {minimum:g}, got {value:g}")
    return float(value)


def whole(place: Place, value: Any, *, minimum: int = 1) -> int:
    """A whole number >= minimum: an integer, or a float with an integral value (1e9)."""
    if isinstance(value, float) and np.isfinite(value) and value == int(value):
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise place.error(f"expected a whole number >= {minimum}, got {describe(value)}")
    if value < minimum:
        raise place.error(f"expected a whole number >= {minimum}, got {value}")
    return value


def number_list(place: Place, value: Any, length: int | None = None) -> list[float]:
    """A flat list of finite numbers (of `length` when given)."""
    if isinstance(value, np.ndarray) and value.ndim == 1:
        value = value.tolist()
    if not isinstance(value, (list, tuple)):
        raise place.error(f"expected a list of numbers, got {describe(value)}")
    out = [number(place / k, x) for k, x in enumerate(value)]
    if length is not None and len(out) != length:
        raise place.error(f"expected {length} numbers, got {len(out)}")
    return out


def numeric(place: Place, value: Any, depth: int) -> Any:
    """Numbers, or lists of them nested at most `depth` deep, or a float array of at most `depth`
    dimensions (the constructors then check the shape); returned as given."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "fiu" or value.ndim > depth:
            raise place.error(f"expected numbers nested at most {depth} deep, got {describe(value)}")
    elif isinstance(value, (list, tuple)):
        if depth == 0:
            raise place.error("expected a number here, got a list")
        for k, x in enumerate(value):
            numeric(place / k, x, depth - 1)
    elif not is_number(value):
        raise place.error(f"expected numbers, got {describe(value)}")
    return value
