"""The `Scenario`: the swarm, the moving region it tracks, and the controller's gains, the plant and
the initial estimates. Plain Python objects (they pickle and serialise to JSON); `Simulation` hands
them to the Rust core."""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from . import _core
from . import _validate as v
from . import obstacles as _obstacles
from ._shapes import Region
from .plants import GROUPS, MassDamper, Plant, parameter_values, plant_from_dict

#: Every Scenario keyword's default: the seed's values (Appendix C), defined once in the Rust core.
DEFAULTS: dict[str, Any] = dict(_core.SCENARIO_DEFAULTS)

# (name, minimum, strict) of each per-agent argument: the gains and plant in the compiled core's
# column order, then the initial estimates.
AGENT_PARAMETERS = tuple(
    (name, *{"mass": (0.0, True), "disturbance_amplitude": (None, False), "disturbance_frequency": (None, False),
             "mass_hat": (None, False), "damping_hat": (None, False),
             "drag_hat": (None, False)}.get(name, (0.0, False)))
    for name in (*_core.AGENT_PARAM_NAMES, "drag", "mass_hat", "damping_hat", "drag_hat", "beta_hat", "delta")
)
#: The plant's parameters and their initial estimates: (N,), or (N, n) with a per-axis plant.
PLANT_PARAMETERS = (*GROUPS, *(f"{g}_hat" for g in GROUPS))

