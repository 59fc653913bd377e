"""The region's motion: piecewise-linear `Keyframes` and the `Motion` of centre, scale and angle
that carries the base shapes into the world, T = A(t) (x - x_o(t))."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import _validate as v


class Keyframes:
    """Piecewise-linear keyframes: `times` (K,) strictly increasing, `values` (K,) or (K, m).

    The first value holds before the first time and the last after the last; the rate is the
    segment's slope on [t_k, t_k+1) and 0 from the last time on.
    """

    def __init__(self, times: Any, values: Any, *, name: str = "Keyframes"):
        times = v.float_array(f"{name}.times", times, (None,))
        if times.size == 0:
            raise ValueError(f"{name}.times: expected at least one time, got none")
        with np.errstate(over="ignore"):  # a step from -1e308 to 1e308 overflows to inf, still > 0
            steps = np.diff(times)
        if np.any(steps <= 0):
            k = int(np.argmax(steps <= 0))
            raise ValueError(f"{name}.times: expected strictly increasing times, got {times[k + 1]} after {times[k]}")
        try:
            nd = np.ndim(values)
        except ValueError as exc:  # ragged nested lists
            raise ValueError(
                f"{name}.values: expected shape ({times.size},) or ({times.size}, m), got a ragged sequence"
            ) from exc
        if nd not in (1, 2):
            raise ValueError(
                f"{name}.values: expected shape ({times.size},) or ({times.size}, m), got {np.shape(values)}"
            )
        shape = (times.size,) if nd == 1 else (times.size, None)
        self.times = times
        self.values = v.float_array(f"{name}.values", values, shape)

    @classmethod
    def constant(cls, value: Any) -> Keyframes:
        if np.ndim(value):
            value = v.float_array("Keyframes.constant", value, (None,))
        else:
            value = np.array(v.scalar("Keyframes.constant", value))
        return cls([0.0], value[None] if value.ndim else [float(value)])

    @property
    def width(self) -> int:
        return 1 if self.values.ndim == 1 else self.values.shape[1]

    def __call__(self, t: Any) -> np.ndarray:
        """The value at time(s) t, interpolated per component (held outside the keyframes)."""
        t = np.asarray(t, dtype=float)
        if self.values.ndim == 1:
            return np.interp(t, self.times, self.values)
        return np.stack([np.interp(t, self.times, self.values[:, c]) for c in range(self.width)], axis=-1)

    def to_dict(self) -> dict[str, Any]:
        return {"times": self.times.tolist(), "values": self.values.tolist()}

    @classmethod
    def from_dict(cls, d: dict[str, Any], place: v.Place | None = None, *, width: int | None = None,
                  flat: bool = False) -> Keyframes:
        """The keyframes of `to_dict`'s form {"times": [...], "values": [...]}, checked strictly (a
        DocumentError, a ValueError, naming `place` and the key). `flat`: values are (K,) numbers;
        else (K,) or, when `width` is given, (K, width) rows."""
        place = v.Place("keyframes") if place is None else place
        d = v.table(place, d, ("times", "values"), required=("times", "values"))
        times = v.number_list(place / "times", d["times"])
        values: Any = d["values"]
        if flat:
            values = v.number_list(place / "values", values, length=len(times))
        elif width is None:
            v.numeric(place / "values", values, depth=2)
        elif not isinstance(values, (list, tuple, np.ndarray)):
            raise (place / "values").error(f"expected a list of rows of {width} numbers, got {v.describe(values)}")
        else:
            values = [v.number_list(place / "values" / k, row, length=width) for k, row in enumerate(values)]
        try:
            return cls(times, values, name=str(place.path[-1]) if place.path else "Keyframes")
        except (TypeError, ValueError) as exc:
            raise place.wrap(exc) from None

    def __eq__(self, other: Any) -> bool:
        return (isinstance(other, Keyframes) and np.array_equal(self.times, other.times)
                and np.array_equal(self.values, other.values))

    def __repr__(self) -> str:
        return f"Keyframes(times={self.times.tolist()}, values={self.values.tolist()})"


def _keyframes(name: str, value: Any) -> Keyframes | None:
    if value is None or isinstance(value, Keyframes):
        return value
    raise TypeError(f"Motion.{name}: expected a Keyframes or None, got {type(value).__name__}")


class Motion:
    """The region's motion: centre x_o(t) (K, n), per-axis scale s(t) (K, n), angle phi(t) (K,) in
    radians about z. A missing one is constant: centre 0, scale 1, angle 0."""

    def __init__(self, center: Keyframes | None = None, scale: Keyframes | None = None, angle: Keyframes | None = None):
        self.center = _keyframes("center", center)
        self.scale = _keyframes("scale", scale)
        self.angle = _keyframes("angle", angle)
        if self.angle is not None and self.angle.values.ndim != 1:
            raise ValueError(f"Motion.angle: expected values of shape (K,), got {self.angle.values.shape}")
        for label, kf in (("center", self.center), ("scale", self.scale)):
            if kf is not None and kf.values.ndim != 2:
                raise ValueError(f"Motion.{label}: expected values of shape (K, n), got {kf.values.shape}")
        if self.scale is not None and np.any(self.scale.values <= 0):
            raise ValueError(f"Motion.scale: expected every scale > 0, got {self.scale.values.min()}")
        widths = {kf.width for kf in (self.center, self.scale) if kf is not None}
        if len(widths) > 1:
            raise ValueError(f"Motion: expected center and scale of one dimension, got dimensions {sorted(widths)}")
        self.dim: int | None = widths.pop() if widths else None

    def resolved(self, n: int) -> Motion:
        """This motion with every missing part filled in for dimension n."""
        if self.dim is not None and self.dim != n:
            raise ValueError(
                f"region.motion: expected a motion of dimension {n} (the agents'), got dimension {self.dim}"
            )
        return Motion(
            self.center if self.center is not None else Keyframes.constant(np.zeros(n)),
            self.scale if self.scale is not None else Keyframes.constant(np.ones(n)),
            self.angle if self.angle is not None else Keyframes.constant(0.0),
        )

    def frame(self, t: Any, n: int | None = None):
        """(A(t), x_o(t)): the map into T-space, T = A (x - x_o), with A = S^-1 R(phi)^T, S = diag(s(t))
        and R(phi) the rotation by phi about z (the plane rotation in 2-D). For a scalar t, A is (n, n)
        and x_o (n,); for times of shape (K...), (K..., n, n) and (K..., n). `n` is needed only when
        neither center nor scale fixes the dimension; a missing part is centre 0, scale 1 or angle 0."""
        if n is not None and (self.dim not in (None, n) or n not in (2, 3)):
            raise ValueError(f"Motion.frame: n: expected {self.dim or '2 or 3'} (the motion's dimension), got {n!r}")
        dim = self.dim if self.dim is not None else n
        if dim is None:
            raise ValueError("Motion.frame: n: expected the dimension (2 or 3) of a motion without center or scale")
        try:
            nd = np.ndim(t)
        except (ValueError, TypeError) as exc:
            raise ValueError("Motion.frame: t: expected a time or an array of times, got a ragged sequence") from exc
        times = v.float_array("Motion.frame: t", t, (None,) * nd).reshape(np.shape(t))  # keeps a scalar 0-d
        full = self.resolved(dim)
        center, scale, angle = full.center, full.scale, full.angle
        assert center is not None and scale is not None and angle is not None  # resolved() fills every part
        x_o, s, phi = center(times), scale(times), angle(times)
        cos, sin = np.cos(phi), np.sin(phi)
        # R(phi)^T = [[c, s, 0], [-s, c, 0], [0, 0, 1]]; row i of A = S^-1 R^T is row i of R^T over s_i.
        r_t = np.zeros(times.shape + (dim, dim))
        r_t[..., 0, 0], r_t[..., 0, 1] = cos, sin
        r_t[..., 1, 0], r_t[..., 1, 1] = -sin, cos
        if dim == 3:
            r_t[..., 2, 2] = 1.0
        return r_t / s[..., :, None], x_o

    def knots(self) -> np.ndarray:
        """Every keyframe time, where the rates may jump."""
        parts = [kf.times for kf in (self.center, self.scale, self.angle) if kf is not None]
        return np.unique(np.concatenate(parts)) if parts else np.zeros(0)

    def to_dict(self) -> dict[str, Any]:
        return {k: (getattr(self, k).to_dict() if getattr(self, k) is not None else None)
                for k in ("center", "scale", "angle")}

    @classmethod
    def from_dict(cls, d: dict[str, Any], place: v.Place | None = None, *, dim: int | None = None) -> Motion:
        """The motion of `to_dict`'s form, checked strictly (errors name `place` and the key): each of
        center, scale, angle is keyframes or None (missing: constant); center and scale have rows of
        `dim` numbers when it is given; angle is in radians, or degrees with "degrees": true."""
        place = v.Place("motion") if place is None else place
        d = v.table(place, d, ("center", "scale", "angle"))
        parts: dict[str, Keyframes | None] = {}
        for name in ("center", "scale"):
            kf = d.get(name)
            parts[name] = None if kf is None else Keyframes.from_dict(kf, place / name, width=dim)
        angle = d.get("angle")
        if angle is not None:
            angle = dict(v.table(place / "angle", angle, ("times", "values", "degrees")))
            degrees = angle.pop("degrees", False)
            if not isinstance(degrees, bool):
                raise (place / "angle" / "degrees").error(f"expected true or false, got {v.describe(degrees)}")
            kf = Keyframes.from_dict(angle, place / "angle", flat=True)
            parts["angle"] = Keyframes(kf.times, kf.values * (math.pi / 180.0)) if degrees else kf
        try:
            return cls(**parts)
        except (TypeError, ValueError) as exc:
            raise place.wrap(exc) from None

    def __eq__(self, other: Any) -> bool:
        return isinstance(other, Motion) and all(
            getattr(self, k) == getattr(other, k) for k in ("center", "scale", "angle"))

    def __repr__(self) -> str:
        return f"Motion(center={self.center!r}, scale={self.scale!r}, angle={self.angle!r})"
