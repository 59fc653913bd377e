"""The seed's experiments (the paper's Appendix C; docs/theory.md) and large swarms on feasible missions."""

from __future__ import annotations

from typing import Any

import numpy as np

from . import _core
from . import _validate as v
from . import obstacles as _obstacles
from ._motion import INTERPOLATIONS, Keyframes, Motion
from ._scenario import DEFAULTS, Scenario
from ._shapes import Ball, Region
from .plants import MassDamper, Terrain

__all__ = ["DOORWAY_T_END", "EARTH_GRAVITY", "LONG_HORIZON", "LOW_GAINS", "PILLARS_T_END", "SEED_HILLS",
           "SEED_PARAMETERS", "T1", "T2", "doorway", "grid", "mission_time", "paper_2d", "paper_3d", "paper_aerial",
           "paper_hills", "paper_motion", "pillars_3d", "seed_motion", "swarm"]

#: Appendix C's common gains, plant and initial estimates: the Scenario defaults (one copy, in Rust).
SEED_PARAMETERS = {k: val for k, val in DEFAULTS.items() if k != "potential"}

#: The seed's third experiment: lower feedback and adaptation gains.
LOW_GAINS = dict(k_s=0.1, k_beta=0.05, k_delta=0.2, k_theta=0.05)

#: The robustness modifications recommended for long runs (docs/theory.md, section 10): the
#: sigma-modifications keep theta_hat and beta_hat bounded (beta_hat -> |s| / sigma_beta) and delta_min
#: keeps delta off the subnormal floor, so the estimates do not drift. The values are small so that the
#: seed's transient stays close to the unmodified law's: the robust term's floor delta_min leaves a
#: residual |zeta| that grows with it.
LONG_HORIZON = dict(sigma_theta=0.01, sigma_beta=0.1, delta_min=1e-5)

#: T1, T2 of the seed's motion: stretch on [0, T1], rotate on [T1, T2].
T1, T2 = _core.SEED_KNOTS


def seed_motion(dim: int = 2, time_scale: float = 1.0, interpolation: str = "linear") -> Motion:
    """The seed's motion (defined once, in the compiled core): x_o = [t/c - 4, 0(, 0)];
    s_x = 1 + t/(15c), s_y = 1 - t/(30c) on [0, 15c], then (2, 0.5) (s_z = 1); phi = 0 until 15c, linear
    to pi/2 at 30c, then held, with c = `time_scale` (1: the paper's).

    interpolation="cubic": the same waypoints joined by natural cubic splines, so nothing jumps at
    15c and 30c: scale and angle keyed at 0, 15c, 30c and once more, held, at 45c (after the seed's
    40 s run: a last keyframe inside a run is where the rates jump to the hold); the centre keeps the
    seed's straight line (docs/motion.md section 5)."""
    v.choice("interpolation", interpolation, INTERPOLATIONS)
    (ct, cv), (st, sv), (at, av) = _core.seed_keyframes(v.count("dim", dim, minimum=2),
                                                        v.scalar("time_scale", time_scale))
    linear = Motion(center=Keyframes(ct, cv), scale=Keyframes(st, sv), angle=Keyframes(at, av))
    if interpolation == "linear":
        return linear
    assert linear.scale is not None and linear.angle is not None
    times = np.array([0.0, T1, T2, 1.5 * T2]) * time_scale
    return Motion(center=linear.center, scale=Keyframes(times, linear.scale(times), "cubic"),
                  angle=Keyframes(times, linear.angle(times), "cubic"))


#: The name `seed_motion` had before 0.2 ("seed" names the paper's experiments in Rust and Python alike).
paper_motion = seed_motion


def grid(shape, spacing: float, center) -> np.ndarray:
    """Agents on a regular grid, row-major with the last axis fastest."""
    axes = [spacing * (np.arange(k) - (k - 1) / 2.0) for k in shape]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1) + np.asarray(center, dtype=float)


