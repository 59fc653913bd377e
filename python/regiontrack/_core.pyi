"""The compiled core (rust/src/bindings/): the closed loop in Rust, driven by `regiontrack.Simulation`.

The lists below are defined once in Rust; Python, the TOML reader and the tests read them from here.
Units are SI (m, s, kg, N), as for `regiontrack.Scenario`, whose docstring gives every parameter's
meaning, unit, the paper's symbol and default. Checked against the built module by
`python -m mypy.stubtest regiontrack._core`.
"""

from collections.abc import Mapping, Sequence
from typing import Any, TypedDict, final

import numpy as np
from numpy.typing import NDArray
from typing_extensions import NotRequired, Unpack

__all__ = [
    "Core",
    "check_shape",
    "check_values",
    "plant_parameters",
    "theta_slots",
    "LiveRobot",
    "LiveSwarm",
    "SimulationError",
    "CollisionError",
    "AGENT_PARAM_NAMES",
    "FIXED_PARAM_NAMES",
    "FIELDS",
    "DIAGNOSTICS",
    "SHAPE_LAYOUTS",
    "SCENARIO_DEFAULTS",
    "SEED_KNOTS",
    "SKIN_FRACTION",
    "seed_keyframes",
    "INTERPOLATIONS",
    "motion_frames",
    "keyframes_sample",
    "lattice",
    "mission_scales",
    "cpu_paths",
    "cpu_path",
    "set_cpu_path",
    "OBSTACLE_LAYOUTS",
    "obstacle_geometry",
    "obstacle_distances",
    "obstacle_terms",
    "__version__",
]

_Array = NDArray[np.float64]
#: A keyframed signal as the core takes it: (times (K,), values (K,) or (K, m)), joined linearly, or
#: (times, values, interpolation) with interpolation one of INTERPOLATIONS.
_Keyframes = tuple[_Array, _Array] | tuple[_Array, _Array, str]
_LinearKeyframes = tuple[_Array, _Array]
#: One value of `Core.run_info()`: a float, an agent index, a pair (i, j), a count, or None.
_InfoValue = float | int | tuple[int, int] | None

__version__: str

#: The per-agent gains and plant parameters of Appendix C's plant:
#: k_g, k_s, k_theta, k_beta, k_delta, alpha, sigma_theta, sigma_beta, delta_min, mass, damping,
#: disturbance_amplitude, disturbance_frequency.
AGENT_PARAM_NAMES: list[str]
#: The per-agent gains and the disturbance's parameters of every plant (`Core(params=...)` holds these
#: and the plant's theta, one column per name of `plant_parameters`).
FIXED_PARAM_NAMES: list[str]
#: The plant argument of the core: (kind "mass_damper" or "terrain", per_axis, drag, gravity (None or
#: its n components in m/s^2; the terrain's [a0]), hills [(height, centre x, centre y, width)] in m);
#: None is Appendix C's plant.
_PlantSpec = tuple[str, bool, bool, Sequence[float] | None, Sequence[tuple[float, float, float, float]]] | None
#: The per-agent fields a run can record (`regiontrack._fields.RECORDED` gives each one's shape and unit).
FIELDS: list[str]
#: The diagnostics every run records at each recorded step (docs/theory.md section 14; shapes and units
#: in `regiontrack._fields.RECORDED`).
DIAGNOSTICS: list[str]
#: Each shape kind's flat parameter layout, kind -> [(name, width)], width 0 meaning "the dimension n".
SHAPE_LAYOUTS: dict[str, list[tuple[str, int]]]
#: The defaults of `regiontrack.Scenario`'s keywords after positions, region and velocities: the seed's
#: values (Appendix C), "potential" -> str, every other keyword -> float.
SCENARIO_DEFAULTS: dict[str, float | str]
#: T1, T2 of the seed's motion (s): the region stretches on [0, T1] and turns on [T1, T2].
SEED_KNOTS: list[float]
#: The Verlet skin of the neighbour lists as a fraction of the sensing range R: pairs are listed, and
#: the recorded nearest distance is seen, out to (1 + SKIN_FRACTION) R.
SKIN_FRACTION: float

