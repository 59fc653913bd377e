"""Running a scenario: the `Simulation` driving the Rust core in chunks (progress, Ctrl-C), the
evaluated `Terms` and the recorded `Result`."""
from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterable
from typing import Any

import numpy as np

from . import _core
from . import _validate as v
from ._fields import ARRAYS, DIAGNOSTICS, FIELDS, describe
from ._io import load_parts, save_result
from ._progress import progress_bar
from ._scenario import Scenario

__all__ = ["DIAGNOSTICS", "FIELDS", "Result", "Simulation", "Terms", "load", "simulate"]

# A chunk of steps runs without the GIL; between chunks Python sees Ctrl-C and updates progress.
_CHUNK_SECONDS = 0.1


class Terms:
    """The closed loop evaluated at one state; all arrays are per agent.

    zeta, xr_dot, xr_ddot, s, tau, v_dot: (N, n); theta_hat_dot: (N, p) in the plant's layout
    (`Scenario.parameter_names`; [M_hat', eta_hat'] for Appendix C's plant);
    beta_hat_dot, delta_dot: (N,); region_energy: (N,) the region potential P_G^i; obstacle: (N, n)
    g_O,i = sum_o dU_O/dx_i, the obstacle potential's gradient in the world frame (zeros without
    obstacles), obstacle_energy: (N,) sum_o U_O(x_i) (docs/theory.md, "Static obstacles").
    """

    zeta: np.ndarray
    xr_dot: np.ndarray
    xr_ddot: np.ndarray
    s: np.ndarray
    tau: np.ndarray
    v_dot: np.ndarray
    theta_hat_dot: np.ndarray
    beta_hat_dot: np.ndarray
    delta_dot: np.ndarray
    region_energy: np.ndarray
    obstacle: np.ndarray
    obstacle_energy: np.ndarray

    def __init__(self, arrays: dict[str, np.ndarray]):
        self.__dict__.update(arrays)

    def __repr__(self) -> str:
        return f"Terms({', '.join(sorted(self.__dict__))})"


class Result:
    """A recorded run: the scenario, the step dt, whether it ran to its end (`complete`), the run-wide
    extremes (`RUN_INFO`, kept in `info`) and one array per recorded name (`regiontrack._fields`);
    fields not recorded are None:

%s
    """

    _ARRAYS = ARRAYS

    def __init__(self, scenario: Scenario, dt: float, arrays: dict[str, np.ndarray], complete: bool = True,
                 info: dict[str, Any] | None = None):
        self.scenario = scenario
        self.dt = float(dt)
        self.complete = complete
        #: JSON-ready scalars of the run as a whole (peaks over every step, step counts, method, ...).
        # JSON turns the pair (i, j) into a list: one form, a tuple, whatever the source.
        self.info: dict[str, Any] = {k: (tuple(val) if isinstance(val, list) else val)
                                     for k, val in (info or {}).items()}
        for name in self._ARRAYS:
            setattr(self, name, arrays.get(name))

    #: The run's extremes over every step (every accepted step for dopri5), whatever is recorded:
    #: peak |tau_i| with its time and agent, the closest pair's T-distance with its time and pair
    #: (i, j), the largest constraint value max_l f_l(T_i) with its time; and the closed-loop
    #: evaluations the integrator made, with dopri5's accepted and rejected steps. With obstacles,
    #: the closest approach of a robot to an obstacle (world distance d, 0 inside) with its time,
    #: robot and obstacle (None without obstacles).
    RUN_INFO = ("peak_tau", "peak_tau_time", "peak_tau_agent", "closest_distance", "closest_time", "closest_pair",
                "worst_violation", "worst_violation_time", "evaluations", "accepted_steps", "rejected_steps",
                "closest_obstacle_distance", "closest_obstacle_time", "closest_obstacle_robot", "closest_obstacle")

    def __getattr__(self, name: str) -> Any:
        # Only called for names not found otherwise: the run-wide scalars live in `info`.
        if name in Result.RUN_INFO:
            return self.__dict__.get("info", {}).get(name)
        raise AttributeError(f"'Result' object has no attribute {name!r}")

    @property
    def min_distance(self) -> np.ndarray:
        """The name `nearest_distance` had before 0.2 (`min_distance` is the parameter r)."""
        return self.nearest_distance

    @property
    def tau_norm(self) -> np.ndarray:
        """|tau_i|(t), (K, N)."""
        return np.linalg.norm(self.tau, axis=-1)

    @property
    def zeta_norm(self) -> np.ndarray:
        """|zeta_i|(t), (K, N)."""
        return np.linalg.norm(self.zeta, axis=-1)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in self._ARRAYS if getattr(self, k) is not None}

    def save(self, path: os.PathLike[str] | str) -> str:
        """Writes the result to one .npz atomically (see `regiontrack._io.save_result`): the arrays
        as numeric members, the scenario's structure and `info` as JSON. Adds `.npz` when the name has
        no suffix, as np.savez does; returns the path written."""
        return save_result(self, path)

    def __eq__(self, other: Any) -> bool:
        if not isinstance(other, Result):
            return NotImplemented
        mine, theirs = self.arrays(), other.arrays()
        return (self.scenario == other.scenario and self.dt == other.dt and mine.keys() == theirs.keys()
                and all(np.array_equal(mine[k], theirs[k]) for k in mine))

    def __repr__(self) -> str:
        t_last = self.t[-1] if self.t is not None and len(self.t) else 0.0
        return f"Result(N={self.scenario.n_agents}, dim={self.scenario.dim}, records={len(self.t)}, t_end={t_last})"


