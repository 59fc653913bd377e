"""The robots' plants: the Euler-Lagrange robots of the seed's eq. (1),

    M(x) x'' + C(x, x') x' + D(x, x') x' + g(x) + tau_d = tau,
    Y(x, x', xr', xr'') theta = M(x) xr'' + C(x, x') xr' + D(x, x') xr' + g(x),

that the controller tau = -k_s s - A^T zeta + Y theta_hat + v, theta_hat' = -k_theta Y^T s drives
(docs/theory.md section 19). theta is laid out [mass (1 or n), damping (1 or n), drag (0, 1 or n)];
`Plant.parameter_names(dim)` names its parameters ("mass", "damping", "drag", or per axis "mass_x",
"mass_y", ...), the names `theta_hat`'s columns have everywhere (`Simulation.state()`, `Result`,
the live controllers). The compiled core owns the equations and the checks; these classes describe a
plant and serialise it.

- `MassDamper()`: Appendix C's M x'' + eta x' (the default, bitwise the seed's results);
  `per_axis=True` estimates M = diag(m_k) and D = diag(eta_k) per axis, `drag=True` adds the
  quadratic drag c |x'| x' (c estimated; per axis diag(c)), `gravity` = a adds g = -M a (for example
  (0, 0, -9.81) for aerial robots), which the law compensates through the mass estimate.
- `Terrain(hills, gravity=9.81)`: 2-D ground robots on z = h(x), h = sum_k a_k exp(-|x - c_k|^2 /
  (2 w_k^2)), with M(x) = m (I + grad h grad h^T), C = m grad h (H_h x')^T, D = eta I and
  g(x) = m a0 grad h; theta = [m, eta].
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from . import _core
from . import _validate as v

__all__ = ["Hill", "MassDamper", "Plant", "Terrain", "plant_from_dict"]

#: The parameter groups of theta, in its order.
GROUPS = ("mass", "damping", "drag")


class Plant:
    """The plant of every robot of a scenario (one per scenario). Subclasses: `MassDamper`, `Terrain`."""

    kind: str = ""
    per_axis: bool = False
    drag: bool = False

    def core_spec(self) -> tuple[str, bool, bool, list[float] | None, list[tuple[float, float, float, float]]] | None:
        """The plant as the compiled core takes it (`_core.Core(plant=...)`)."""
        raise NotImplementedError

    def parameter_names(self, dim: int) -> tuple[str, ...]:
        """The names of theta's p parameters in dimension `dim`, in its layout (ValueError naming the
        argument for a plant that does not exist there, e.g. hills in 3-D or gravity of another length)."""
        return tuple(_core.plant_parameters(self.core_spec(), dim))

    def layout(self, dim: int) -> dict[str, int]:
        """How many parameters each group holds: {"mass": 1 or n, "damping": 1 or n, "drag": 0, 1 or n}."""
        k = dim if self.per_axis else 1
        return {"mass": k, "damping": k, "drag": k if self.drag else 0}

    def columns(self, group: str, dim: int) -> list[int]:
        """theta's columns of one group ("mass", "damping" or "drag")."""
        layout = self.layout(dim)
        start = sum(layout[g] for g in GROUPS[: GROUPS.index(group)])
        return list(range(start, start + layout[group]))

    def is_seed(self) -> bool:
        """Whether this is Appendix C's plant M x'' + eta x' (the default)."""
        return self.core_spec() is None

    def to_dict(self) -> dict[str, Any]:
        raise NotImplementedError

    def __eq__(self, other: Any) -> bool:
        return isinstance(other, Plant) and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(repr(self.to_dict()))


def _flag(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name}: expected True or False, got {v.describe(value)}")
    return bool(value)


