"""Argument checks at the Python boundary: each error names the argument, what was expected and
what was given. Rust checks everything again; these make the messages speak Python."""
from __future__ import annotations

import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np


def _describe(value: Any) -> str:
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
        raise TypeError(f"{name}: expected {expected}, got {_describe(value)}")
    try:
        raw = value if isinstance(value, np.ndarray) else np.asarray(value)
    except (ValueError, OverflowError) as exc:  # ragged nested sequences
        raise ValueError(f"{name}: expected {expected}, got a ragged or invalid sequence ({exc})") from exc
    except TypeError as exc:
        raise TypeError(f"{name}: expected {expected}, got {_describe(value)}") from exc
    kind = raw.dtype.kind
    if kind == "O":
        bad = next((x for x in raw.flat if isinstance(x, (bool, np.bool_)) or not isinstance(x, numbers.Real)),
                   _NOTHING)
        if bad is not _NOTHING:
            raise TypeError(f"{name}: expected {expected} of real numbers, got an element {_describe(bad)}")
    elif kind not in "iuf":
        what = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "bytes"}.get(kind, f"dtype {raw.dtype}")
        raise TypeError(f"{name}: expected {expected} of real numbers, got {what}")
    try:
        with np.errstate(over="raise", invalid="raise"):
            array = np.array(raw, dtype=np.float64, copy=True)
    except (OverflowError, FloatingPointError) as exc:
        raise ValueError(f"{name}: expected finite values, got a number too large for a float64") from exc
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name}: expected {expected}, got {_describe(value)}") from exc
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
        raise TypeError(f"{name}: expected a real number, got {_describe(value)}")
    try:
        value = float(value)
    except OverflowError as exc:  # an int beyond the float range
        raise ValueError(
            f"{name}: expected a finite number, got an integer too large for a float ({_describe(value)})"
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
        raise ValueError(f"{name}: expected one of {', '.join(repr(o) for o in options)}, got {_describe(value)}")
    return value


def count(name: str, value: Any, *, minimum: int = 1, maximum: int | None = None) -> int:
    """An integer in [minimum, maximum] (booleans are not integers here)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Integral, np.integer)):
        bound = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
        raise TypeError(f"{name}: expected an integer {bound}, got {_describe(value)}")
    if int(value) < minimum or (maximum is not None and int(value) > maximum):
        bound = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
        raise ValueError(f"{name}: expected an integer {bound}, got {int(value)}")
    return int(value)


def is_number(value: Any) -> bool:
    """A real number as a parsed document holds it (JSON, TOML): int or float, never a bool (which
    Python counts as an int)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)
