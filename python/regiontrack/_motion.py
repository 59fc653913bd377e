"""The region's motion: `Keyframes` (piecewise-linear or natural cubic) and the `Motion` of centre,
scale and turn (an angle about z, or 3-D rotation vectors) that carries the base shapes into the
world, T = A(t) (x - x_o(t)) (docs/motion.md)."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import _core
from . import _validate as v

#: How keyframes may be joined (defined in the compiled core).
INTERPOLATIONS = tuple(_core.INTERPOLATIONS)
_MOTION_PARTS = ("center", "scale", "angle", "rotation")


class Keyframes:
    """Keyframes: `times` (K,) strictly increasing, `values` (K,) or (K, m), joined by `interpolation`.

    "linear" (the default): straight segments; the rate is the segment's slope on [t_k, t_k+1), so it
    jumps at every keyframe time. "cubic": the natural cubic spline through the keyframes (second
    derivative 0 at the first and last time; scipy's `CubicSpline(bc_type="natural")`), continuous
    with its rate and second derivative on [t_0, t_K-1], so the region's A'' has no jumps inside.
    Either way the first value holds before the first time and the last after the last, every rate 0
    there (docs/motion.md).
    """

    #: "linear" or "cubic" (a class default, so that objects pickled before it existed read as linear)
    interpolation: str = "linear"

    def __init__(self, times: Any, values: Any, interpolation: str = "linear", *, name: str = "Keyframes"):
        if not isinstance(interpolation, str):
            raise TypeError(f"{name}.interpolation: expected 'linear' or 'cubic', got {type(interpolation).__name__}")
        if interpolation not in INTERPOLATIONS:
            raise ValueError(f"{name}.interpolation: expected 'linear' or 'cubic', got {interpolation!r}")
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
        self.interpolation = interpolation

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

    def core_tuple(self) -> tuple[Any, ...]:
        """(times, values) or (times, values, interpolation): the keyframes as the compiled core takes them."""
        if self.interpolation == "linear":
            return (self.times, self.values)
        return (self.times, self.values, self.interpolation)

    def __call__(self, t: Any, nu: int = 0) -> np.ndarray:
        """The value (nu = 0), rate (1) or second derivative (2) at time(s) t, per component, of the
        curve the core follows (held outside the keyframes, rates 0 there; a linear rate is the
        right-continuous one, its second derivative 0)."""
        if isinstance(nu, bool) or nu not in (0, 1, 2):
            raise ValueError(f"Keyframes: nu: expected 0, 1 or 2 (the derivative's order), got {nu!r}")
        t = np.asarray(t, dtype=float)
        if self.interpolation == "linear" and nu == 0:
            if self.values.ndim == 1:
                return np.interp(t, self.times, self.values)
            return np.stack([np.interp(t, self.times, self.values[:, c]) for c in range(self.width)], axis=-1)
        flat = np.ascontiguousarray(t.reshape(-1))
        out = _core.keyframes_sample(self.core_tuple(), flat)[nu]
        return out.reshape(t.shape + out.shape[1:])

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"times": self.times.tolist(), "values": self.values.tolist()}
        if self.interpolation != "linear":
            d["interpolation"] = self.interpolation
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], place: v.Place | None = None, *, width: int | None = None,
                  flat: bool = False) -> Keyframes:
        """The keyframes of `to_dict`'s form {"times": [...], "values": [...]} and an optional
        "interpolation" ("linear", the default, or "cubic"), checked strictly (a DocumentError, a
        ValueError, naming `place` and the key). `flat`: values are (K,) numbers; else (K,) or, when
        `width` is given, (K, width) rows."""
        place = v.Place("keyframes") if place is None else place
        d = v.table(place, d, ("times", "values", "interpolation"), required=("times", "values"))
        interpolation = d.get("interpolation", "linear")
        if not isinstance(interpolation, str) or interpolation not in INTERPOLATIONS:
            raise (place / "interpolation").error(
                f"expected {' or '.join(repr(i) for i in INTERPOLATIONS)}, got {v.describe(interpolation)}")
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
            return cls(times, values, interpolation, name=str(place.path[-1]) if place.path else "Keyframes")
        except (TypeError, ValueError) as exc:
            raise place.wrap(exc) from None

    def __eq__(self, other: Any) -> bool:
        return (isinstance(other, Keyframes) and np.array_equal(self.times, other.times)
                and np.array_equal(self.values, other.values) and self.interpolation == other.interpolation)

    def __repr__(self) -> str:
        extra = "" if self.interpolation == "linear" else f", interpolation={self.interpolation!r}"
        return f"Keyframes(times={self.times.tolist()}, values={self.values.tolist()}{extra})"


def _keyframes(name: str, value: Any) -> Keyframes | None:
    if value is None or isinstance(value, Keyframes):
        return value
    raise TypeError(f"Motion.{name}: expected a Keyframes or None, got {type(value).__name__}")


class Motion:
    """The region's motion: centre x_o(t) (K, n) in m, per-axis scale s(t) (K, n), and its turn:
    either `angle` phi(t) (K,) in radians about z, or in 3-D `rotation`, rotation vectors r(t) (K, 3)
    in radians (axis times angle), R(t) = exp([r(t)]x), which turns about any axis. A missing part is
    constant: centre 0, scale 1, no turn. A = S^-1 R^T (docs/motion.md)."""

    #: r(t), or None (a class default, so that objects pickled before it existed read as None)
    rotation: Keyframes | None = None

    def __init__(self, center: Keyframes | None = None, scale: Keyframes | None = None, angle: Keyframes | None = None,
                 rotation: Keyframes | None = None):
        self.center = _keyframes("center", center)
        self.scale = _keyframes("scale", scale)
        self.angle = _keyframes("angle", angle)
        self.rotation = _keyframes("rotation", rotation)
        if self.angle is not None and self.rotation is not None:
            raise ValueError("Motion: expected angle (about z) or rotation (3-D rotation vectors), not both")
        if self.angle is not None and self.angle.values.ndim != 1:
            raise ValueError(f"Motion.angle: expected values of shape (K,), got {self.angle.values.shape}")
        if self.rotation is not None and (self.rotation.values.ndim != 2 or self.rotation.width != 3):
            raise ValueError("Motion.rotation: expected rotation vectors of shape (K, 3) (axis times angle, rad), "
                             f"got {self.rotation.values.shape}")
        for label, kf in (("center", self.center), ("scale", self.scale)):
            if kf is not None and kf.values.ndim != 2:
                raise ValueError(f"Motion.{label}: expected values of shape (K, n), got {kf.values.shape}")
        if self.scale is not None and np.any(self.scale.values <= 0):
            raise ValueError(f"Motion.scale: expected every scale > 0, got {self.scale.values.min()}")
        widths = {kf.width for kf in (self.center, self.scale) if kf is not None}
        if len(widths) > 1:
            raise ValueError(f"Motion: expected center and scale of one dimension, got dimensions {sorted(widths)}")
        if self.rotation is not None and widths - {3}:
            raise ValueError(f"Motion.rotation: rotation vectors turn a 3-D region, but center and scale are "
                             f"{widths.pop()}-D (a 2-D region turns by angle)")
        self.dim: int | None = widths.pop() if widths else (3 if self.rotation is not None else None)

    def resolved(self, n: int) -> Motion:
        """This motion with every missing part filled in for dimension n."""
        if self.rotation is not None and n != 3:
            raise ValueError(f"region.motion.rotation: rotation vectors turn a 3-D region, the agents are {n}-D "
                             "(a 2-D region turns by angle)")
        if self.dim is not None and self.dim != n:
            raise ValueError(
                f"region.motion: expected a motion of dimension {n} (the agents'), got dimension {self.dim}"
            )
        return Motion(
            self.center if self.center is not None else Keyframes.constant(np.zeros(n)),
            self.scale if self.scale is not None else Keyframes.constant(np.ones(n)),
            self.angle if self.angle is not None or self.rotation is not None else Keyframes.constant(0.0),
            self.rotation,
        )

    def core_keyframes(self) -> dict[str, Any]:
        """center, scale, angle and rotation as the compiled core's keyword arguments take them
        (`Keyframes.core_tuple`; a missing part None, a missing centre and scale those of `resolved`)."""
        full = self.resolved(self.dim) if self.dim is not None else self
        return {k: (getattr(full, k).core_tuple() if getattr(full, k) is not None else None) for k in _MOTION_PARTS}

    def _frames(self, where: str, t: Any, n: int | None) -> tuple[dict[str, np.ndarray], tuple[int, ...]]:
        if n is not None and (self.dim not in (None, n) or n not in (2, 3)):
            raise ValueError(f"{where}: n: expected {self.dim or '2 or 3'} (the motion's dimension), got {n!r}")
        dim = self.dim if self.dim is not None else n
        if dim is None:
            raise ValueError(f"{where}: n: expected the dimension (2 or 3) of a motion without center or scale")
        try:
            nd = np.ndim(t)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{where}: t: expected a time or an array of times, got a ragged sequence") from exc
        times = v.float_array(f"{where}: t", t, (None,) * nd)
        parts = self.resolved(dim).core_keyframes()
        frames = _core.motion_frames(dim, np.ascontiguousarray(times.reshape(-1)), **parts)
        return frames, np.shape(t)  # a scalar t keeps a 0-d shape: its frame is (n, n) and (n,)

    def frame(self, t: Any, n: int | None = None):
        """(A(t), x_o(t)): the map into T-space, T = A (x - x_o), with A = S^-1 R^T, S = diag(s(t)) and R
        the rotation by phi about z (the plane rotation in 2-D) or exp([r]x). For a scalar t, A is (n, n)
        and x_o (n,); for times of shape (K...), (K..., n, n) and (K..., n). `n` is needed only when
        neither center nor scale fixes the dimension; a missing part is centre 0, scale 1 or no turn.
        The values are the compiled core's, the ones the law uses."""
        frames, shape = self._frames("Motion.frame", t, n)
        A, x_o = frames["A"], frames["center"]
        return A.reshape(shape + A.shape[1:]), x_o.reshape(shape + x_o.shape[1:])

    def derivatives(self, t: Any, n: int | None = None) -> dict[str, np.ndarray]:
        """What the law uses of the motion at time(s) t: {"A", "A_dot", "A_ddot", "center",
        "center_dot", "center_ddot"}, A = S^-1 R^T with its exact first and second time derivatives,
        and x_o with its. Shapes as `frame`: (n, n) and (n,) for a scalar t, (K..., n, n) and (K..., n)
        for times (K...). Outside the keyframes' span every part holds, its rates 0; a linear part's
        rate is the right-continuous one and its second derivative 0."""
        frames, shape = self._frames("Motion.derivatives", t, n)
        return {k: a.reshape(shape + a.shape[1:]) for k, a in frames.items()}

    def knots(self) -> np.ndarray:
        """The times where the rates may jump: every keyframe time of a linear part, the first and last
        of a cubic one (where the held ends meet the spline)."""
        parts = [kf.times if kf.interpolation == "linear" else kf.times[[0, -1]]
                 for kf in (getattr(self, k) for k in _MOTION_PARTS) if kf is not None]
        return np.unique(np.concatenate(parts)) if parts else np.zeros(0)

    def to_dict(self) -> dict[str, Any]:
        d = {k: (getattr(self, k).to_dict() if getattr(self, k) is not None else None)
             for k in ("center", "scale", "angle")}
        if self.rotation is not None:
            d["rotation"] = self.rotation.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], place: v.Place | None = None, *, dim: int | None = None) -> Motion:
        """The motion of `to_dict`'s form, checked strictly (errors name `place` and the key): each of
        center, scale, angle, rotation is keyframes or None (missing: constant); center and scale have
        rows of `dim` numbers when it is given, rotation rows of 3 (a 3-D region only; not with angle);
        angle and rotation are in radians, or degrees with "degrees": true."""
        place = v.Place("motion") if place is None else place
        d = v.table(place, d, _MOTION_PARTS)
        if d.get("angle") is not None and d.get("rotation") is not None:
            raise place.error("expected angle (about z) or rotation (3-D rotation vectors), not both")
        if d.get("rotation") is not None and dim not in (None, 3):
            raise (place / "rotation").error(f"rotation vectors turn a 3-D region, the agents are {dim}-D "
                                             "(a 2-D region turns by angle)")
        parts: dict[str, Keyframes | None] = {}
        for name in ("center", "scale"):
            kf = d.get(name)
            parts[name] = None if kf is None else Keyframes.from_dict(kf, place / name, width=dim)
        for name in ("angle", "rotation"):
            turn = d.get(name)
            if turn is None:
                continue
            turn = dict(v.table(place / name, turn, ("times", "values", "interpolation", "degrees")))
            degrees = turn.pop("degrees", False)
            if not isinstance(degrees, bool):
                raise (place / name / "degrees").error(f"expected true or false, got {v.describe(degrees)}")
            if name == "angle":
                kf = Keyframes.from_dict(turn, place / name, flat=True)
            else:
                kf = Keyframes.from_dict(turn, place / name, width=3)
            parts[name] = Keyframes(kf.times, kf.values * (math.pi / 180.0), kf.interpolation) if degrees else kf
        try:
            return cls(**parts)
        except (TypeError, ValueError) as exc:
            raise place.wrap(exc) from None

    def __eq__(self, other: Any) -> bool:
        return isinstance(other, Motion) and all(getattr(self, k) == getattr(other, k) for k in _MOTION_PARTS)

    def __repr__(self) -> str:
        turn = f"angle={self.angle!r}" if self.rotation is None else f"rotation={self.rotation!r}"
        return f"Motion(center={self.center!r}, scale={self.scale!r}, {turn})"