class SimulationError(RuntimeError):
    """A run failed: a non-finite state or term."""

class CollisionError(SimulationError):
    """Two agents came to or inside min_distance."""

def seed_keyframes(dim: int, time_scale: float) -> tuple[_LinearKeyframes, _LinearKeyframes, _LinearKeyframes]:
    """The seed's motion, its time axis stretched `time_scale`-fold (1 = the paper's): the keyframes
    (times, values) of the centre x_o (K, dim) in m, the scale s (K, dim) and the angle phi (K,) in
    rad. ValueError unless dim is 2 or 3 and time_scale > 0."""

#: How keyframes may be joined: "linear" (straight segments) and "cubic" (the natural cubic spline).
INTERPOLATIONS: list[str]

def motion_frames(
    dim: int,
    t: _Array,
    center: _Keyframes,
    scale: _Keyframes,
    angle: _Keyframes | None = None,
    rotation: _Keyframes | None = None,
) -> dict[str, _Array]:
    """The motion's frame at the times t (K,), as the law uses it: "A", "A_dot", "A_ddot" (K, dim, dim)
    (A = S^-1 R^T, dimensionless, and its time derivatives in 1/s and 1/s^2) and "center",
    "center_dot", "center_ddot" (K, dim) (x_o in m, m/s, m/s^2). angle: phi(t) in rad about z;
    rotation: the rotation vectors r(t) (K', 3) in rad (3-D only); not both (neither: angle 0).
    ValueError naming the part for bad keyframes."""

def keyframes_sample(keyframes: _Keyframes, t: _Array) -> tuple[_Array, _Array, _Array]:
    """(value, rate, second derivative) of the keyframes at the times t (K,): each (K, m) for values
    (K', m), (K,) for values (K',)."""

def lattice(n: int, dim: int, seed: int) -> _Array:
    """n positions (n, dim) in m on a lattice of spacing 1 m centred at (-4, 0(, 0)), each coordinate
    jittered uniformly in [-0.05, 0.05) by a generator seeded with `seed`."""

def check_values(
    params: Mapping[str, float | _Array],
    k_p: float,
    sensing_range: float,
    min_distance: float,
    beta_hat: float | _Array,
    delta: float | _Array,
    n: int,
    plant: _PlantSpec = None,
    dim: int = 2,
) -> None:
    """The core's value rules for a Scenario's numbers (gains per FIXED_PARAM_NAMES and the plant's
    theta per `plant_parameters(plant, dim)`: masses > 0, dampings and drags >= 0; the pair potential,
    beta_hat >= 0 and delta >= 0); ValueError naming the argument and agent."""

def plant_parameters(plant: _PlantSpec, dim: int) -> list[str]:
    """The names of theta's parameters of `plant` in dimension `dim`, in its layout [mass (1 or n),
    damping (1 or n), drag (0, 1 or n)]: "mass", "damping", "drag", per axis "mass_x", ...; ValueError
    naming the argument for a plant that does not exist there (hills in 3-D, gravity of another
    length)."""

def theta_slots(plant: _PlantSpec, dim: int) -> int:
    """How many slots a state stores theta of `plant` in, in dimension `dim` (the compiled layout
    that fits it): p, the number of its parameters, for every plant; ValueError naming the argument
    for a plant that does not exist there."""

def check_shape(kind: str, parameters: Sequence[float], dim: int) -> None:
    """The core's rules for one shape, its parameters laid out as SHAPE_LAYOUTS[kind] says."""

def mission_scales(n: int, dim: int) -> tuple[float, float]:
    """(D, c) of the swarm preset: the Ball's radius D = 0.75 n^(1/dim) in m and the time scale
    c = max(1, D/4) by which the seed's motion is slowed."""

def cpu_paths() -> list[str]:
    """The CPU paths this CPU can run, slowest first, from "scalar", "baseline" (4-wide SSE2
    code), "avx2", "avx512"; the engine picks the last. Every path gives bitwise the same results."""