# The arrays' lines come from the one table of recorded arrays.
Result.__doc__ = (Result.__doc__ or "") % describe()


def load(path: os.PathLike[str] | str) -> Result:
    """Reads a `Result.save` file back (see `regiontrack._io.load_result`); a malformed file is a
    ValueError naming the file and what is wrong."""
    return Result(*load_parts(path))


def core_arguments(scenario: Scenario) -> dict[str, Any]:
    """The keyword arguments of `_core.Core` for a scenario (tests use them to reach the Rust checks
    directly)."""
    sc = scenario
    # Scenario resolves its region (Region.resolved fills every missing part of the motion).
    motion = sc.region.motion.core_keyframes()
    params = sc.core_params()
    extra: dict[str, Any] = {}
    if sc.obstacles:
        extra = dict(obstacles=[o._spec() for o in sc.obstacles], k_o=sc.k_o, obstacle_range=sc.obstacle_range,
                     clearance=sc.clearance)
    return dict(
        positions=sc.positions,
        velocities=sc.velocities,
        potential=sc.potential,
        shapes=[(s.kind, s.parameters(sc.dim)) for s in sc.region.shapes],
        center=motion["center"],
        scale=motion["scale"],
        angle=motion["angle"],
        rotation=motion["rotation"],
        k_p=sc.k_p,
        sensing_range=sc.sensing_range,
        min_distance=sc.min_distance,
        params=params,
        theta_hat=sc.theta_hat0(),
        beta_hat=sc.beta_hat,
        delta=sc.delta,
        plant=sc.plant.core_spec(),
        **extra,
    )


def _core_for(scenario: Scenario) -> _core.Core:
    return _core.Core(**core_arguments(scenario))


