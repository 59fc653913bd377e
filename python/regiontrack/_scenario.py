"""Scenario description: keyframed motion, base shapes, the region and the swarm with its gains.

Plain Python objects (they pickle and serialise to JSON); `Simulation` hands them to the Rust core.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from . import _core
from . import _validate as v

#: Every Scenario keyword's default: the seed's values (Appendix C), defined once in the Rust core.
DEFAULTS: dict[str, Any] = dict(_core.SCENARIO_DEFAULTS)

# (name, minimum, strict) of each per-agent argument: the gains and plant in the compiled core's
# column order, then the initial estimates.
AGENT_PARAMETERS = tuple(
    (name, *{"mass": (0.0, True), "disturbance_amplitude": (None, False), "disturbance_frequency": (None, False),
             "mass_hat": (None, False), "damping_hat": (None, False)}.get(name, (0.0, False)))
    for name in (*_core.AGENT_PARAM_NAMES, "mass_hat", "damping_hat", "beta_hat", "delta")
)

POTENTIALS = ("logcosh", "quadratic")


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
    def from_dict(cls, d: dict[str, Any]) -> Keyframes:
        return cls(d["times"], d["values"], d.get("interpolation", "linear"))

    def __eq__(self, other: Any) -> bool:
        return (isinstance(other, Keyframes) and np.array_equal(self.times, other.times)
                and np.array_equal(self.values, other.values) and self.interpolation == other.interpolation)

    def __repr__(self) -> str:
        extra = "" if self.interpolation == "linear" else f", interpolation={self.interpolation!r}"
        return f"Keyframes(times={self.times.tolist()}, values={self.values.tolist()}{extra})"


#: How keyframes may be joined (defined in the compiled core).
INTERPOLATIONS = tuple(_core.INTERPOLATIONS)
_MOTION_PARTS = ("center", "scale", "angle", "rotation")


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
    def from_dict(cls, d: dict[str, Any]) -> Motion:
        return cls(**{k: (Keyframes.from_dict(d[k]) if d.get(k) is not None else None) for k in _MOTION_PARTS})

    def __eq__(self, other: Any) -> bool:
        return isinstance(other, Motion) and all(getattr(self, k) == getattr(other, k) for k in _MOTION_PARTS)

    def __repr__(self) -> str:
        turn = f"angle={self.angle!r}" if self.rotation is None else f"rotation={self.rotation!r}"
        return f"Motion(center={self.center!r}, scale={self.scale!r}, {turn})"


def _unit_circle(points: int) -> np.ndarray:
    """(points, 2) on the unit circle, the first point repeated last (a closed polyline)."""
    u = np.linspace(0.0, 2.0 * np.pi, points)
    circle = np.stack([np.cos(u), np.sin(u)], axis=1)
    circle[-1] = circle[0]  # exactly closed (sin 2 pi is not 0 in floating point)
    return circle


def _unit_sphere_wireframe(points: int, lines: int) -> list[np.ndarray]:
    """Closed polylines (points, 3) on the unit sphere: `lines` meridian great circles through the
    poles (longitudes 0, pi/lines, ...) and lines - 2 parallels between the poles."""
    w = np.linspace(0.0, 2.0 * np.pi, points)
    w[-1] = 0.0  # exactly closed
    out = [np.stack([np.cos(lon) * np.sin(w), np.sin(lon) * np.sin(w), np.cos(w)], axis=1)
           for lon in np.linspace(0.0, np.pi, lines, endpoint=False)]
    out += [np.stack([np.cos(lat) * np.cos(w), np.cos(lat) * np.sin(w), np.full(points, np.sin(lat))], axis=1)
            for lat in np.linspace(-np.pi / 2, np.pi / 2, lines)[1:-1]]
    return out


def _layout_names(kind: str) -> tuple[str, ...]:
    """The parameter names of a shape kind, in the core's layout order."""
    return tuple(name for name, _ in _core.SHAPE_LAYOUTS[kind])