def cpu_path() -> str:
    """The CPU path the engine runs now."""

def set_cpu_path(name: str) -> None:
    """Makes the engine run `name` (one of `cpu_paths()`) from now on, for comparisons and benchmarks;
    ValueError naming `cpu_path` for a path this CPU cannot run."""

class _CoreArguments(TypedDict):
    """The keywords every closed loop of the core is built from (`Core`, `LiveSwarm`, `LiveRobot`),
    as `regiontrack._simulation.core_arguments` makes them from a `regiontrack.Scenario`.

    Every array is float64; N >= 1 agents in dimension n = 2 or 3.

    positions, velocities: (N, n), x_i(0) in m and x_i'(0) in m/s.
    potential: "logcosh" (the paper's (B1)) or "quadratic" ((C1)).
    shapes: [(kind, parameters)], each kind's flat parameters laid out as `SHAPE_LAYOUTS` says,
        lengths in m in T-space.
    center, scale, angle: keyframes (times in s, values[, interpolation]) of the region's centre
        x_o(t) (K, n) in m, per-axis scale s(t) (K, n) > 0 (dimensionless) and angle phi(t) (K,) in rad
        about z (None: 0).
    rotation: optional, 3-D only, instead of the angle: keyframes of the rotation vector r(t) (K, 3) in
        rad (axis times angle), R = exp([r]x).
    k_p, sensing_range, min_distance: the pair potential's gain k_p (m^2/s), sensing range R (m) and
        minimum distance r (m), 0 < r < R, one number each.
    params: every name of `FIXED_PARAM_NAMES` and of `plant_parameters(plant, n)` -> a float (shared by
        every agent) or an (N,) array; meanings and units as the `regiontrack.Scenario` keywords.
    theta_hat: (N, p), the initial estimates in the plant's layout ([M_hat_i(0) in kg, eta_hat_i(0) in
        N s/m] for Appendix C's plant).
    plant: optional, the plant (`_PlantSpec`); None is Appendix C's.
    beta_hat, delta: (N,), the initial beta_hat_i(0) in N and delta_i(0) in W.
    obstacles: optional, static obstacles [(kind, parameters, points)] as `obstacle_terms` takes them
        (world lengths in m), with their potential's k_o, obstacle_range R_o (m) and clearance r_o (m),
        0 <= r_o < R_o: the three numbers are required with a non-empty list. None or [] is no
        obstacle, the seed's law.
    """

    positions: _Array
    velocities: _Array
    potential: str
    shapes: Sequence[tuple[str, Sequence[float]]]
    center: _Keyframes
    scale: _Keyframes
    angle: _Keyframes | None
    rotation: NotRequired[_Keyframes | None]
    k_p: float
    sensing_range: float
    min_distance: float
    params: dict[str, float | _Array]
    theta_hat: _Array
    beta_hat: _Array
    delta: _Array
    obstacles: NotRequired[Sequence[tuple[str, Sequence[float], _Array]] | None]
    k_o: NotRequired[float | None]
    obstacle_range: NotRequired[float | None]
    clearance: NotRequired[float | None]
    plant: NotRequired[_PlantSpec]