POTENTIALS = ("logcosh", "quadratic")
#: The parameters of the pair potential, one number each.
PAIR_PARAMETERS = ("k_p", "sensing_range", "min_distance")
#: The parameters of the obstacle potential, one number each.
OBSTACLE_PARAMETERS = ("k_o", "obstacle_range", "clearance")
#: Every constructor keyword.
KEYWORDS = ("positions", "region", "velocities", "potential", "plant", *PAIR_PARAMETERS,
            *(p for p, *_ in AGENT_PARAMETERS), "obstacles", *OBSTACLE_PARAMETERS)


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
        M_i, the robot's true mass (§1); > 0; with a per-axis plant also (n,) or (N, n), one per axis.
        Unit: kg.
    damping : float or (N,) array_like, default 0.5
        η_i, the plant's true damping (§1); >= 0; per axis as `mass`. Unit: N·s/m.
    mass_hat : float or (N,) array_like, default 0.5
        M̂_i(0), the initial estimate of the mass (§1, §8); per axis as `mass`. Unit: kg.
    damping_hat : float or (N,) array_like, default 0.0
        η̂_i(0), the initial estimate of the damping (§1, §8); per axis as `mass`. Unit: N·s/m.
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
    plant : regiontrack.plants.Plant, default None
        The robots' plant (§1, §19); None is `MassDamper()`, Appendix C's M_i ẍ_i + η_i ẋ_i + τ_d,i =
        τ_i; `MassDamper(per_axis=True, drag=True, gravity=a)` and `Terrain(hills)` are the seed's
        Euler-Lagrange robots. It sets θ_i's layout [mass (1 or n), damping (1 or n), drag (0, 1 or
        n)], named by `plant.parameter_names(n)`. Unit: none (a description of the plant).
    drag : float or (N,) array_like, default 0.0
        c_i, the quadratic drag coefficient of a `MassDamper(drag=True)` (force c |ẋ| ẋ); >= 0; per
        axis as `mass`; must be 0 for a plant without drag. Unit: kg/m.
    drag_hat : float or (N,) array_like, default 0.0
        ĉ_i(0), the initial estimate of the drag (§19); per axis as `mass`; 0 without drag. Unit: kg/m.
    obstacles : sequence of regiontrack.obstacles shapes, default ()
        Static obstacles in the world frame (not carried by the region): `obstacles.Sphere`, `Box`,
        `Capsule`, `ConvexPolygon` (2-D), `ConvexHull` (3-D), of the agents' dimension. Each robot i is
        repelled from each obstacle o by U_O = k_o min(0, d² - R_o²)² / (d² - r_o²)², d the distance
        from x_i to o, which enters ζ_i as A⁻ᵀ ∇U_O (docs/theory.md, "Static obstacles"). A robot at or
        inside the clearance ends the run with CollisionError; one there at t = 0 is a ValueError.
        () is the seed's law exactly. Unit: m (the obstacles' lengths, world frame).
    k_o : float, default 0.5
        k_o, gain of the obstacle potential; >= 0. Unit: J (U_O is an energy in V).
    obstacle_range : float, default 0.6
        R_o, the distance from an obstacle within which a robot feels it; > clearance. Unit: m
        (world lengths).
    clearance : float, default 0.1
        r_o, the closest a robot may come to an obstacle (a robot's radius and a margin); a robot at
        or inside it is a collision; 0 <= r_o < R_o. Unit: m.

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
    plant: Plant
    #: the names of θ's parameters in the plant's layout (`Plant.parameter_names`)
    parameter_names: tuple[str, ...]
    mass: npt.NDArray[np.float64]
    damping: npt.NDArray[np.float64]
    drag: npt.NDArray[np.float64]
    disturbance_amplitude: npt.NDArray[np.float64]
    disturbance_frequency: npt.NDArray[np.float64]
    mass_hat: npt.NDArray[np.float64]
    damping_hat: npt.NDArray[np.float64]
    drag_hat: npt.NDArray[np.float64]
    beta_hat: npt.NDArray[np.float64]
    delta: npt.NDArray[np.float64]
    obstacles: tuple[_obstacles.Obstacle, ...]
    k_o: float
    obstacle_range: float
    clearance: float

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
        plant: Plant | None = None,
        drag: float | npt.ArrayLike = DEFAULTS["drag"],
        drag_hat: float | npt.ArrayLike = DEFAULTS["drag_hat"],
        obstacles: Sequence[_obstacles.Obstacle] = (),
        k_o: float = DEFAULTS["k_o"],
        obstacle_range: float = DEFAULTS["obstacle_range"],
        clearance: float = DEFAULTS["clearance"],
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
        if plant is None:
            plant = MassDamper()
        if not isinstance(plant, Plant):
            raise TypeError(f"plant: expected a regiontrack.plants.Plant (MassDamper or Terrain), "
                            f"got {type(plant).__name__}")
        self.plant = plant
        # The core checks the plant in this dimension (hills in 3-D, gravity of another length).
        self.parameter_names = plant.parameter_names(dim)

        given = dict(k_g=k_g, k_s=k_s, k_theta=k_theta, k_beta=k_beta, k_delta=k_delta, alpha=alpha, mass=mass,
                     damping=damping, drag=drag, mass_hat=mass_hat, damping_hat=damping_hat, drag_hat=drag_hat,
                     beta_hat=beta_hat, delta=delta,
                     disturbance_amplitude=disturbance_amplitude, disturbance_frequency=disturbance_frequency,
                     sigma_theta=sigma_theta, sigma_beta=sigma_beta, delta_min=delta_min)
        for name, _minimum, _strict in AGENT_PARAMETERS:
            if name in PLANT_PARAMETERS:
                setattr(self, name, parameter_values(name, given[name], n_agents, dim, plant.per_axis))
            else:
                setattr(self, name, v.per_agent(name, given[name], n_agents))
        if not plant.drag:
            for name in ("drag", "drag_hat"):
                if np.any(getattr(self, name) != 0.0):
                    raise ValueError(f"{name}: expected 0 for a plant without drag (MassDamper(drag=True) has "
                                     f"one), got {float(np.max(np.abs(getattr(self, name))))}")
        # Python checked types and shapes; the value rules are the core's (one owner).
        estimates = self.core_values(("beta_hat", "delta"))
        _core.check_values(self.core_params(), self.k_p, self.sensing_range, self.min_distance,
                           estimates["beta_hat"], estimates["delta"], n_agents, plant.core_spec(), dim)
        self._set_obstacles(obstacles, k_o, obstacle_range, clearance)

    def _set_obstacles(self, obstacles: Any, k_o: Any, obstacle_range: Any, clearance: Any) -> None:
        """Checks and keeps the obstacles and their potential's numbers: each obstacle of the agents'
        dimension, the numbers by the core's rules (k_o >= 0, 0 <= clearance < obstacle_range), and
        every robot farther than the clearance from every obstacle at t = 0."""
        if isinstance(obstacles, _obstacles.Obstacle) or not isinstance(obstacles, Sequence):
            raise TypeError(f"obstacles: expected a sequence of regiontrack.obstacles shapes, "
                            f"got {type(obstacles).__name__}")
        for o, obstacle in enumerate(obstacles):
            if not isinstance(obstacle, _obstacles.Obstacle):
                raise TypeError(f"obstacles[{o}]: expected a regiontrack.obstacles shape, "
                                f"got {type(obstacle).__name__}")
            if obstacle.dim() != self.dim:
                raise ValueError(f"obstacles[{o}]: expected a {self.dim}-D obstacle (the agents' dimension), "
                                 f"got {obstacle!r} ({obstacle.dim()}-D)")
        self.obstacles = tuple(obstacles)
        self.k_o = v.scalar("k_o", k_o)
        self.obstacle_range = v.scalar("obstacle_range", obstacle_range)
        self.clearance = v.scalar("clearance", clearance)
        # The numbers' rules are the core's: a field of no obstacle at no point checks them.
        _obstacles.potential_terms([], self.positions[:0], self.k_o, self.obstacle_range, self.clearance)
        for o, obstacle in enumerate(self.obstacles):
            d = obstacle.distance(self.positions)
            i = int(np.argmin(d))
            if not d[i] > self.clearance:
                raise ValueError(f"positions: expected every robot farther than clearance = {self.clearance!r} "
                                 f"from every obstacle at t = 0, got robot {i} at distance {float(d[i])!r} "
                                 f"from obstacles[{o}] ({obstacle!r})")

    def core_values(self, names: Sequence[str]) -> dict[str, float | npt.NDArray[np.float64]]:
        """The per-agent arguments `names` as the compiled core takes them: one number for a value every
        agent shares (a read-only broadcast view, stride 0), else a C-contiguous (N,) array."""
        return {name: (float(a[0]) if a.strides == (0,) else np.ascontiguousarray(a))
                for name in names for a in [getattr(self, name)]}

    def core_params(self) -> dict[str, float | npt.NDArray[np.float64]]:
        """The `params` of the compiled core: the gains' and the disturbance's columns and the true
        theta's, one column per parameter named as `parameter_names`."""
        return {**self.core_values(_core.FIXED_PARAM_NAMES), **self._theta_columns("")}

    def _theta_columns(self, suffix: str) -> dict[str, float | npt.NDArray[np.float64]]:
        names = iter(self.parameter_names)
        out: dict[str, float | npt.NDArray[np.float64]] = {}
        for group, count in self.plant.layout(self.dim).items():
            values = getattr(self, group + suffix)
            for k in range(count):
                column = values[:, k] if values.ndim == 2 else values
                out[next(names)] = float(column[0]) if column.strides == (0,) else np.ascontiguousarray(column)
        return out

    def theta(self) -> npt.NDArray[np.float64]:
        """The true θ_i (N, p) in the plant's layout [mass, damping, drag]."""
        return self._stack("")

    def theta_hat0(self) -> npt.NDArray[np.float64]:
        """θ̂_i(0) (N, p), the initial estimates in the plant's layout."""
        return self._stack("_hat")

    def _stack(self, suffix: str) -> npt.NDArray[np.float64]:
        columns = self._theta_columns(suffix)
        return np.column_stack([np.broadcast_to(c, (self.n_agents,)) for c in columns.values()])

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
                                   potential=self.potential, plant=self.plant, k_p=self.k_p,
                                   sensing_range=self.sensing_range, min_distance=self.min_distance)
        out.update({name: getattr(self, name) for name, *_ in AGENT_PARAMETERS})
        out.update(obstacles=self.obstacles, k_o=self.k_o, obstacle_range=self.obstacle_range,
                   clearance=self.clearance)
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (lists and floats)."""
        out = {k: (val.tolist() if isinstance(val, np.ndarray) else val) for k, val in self.arguments().items()}
        out["region"] = self.region.to_dict()
        out["obstacles"] = [o.to_dict() for o in self.obstacles]
        if self.plant.is_seed():
            # Appendix C's plant, and no drag: the seed's document, as before plants existed.
            del out["plant"], out["drag"], out["drag_hat"]
        else:
            out["plant"] = self.plant.to_dict()
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any], place: v.Place | None = None) -> Scenario:
        """The scenario of `to_dict`'s form, checked strictly (a DocumentError, a ValueError, naming
        `place` and the key): the constructor's keywords, positions and region required, numbers as
        numbers (a bool or a string is none), per-agent values one number or one per agent, the
        region's vectors of the agents' dimension. `rt.load` and the TOML reader decode with it."""
        place = v.Place("scenario") if place is None else place
        d = v.table(place, d, KEYWORDS, required=("positions", "region"))
        args = {name: d[name] for name in ("potential",) if name in d}
        for name in ("positions", "velocities"):
            if d.get(name) is not None:
                args[name] = v.numeric(place / name, d[name], depth=2)
        try:
            positions = args.get("positions")
            rows: tuple[int, ...] = () if positions is None else np.shape(positions)
        except ValueError:  # ragged
            rows = ()
        if len(rows) != 2 or rows[1] not in (2, 3):
            raise (place / "positions").error(f"expected (N, 2) or (N, 3): a list of [x, y] or [x, y, z] rows, "
                                              f"got {v.describe(d['positions'])}")
        for name in (*PAIR_PARAMETERS, *(p for p, *_ in AGENT_PARAMETERS)):
            if name in d:
                args[name] = v.numeric(place / name, d[name], depth=2 if name in PLANT_PARAMETERS else 1)
        if d.get("plant") is not None:
            args["plant"] = plant_from_dict(d["plant"], place / "plant")
        for name in OBSTACLE_PARAMETERS:
            if name in d:
                args[name] = v.number(place / name, d[name])
        if "obstacles" in d:
            args["obstacles"] = _obstacles_from_list(place / "obstacles", d["obstacles"])
        region = Region.from_dict(d["region"], place / "region", dim=rows[1])
        try:
            return cls(region=region, **args)
        except (TypeError, ValueError) as exc:
            raise place.wrap(exc, KEYWORDS) from None

    def __eq__(self, other: Any) -> bool:
        if not isinstance(other, Scenario):
            return NotImplemented
        a, b = self.arguments(), other.arguments()
        return all(np.array_equal(a[k], b[k]) if isinstance(a[k], np.ndarray) else a[k] == b[k] for k in a)

    def __repr__(self) -> str:
        more = f", obstacles={len(self.obstacles)}" if self.obstacles else ""
        plant = "" if self.plant.is_seed() else f", plant={self.plant!r}"
        return (f"Scenario(N={self.n_agents}, dim={self.dim}, potential={self.potential!r}, "
                f"region={self.region!r}{plant}{more})")


def _obstacles_from_list(place: v.Place, items: Any) -> list[_obstacles.Obstacle]:
    """Obstacles from a list of their `to_dict` forms, each error naming its place."""
    if not isinstance(items, list):
        raise place.error(f"expected a list of obstacle tables, got {v.describe(items)}")
    out = []
    for k, item in enumerate(items):
        try:
            out.append(_obstacles.from_dict(item))
        except (TypeError, ValueError) as exc:
            raise (place / k).error(str(exc)) from None
    return out
