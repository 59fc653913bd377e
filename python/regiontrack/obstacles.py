"""Static obstacles in the world frame, on parry's shapes in the Rust core (docs/obstacles.md).

    import regiontrack.obstacles as ob
    post = ob.Capsule([0.0, 0.0], [0.0, 2.0], 0.1)
    post.distance([[1.0, 1.0], [0.0, 3.0]])        # array([0.9, 0.9]): 0 inside
    post.outline()                                 # polylines (points, n) for a figure

- `Sphere(radius, center)`: a disc in 2-D.
- `Box(half_extents, center, angle=0.0)`: in 2-D rotated by `angle` (radians, counter-clockwise); in
  3-D axis-aligned (`angle` must be 0).
- `Capsule(a, b, radius)`: the points within `radius` of the segment [a, b] (walls, posts).
- `ConvexPolygon(vertices)` (2-D): a strictly convex polygon, its vertices in order (either way round).
- `ConvexHull(points)` (3-D): the convex hull of points not all in one plane.

`potential_terms(obstacles, points, k_o, obstacle_range, clearance)` evaluates the obstacle potential
U_O = k_o min(0, d^2 - R_o^2)^2 / (d^2 - r_o^2)^2 (d the distance to an obstacle, R_o = obstacle_range,
r_o = clearance < R_o), summed over the obstacles, with its gradient and Hessian at each point.

Python checks types and shapes; the values (a positive radius, a convex polygon, a hull not in one
plane, a clearance below the range) are the core's rules, and a bad one is a ValueError naming it.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from . import _core
from . import _validate as v

__all__ = ["Box", "Capsule", "ConvexHull", "ConvexPolygon", "Obstacle", "Sphere", "from_dict", "potential_terms"]


def _circle(points: int) -> np.ndarray:
    """(points, 2) on the unit circle, closed (the first point repeated last)."""
    u = np.linspace(0.0, 2.0 * np.pi, points)
    circle = np.stack([np.cos(u), np.sin(u)], axis=1)
    circle[-1] = circle[0]
    return circle


def _frame(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors orthogonal to the unit vector `axis` and to each other."""
    a = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    return a, np.cross(axis, a)


class Obstacle:
    """A static obstacle: its distance from points, its outline, and its dictionary form."""

    kind = ""
    _fields: Sequence[str] = ()

    def _spec(self) -> tuple[str, list[float], np.ndarray]:
        """(kind, fixed parameters in the core's layout, points) as the core reads an obstacle."""
        flat: list[float] = []
        for name, width in _core.OBSTACLE_LAYOUTS[self.kind]:
            value = getattr(self, name)
            flat.extend([float(value)] if width == 1 else [float(x) for x in value])
        return self.kind, flat, np.zeros((0, self.dim()))

    def dim(self) -> int:
        """The obstacle's dimension, 2 or 3."""
        raise NotImplementedError

    def _check(self) -> None:
        sizes = {np.size(getattr(self, f)) for f in self._fields if np.ndim(getattr(self, f)) == 1}
        if len(sizes) > 1:
            raise ValueError(f"{type(self).__name__}: expected its vectors to have one length, got {sorted(sizes)}")
        if self.dim() not in (2, 3):
            raise ValueError(f"{type(self).__name__}: expected 2-D or 3-D vectors, got {self.dim()}-D")
        kind, parameters, points = self._spec()
        self._vertices, self._faces = _core.obstacle_geometry(kind, parameters, points, self.dim())

    def distance(self, points: Any) -> np.ndarray:
        """The distance d from each point (..., n) to the obstacle, 0 inside or on it: an array (...)."""
        name = f"{type(self).__name__}.distance: points"
        try:
            nd = np.ndim(points)
        except (ValueError, TypeError, OverflowError) as exc:
            raise ValueError(f"{name}: expected an array of points (..., n), got a ragged or invalid sequence") from exc
        x = v.float_array(name, points, (None,) * max(nd - 1, 0) + (self.dim(),))
        kind, parameters, vertices = self._spec()
        flat = _core.obstacle_distances(kind, parameters, vertices, x.reshape(-1, self.dim()))
        return flat.reshape(x.shape[:-1])

    def outline(self, points: int = 73, lines: int = 7) -> list[np.ndarray]:
        """The obstacle's boundary as polylines (k, n) for figures: closed curves in 2-D; in 3-D a
        wireframe (a sphere's or a capsule's `lines` meridians and parallels, a box's or a hull's
        edges)."""
        points = v.count(f"{type(self).__name__}.outline: points", points, minimum=3)
        lines = v.count(f"{type(self).__name__}.outline: lines", lines, minimum=3)
        return self._outline(points, lines)

    def _outline(self, points: int, lines: int) -> list[np.ndarray]:
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kind": self.kind}
        for f in self._fields:
            value = getattr(self, f)
            out[f] = value.tolist() if isinstance(value, np.ndarray) else value
        return out

    def __eq__(self, other: Any) -> bool:
        return type(self) is type(other) and all(
            np.array_equal(getattr(self, f), getattr(other, f)) for f in self._fields)

    def __repr__(self) -> str:
        def text(value: Any) -> str:
            return repr(value.tolist() if isinstance(value, np.ndarray) else value)

        return f"{type(self).__name__}({', '.join(f'{f}={text(getattr(self, f))}' for f in self._fields)})"