class MassDamper(Plant):
    """M x'' + D(x') x' + g = tau - tau_d with M = diag(m), D(x') = diag(eta + c |x'|), g = -M a.

    Parameters
    ----------
    per_axis : bool, default False
        One mass and damping (and drag) per axis, each estimated: theta = [m_1..m_n, eta_1..eta_n
        (, c_1..c_n)], named mass_x, mass_y(, mass_z), damping_x, ...
    drag : bool, default False
        The quadratic drag force c |x'| x' (N), c estimated (unit kg/m).
    gravity : None or sequence of n floats, default None
        a, the gravitational acceleration on every robot (m/s^2), e.g. (0, 0, -9.81); its length must
        be the scenario's dimension. The law compensates it through the mass estimate: the mass
        column of Y is xr'' - a.
    """

    kind = "mass_damper"

    def __init__(self, per_axis: bool = False, drag: bool = False, gravity: Sequence[float] | None = None):
        self.per_axis = _flag("per_axis", per_axis)
        self.drag = _flag("drag", drag)
        if gravity is None:
            self.gravity: tuple[float, ...] | None = None
        else:
            g = v.float_array("gravity", gravity, (None,))
            if len(g) not in (2, 3):
                raise ValueError(f"gravity: expected None or 2 or 3 components (the dimension), got {len(g)}")
            self.gravity = tuple(float(x) for x in g)

    def core_spec(self):
        if not (self.per_axis or self.drag or self.gravity is not None):
            return None
        return ("mass_damper", self.per_axis, self.drag,
                None if self.gravity is None else list(self.gravity), [])

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "per_axis": self.per_axis, "drag": self.drag,
                "gravity": None if self.gravity is None else list(self.gravity)}

    def __repr__(self) -> str:
        return f"MassDamper(per_axis={self.per_axis}, drag={self.drag}, gravity={self.gravity})"


#: One hill of a Terrain: (height a, (centre x, centre y), width w).
Hill = tuple[float, tuple[float, float], float]


class Terrain(Plant):
    """2-D ground robots on the terrain z = h(x) = sum_k a_k exp(-|x - c_k|^2 / (2 w_k^2)).

    M(x) = m (I + grad h grad h^T), C(x, x') = m grad h (H_h x')^T, D = eta I, g(x) = m a0 grad h,
    theta = [m, eta]: the robot's horizontal motion as a point mass on the surface (docs/theory.md
    section 19).

    Parameters
    ----------
    hills : sequence of (a, (cx, cy), w)
        Each hill's height a (m, negative for a hollow), centre (m) and width w > 0 (m).
    gravity : float, default 9.81
        a0, the gravitational acceleration along -z (m/s^2).
    """

    kind = "terrain"

    def __init__(self, hills: Sequence[Any], gravity: float = 9.81):
        if isinstance(hills, (str, bytes)) or not isinstance(hills, Sequence):
            raise TypeError(f"hills: expected a sequence of (a, (cx, cy), w), got {v.describe(hills)}")
        out: list[Hill] = []
        for k, hill in enumerate(hills):
            if not isinstance(hill, Sequence) or isinstance(hill, (str, bytes)) or len(hill) != 3:
                raise TypeError(f"hills[{k}]: expected (a, (cx, cy), w), got {v.describe(hill)}")
            a = v.scalar(f"hills[{k}] height", hill[0])
            c = v.float_array(f"hills[{k}] centre", hill[1], (2,))
            w = v.scalar(f"hills[{k}] width", hill[2], minimum=0.0, strict=True)
            out.append((a, (float(c[0]), float(c[1])), w))
        self.hills = out
        self.gravity_constant = v.scalar("gravity", gravity)

    def core_spec(self):
        return ("terrain", False, False, [self.gravity_constant],
                [(a, c[0], c[1], w) for a, c, w in self.hills])

    def height(self, x: Any) -> np.ndarray:
        """h(x) at points x (..., 2)."""
        x = np.asarray(x, float)
        h = np.zeros(x.shape[:-1])
        for a, c, w in self.hills:
            h += a * np.exp(-np.sum((x - np.asarray(c)) ** 2, axis=-1) / (2 * w * w))
        return h

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "hills": [[a, list(c), w] for a, c, w in self.hills],
                "gravity": self.gravity_constant}

    def __repr__(self) -> str:
        return f"Terrain(hills={self.hills}, gravity={self.gravity_constant})"