class _Shape:
    """A base shape in T-space: constraints f_l(T) <= 0 (all must hold) and its outline."""

    kind = ""
    _fields: Sequence[str] = ()
    #: The unit of f_l for T in metres (matplotlib mathtext; "" when dimensionless).
    constraint_unit = "m$^2$"

    def _center(self, center: Any) -> np.ndarray | None:
        return None if center is None else v.float_array(f"{type(self).__name__}.center", center, (None,))

    def dim(self) -> int | None:
        """The shape's dimension, or None when it fits any."""
        sizes = {np.size(getattr(self, f)) for f in self._fields if isinstance(getattr(self, f), np.ndarray)}
        if len(sizes) > 1:
            raise ValueError(f"{type(self).__name__}: expected its vectors to have one length, got {sorted(sizes)}")
        return sizes.pop() if sizes else None

    def _check_values(self) -> None:
        """The core's value rules for this shape (Python checks only types and shapes). A shape of an
        unsupported dimension is refused where the region is resolved."""
        n = self.dim() or 2
        if n in (2, 3):
            _core.check_shape(self.kind, self.parameters(n), n)

    def parameters(self, n: int) -> list[float]:
        """The flat parameter list the Rust core reads for this shape kind, laid out as the core's
        `SHAPE_LAYOUTS` says ((name, width), width 0 = the dimension n; a missing centre is 0)."""
        flat: list[float] = []
        for name, width in _core.SHAPE_LAYOUTS[self.kind]:
            value = getattr(self, name)
            if width == 0:
                flat.extend(float(x) for x in (np.zeros(n) if value is None else value))
            else:
                flat.append(float(value))
        return flat

    def _center_vector(self, n: int) -> np.ndarray:
        c = getattr(self, "center", None)
        return np.zeros(n) if c is None else c

    def _points(self, T: Any) -> np.ndarray:
        """T as a finite float array (..., n), n the shape's dimension when it has one."""
        name = f"{type(self).__name__}.constraints: T"
        try:
            nd = np.ndim(T)
        except (ValueError, TypeError, OverflowError) as exc:
            raise ValueError(f"{name}: expected an array of points (..., n), got a ragged or invalid sequence") from exc
        return v.float_array(name, T, (None,) * max(nd - 1, 0) + (self.dim(),))

    def constraints(self, T: Any) -> np.ndarray:
        """f_l(T) of every constraint l at the T-space points T (..., n): an array (..., L), where
        L is the shape's number of constraints (Ring 2, the others 1). T is inside where all are <= 0."""
        raise NotImplementedError

    def bounding_radius(self) -> float | None:
        """A radius about the T-space origin that holds the whole shape; None when it is unbounded."""
        return None

    def _surface(self, n: int, points: int, lines: int, extent: float) -> list[np.ndarray]:
        raise NotImplementedError

    def outline(self, n: int, points: int = 361, extent: float | None = None, lines: int = 9,
                clip: Sequence[_Shape] = ()) -> list[np.ndarray]:
        """The shape's boundary in T-space as polylines (points, n) on which some f_l = 0 and none is
        > 0. 2-D: closed curves (a half-plane: its line, within `extent` of the point nearest the
        origin); 3-D: a wireframe of `lines` meridians and lines - 2 parallels (a half-space: a grid
        of 2 `lines` lines on its plane). Points outside any shape of `clip` (some f_l > 1e-9
        max(extent, 1)^2) are NaN, so a line breaks there: the outline of an intersection is each
        shape's outline clipped by the others."""
        if n not in (2, 3):
            raise ValueError(f"{type(self).__name__}.outline: n: expected 2 or 3, got {n!r}")
        if self.dim() not in (None, n):
            raise ValueError(f"{type(self).__name__}.outline: n: expected the shape's dimension {self.dim()}, got {n}")
        points = v.count(f"{type(self).__name__}.outline: points", points, minimum=3)
        lines = v.count(f"{type(self).__name__}.outline: lines", lines, minimum=3)
        if extent is None:
            extent = self.bounding_radius() or 10.0
        extent = v.scalar(f"{type(self).__name__}.outline: extent", extent, minimum=0.0, strict=True)
        curves = self._surface(n, points, lines, extent)
        tolerance = 1e-9 * max(extent, 1.0) ** 2
        for other in clip:
            for T in curves:
                outside = np.nanmax(other.constraints(np.nan_to_num(T)), axis=-1) > tolerance
                T[outside | np.isnan(T).any(axis=-1)] = np.nan
        return curves

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kind": self.kind}
        for f in self._fields:
            val = getattr(self, f)
            out[f] = val.tolist() if isinstance(val, np.ndarray) else val
        return out

    def __eq__(self, other: Any) -> bool:
        return type(self) is type(other) and all(
            np.array_equal(np.asarray(getattr(self, f), dtype=object), np.asarray(getattr(other, f), dtype=object))
            for f in self._fields)

    def __repr__(self) -> str:
        def text(value: Any) -> str:
            return repr(value.tolist() if isinstance(value, np.ndarray) else value)

        args = ", ".join(f"{f}={text(getattr(self, f))}" for f in self._fields)
        return f"{type(self).__name__}({args})"