class Sphere(Obstacle):
    """The points within `radius` of `center` (a disc in 2-D)."""

    kind = "sphere"
    _fields = ("radius", "center")

    def __init__(self, radius: float, center: Any):
        self.radius = v.scalar("Sphere.radius", radius)
        self.center = v.float_array("Sphere.center", center, (None,))
        self._check()

    def dim(self) -> int:
        return int(self.center.size)

    def _outline(self, points: int, lines: int) -> list[np.ndarray]:
        if self.dim() == 2:
            return [self.center + self.radius * _circle(points)]
        return _sphere_wireframe(self.center, self.radius, points, lines)


def _sphere_wireframe(center: np.ndarray, radius: float, points: int, lines: int) -> list[np.ndarray]:
    """Meridians and parallels of the sphere |x - center| = radius."""
    w = np.linspace(0.0, 2.0 * np.pi, points)
    w[-1] = 0.0
    out = [np.stack([np.cos(lon) * np.sin(w), np.sin(lon) * np.sin(w), np.cos(w)], axis=1)
           for lon in np.linspace(0.0, np.pi, lines, endpoint=False)]
    out += [np.stack([np.cos(lat) * np.cos(w), np.cos(lat) * np.sin(w), np.full(points, np.sin(lat))], axis=1)
            for lat in np.linspace(-np.pi / 2, np.pi / 2, lines)[1:-1]]
    return [center + radius * p for p in out]


class Box(Obstacle):
    """|R(angle)^T (x - center)|_k <= half_extents_k: rotated by `angle` in 2-D, axis-aligned in 3-D."""

    kind = "box"
    _fields = ("half_extents", "center", "angle")

    def __init__(self, half_extents: Any, center: Any, angle: float = 0.0):
        self.half_extents = v.float_array("Box.half_extents", half_extents, (None,))
        self.center = v.float_array("Box.center", center, (None,))
        self.angle = v.scalar("Box.angle", angle)
        self._check()

    def dim(self) -> int:
        return int(self.center.size)

    def _corners(self) -> np.ndarray:
        """The corners (2^n, n), corner k at the signs of k's bits."""
        n = self.dim()
        signs = np.array([[1.0 if (k >> j) & 1 else -1.0 for j in range(n)] for k in range(2 ** n)])
        local = signs * self.half_extents
        if n == 2:
            c, s = np.cos(self.angle), np.sin(self.angle)
            local = local @ np.array([[c, s], [-s, c]])
        return self.center + local

    def _outline(self, points: int, lines: int) -> list[np.ndarray]:
        corners = self._corners()
        if self.dim() == 2:
            return [corners[[0, 1, 3, 2, 0]]]
        # The 12 edges: corners differing in one bit.
        return [corners[[k, k | 1 << j]] for k in range(8) for j in range(3) if not k >> j & 1]