def plant_from_dict(d: Any, place: v.Place | None = None) -> Plant:
    """The plant of `Plant.to_dict`'s form (also a TOML [scenario.plant] table), checked strictly:
    kind "mass_damper" (per_axis, drag, gravity) or "terrain" (hills, gravity)."""
    place = v.Place("plant") if place is None else place
    d = v.table(place, d, ("kind", "per_axis", "drag", "gravity", "hills"), required=("kind",))
    kind = d["kind"]
    try:
        if kind == "mass_damper":
            if "hills" in d:
                raise ValueError("hills: a mass_damper plant has no hills (kind = 'terrain' has)")
            gravity = d.get("gravity")
            return MassDamper(per_axis=d.get("per_axis", False), drag=d.get("drag", False),
                              gravity=None if gravity is None else v.number_list(place / "gravity", gravity))
        if kind == "terrain":
            extra = [k for k in ("per_axis", "drag") if k in d]
            if extra:
                raise ValueError(f"{extra[0]}: a terrain plant has none (theta = [mass, damping])")
            if "hills" not in d:
                raise ValueError("hills: a terrain plant needs its hills")
            hills = d["hills"]
            if not isinstance(hills, (list, tuple)):
                raise TypeError(f"hills: expected a list of [a, [cx, cy], w], got {v.describe(hills)}")
            gravity = d.get("gravity", 9.81)
            if not v.is_number(gravity):
                raise TypeError(f"gravity: expected a number, got {v.describe(gravity)}")
            return Terrain(hills, gravity=gravity)
    except (TypeError, ValueError) as exc:
        raise place.wrap(exc, ("kind", "per_axis", "drag", "gravity", "hills")) from None
    raise (place / "kind").error(f"expected 'mass_damper' or 'terrain', got {v.describe(kind)}")


def parameter_values(name: str, value: Any, n_agents: int, dim: int, per_axis: bool, *,
                     minimum: float | None = None, strict: bool = False) -> np.ndarray:
    """A plant parameter (mass, damping, drag or their initial estimates): a number or (N,), and with
    `per_axis` also (n,) or (N, n); returned (N,) or, per axis, (N, n) (read-only broadcast views where
    shared). A wrong shape, a non-finite value or one below `minimum` is an error naming `name`."""
    if not per_axis:
        try:
            nd = np.ndim(value)
        except (ValueError, TypeError, OverflowError):  # ragged: per_agent names it
            nd = -1
        if nd == 2 or (nd == 1 and len(value) != n_agents and len(value) == dim):
            raise ValueError(f"{name}: expected a number or an array of shape ({n_agents},) "
                             f"(per-axis values need MassDamper(per_axis=True)), got shape {np.shape(value)}")
        return v.per_agent(name, value, n_agents, minimum=minimum, strict=strict)
    try:
        nd = np.ndim(value)
    except (ValueError, TypeError, OverflowError) as exc:
        raise ValueError(f"{name}: expected a number, ({n_agents},), ({dim},) or ({n_agents}, {dim}), "
                         f"got a ragged or invalid sequence") from exc
    if nd == 0 and not isinstance(value, (str, bytes)):
        out = np.broadcast_to(np.float64(v.scalar(name, value, minimum=minimum, strict=strict)), (n_agents, dim))
        return out
    shape = np.shape(value)
    if shape == (n_agents, dim):
        array = v.float_array(name, value, (n_agents, dim))
    elif shape == (dim,):
        array = np.broadcast_to(v.float_array(name, value, (dim,)), (n_agents, dim))
    elif shape == (n_agents,):
        array = np.ascontiguousarray(np.broadcast_to(v.float_array(name, value, (n_agents,))[:, None],
                                                     (n_agents, dim)))
    else:
        raise ValueError(f"{name}: expected a number or an array of shape ({n_agents},), ({dim},) or "
                         f"({n_agents}, {dim}) (per axis), got shape {shape}")
    if minimum is not None:
        bad = array <= minimum if strict else array < minimum
        if bad.any():
            i, k = (int(b) for b in np.argwhere(bad)[0])
            raise ValueError(f"{name}: expected every value {'>' if strict else '>='} {minimum}, "
                             f"got {array[i, k]} at agent {i}, axis {k}")
    return array