@final
class Core:
    """The compiled closed loop with its state and recording, built from the keywords of
    `_CoreArguments`. Driven by `regiontrack.Simulation`. Bad values raise ValueError naming the
    argument; a wrong type, TypeError.
    """

    def __new__(cls, **kwargs: Unpack[_CoreArguments]) -> Core: ...
    @property
    def n_agents(self) -> int:
        """Number of agents N."""
    @property
    def dim(self) -> int:
        """Dimension n, 2 or 3."""
    @property
    def step(self) -> int:
        """Steps taken; the state is at time step * dt."""
    @property
    def time(self) -> float:
        """The state's time in s."""
    @property
    def total_steps(self) -> int | None:
        """The planned run's last step, round(t_end / dt); None before the first `start`."""
    @property
    def finished(self) -> bool:
        """Whether the planned run has reached its last step."""
    @property
    def neighbour_builds(self) -> int:
        """How often the Verlet neighbour list was rebuilt from scratch."""
    def evaluate(
        self, t: float, x: _Array, v: _Array, theta_hat: _Array, beta_hat: _Array, delta: _Array
    ) -> dict[str, _Array]:
        """Every controller term at the state (t, x, v, theta_hat, beta_hat, delta), shaped as in
        `Core.state()`; the simulation's own state is not changed. Keys: zeta, xr_dot, xr_ddot, s, tau,
        v_dot (N, n); theta_hat_dot (N, p); beta_hat_dot, delta_dot, region_energy (N,)."""
    def lyapunov(
        self, t: float, x: _Array, v: _Array, theta_hat: _Array, beta_hat: _Array, delta: _Array
    ) -> float:
        """The Lyapunov function V (B5) at a state (docs/theory.md section 9)."""
    def start(
        self,
        t_end: float,
        dt: float,
        record_every: int,
        fields: Sequence[str],
        method: str = "rk4",
        rtol: float = 1e-6,
        atol: float = 1e-9,
        control_period: float | None = None,
        measurement_noise: float = 0.0,
        latency: int = 0,
        noise_seed: int = 0,
    ) -> None:
        """Plans a run to t_end (s) with step dt (s), or the continuation of one, and records its
        first state. It records steps 0, record_every, 2 record_every, ... and the last, with the
        per-agent `fields` (among `FIELDS`). method "rk4": round(t_end / dt) classical RK4 steps;
        "dopri5": Dormand-Prince 5(4) with the tolerances rtol, atol, dt then being the recording grid
        and the first step's guess. control_period h (s, a whole multiple of dt; rk4 only) runs the
        sampled-data loop (docs/theory.md section 13): measurement noise of standard deviation
        `measurement_noise` (m and m/s) seeded by `noise_seed`, the input applied `latency` periods
        late and held. ValueError for a bad value, MemoryError when the run would not fit in memory;
        a refused call changes nothing."""
    def advance(self, max_steps: int) -> int:
        """Takes up to `max_steps` steps without the GIL; returns how many it took."""
    def take_recording(self) -> dict[str, NDArray[np.float64] | NDArray[np.int64]]:
        """What has been recorded since the last call, moved (not copied) into arrays: step, t, the
        recorded `FIELDS` and the `DIAGNOSTICS`, each shaped as `regiontrack._fields.RECORDED` says. The
        simulation records on into empty buffers."""
    def run_info(self) -> dict[str, _InfoValue]:
        """The run's extremes over every step and its evaluation counts: peak_tau (N),
        peak_tau_time (s), peak_tau_agent, closest_distance (m, in T-space), closest_time,
        closest_pair (i, j), worst_violation, worst_violation_time, evaluations, and for dopri5
        accepted_steps and rejected_steps. None before anything has been recorded."""
    def state(self) -> dict[str, _Array]:
        """The current state: x, v (N, n), theta_hat (N, p), beta_hat, delta (N,)."""
    @property
    def parameter_names(self) -> list[str]:
        """The names of theta's p parameters, in its layout."""
    def restore(
        self, dt: float, step: int, x: _Array, v: _Array, theta_hat: _Array, beta_hat: _Array, delta: _Array
    ) -> None:
        """Puts the simulation at `step` of a run with step `dt`, in the given state (unpickling)."""
    def write_checkpoint(self, out: Any) -> None:
        """Writes the simulation's dynamic state (a checkpoint's engine part; rust/src/simulation/
        checkpoint.rs has the layout) into `out`, a binary file object, one `out.write(bytes)` per
        chunk of at most 1 MiB; an error of `out.write` is raised as it is."""
    def read_checkpoint(self, input: Any) -> None:
        """Reads a state `write_checkpoint` wrote from `input` (`input.read(n)` returns bytes) to its
        end, for this closed loop: the next step is bitwise the saved one's. ValueError for anything
        malformed (truncated, another layout version, agents or dimension, a bad value); a refused
        call changes nothing."""
    def reset(self) -> None:
        """Back to the initial state, with nothing recorded."""