class Capsule(Obstacle):
    """The points within `radius` of the segment [a, b]."""

    kind = "capsule"
    _fields = ("a", "b", "radius")

    def __init__(self, a: Any, b: Any, radius: float):
        self.a = v.float_array("Capsule.a", a, (None,))
        self.b = v.float_array("Capsule.b", b, (None,))
        self.radius = v.scalar("Capsule.radius", radius)
        self._check()

    def dim(self) -> int:
        return int(self.a.size)

    def _outline(self, points: int, lines: int) -> list[np.ndarray]:
        axis = self.b - self.a
        length = float(np.linalg.norm(axis))
        if self.dim() == 2:
            # Two half-circles joined by the two sides, one closed curve.
            start = np.arctan2(axis[1], axis[0]) if length > 0 else 0.0
            half = max(points // 2, 2)
            u = start + np.linspace(-np.pi / 2, np.pi / 2, half)
            cap_b = self.b + self.radius * np.stack([np.cos(u), np.sin(u)], axis=1)
            cap_a = self.a + self.radius * np.stack([np.cos(u + np.pi), np.sin(u + np.pi)], axis=1)
            return [np.concatenate([cap_b, cap_a, cap_b[:1]])]
        unit = axis / length if length > 0 else np.array([0.0, 0.0, 1.0])
        e1, e2 = _frame(unit)
        w = np.linspace(0.0, 2.0 * np.pi, points)
        w[-1] = 0.0
        ring = np.cos(w)[:, None] * e1 + np.sin(w)[:, None] * e2
        out = [self.a + self.radius * ring, self.b + self.radius * ring]
        for phi in np.linspace(0.0, np.pi, lines, endpoint=False):
            side = np.cos(phi) * e1 + np.sin(phi) * e2
            u = np.linspace(0.0, np.pi, max(points // 2, 2))
            around_b = self.b + self.radius * (np.cos(u)[:, None] * side + np.sin(u)[:, None] * unit)
            around_a = self.a + self.radius * (-np.cos(u)[:, None] * side - np.sin(u)[:, None] * unit)
            out.append(np.concatenate([around_b, around_a, around_b[:1]]))
        return out


class ConvexPolygon(Obstacle):
    """A strictly convex polygon (2-D), its vertices (k, 2) in order, either way round."""

    kind = "convex_polygon"
    _fields = ("vertices",)

    def __init__(self, vertices: Any):
        self.vertices = v.float_array("ConvexPolygon.vertices", vertices, (None, 2))
        self._check()

    def dim(self) -> int:
        return 2

    def _spec(self) -> tuple[str, list[float], np.ndarray]:
        return self.kind, [], self.vertices

    def _outline(self, points: int, lines: int) -> list[np.ndarray]:
        return [np.concatenate([self._vertices, self._vertices[:1]])]


class ConvexHull(Obstacle):
    """The convex hull of points (k, 3) not all in one plane (3-D)."""

    kind = "convex_hull"
    _fields = ("points",)

    def __init__(self, points: Any):
        self.points = v.float_array("ConvexHull.points", points, (None, 3))
        self._check()

    def dim(self) -> int:
        return 3

    def _spec(self) -> tuple[str, list[float], np.ndarray]:
        return self.kind, [], self.points

    @property
    def vertices(self) -> np.ndarray:
        """The hull's vertices (k, 3), a subset of `points`."""
        return self._vertices.copy()

    @property
    def faces(self) -> list[list[int]]:
        """The hull's faces, each a list of indices into `vertices` in order around it."""
        return [list(f) for f in self._faces]

    def _outline(self, points: int, lines: int) -> list[np.ndarray]:
        return [self._vertices[list(f) + [f[0]]] for f in self._faces]


OBSTACLES: dict[str, type[Obstacle]] = {cls.kind: cls for cls in (Sphere, Box, Capsule, ConvexPolygon, ConvexHull)}


def from_dict(d: dict[str, Any]) -> Obstacle:
    """An obstacle from its `to_dict()` form: {"kind": ..., and its constructor's arguments}."""
    if not isinstance(d, dict) or d.get("kind") not in OBSTACLES:
        raise ValueError(f"obstacle: expected a dict with 'kind' one of {sorted(OBSTACLES)}, got {d!r}")
    cls = OBSTACLES[d["kind"]]
    extra = set(d) - set(cls._fields) - {"kind"}
    if extra:
        raise ValueError(f"obstacle {d['kind']!r}: unknown keys {sorted(extra)}")
    return cls(**{k: val for k, val in d.items() if k != "kind"})


def potential_terms(obstacles: Sequence[Obstacle], points: Any, k_o: float, obstacle_range: float,
                    clearance: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The obstacle potential at each point x (m, n): (U (m,), dU/dx (m, n), d^2U/dx^2 (m, n, n)),
    with U = sum over the obstacles o of U_O = k_o min(0, d_o^2 - R_o^2)^2 / (d_o^2 - r_o^2)^2,
    d_o the distance from x to o, R_o = obstacle_range and r_o = clearance (0 <= r_o < R_o). The
    gradient and Hessian come from parry's projection onto each obstacle's nearest feature (face,
    edge or vertex; docs/obstacles.md). A point at or inside the clearance of an obstacle is a
    CollisionError naming the point and the obstacle."""
    if isinstance(obstacles, Obstacle) or not all(isinstance(o, Obstacle) for o in obstacles):
        raise TypeError("potential_terms: obstacles: expected a sequence of regiontrack.obstacles shapes")
    dims = sorted({o.dim() for o in obstacles})
    if len(dims) > 1:
        raise ValueError(f"potential_terms: obstacles: expected one dimension, got {dims}")
    n = dims[0] if dims else None
    x = v.float_array("potential_terms: points", points, (None, n))
    k_o = v.scalar("potential_terms: k_o", k_o)
    obstacle_range = v.scalar("potential_terms: obstacle_range", obstacle_range)
    clearance = v.scalar("potential_terms: clearance", clearance)
    u, gradient, hessian = _core.obstacle_terms([o._spec() for o in obstacles], x, k_o, obstacle_range, clearance)
    return u, gradient, hessian
