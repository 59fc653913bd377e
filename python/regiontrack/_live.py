"""Live controllers: the scenario's control law run by a real controller at a fixed rate, on measured
states, with its estimates advanced in discrete time (the Rust core's `live` module).

A control period of length h is, for every robot::

    tau = ctrl.command(t_k, x, v)   # measured at t_k; held on the robots until the next tick
    ctrl.update(h)                  # theta_hat += h theta_hat', beta_hat += h beta_hat',
                                    # delta = delta_min + (delta - delta_min) exp(-k_delta h)

with the rates theta_hat', beta_hat' of that command. `SwarmController` serves every robot from a base
station and finds the neighbours itself; `RobotController` serves one robot given the neighbours it
sees, and returns bitwise what `SwarmController` returns for that robot: both sum the pair terms of
the neighbours within the sensing range (|T_i - T_j| < sensing_range, in T-space as in the law) in one
order that does not depend on how they are numbered or listed.

The disturbance acts on the plant and is not the controller's: `command` returns tau only. Commands
run without the GIL and, once warmed up, allocate nothing but the returned array (pass `out=` to
reuse one); the swarm controller's neighbour list is rebuilt (its cell list allocated anew) only when
robots have moved farther than its skin, 0.3 sensing ranges, since the last build.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from . import _core
from . import _validate as checks
from ._scenario import Scenario
from ._simulation import core_arguments


def _measured(name: str, value: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    """`value` as a C-contiguous float64 array of `shape`. An array that already is one is passed as
    it is (the core checks that every value is finite and names the argument); anything else gets
    the full check."""
    if (isinstance(value, np.ndarray) and value.dtype == np.float64 and value.flags.c_contiguous
            and value.ndim == len(shape) and all(w is None or g == w for g, w in zip(value.shape, shape))):
        return value
    return checks.float_array(name, value, shape)


def _output(out: Any, shape: tuple[int, ...], *inputs: np.ndarray) -> np.ndarray:
    """A new array of `shape`, or `out` if it is a writeable C-contiguous float64 one that overlaps
    none of the `inputs`."""
    if out is None:
        return np.empty(shape)
    if not (isinstance(out, np.ndarray) and out.dtype == np.float64 and out.shape == shape
            and out.flags.c_contiguous and out.flags.writeable):
        raise TypeError(f"out: expected None or a writeable C-contiguous float64 array of shape {shape}, "
                        f"got {checks.describe(out)}")
    if any(np.may_share_memory(out, a) for a in inputs):
        raise ValueError("out: expected an array that does not overlap the measured states")
    return out


def _scenario(scenario: Any) -> Scenario:
    if not isinstance(scenario, Scenario):
        raise TypeError(f"scenario: expected a regiontrack.Scenario, got {type(scenario).__name__}")
    return scenario


class SwarmController:
    """The controller of every robot of `scenario`, for a base station: it holds the region, the gains
    and every robot's estimates (initially the scenario's mass_hat, damping_hat, beta_hat, delta).

    `command(t, x, v)` returns the inputs tau (N, n) at measured positions and velocities x, v (N, n),
    using the estimates held; it finds the neighbours itself (the simulator's broadphase) and changes no
    estimate. `update(dt)` then advances the estimates over the control period dt (module doc)."""

    def __init__(self, scenario: Scenario):
        self.scenario = _scenario(scenario)
        self._core = _core.LiveSwarm(**core_arguments(scenario))
        self._shape = (scenario.n_agents, scenario.dim)

    @property
    def n_agents(self) -> int:
        return self._shape[0]

    @property
    def dim(self) -> int:
        return self._shape[1]

    def command(self, t: float, x: Any, v: Any, out: np.ndarray | None = None) -> np.ndarray:
        """tau (N, n) at time t from measured x, v (N, n), written into `out` if given. The rates of the
        estimates are kept for the next `update`. Raises CollisionError if two robots are at or inside
        min_distance in T-space (the law is singular there); a refused call changes nothing."""
        t = checks.scalar("t", t)
        x = _measured("x", x, self._shape)
        v = _measured("v", v, self._shape)
        out = _output(out, self._shape, x, v)
        self._core.command(t, x, v, out)
        return out

    def update(self, dt: float) -> None:
        """Advances every robot's estimates over one control period dt > 0 from the rates of the last
        `command`: theta_hat += dt theta_hat', beta_hat += dt beta_hat', and
        delta = delta_min + (delta - delta_min) exp(-k_delta dt). RuntimeError if no command came since
        the last update (or `set_estimates`)."""
        self._core.update(checks.scalar("dt", dt, minimum=0.0, strict=True))

    def estimates(self) -> dict[str, np.ndarray]:
        """Copies of the estimates: theta_hat (N, p) in the plant's layout (`Scenario.parameter_names`,
        [mass, damping] for Appendix C's plant), beta_hat (N,), delta (N,)."""
        return dict(self._core.estimates())

    def set_estimates(self, theta_hat: Any = None, beta_hat: Any = None, delta: Any = None) -> None:
        """Replaces the estimates given (None keeps one): theta_hat (N, p) finite, beta_hat (N,) >= 0,
        delta (N,) >= 0 (each also as one number for every robot). The next `update` needs a new
        `command`, the last one's rates belonging to the old estimates."""
        n = self.n_agents
        now = self.estimates()
        p = len(self.scenario.parameter_names)
        theta_hat = now["theta_hat"] if theta_hat is None else _broadcast("theta_hat", theta_hat, (n, p))
        beta_hat = now["beta_hat"] if beta_hat is None else checks.per_agent("beta_hat", beta_hat, n, minimum=0.0)
        delta = now["delta"] if delta is None else checks.per_agent("delta", delta, n, minimum=0.0)
        self._core.set_estimates(np.ascontiguousarray(theta_hat), np.ascontiguousarray(beta_hat),
                                 np.ascontiguousarray(delta))

    def __repr__(self) -> str:
        return f"SwarmController(N={self.n_agents}, dim={self.dim})"


def _broadcast(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    """An array of `shape`, or one row of it for every robot."""
    if np.ndim(value) == len(shape) - 1:
        return np.broadcast_to(checks.float_array(name, value, shape[1:]), shape)
    return checks.float_array(name, value, shape)


class RobotController:
    """The controller of robot `i` of `scenario` alone, for its on-board computer: its gains and
    estimates (initially the scenario's).

    `command(t, x_i, v_i, neighbour_x, neighbour_v)` returns tau_i (n,) from the robot's measured
    position and velocity (n,) and those of the neighbours it can see (K, n), K >= 0, in any order;
    neighbours at |T_i - T_j| >= sensing_range are ignored. For the same inputs it returns exactly
    (bitwise) what `SwarmController` returns for row i. `update(dt)` as `SwarmController.update`."""

    def __init__(self, scenario: Scenario, i: int):
        self.scenario = _scenario(scenario)
        i = checks.count("i", i, minimum=0, maximum=scenario.n_agents - 1)
        self._core = _core.LiveRobot(i, **core_arguments(scenario))
        self._dim = scenario.dim

    @property
    def index(self) -> int:
        """The robot's number i in the scenario."""
        return self._core.index

    @property
    def dim(self) -> int:
        return self._dim

    def command(self, t: float, x: Any, v: Any, neighbour_x: Any, neighbour_v: Any,
                out: np.ndarray | None = None) -> np.ndarray:
        """tau_i (n,) at time t, written into `out` if given. Raises CollisionError naming the
        neighbour (its row in neighbour_x) if one is at or inside min_distance; a refused call changes
        nothing."""
        d = self._dim
        t = checks.scalar("t", t)
        x = _measured("x", x, (d,))
        v = _measured("v", v, (d,))
        neighbour_x = _measured("neighbour_x", _rows_of(neighbour_x, d), (None, d))
        neighbour_v = _measured("neighbour_v", _rows_of(neighbour_v, d), (neighbour_x.shape[0], d))
        out = _output(out, (d,), x, v, neighbour_x, neighbour_v)
        self._core.command(t, x, v, neighbour_x, neighbour_v, out)
        return out

    def update(self, dt: float) -> None:
        """Advances the estimates over one control period dt > 0 (see `SwarmController.update`)."""
        self._core.update(checks.scalar("dt", dt, minimum=0.0, strict=True))

    def estimates(self) -> dict[str, Any]:
        """Copies of the estimates: theta_hat (p,) in the plant's layout, beta_hat and delta (floats)."""
        return dict(self._core.estimates())

    def set_estimates(self, theta_hat: Any = None, beta_hat: Any = None, delta: Any = None) -> None:
        """Replaces the estimates given (None keeps one): theta_hat (p,) finite, beta_hat >= 0,
        delta >= 0. The next `update` needs a new `command`."""
        now = self.estimates()
        p = len(self.scenario.parameter_names)
        theta_hat = now["theta_hat"] if theta_hat is None else checks.float_array("theta_hat", theta_hat, (p,))
        beta_hat = now["beta_hat"] if beta_hat is None else checks.scalar("beta_hat", beta_hat, minimum=0.0)
        delta = now["delta"] if delta is None else checks.scalar("delta", delta, minimum=0.0)
        self._core.set_estimates(np.ascontiguousarray(theta_hat), np.array(beta_hat, dtype=np.float64),
                                 np.array(delta, dtype=np.float64))

    def __repr__(self) -> str:
        return f"RobotController(i={self.index}, dim={self.dim})"


def _rows_of(value: Any, d: int) -> Any:
    """No neighbours may be given as any empty sequence ([] or an array of size 0)."""
    if isinstance(value, (list, tuple)) and len(value) == 0:
        return np.empty((0, d))
    if isinstance(value, np.ndarray) and value.size == 0 and value.ndim == 1:
        return np.empty((0, d))
    return value