def paper_2d(potential: str = "logcosh", gains: str = "default", **overrides: Any) -> Scenario:
    """Experiments 1-3: 49 agents on a 7 x 7 grid (spacing 1.5, centred at (-4, 0)) in Ball(4).
    potential="quadratic" uses k_g = 0.02; gains="low" the seed's low gains. Any Scenario keyword in
    `overrides` replaces the seed's value (e.g. `paper_2d(**LONG_HORIZON)`)."""
    v.choice("potential", potential, ("logcosh", "quadratic"))
    v.choice("gains", gains, ("default", "low"))
    params: dict[str, Any] = dict(SEED_PARAMETERS)
    if potential == "quadratic":
        params["k_g"] = 0.02
    if gains == "low":
        params.update(LOW_GAINS)
    params.update(overrides)
    region = params.pop("region", Region([Ball(4.0)], seed_motion(2)))
    positions = params.pop("positions", grid((7, 7), 1.5, (-4.0, 0.0)))
    return Scenario(positions, region, potential=potential, **params)


def paper_3d(**overrides: Any) -> Scenario:
    """Experiment 4: 125 agents on a 5 x 5 x 5 grid (spacing 1.5, centred at (-4, 0, 0)) in Ball(4). Any
    Scenario keyword in `overrides` replaces the seed's value."""
    params: dict[str, Any] = dict(SEED_PARAMETERS, **overrides)
    region = params.pop("region", Region([Ball(4.0)], seed_motion(3)))
    positions = params.pop("positions", grid((5, 5, 5), 1.5, (-4.0, 0.0, 0.0)))
    return Scenario(positions, region, **params)


#: Hills on the seed's path (its centre x_o runs from (-4, 0) to (36, 0)): (height a, centre, width w)
#: in m, for `paper_hills`.
SEED_HILLS = ((0.6, (4.0, 1.0), 3.0), (0.5, (16.0, -1.5), 3.5), (-0.4, (27.0, 0.5), 3.0))

#: Gravity on the aerial robots of `paper_aerial` (m/s^2).
EARTH_GRAVITY = (0.0, 0.0, -9.81)


def paper_hills(**overrides: Any) -> Scenario:
    """Experiment 1 on uneven ground: the seed's 49 ground robots and region (`paper_2d`) driving over
    `SEED_HILLS`, a `regiontrack.plants.Terrain` (M(x) = m (I + grad h grad h^T), gravity 9.81 m/s^2
    along -z), with the seed's gains, masses and initial estimates. Any Scenario keyword in
    `overrides` replaces the seed's value."""
    return paper_2d(**{"plant": Terrain(SEED_HILLS), **overrides})


def paper_aerial(**overrides: Any) -> Scenario:
    """Experiment 4 flown: the seed's 125 robots and region (`paper_3d`) as aerial robots under gravity
    `EARTH_GRAVITY` with quadratic drag (c = 0.05 kg/m, estimated from 0), a
    `regiontrack.plants.MassDamper(drag=True, gravity=EARTH_GRAVITY)`: the law compensates gravity
    through the mass estimate, which starts at the seed's 0.5 kg for a 1 kg robot. Any Scenario keyword
    in `overrides` replaces the seed's value."""
    return paper_3d(**{"plant": MassDamper(drag=True, gravity=EARTH_GRAVITY), "drag": 0.05, **overrides})


def swarm(n: int, dim: int = 2, seed: int = 0) -> Scenario:
    """A large swarm on a mission that is feasible at every size: n robots at rest on a lattice of
    spacing 1 around x_o(0) = (-4, 0[, 0]), each coordinate jittered by at most 0.05 (so lattice
    neighbours start >= 0.82 apart, far from min_distance = 0.4), inside Ball(D) with
    D = 0.75 n^(1/dim), k_g = 0.2 (4 / D)^2 (the seed's stiffness at any size) and the seed's other
    gains.

    The region follows the seed's motion with its time axis slowed c = max(1, D/4)-fold, so no robot
    is asked for more than the seed's speeds (the seed's Ball has D = 4): it stretches on [0, 15c] and
    turns on [15c, 30c]; the whole mission is 40c s (e.g. n = 2e4 in 2-D: D = 106, c = 26.5, 1,060 s).
    The positions come from the compiled core's generator (splitmix64), the same as the Rust preset
    `presets::swarm`."""
    n = v.count("n", n)
    dim = v.count("dim", dim, minimum=2)
    if dim not in (2, 3):
        raise ValueError(f"dim: expected 2 or 3, got {dim}")
    seed = v.count("seed", seed, minimum=0, maximum=2**64 - 1)
    radius, time_scale = _core.mission_scales(n, dim)
    params: dict[str, Any] = dict(SEED_PARAMETERS, k_g=0.2 * (4.0 / radius) ** 2)
    return Scenario(_core.lattice(n, dim, seed), Region([Ball(radius)], seed_motion(dim, time_scale)), **params)