class Simulation:
    """A scenario's closed loop with its current state. `run` continues from that state, so a run
    stopped by an error or Ctrl-C keeps its last good state and what it recorded (`result()`), and
    calling `run` again with the same dt goes on from there."""

    def __init__(self, scenario: Scenario):
        if not isinstance(scenario, Scenario):
            raise TypeError(f"scenario: expected a regiontrack.Scenario, got {type(scenario).__name__}")
        self.scenario = scenario
        self._core = _core_for(scenario)
        self._dt: float | None = None
        # The recording layout (fields, record_every) of the last run; None before the first.
        self._layout: tuple[tuple[str, ...], int] | None = None
        # What Rust has handed over so far (moved, not copied), and their concatenation once asked for.
        self._records: list[dict[str, np.ndarray]] = []
        # Held around every call into the core: a second thread gets a clear error instead of
        # PyO3's borrow error, and never disturbs the run in progress.
        self._lock = threading.Lock()
        # Called between two chunks of a run (the CLI's periodic checkpoints); None: nothing.
        self._on_chunk: Any = None

    def _locked(self) -> _Held:
        return _Held(self._lock)

    def save(self, path: os.PathLike[str] | str) -> str:
        """Writes the whole simulation to one checkpoint file atomically (see
        `regiontrack._checkpoint`): scenario, state, time, the integrator's own state, the run's
        extremes and the records so far. `Simulation.load(path)` continues it bitwise; returns the path."""
        from ._checkpoint import save

        with self._locked():
            return save(self, path)

    @classmethod
    def load(cls, path: os.PathLike[str] | str) -> Simulation:
        """The Simulation a `save` wrote: its next `run(...)` (same dt and method) continues bitwise as
        if never interrupted, its result holding the whole run from t = 0. A truncated, corrupted or
        foreign file is a ValueError naming the file and what is wrong; nothing is unpickled."""
        from ._checkpoint import load

        return load(path, cls).simulation

    def __reduce__(self):
        return (_restore, (self.scenario, self._dt, self._core.step, self.state()))

    @property
    def n_agents(self) -> int:
        return self._core.n_agents

    @property
    def step(self) -> int:
        """Steps taken; the state is at time step * dt."""
        return self._core.step

    @property
    def time(self) -> float:
        return self._core.time

    @property
    def neighbour_builds(self) -> int:
        """How often the Verlet neighbour list was rebuilt from scratch."""
        return self._core.neighbour_builds

    def state(self) -> dict[str, np.ndarray]:
        """The current state: x, v (N, n), theta_hat (N, p) (the plant's layout, `Scenario.parameter_names`),
        beta_hat, delta (N,)."""
        return dict(self._core.state())

    def _state_arrays(self, x, v_, theta_hat, beta_hat, delta):
        n, d = self.scenario.n_agents, self.scenario.dim
        return (v.float_array("x", x, (n, d)), v.float_array("v", v_, (n, d)),
                v.float_array("theta_hat", theta_hat, (n, len(self.scenario.parameter_names))),
                v.float_array("beta_hat", beta_hat, (n,)),
                v.float_array("delta", delta, (n,)))

    def evaluate(self, t: float, x: Any, v: Any, theta_hat: Any, beta_hat: Any, delta: Any) -> Terms:
        """The closed loop at any state (the simulation's own state is not changed)."""
        t = _validate_time(t)
        arrays = self._state_arrays(x, v, theta_hat, beta_hat, delta)
        with self._locked():
            return Terms(self._core.evaluate(t, *arrays))

    def lyapunov(self, t: float, x: Any, v: Any, theta_hat: Any, beta_hat: Any, delta: Any) -> float:
        """The Lyapunov function V (B5) at any state."""
        t = _validate_time(t)
        arrays = self._state_arrays(x, v, theta_hat, beta_hat, delta)
        with self._locked():
            return self._core.lyapunov(t, *arrays)

    def reset(self) -> None:
        """Back to the scenario's initial state; nothing recorded."""
        with self._locked():
            self._core.reset()
            self._dt = None
            self._records = []
            self._layout = None

    def result(self) -> Result:
        """Everything recorded so far. The arrays are shared with the simulation (one copy in
        memory, whatever the number of calls): treat them as read-only."""
        with self._locked():
            return self._result()

    def forget_records(self) -> None:
        """Drops what has been recorded so far (the Simulation's state and run-wide extremes stay):
        for long runs processed in segments, so that memory does not grow with the run's length.
        Results returned earlier keep their arrays."""
        with self._locked():
            self._core.take_recording()
            self._records = []

    def _result(self) -> Result:
        fresh = self._core.take_recording()
        if len(fresh["t"]):
            self._records.append(fresh)
        if len(self._records) > 1:
            # A continued run: join the parts once, then keep only the joined copy.
            joined = {k: np.concatenate([r[k] for r in self._records]) for k in self._records[0]}
            self._records = [joined]
        arrays = dict(self._records[0]) if self._records else dict(fresh)
        for a in arrays.values():
            a.flags.writeable = False
        return Result(self.scenario, self._dt or 0.0, arrays, complete=self._core.finished, info=self._core.run_info())

    def run(self, t_end: float, dt: float, record_every: int = 1, progress: bool = False,
            record: Iterable[str] | None = None, method: str = "rk4", rtol: float = 1e-6,
            atol: float = 1e-9, control_period: float | None = None, measurement_noise: float = 0.0,
            latency: int = 0, noise_seed: int = 0) -> Result:
        """Integrates to t_end, recording steps 0, record_every, 2 record_every, ... and the last.

        method="rk4" (the default): round(t_end / dt) classical RK4 steps, step k at time k * dt.
        method="dopri5": Dormand-Prince 5(4) with error control (error norm over the whole state,
        scaled by atol + rtol |y|), step rejection and a PI step-size controller; dt is then the
        recording grid and the first step's guess, and the records at k * dt * record_every (and
        t_end) come from the method's dense output. `record` picks the per-agent fields (default:
        all of x, v, tau, zeta, theta_hat, beta_hat, delta). The result's peak_tau, closest_distance,
        worst_violation (and their times and agents) are extremes over every step, whatever is
        recorded.

        control_period=h (a whole multiple of dt) runs the sampled-data loop instead: at each tick
        t_k = k h the controller computes the input and its estimates' rates from the state at t_k
        (as seen with Gaussian `measurement_noise` of that standard deviation on x and v, seeded by
        `noise_seed`), the input acts `latency` whole periods later and is held (zero-order hold)
        while RK4 integrates the plant with step dt, and the estimates advance at the end of each
        period by `SwarmController.update`'s rule. Its recorded tau is the input held on the plant,
        and its peaks are over the ticks. None keeps the continuous-time loop, bit for bit.

        On an error or Ctrl-C the exception carries `.result`, what was recorded up to the last good
        step."""
        t_end, dt, record_every, fields = _run_arguments(t_end, dt, record_every, record)
        method = v.choice("method", method, METHODS)
        rtol = v.scalar("rtol", rtol, minimum=0.0)
        atol = v.scalar("atol", atol, minimum=0.0)
        sampled = dict(
            control_period=None if control_period is None else v.scalar("control_period", control_period),
            measurement_noise=v.scalar("measurement_noise", measurement_noise),
            latency=v.count("latency", latency, minimum=0),
            noise_seed=v.count("noise_seed", noise_seed, minimum=0, maximum=2**64 - 1),
        )
        with self._locked():
            return self._run(t_end, dt, record_every, progress, fields, method, rtol, atol, sampled)

    def _run(self, t_end, dt, record_every, progress, fields, method, rtol, atol, sampled) -> Result:
        try:
            self._core.start(t_end, dt, record_every, fields, method, rtol, atol, **sampled)
        except KeyboardInterrupt as exc:
            exc.result = self._result()  # type: ignore[attr-defined]
            raise
        # A new recording layout starts the recording over, in the core and here (after the core
        # accepted the run: a refused call changes nothing).
        layout = (tuple(fields), record_every)
        if self._layout != layout:
            self._records = []
        self._layout = layout
        self._dt = dt
        total = self._core.total_steps
        assert total is not None  # the core plans the run in start()
        bar = progress_bar(total, initial=self._core.step, unit="step", desc="regiontrack") if progress else None
        chunk = 1
        try:
            while not self._core.finished:
                began = time.perf_counter()
                taken = self._core.advance(chunk)
                elapsed = time.perf_counter() - began
                if bar is not None:
                    bar.update(taken)
                # Aim each chunk at ~0.1 s so Ctrl-C and the bar answer quickly, whatever N is.
                chunk = max(1, min(4 * chunk, int(taken * _CHUNK_SECONDS / max(elapsed, 1e-9))))
                if self._on_chunk is not None:
                    self._on_chunk()
        except BaseException as exc:
            exc.result = self._result()  # type: ignore[attr-defined]
            raise
        finally:
            if bar is not None:
                bar.close()
        return self._result()