@final
class LiveSwarm:
    """The swarm's sampled-data controller (docs/theory.md section 13), built from the keywords of
    `_CoreArguments`. Wrapped by `regiontrack.SwarmController`; every array is float64 and
    C-contiguous."""

    def __new__(cls, **kwargs: Unpack[_CoreArguments]) -> LiveSwarm: ...
    @property
    def n_agents(self) -> int:
        """Number of robots N."""
    @property
    def dim(self) -> int:
        """Dimension n, 2 or 3."""
    def command(self, t: float, x: _Array, v: _Array, out: _Array) -> None:
        """Writes every robot's input tau (N, n) in N, at time t (s) and the measured x (m), v (m/s)
        (N, n), into `out`, without the GIL."""
    def update(self, dt: float) -> None:
        """Advances the estimates over one control period dt (s) with the last command's rates.
        RuntimeError when there was no command since the last update."""
    def estimates(self) -> dict[str, _Array]:
        """The estimates: theta_hat (N, p) in the plant's layout, beta_hat (N,) in N, delta (N,) in W."""
    def set_estimates(self, theta_hat: _Array, beta_hat: _Array, delta: _Array) -> None:
        """Replaces every robot's estimates, shaped as `estimates()` returns them."""

@final
class LiveRobot:
    """One robot's sampled-data controller, robot `index` (0-based) of the swarm built from the
    keywords of `_CoreArguments`. Wrapped by `regiontrack.RobotController`."""

    def __new__(cls, index: int, **kwargs: Unpack[_CoreArguments]) -> LiveRobot: ...
    @property
    def index(self) -> int:
        """The robot's 0-based index in the swarm."""
    @property
    def dim(self) -> int:
        """Dimension n, 2 or 3."""
    def command(
        self, t: float, x: _Array, v: _Array, neighbour_x: _Array, neighbour_v: _Array, out: _Array
    ) -> None:
        """Writes the robot's input tau (n,) in N, at time t (s), its measured x, v (n,) and its
        neighbours' (K, n), into `out`, without the GIL. A collision names the neighbour by its row."""
    def update(self, dt: float) -> None:
        """Advances the estimates over one control period dt (s) with the last command's rates.
        RuntimeError when there was no command since the last update."""
    def estimates(self) -> dict[str, _Array | float]:
        """The estimates: theta_hat (p,) in the plant's layout, beta_hat in N and delta in W (floats)."""
    def set_estimates(self, theta_hat: _Array, beta_hat: _Array, delta: _Array) -> None:
        """Replaces the estimates: theta_hat (p,), beta_hat and delta as arrays of shape ()."""


#: Each obstacle kind's fixed parameters, kind -> [(name, width)], width 0 meaning "the dimension n"
#: (a polygon's vertices and a hull's points are passed as points of their own).
OBSTACLE_LAYOUTS: dict[str, list[tuple[str, int]]]

def obstacle_geometry(
    kind: str, parameters: Sequence[float], points: _Array, dim: int
) -> tuple[_Array, list[list[int]]]:
    """Checks an obstacle (ValueError naming the bad argument) and returns its vertices (k, dim) and
    faces (lists of vertex indices): a polygon's vertices counter-clockwise, a hull's vertices and
    faces; none for the other kinds."""

def obstacle_distances(kind: str, parameters: Sequence[float], points: _Array, at: _Array) -> _Array:
    """The distance d from each row of `at` (m, n) to the obstacle, 0 inside: an array (m,)."""

def obstacle_terms(
    obstacles: Sequence[tuple[str, Sequence[float], _Array]],
    points: _Array,
    k_o: float,
    obstacle_range: float,
    clearance: float,
) -> tuple[_Array, _Array, _Array]:
    """At each row x of `points` (m, n): (sum_o U_O (m,), its gradient (m, n), its Hessian (m, n, n))
    over the obstacles (kind, parameters, points). CollisionError naming the point and the obstacle
    for a point at or inside the clearance."""
