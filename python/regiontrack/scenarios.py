"""The seed's experiments (Appendix C, as SPEC.md fixes them) and large swarms for benchmarks."""
from __future__ import annotations

import math

import numpy as np

from ._scenario import Ball, Keyframes, Motion, Region, Scenario
from . import _validate as v

#: Appendix C's common gains, plant and initial estimates.
SEED_PARAMETERS = dict(
    k_g=0.2, k_p=0.5, sensing_range=1.0, min_distance=0.4, k_s=1.0, k_beta=0.1, k_delta=0.5, k_theta=0.1,
    alpha=1.0, mass=1.0, damping=0.5, mass_hat=0.5, damping_hat=0.0, beta_hat=0.0, delta=10.0,
    disturbance_amplitude=0.1, disturbance_frequency=1.0,
)

#: The seed's third experiment: lower feedback and adaptation gains.
LOW_GAINS = dict(k_s=0.1, k_beta=0.05, k_delta=0.2, k_theta=0.05)

#: T1, T2 of the seed's motion: stretch on [0, T1], rotate on [T1, T2].
T1, T2 = 15.0, 30.0


def paper_motion(dim: int = 2) -> Motion:
    """x_o = [t - 4, 0(, 0)]; s_x = 1 + t/15, s_y = 1 - t/30 on [0, 15], then (2, 0.5) (s_z = 1);
    phi = 0 until 15, linear to pi/2 at 30, then held."""
    # x_o moves at unit speed for as long as anyone simulates; one far keyframe keeps its rate 1.
    far = 1.0e6
    center = np.zeros((2, dim))
    center[:, 0] = [-4.0, far - 4.0]
    scale = np.ones((2, dim))
    scale[1, :2] = [2.0, 0.5]
    return Motion(
        center=Keyframes([0.0, far], center),
        scale=Keyframes([0.0, T1], scale),
        angle=Keyframes([T1, T2], [0.0, math.pi / 2]),
    )


def grid(shape, spacing: float, center) -> np.ndarray:
    """Agents on a regular grid, row-major with the last axis fastest."""
    axes = [spacing * (np.arange(k) - (k - 1) / 2.0) for k in shape]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1) + np.asarray(center, dtype=float)


def paper_2d(potential: str = "logcosh", gains: str = "default") -> Scenario:
    """Experiments 1-3: 49 agents on a 7 x 7 grid (spacing 1.5, centred at (-4, 0)) in Ball(4).
    potential="quadratic" uses k_g = 0.02; gains="low" the seed's low gains."""
    v.choice("potential", potential, ("logcosh", "quadratic"))
    v.choice("gains", gains, ("default", "low"))
    params = dict(SEED_PARAMETERS)
    if potential == "quadratic":
        params["k_g"] = 0.02
    if gains == "low":
        params.update(LOW_GAINS)
    region = Region([Ball(4.0)], paper_motion(2))
    return Scenario(grid((7, 7), 1.5, (-4.0, 0.0)), region, potential=potential, **params)


def paper_3d() -> Scenario:
    """Experiment 4: 125 agents on a 5 x 5 x 5 grid (spacing 1.5, centred at (-4, 0, 0)) in Ball(4)."""
    region = Region([Ball(4.0)], paper_motion(3))
    return Scenario(grid((5, 5, 5), 1.5, (-4.0, 0.0, 0.0)), region, **SEED_PARAMETERS)


def swarm(n: int, dim: int = 2, seed: int = 0) -> Scenario:
    """A large swarm for benchmarks: n agents on a jittered lattice of spacing 1.0 around
    (-4, 0[, 0]) in Ball(D), D = 0.75 n^(1/dim), k_g = 0.2 (4 / D)^2 (the seed's stiffness at any
    size), the seed's motion and gains.

    The region stretches at 1/15 per second, so robots far from its centre are asked for speeds up
    to D / 20 m/s from rest; in 2-D above ~10^5 robots the outermost ones then need a smaller dt than
    0.01 after the first ~0.1 s (they end in a CollisionError, not in NaN). 3-D swarms are compact
    enough (D = 75 at 10^6)."""
    n = v.count("n", n)
    dim = v.count("dim", dim, minimum=2)
    if dim not in (2, 3):
        raise ValueError(f"dim: expected 2 or 3, got {dim}")
    side = math.ceil(n ** (1.0 / dim) - 1e-9)
    lattice = grid((side,) * dim, 1.0, np.zeros(dim))[:n]
    rng = np.random.default_rng(seed)
    # A small jitter (at most 0.05 per axis): lattice neighbours start just inside the sensing
    # range, where the repulsion is gentle; a larger one would start pairs near min_distance,
    # where it is stiff enough to need a much smaller dt.
    positions = lattice + rng.uniform(-0.05, 0.05, size=lattice.shape)
    positions[:, 0] -= 4.0
    radius = 0.75 * n ** (1.0 / dim)
    params = dict(SEED_PARAMETERS, k_g=0.2 * (4.0 / radius) ** 2)
    return Scenario(positions, Region([Ball(radius)], paper_motion(dim)), **params)
