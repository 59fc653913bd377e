"""Argument checks at the Python boundary: each error names the argument, what was expected and
what was given. Rust checks everything again; these make the messages speak Python."""
from __future__ import annotations

import numbers
from typing import Any, Optional, Sequence

import numpy as np


def _describe(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape} and dtype {value.dtype}"
    text = repr(value)
    return text if len(text) < 60 else text[:57] + "..."


def float_array(name: str, value: Any, shape: Sequence[Optional[int]]) -> np.ndarray:
    """`value` as a finite C-contiguous float64 array of `shape` (None = any length there)."""
    if isinstance(value, (str, bytes)) or value is None:
        raise TypeError(f"{name}: expected a numeric array of shape {_shape_text(shape)}, got {_describe(value)}")
    try:
        array = np.array(value, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name}: expected a numeric array of shape {_shape_text(shape)}, got {_describe(value)}") from exc
    if array.ndim != len(shape) or any(w is not None and g != w for g, w in zip(array.shape, shape)):
        raise ValueError(f"{name}: expected an array of shape {_shape_text(shape)}, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        bad = np.argwhere(~np.isfinite(array))[0]
        raise ValueError(f"{name}: expected finite values, got {array[tuple(bad)]} at index {tuple(int(b) for b in bad)}")
    return np.ascontiguousarray(array)


def _shape_text(shape: Sequence[Optional[int]]) -> str:
    inner = ", ".join("K" if s is None else str(s) for s in shape)
    return f"({inner},)" if len(shape) == 1 else f"({inner})"


def scalar(name: str, value: Any, *, minimum: Optional[float] = None, strict: bool = False) -> float:
    """A finite real number, optionally > (strict) or >= `minimum`."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        if isinstance(value, np.ndarray) and value.shape == ():
            value = value.item()
        else:
            raise TypeError(f"{name}: expected a real number, got {_describe(value)}")
    value = float(value)
    if not np.isfinite(value):
        raise ValueError(f"{name}: expected a finite number, got {value}")
    if minimum is not None and (value <= minimum if strict else value < minimum):
        raise ValueError(f"{name}: expected a number {'>' if strict else '>='} {minimum}, got {value}")
    return value


def per_agent(name: str, value: Any, n: int, *, minimum: Optional[float] = None, strict: bool = False) -> np.ndarray:
    """A scalar or an (n,) array, broadcast to (n,), finite and bounded below."""
    if np.ndim(value) == 0 and not isinstance(value, (str, bytes)):
        return np.full(n, scalar(name, value, minimum=minimum, strict=strict))
    array = float_array(name, value, (n,))
    if minimum is not None:
        bad = array <= minimum if strict else array < minimum
        if bad.any():
            k = int(np.argmax(bad))
            raise ValueError(f"{name}: expected every value {'>' if strict else '>='} {minimum}, got {array[k]} at agent {k}")
    return array


def uniform(name: str, value: Any, n: int, *, minimum: float, strict: bool) -> float:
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


def count(name: str, value: Any, *, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (numbers.Integral, np.integer)):
        raise TypeError(f"{name}: expected an integer >= {minimum}, got {_describe(value)}")
    if int(value) < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {int(value)}")
    return int(value)