class _Held:
    """The Simulation's lock, taken without waiting: a second thread is told, not blocked."""

    def __init__(self, lock: threading.Lock):
        self._lock = lock

    def __enter__(self) -> None:
        if not self._lock.acquire(blocking=False):
            raise RuntimeError("this Simulation is already running in another thread")

    def __exit__(self, *exc: Any) -> None:
        self._lock.release()


#: How `run` may advance the closed loop.
METHODS = ("rk4", "dopri5")


def _restore(scenario: Scenario, dt: float | None, step: int, state: dict[str, np.ndarray]) -> Simulation:
    sim = Simulation(scenario)
    if step:
        if dt is None:
            raise ValueError(f"Simulation pickle: a state at step {step} without the dt of its run")
        # Put the state back at step `step` of a run with this dt (nothing recorded).
        sim._core.restore(dt, step, state["x"], state["v"], state["theta_hat"], state["beta_hat"], state["delta"])
        sim._dt = dt
    return sim


def _run_arguments(t_end: Any, dt: Any, record_every: Any, record: Any):
    """Checks run()'s arguments' types: t_end >= 0 and dt > 0 real numbers, record_every an integer
    >= 1, record None, a field name or an iterable of field names."""
    t_end = v.scalar("t_end", t_end, minimum=0.0)
    dt = v.scalar("dt", dt, minimum=0.0, strict=True)
    record_every = v.count("record_every", record_every, maximum=2**63 - 1)
    if record is None:
        fields = list(FIELDS)
    elif isinstance(record, str):
        fields = [v.choice("record", record, FIELDS)]
    else:
        try:
            items = list(record)
        except TypeError as exc:
            raise TypeError(
                f"record: expected None, a field name or an iterable of field names among {FIELDS}, "
                f"got {v.describe(record)}"
            ) from exc
        fields = [v.choice("record", f, FIELDS) for f in items]
    # The step cap (round(t_end / dt) <= 1e12) and the memory budget are the core's rules.
    return t_end, dt, record_every, fields


def _validate_time(t: Any) -> float:
    return v.scalar("t", t)


def simulate(scenario: Scenario, t_end: float, dt: float, record_every: int = 1, progress: bool = False,
             record: Iterable[str] | None = None, method: str = "rk4", rtol: float = 1e-6,
             atol: float = 1e-9, control_period: float | None = None, measurement_noise: float = 0.0,
             latency: int = 0, noise_seed: int = 0) -> Result:
    """Runs `scenario` from its initial state: `Simulation(scenario).run(...)` (see there)."""
    return Simulation(scenario).run(t_end, dt, record_every=record_every, progress=progress, record=record,
                                    method=method, rtol=rtol, atol=atol, control_period=control_period,
                                    measurement_noise=measurement_noise, latency=latency, noise_seed=noise_seed)
