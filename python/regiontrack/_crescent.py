"""The crescent base shape: a ball less an off-centre ball (Cheah, Hou and Slotine 2009). Its two
constraints are the core's (rust/src/shapes.rs, kind "crescent")."""
from __future__ import annotations

from typing import Any

import numpy as np

from . import _validate as v
from ._shapes import _layout_names, _Shape, _unit_circle, _unit_sphere_wireframe


class Crescent(_Shape):
    """|T - c| <= radius and |T - c_h| >= hole_radius: f1 = |T - c|^2 - radius^2,
    f2 = hole_radius^2 - |T - c_h|^2. The hole must leave part of the ball."""

    kind = "crescent"
    _fields = _layout_names("crescent")

    def __init__(self, radius: float, center: Any = None, hole_radius: float = 0.0, hole_center: Any = None):
        self.radius = v.scalar("Crescent.radius", radius)
        self.center = self._center(center)
        self.hole_radius = v.scalar("Crescent.hole_radius", hole_radius)
        self.hole_center = None if hole_center is None else v.float_array("Crescent.hole_center", hole_center, (None,))
        self._check_values()

    def _hole_vector(self, n: int) -> np.ndarray:
        return np.zeros(n) if self.hole_center is None else self.hole_center

    def constraints(self, T: Any) -> np.ndarray:
        T = self._points(T)
        n = T.shape[-1]
        q = np.sum((T - self._center_vector(n)) ** 2, axis=-1)
        hole = np.sum((T - self._hole_vector(n)) ** 2, axis=-1)
        return np.stack([q - self.radius ** 2, self.hole_radius ** 2 - hole], axis=-1)

    def bounding_radius(self) -> float | None:
        return float(np.linalg.norm(self._center_vector(1))) + self.radius

    def _surface(self, n: int, points: int, lines: int, extent: float) -> list[np.ndarray]:
        unit = [_unit_circle(points)] if n == 2 else _unit_sphere_wireframe(points, lines)
        outer = [self._center_vector(n) + self.radius * p for p in unit]
        hole = [self._hole_vector(n) + self.hole_radius * p for p in unit]
        # Each circle only where the other constraint holds: the crescent's boundary.
        for curves, other in ((outer, 1), (hole, 0)):
            for T in curves:
                T[self.constraints(T)[:, other] > 1e-9 * max(self.radius, 1.0) ** 2] = np.nan
        return outer + hole
