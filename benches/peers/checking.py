"""Cross-checks of the peers: random check scenarios and states, and the error measure.

A check puts the agents on a jittered lattice in T-space, so that every agent has pairs inside the
sensing range R = 1 and none is near r = 0.4: spacing 0.8, jitter 0.1 per axis for one evaluation;
0.9 and 0.05 for a trajectory, where the repulsion's stiffness at small distances would otherwise ask
for a smaller dt than the seed's 0.01. The region moves so that
x_o', s' and phi' are all non-zero at once (every term of A' and A''), with the Ball off-centre and
smaller than the swarm (the region potential acts on the outer agents). The states have random
velocities and estimates.

The error of a term is max |a - b| / max |b| over all its entries (b the reference's): relative to
the term's scale, so that entries near zero do not dominate.
"""
from __future__ import annotations

import math
import os
import sys

import numpy as np

import regiontrack as rt

from . import common

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tests"))
import reference  # noqa: E402  (tests/reference.py, the NumPy oracle)

#: The largest error the peers may have against the reference and regiontrack.
TOLERANCE = 1e-9
#: Trajectory checks: RK4 steps of DT (long enough for the Verlet list to be rebuilt).
STEPS, DT = 40, 0.01
#: The fields of a state, in `reference.initial_state`'s order.
STATE = ("x", "v", "theta_hat", "beta_hat", "delta")
#: regiontrack's `Terms` names of the reference's terms it also returns.
REGIONTRACK_TERMS = dict(zeta="zeta", xr_dot="xr_dot", xr_ddot="xr_ddot", s="s", tau="tau", v_dot="v_dot",
                         theta_hat_dot="theta_hat_dot", beta_hat_dot="beta_hat_dot", delta_dot="delta_dot",
                         P_G="region_energy")


#: The terms of tests/reference.py's obstacle potential (U_O, and its gradient in the law).
OBSTACLE_TERMS = ("U_O", "obstacle")


def error(value, expected) -> float:
    """max |value - expected| / max |expected| (0 when both are 0)."""
    value, expected = np.asarray(value, dtype=float), np.asarray(expected, dtype=float)
    scale = np.max(np.abs(expected))
    difference = np.max(np.abs(value - expected))
    return float(difference / scale) if scale > 0 else float(difference)


def motion(dim: int) -> rt.Motion:
    """Centre, scale and angle all moving on [0, 20] s."""
    center = np.zeros((2, dim))
    center[1, :2] = [0.9, -0.5]
    scale = np.ones((2, dim))
    scale[1] = [1.3, 0.8, 1.1][:dim]
    return rt.Motion(center=rt.Keyframes([0.0, 20.0], center), scale=rt.Keyframes([0.0, 20.0], scale),
                     angle=rt.Keyframes([0.0, 20.0], [0.2, 0.9]))


def _positions_at(n: int, dim: int, t: float, region_motion: rt.Motion, spacing: float, jitter: float,
                  rng) -> np.ndarray:
    """x of n agents whose T at time t lie on a jittered lattice around the origin."""
    side = math.ceil(n ** (1.0 / dim) - 1e-9)
    lattice = rt.scenarios.grid((side,) * dim, spacing, np.zeros(dim))[:n]
    transformed = lattice + rng.uniform(-jitter, jitter, size=lattice.shape)
    frame = reference.transform(region_motion, t, dim)
    return transformed @ frame["A_inv"].T + frame["x_o"]


def scenario(n: int, dim: int, potential: str, seed: int) -> rt.Scenario:
    """A check scenario whose initial state has random velocities and estimates."""
    rng = np.random.default_rng(seed)
    region_motion = motion(dim)
    positions = _positions_at(n, dim, 0.0, region_motion, 0.9, 0.05, rng)
    half_extent = 0.45 * math.ceil(n ** (1.0 / dim) - 1e-9)
    center = np.array([0.3, -0.2, 0.1][:dim])
    radius = 0.85 * half_extent
    region = rt.Region([rt.Ball(radius, center)], region_motion)
    params = dict(rt.scenarios.SEED_PARAMETERS)
    # The seed's k_g scaled to the region's size as rt.scenarios.swarm does. The quadratic force
    # 2 k_g f grad f grows as |T|^3 outside: a quarter of the seed's experiment-2 k_g (0.02) keeps
    # the corners of the lattice within what dt = 0.01 follows.
    params["k_g"] = (0.005 if potential == "quadratic" else 0.2) * (4.0 / radius) ** 2
    params.update(mass_hat=rng.uniform(0.3, 0.7, n), damping_hat=rng.uniform(-0.2, 0.2, n),
                  beta_hat=rng.uniform(0.0, 0.5, n), delta=rng.uniform(0.5, 10.0, n))
    return rt.Scenario(positions, region, velocities=rng.normal(0.0, 0.3, (n, dim)), potential=potential, **params)