class Ball(_Shape):
    """f = |T - c|^2 - radius^2."""

    kind = "ball"
    _fields = _layout_names("ball")

    def __init__(self, radius: float, center: Any = None):
        self.radius = v.scalar("Ball.radius", radius)
        self.center = self._center(center)
        self._check_values()

    def constraints(self, T: Any) -> np.ndarray:
        T = self._points(T)
        return (np.sum((T - self._center_vector(T.shape[-1])) ** 2, axis=-1) - self.radius ** 2)[..., None]

    def bounding_radius(self) -> float | None:
        return float(np.linalg.norm(self._center_vector(1))) + self.radius

    def _surface(self, n: int, points: int, lines: int, extent: float) -> list[np.ndarray]:
        unit = [_unit_circle(points)] if n == 2 else _unit_sphere_wireframe(points, lines)
        return [self._center_vector(n) + self.radius * p for p in unit]


class Ellipsoid(_Shape):
    """f = sum_k ((T_k - c_k) / a_k)^2 - 1."""

    kind = "ellipsoid"
    _fields = _layout_names("ellipsoid")
    constraint_unit = ""

    def __init__(self, semi_axes: Any, center: Any = None):
        self.semi_axes = v.float_array("Ellipsoid.semi_axes", semi_axes, (None,))
        self.center = self._center(center)
        self._check_values()

    def constraints(self, T: Any) -> np.ndarray:
        T = self._points(T)
        return (np.sum(((T - self._center_vector(T.shape[-1])) / self.semi_axes) ** 2, axis=-1) - 1.0)[..., None]

    def bounding_radius(self) -> float | None:
        return float(np.linalg.norm(self._center_vector(1))) + float(self.semi_axes.max())

    def _surface(self, n: int, points: int, lines: int, extent: float) -> list[np.ndarray]:
        unit = [_unit_circle(points)] if n == 2 else _unit_sphere_wireframe(points, lines)
        return [self._center_vector(n) + self.semi_axes * p for p in unit]


class Ring(_Shape):
    """inner <= |T - c| <= outer: f1 = |T - c|^2 - outer^2, f2 = inner^2 - |T - c|^2."""

    kind = "ring"
    _fields = _layout_names("ring")

    def __init__(self, inner: float, outer: float, center: Any = None):
        self.inner = v.scalar("Ring.inner", inner)
        self.outer = v.scalar("Ring.outer", outer)
        self.center = self._center(center)
        self._check_values()

    def constraints(self, T: Any) -> np.ndarray:
        T = self._points(T)
        q = np.sum((T - self._center_vector(T.shape[-1])) ** 2, axis=-1)
        return np.stack([q - self.outer ** 2, self.inner ** 2 - q], axis=-1)

    def bounding_radius(self) -> float | None:
        return float(np.linalg.norm(self._center_vector(1))) + self.outer

    def _surface(self, n: int, points: int, lines: int, extent: float) -> list[np.ndarray]:
        unit = [_unit_circle(points)] if n == 2 else _unit_sphere_wireframe(points, lines)
        c = self._center_vector(n)
        return [c + self.outer * p for p in unit] + [c + self.inner * p for p in unit]


