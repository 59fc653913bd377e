"""Base shapes in T-space (`Ball`, `Ellipsoid`, `Ring`, `Halfspace`: constraints f_l(T) <= 0 and
their outlines) and the `Region`, their intersection carried by a `Motion`."""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from . import _core
from . import _validate as v
from ._motion import Motion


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


SHAPES: dict[str, type[_Shape]] = {cls.kind: cls for cls in (Ball, Ellipsoid, Ring, Halfspace)}


#: The keys of each shape kind that hold one number per dimension (the others hold one number).
_VECTOR_KEYS = {name for layout in _core.SHAPE_LAYOUTS.values() for name, width in layout if width == 0}


def shape_from_dict(d: dict[str, Any], place: v.Place | None = None, *, dim: int | None = None) -> _Shape:
    """The shape of `to_dict`'s form {"kind": ..., parameters}, checked strictly (a DocumentError, a
    ValueError, naming `place` and the key); a vector has `dim` numbers when it is given."""
    place = v.Place("shape") if place is None else place
    kind = d.get("kind") if isinstance(d, dict) else None
    if not isinstance(kind, str) or kind not in SHAPES:
        if not isinstance(d, dict):
            raise place.error(f"expected a table with a 'kind', got {v.describe(d)}")
        raise (place / "kind").error(f"expected one of {sorted(SHAPES)}, got {v.describe(kind)}")
    cls = SHAPES[kind]
    v.table(place, d, ("kind", *cls._fields))
    args: dict[str, Any] = {}
    for key, value in d.items():
        if key in _VECTOR_KEYS:  # None: the default (a centre at the origin), as to_dict writes it
            args[key] = None if value is None else v.number_list(place / key, value, length=dim)
        elif key != "kind":
            args[key] = v.number(place / key, value)
    try:
        return cls(**args)
    except (TypeError, ValueError) as exc:
        raise place.wrap(exc) from None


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
    def from_dict(cls, d: dict[str, Any], place: v.Place | None = None, *, dim: int | None = None) -> Region:
        """The region of `to_dict`'s form {"shapes": [...], "motion": {...}}, checked strictly (a
        DocumentError, a ValueError, naming `place` and the key): at least one shape; the motion is
        optional (at rest); vectors have `dim` numbers when it is given."""
        place = v.Place("region") if place is None else place
        d = v.table(place, d, ("shapes", "motion"), required=("shapes",))
        shapes = d["shapes"]
        if not isinstance(shapes, list) or not shapes:
            raise (place / "shapes").error(f"expected a list of at least one shape, got {v.describe(shapes)}")
        motion = d.get("motion")
        try:
            return cls([shape_from_dict(s, place / "shapes" / k, dim=dim) for k, s in enumerate(shapes)],
                       Motion.from_dict({} if motion is None else motion, place / "motion", dim=dim))
        except v.DocumentError:
            raise
        except (TypeError, ValueError) as exc:
            raise place.wrap(exc) from None

    def __eq__(self, other: Any) -> bool:
        return isinstance(other, Region) and self.shapes == other.shapes and self.motion == other.motion

    def __repr__(self) -> str:
        return f"Region(shapes={self.shapes!r}, motion={self.motion!r})"


# The region's outline, in T-space and in the world at time t (what plot and viewer draw).

def region_outline(region, n: int, points: int = 361, lines: int = 9) -> list[np.ndarray]:
    """The outline of `region` (the intersection of its shapes) in T-space: each shape's `outline`
    clipped by the other shapes (NaN where a line leaves the intersection). A half-space's line
    spans 1.1 times the bounded shapes' largest `bounding_radius` (10 when there is none)."""
    shapes = list(region.shapes)
    radii = [r for r in (s.bounding_radius() for s in shapes) if r is not None]
    extent = 1.1 * max(radii) if radii else 10.0
    return [T for k, shape in enumerate(shapes)
            for T in shape.outline(n, points, extent, lines, clip=shapes[:k] + shapes[k + 1:])]


def boundary(region, t: float, n: int | None = None, points: int = 361, lines: int = 9) -> list[np.ndarray]:
    """The boundary of `region` (an intersection of shapes) at time t, in world coordinates: a list
    of polylines (m, n); points outside another shape's constraint are NaN (the line breaks there).
    2-D: closed curves (and half-space segments) of `points` points; 3-D: a wireframe of `lines`
    meridians and lines - 2 parallels of max(points // 5, 25) points each. Each point T of the
    T-space outline maps to x = x_o(t) + A(t)^-1 T, (A, x_o) = `Motion.frame(t)`."""
    n = n or region.dim() or 2
    region = region.resolved(n)
    A, x_o = region.motion.frame(t)
    A_inv = np.linalg.inv(A)
    m = points if n == 2 else max(points // 5, 25)
    return [x_o + T @ A_inv.T for T in region_outline(region, n, m, lines)]


# The crescent lives in its own module, which reads this one's helpers: registered once both exist.
from ._crescent import Crescent  # noqa: E402

SHAPES["crescent"] = Crescent