def mission_time(n: int, dim: int = 2) -> float:
    """The length 40c s of `swarm(n, dim)`'s mission (the seed's 40 s, slowed c-fold)."""
    return 40.0 * _core.mission_scales(v.count("n", n), v.count("dim", dim, minimum=2))[1]


#: The length of `doorway()`'s mission: squeeze on [0, 10], through the gap on [10, 40], widen on
#: [40, 48], then at rest (where the obstacle term's Lyapunov argument holds, docs/theory.md section 18).
DOORWAY_T_END = 60.0

#: The length of `pillars_3d()`'s mission: at rest on [0, 5], across the pillars on [5, 35], then at rest.
PILLARS_T_END = 50.0


def doorway(**overrides: Any) -> Scenario:
    """The seed's 2-D swarm (49 robots on the 7 x 7 grid of `paper_2d`, Ball(4), the seed's gains)
    squeezing through a doorway: two walls (Capsules of radius 0.15 along x = 6, from |y| = 2.15 out to
    |y| = 12) leave a gap 4 m wide. The region squeezes to semi-axes (8, 2) m (scale (2, 0.5)) while its
    centre waits at (-4, 0) on [0, 10] s, moves to (16, 0) on [10, 40] s, widens back to Ball(4) on
    [40, 48] s and then rests, until `DOORWAY_T_END` = 60 s. Its edge meets the walls, so the robots
    nearest them feel the obstacle term (k_o = 0.5, obstacle_range = 0.6 m, clearance = 0.1 m: the
    defaults) while the pair term keeps them apart; the run is collision-free at dt = 0.01 and ends
    with every robot inside, past the walls. Any Scenario keyword in `overrides` replaces the preset's."""
    center = Keyframes([0.0, 10.0, 40.0, DOORWAY_T_END], [[-4.0, 0.0], [-4.0, 0.0], [16.0, 0.0], [16.0, 0.0]])
    scale = Keyframes([0.0, 10.0, 40.0, 48.0, DOORWAY_T_END],
                      [[1.0, 1.0], [2.0, 0.5], [2.0, 0.5], [1.0, 1.0], [1.0, 1.0]])
    radius, wall_x, half_gap = 0.15, 6.0, 2.0
    walls = [_obstacles.Capsule([wall_x, sign * (half_gap + radius)], [wall_x, sign * 12.0], radius)
             for sign in (1.0, -1.0)]
    params: dict[str, Any] = dict(region=Region([Ball(4.0)], Motion(center=center, scale=scale)), obstacles=walls)
    params.update(overrides)
    return paper_2d(**params)


def pillars_3d(**overrides: Any) -> Scenario:
    """The seed's 3-D swarm (125 robots on the 5 x 5 x 5 grid of `paper_3d`, Ball(4), the seed's gains)
    crossing a room of three vertical pillars (Capsules of radius 0.3 along z, at (5, +-2) and (9, 0),
    from z = -10 to 10). The region's centre rests at (-4, 0, 0) on [0, 5] s, moves to (16, 0, 0) on
    [5, 35] s and rests until `PILLARS_T_END` = 50 s; the region passes over the pillars, the robots go
    round them (the obstacle defaults: k_o = 0.5, obstacle_range = 0.6 m, clearance = 0.1 m). The run is
    collision-free at dt = 0.01 and ends with every robot inside. Any Scenario keyword in `overrides`
    replaces the preset's."""
    center = Keyframes([0.0, 5.0, 35.0, PILLARS_T_END],
                       [[-4.0, 0.0, 0.0], [-4.0, 0.0, 0.0], [16.0, 0.0, 0.0], [16.0, 0.0, 0.0]])
    pillars = [_obstacles.Capsule([x, y, -10.0], [x, y, 10.0], 0.3) for x, y in ((5.0, 2.0), (5.0, -2.0), (9.0, 0.0))]
    params: dict[str, Any] = dict(region=Region([Ball(4.0)], Motion(center=center)), obstacles=pillars)
    params.update(overrides)
    return paper_3d(**params)


def __dir__() -> list:
    # The public names only: the module's imports are not part of its interface.
    return list(__all__)