class Halfspace(_Shape):
    """f = normal . T - offset (the side normal points away from is inside)."""

    kind = "halfspace"
    _fields = _layout_names("halfspace")
    constraint_unit = "m"  # for a dimensionless normal

    def __init__(self, normal: Any, offset: float):
        self.normal = v.float_array("Halfspace.normal", normal, (None,))
        self.offset = v.scalar("Halfspace.offset", offset)
        self._check_values()

    def constraints(self, T: Any) -> np.ndarray:
        return (self._points(T) @ self.normal - self.offset)[..., None]

    def _surface(self, n: int, points: int, lines: int, extent: float) -> list[np.ndarray]:
        # The plane m . T = b: its point nearest the origin, foot = b m / |m|^2, plus spans of an
        # orthonormal basis of the plane, out to `extent` either way.
        scale = np.abs(self.normal).max()  # |m| without underflow for a tiny normal
        unit = (self.normal / scale) / np.linalg.norm(self.normal / scale)
        foot = unit * (self.offset / scale) / np.linalg.norm(self.normal / scale)
        w = np.linspace(-extent, extent, points)[:, None]
        if n == 2:
            return [foot + w * np.array([-unit[1], unit[0]])]
        a = np.cross(unit, [1.0, 0.0, 0.0] if abs(unit[0]) < 0.9 else [0.0, 1.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(unit, a)
        offsets = np.linspace(-extent, extent, lines)
        return [foot + o * a + w * b for o in offsets] + [foot + o * b + w * a for o in offsets]


SHAPES = {cls.kind: cls for cls in (Ball, Ellipsoid, Ring, Halfspace)}


def shape_from_dict(d: dict[str, Any]) -> _Shape:
    if not isinstance(d, dict):
        raise TypeError(f"shape: expected a dict with a 'kind', got {type(d).__name__}")
    d = dict(d)
    kind = d.pop("kind", None)
    if kind not in SHAPES:
        raise ValueError(f"shape kind: expected one of {', '.join(repr(k) for k in SHAPES)}, got {kind!r}")
    return SHAPES[kind](**d)


class Region:
    """The intersection of the shapes' constraints, carried by `motion`."""

    def __init__(self, shapes: Sequence[_Shape], motion: Motion | None = None):
        if isinstance(shapes, _Shape):
            shapes = [shapes]
        if isinstance(shapes, (str, bytes)) or not hasattr(shapes, "__iter__"):
            raise TypeError(f"Region.shapes: expected a shape or a sequence of shapes, got {type(shapes).__name__}")
        shapes = list(shapes)
        if not shapes:
            raise ValueError("Region.shapes: expected at least one shape, got none")
        for k, s in enumerate(shapes):
            if not isinstance(s, _Shape):
                raise TypeError(
                    f"Region.shapes[{k}]: expected Ball, Ellipsoid, Ring or Halfspace, got {type(s).__name__}"
                )
        if motion is not None and not isinstance(motion, Motion):
            raise TypeError(f"Region.motion: expected a Motion, got {type(motion).__name__}")
        self.shapes = shapes
        self.motion = motion if motion is not None else Motion()

    def dim(self) -> int | None:
        dims = {d for d in [s.dim() for s in self.shapes] + [self.motion.dim] if d is not None}
        if len(dims) > 1:
            raise ValueError(f"Region: expected shapes and motion of one dimension, got dimensions {sorted(dims)}")
        return dims.pop() if dims else None

    def resolved(self, n: int) -> Region:
        if self.motion.rotation is not None and n != 3:
            self.motion.resolved(n)  # refuses it, naming the rotation
        d = self.dim()
        if d is not None and d != n:
            raise ValueError(f"region: expected shapes and motion of dimension {n} (the agents'), got dimension {d}")
        return Region(self.shapes, self.motion.resolved(n))

    def to_dict(self) -> dict[str, Any]:
        return {"shapes": [s.to_dict() for s in self.shapes], "motion": self.motion.to_dict()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Region:
        return cls([shape_from_dict(s) for s in d["shapes"]], Motion.from_dict(d["motion"]))

    def __eq__(self, other: Any) -> bool:
        return isinstance(other, Region) and self.shapes == other.shapes and self.motion == other.motion

    def __repr__(self) -> str:
        return f"Region(shapes={self.shapes!r}, motion={self.motion!r})"


class Scenario:
    """A swarm of N robots in dimension n = 2 or 3, the moving region it tracks, and the controller's
    gains, the plant and the initial estimates. docs/theory.md states every equation (its sections
    are cited as §k); symbols are the paper's, i = 1..N the agent's 1-based number.

    Every gain, plant and estimate parameter is a float, shared by all agents, or an (N,) array, one
    value per agent; k_p, sensing_range and min_distance set the symmetric pair potential and are one
    number each. The defaults are the seed's values (the paper's Appendix C), defined once in
    `regiontrack._core.SCENARIO_DEFAULTS`.

    Units are SI: m, s, kg, N. ζ_i = α_i ξ_i + ρ_i is a velocity in T-space (m/s): the law makes
    T_i' = -ζ_i when s_i = 0. The paper writes its law in numbers, so ζ meets forces and energies (in
    τ_i and in V) through an implicit gain of 1 N·s/m, and a constraint value f enters ln cosh as a
    number. The units below are those that make every term consistent under that reading.

    Parameters
    ----------
    positions : array_like, shape (N, n)
        x_i(0), the initial positions. Unit: m.
    region : Region
        The region to track: base shapes in T-space, T = A(t)(x - x_o(t)), carried by the region's
        Motion (§2, §3). Unit: m (T-space lengths).
    velocities : array_like, shape (N, n), default None
        ẋ_i(0), the initial velocities; None is all zeros. Unit: m/s.
    potential : {'logcosh', 'quadratic'}, default 'logcosh'
        φ, the region potential: 'logcosh' φ(f) = ln cosh f, the paper's (B1), whose force is
        bounded; 'quadratic' φ(f) = f², the conventional (C1) (§4). Unit: none (a name).
    k_g : float or (N,) array_like, default 0.2
        k_g, gain of the region potential P_G = k_g Σ_l φ(f_l⁺), whose force ξ_i = k_g Σ_l φ'(f_l⁺) ∇f_l
        is a T-space velocity (§4); >= 0. Unit: 1/s for 'logcosh' with a Ball or Ring (f in m²,
        ∇f in m); in general m/s over the unit of φ'(f) ∇f.
    k_p : float, default 0.5
        k_p, gain of the pair potential U_Rij = k_p min(0, q - R²)² / (q - r²)², q = |T_i - T_j|²,
        whose force ρ_i adds to ζ_i (§5); >= 0. Unit: m²/s.
    sensing_range : float, default 1.0
        R, the sensing range in T-space: pairs closer than R repel each other (§5); > min_distance.
        Unit: m.
    min_distance : float, default 0.4
        r, the minimum distance in T-space: a pair at or inside r is a collision, which ends the run
        with CollisionError (§5); > 0. Unit: m.
    k_s : float or (N,) array_like, default 1.0
        k_s, feedback gain on the sliding variable s_i = ẋ_i - ẋ_ri in τ_i = -k_s s_i - ... (§7);
        >= 0. Unit: N·s/m.
    k_theta : float or (N,) array_like, default 0.1
        k_θ, adaptation gain of θ̂_i = [M̂_i, η̂_i]: θ̂_i' = -k_θ Y_iᵀ s_i (§8); 0 switches the
        adaptation off. Unit: kg·s²/m² on the mass estimate, kg/m² on the damping estimate (one number
        for both, as in the paper).
    k_beta : float or (N,) array_like, default 0.1
        k_β, adaptation gain of β̂_i, the estimate of the disturbance bound: β̂_i' = k_β |s_i| (§8);
        0 switches the adaptation off. Unit: N/m (β̂' in N/s per |s| in m/s).
    k_delta : float or (N,) array_like, default 0.5
        k_δ, decay rate of the robust term's smoothing δ_i: δ_i' = -k_δ (δ_i - δ_min) (§8); >= 0.
        Unit: 1/s.
    alpha : float or (N,) array_like, default 1.0
        α_i, weight of the region force in ζ_i = α_i ξ_i + ρ_i: how hard agent i is pulled into the
        region against its neighbours' repulsion (§7); >= 0. Unit: 1 (dimensionless).
    mass : float or (N,) array_like, default 1.0
        M_i, the robot's true mass in the plant M_i ẍ_i + η_i ẋ_i + τ_d,i = τ_i (§1); > 0. Unit: kg.
    damping : float or (N,) array_like, default 0.5
        η_i, the plant's true damping (§1); >= 0. Unit: N·s/m.
    mass_hat : float or (N,) array_like, default 0.5
        M̂_i(0), the initial estimate of the mass (§1, §8). Unit: kg.
    damping_hat : float or (N,) array_like, default 0.0
        η̂_i(0), the initial estimate of the damping (§1, §8). Unit: N·s/m.
    beta_hat : float or (N,) array_like, default 0.0
        β̂_i(0), the initial estimate of β_i = |a| √n, the bound on |τ_d,i| (§8); >= 0. Unit: N.
    delta : float or (N,) array_like, default 10.0
        δ_i(0), the initial smoothing of the robust term v_i = -β̂_i² s_i / (β̂_i |s_i| + δ_i) (§7);
        >= 0 (the theorem needs > 0). Unit: W (= N·m/s, as β̂_i |s_i|).
    disturbance_amplitude : float or (N,) array_like, default 0.1
        a, the amplitude of the disturbance τ_d,i = a sin(w i t) 1_n (§1). Unit: N.
    disturbance_frequency : float or (N,) array_like, default 1.0
        w, the disturbance's base frequency: agent i is disturbed at w i (§1). Unit: rad/s.
    sigma_theta : float or (N,) array_like, default 0.0
        σ_θ, leakage of θ̂_i towards θ̂_i(0): θ̂_i' = -k_θ (Y_iᵀ s_i + σ_θ (θ̂_i - θ̂_i(0))); 0 is the
        seed's law (§8, §10); >= 0. Unit: m²/(kg·s³) on the mass, m²/(kg·s) on the damping estimate,
        so that k_θ σ_θ is a rate in 1/s.
    sigma_beta : float or (N,) array_like, default 0.0
        σ_β, leakage of β̂_i: β̂_i' = k_β (|s_i| - σ_β β̂_i); 0 is the seed's law (§8, §10); >= 0.
        Unit: m/(N·s), so that k_β σ_β is a rate in 1/s.
    delta_min : float or (N,) array_like, default 0.0
        δ_min, the floor δ_i decays to instead of 0; 0 is the seed's law (§8, §10); >= 0. Unit: W.

    The robustness modifications σ_θ, σ_β and δ_min act together (§10): with all three > 0, V is
    ultimately bounded instead of non-increasing, which stops the estimates' drift on long runs;
    `regiontrack.scenarios.LONG_HORIZON` sets them.
    Bad input raises ValueError or TypeError naming the parameter.
    """

    # The validated arguments: arrays are float64, per-agent ones (N,) (a read-only broadcast view when
    # one number is shared by every agent); the pair parameters are one float each.
    positions: npt.NDArray[np.float64]
    velocities: npt.NDArray[np.float64]
    region: Region
    potential: str
    k_p: float
    sensing_range: float
    min_distance: float
    k_g: npt.NDArray[np.float64]
    k_s: npt.NDArray[np.float64]
    k_theta: npt.NDArray[np.float64]
    k_beta: npt.NDArray[np.float64]
    k_delta: npt.NDArray[np.float64]
    alpha: npt.NDArray[np.float64]
    sigma_theta: npt.NDArray[np.float64]
    sigma_beta: npt.NDArray[np.float64]
    delta_min: npt.NDArray[np.float64]
    mass: npt.NDArray[np.float64]
    damping: npt.NDArray[np.float64]
    disturbance_amplitude: npt.NDArray[np.float64]
    disturbance_frequency: npt.NDArray[np.float64]
    mass_hat: npt.NDArray[np.float64]
    damping_hat: npt.NDArray[np.float64]
    beta_hat: npt.NDArray[np.float64]
    delta: npt.NDArray[np.float64]

    def __init__(
        self,
        positions: npt.ArrayLike,
        region: Region,
        velocities: npt.ArrayLike | None = None,
        potential: str = DEFAULTS["potential"],
        k_g: float | npt.ArrayLike = DEFAULTS["k_g"],
        k_p: float | npt.ArrayLike = DEFAULTS["k_p"],
        sensing_range: float | npt.ArrayLike = DEFAULTS["sensing_range"],
        min_distance: float | npt.ArrayLike = DEFAULTS["min_distance"],
        k_s: float | npt.ArrayLike = DEFAULTS["k_s"],
        k_theta: float | npt.ArrayLike = DEFAULTS["k_theta"],
        k_beta: float | npt.ArrayLike = DEFAULTS["k_beta"],
        k_delta: float | npt.ArrayLike = DEFAULTS["k_delta"],
        alpha: float | npt.ArrayLike = DEFAULTS["alpha"],
        mass: float | npt.ArrayLike = DEFAULTS["mass"],
        damping: float | npt.ArrayLike = DEFAULTS["damping"],
        mass_hat: float | npt.ArrayLike = DEFAULTS["mass_hat"],
        damping_hat: float | npt.ArrayLike = DEFAULTS["damping_hat"],
        beta_hat: float | npt.ArrayLike = DEFAULTS["beta_hat"],
        delta: float | npt.ArrayLike = DEFAULTS["delta"],
        disturbance_amplitude: float | npt.ArrayLike = DEFAULTS["disturbance_amplitude"],
        disturbance_frequency: float | npt.ArrayLike = DEFAULTS["disturbance_frequency"],
        sigma_theta: float | npt.ArrayLike = DEFAULTS["sigma_theta"],
        sigma_beta: float | npt.ArrayLike = DEFAULTS["sigma_beta"],
        delta_min: float | npt.ArrayLike = DEFAULTS["delta_min"],
    ):
        positions = v.float_array("positions", positions, (None, None))
        n_agents, dim = positions.shape
        if n_agents < 1:
            raise ValueError("positions: expected at least one agent (shape (N, n) with N >= 1), got N = 0")
        if dim not in (2, 3):
            raise ValueError(f"positions: expected shape (N, 2) or (N, 3), got {positions.shape}")
        if not isinstance(region, Region):
            raise TypeError(f"region: expected a Region, got {type(region).__name__}")
        self.positions = positions
        self.velocities = (np.zeros_like(positions) if velocities is None
                           else v.float_array("velocities", velocities, (n_agents, dim)))
        self.region = region.resolved(dim)
        self.potential = v.choice("potential", potential, POTENTIALS)
        self.k_p = v.uniform("k_p", k_p, n_agents)
        self.sensing_range = v.uniform("sensing_range", sensing_range, n_agents)
        self.min_distance = v.uniform("min_distance", min_distance, n_agents)

        given = dict(k_g=k_g, k_s=k_s, k_theta=k_theta, k_beta=k_beta, k_delta=k_delta, alpha=alpha, mass=mass,
                     damping=damping, mass_hat=mass_hat, damping_hat=damping_hat, beta_hat=beta_hat, delta=delta,
                     disturbance_amplitude=disturbance_amplitude, disturbance_frequency=disturbance_frequency,
                     sigma_theta=sigma_theta, sigma_beta=sigma_beta, delta_min=delta_min)
        for name, _minimum, _strict in AGENT_PARAMETERS:
            setattr(self, name, v.per_agent(name, given[name], n_agents))
        # Python checked types and shapes; the value rules are the core's (one owner).
        estimates = self.core_values(("beta_hat", "delta"))
        _core.check_values(self.core_values(_core.AGENT_PARAM_NAMES), self.k_p, self.sensing_range,
                           self.min_distance, estimates["beta_hat"], estimates["delta"], n_agents)

    def core_values(self, names: Sequence[str]) -> dict[str, float | npt.NDArray[np.float64]]:
        """The per-agent arguments `names` as the compiled core takes them: one number for a value every
        agent shares (a read-only broadcast view, stride 0), else a C-contiguous (N,) array."""
        return {name: (float(a[0]) if a.strides == (0,) else np.ascontiguousarray(a))
                for name in names for a in [getattr(self, name)]}

    @property
    def n_agents(self) -> int:
        return self.positions.shape[0]

    @property
    def dim(self) -> int:
        return self.positions.shape[1]

    def replace(self, **changes: Any) -> Scenario:
        """A copy with some arguments changed, e.g. `sc.replace(k_s=0.1)`."""
        args = self.arguments()
        unknown = set(changes) - set(args)
        if unknown:
            raise TypeError(f"replace: unknown argument(s) {sorted(unknown)}")
        args.update(changes)
        return Scenario(**args)

    def arguments(self) -> dict[str, Any]:
        """The constructor arguments that rebuild this scenario."""
        out: dict[str, Any] = dict(positions=self.positions, region=self.region, velocities=self.velocities,
                                   potential=self.potential, k_p=self.k_p, sensing_range=self.sensing_range,
                                   min_distance=self.min_distance)
        out.update({name: getattr(self, name) for name, *_ in AGENT_PARAMETERS})
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (lists and floats)."""
        out = {k: (val.tolist() if isinstance(val, np.ndarray) else val) for k, val in self.arguments().items()}
        out["region"] = self.region.to_dict()
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Scenario:
        d = dict(d)
        d["region"] = Region.from_dict(d["region"])
        return cls(**d)

    def __eq__(self, other: Any) -> bool:
        if not isinstance(other, Scenario):
            return NotImplemented
        a, b = self.arguments(), other.arguments()
        return all(np.array_equal(a[k], b[k]) if isinstance(a[k], np.ndarray) else a[k] == b[k] for k in a)

    def __repr__(self) -> str:
        return f"Scenario(N={self.n_agents}, dim={self.dim}, potential={self.potential!r}, region={self.region!r})"