def random_state(sc: rt.Scenario, seed: int) -> tuple[float, tuple[np.ndarray, ...]]:
    """(t, state): a time in (0, 20) and a state at it with random velocities and estimates."""
    rng = np.random.default_rng(seed)
    n, dim = sc.n_agents, sc.dim
    t = float(rng.uniform(0.5, 19.5))
    x = _positions_at(n, dim, t, sc.region.motion, 0.8, 0.1, rng)
    theta_hat = np.column_stack([rng.uniform(0.3, 0.7, n), rng.uniform(-0.2, 0.2, n)])
    return t, (x, rng.normal(0.0, 0.5, (n, dim)), theta_hat, rng.uniform(0.0, 0.5, n), rng.uniform(0.5, 10.0, n))


def coverage(sc: rt.Scenario, t: float, state) -> tuple[float, float]:
    """(fraction of agents outside the region, pairs within the sensing range per agent) at (t, state):
    what a check at that state exercises."""
    terms = reference.evaluate(sc, t, *state, pairs="kdtree")
    pairs = reference.cKDTree(terms["T"]).query_pairs(sc.sensing_range, output_type="ndarray")
    return float(np.mean(terms["P_G"] > 0)), len(pairs) / sc.n_agents


def evaluation_errors(peer, sc: rt.Scenario, t: float, state, regiontrack: bool = True) -> dict[str, dict[str, float]]:
    """The peer's errors at (t, state): {"reference": on every term tests/reference.py returns (the
    transform's parts as transform.A, ...), "regiontrack": on every term regiontrack's
    `Simulation.evaluate` returns (with `regiontrack`)}."""
    expected = reference.evaluate(sc, t, *state, pairs="kdtree")
    got = peer.evaluate(t, *state)
    # The peers implement the seed's closed loop, without obstacles: the reference's obstacle terms
    # must then be zero, and are checked against zero.
    got = {**{name: np.zeros_like(expected[name]) for name in OBSTACLE_TERMS}, **got}
    errors = {"reference": {name: error(got[name], value) for name, value in expected.items() if name != "transform"}}
    frame, origin = common.frame(*peer.p.motion, t)  # the frame both peers use
    for name, value in (("A", frame[0]), ("A_dot", frame[1]), ("A_ddot", frame[2]), ("A_inv", frame[3]),
                        ("x_o", origin[0]), ("x_o_dot", origin[1])):
        errors["reference"]["transform." + name] = error(value, expected["transform"][name])
    if regiontrack:
        terms = rt.Simulation(sc).evaluate(t, *state)
        errors["regiontrack"] = {name: error(got[name], getattr(terms, rt_name))
                                 for name, rt_name in REGIONTRACK_TERMS.items()}
    return errors


def trajectory_errors(peer, sc: rt.Scenario, regiontrack: bool = True) -> dict[str, dict[str, float]]:
    """The errors of the peer's state after STEPS RK4 steps from the initial state: {"reference":
    against reference.rk4, "regiontrack": against rt.simulate (with `regiontrack`)}."""
    got = peer.simulate(STEPS, DT)
    expected = reference.rk4(sc, STEPS * DT, DT, record_every=STEPS, pairs="kdtree")
    errors = {"reference": {name: error(got[name], expected[name][-1]) for name in STATE}}
    if regiontrack:
        result = rt.simulate(sc, STEPS * DT, DT, record_every=STEPS, record=STATE)
        errors["regiontrack"] = {name: error(got[name], getattr(result, name)[-1]) for name in STATE}
    return errors
