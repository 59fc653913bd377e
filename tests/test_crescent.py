"""The crescent base shape (a ball less an off-centre ball): its constraints against NumPy, its
outline on the boundary, its checks in the core, and a concentric crescent running bit for bit as
the ring it then is."""
from __future__ import annotations

import numpy as np
import pytest

import regiontrack as rt
from regiontrack._crescent import Crescent


def test_constraints_are_the_ball_and_the_hole():
    shape = Crescent(2.0, [0.0, 0.5], 1.5, [1.0, 0.0])
    T = np.random.default_rng(3).uniform(-3, 3, (400, 2))
    f = shape.constraints(T)
    np.testing.assert_allclose(f[:, 0], np.sum((T - [0.0, 0.5]) ** 2, axis=1) - 4.0, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(f[:, 1], 2.25 - np.sum((T - [1.0, 0.0]) ** 2, axis=1), rtol=1e-14, atol=1e-14)
    inside = (f <= 0).all(axis=1)
    assert inside.any() and not inside.all()
    assert shape.to_dict() == {"kind": "crescent", "radius": 2.0, "center": [0.0, 0.5], "hole_radius": 1.5,
                               "hole_center": [1.0, 0.0]}
    assert shape.dim() == 2


@pytest.mark.parametrize("n", [2, 3])
def test_outline_lies_on_the_crescent_boundary(n):
    shape = Crescent(2.0, np.zeros(n), 1.5, np.eye(n)[0])
    curves = shape.outline(n, points=181, lines=6)
    finite = [c[np.isfinite(c).all(axis=1)] for c in curves]
    assert all(len(c) > 10 for c in finite)
    for c in finite:
        np.testing.assert_allclose(shape.constraints(c).max(axis=1), 0.0, atol=1e-9)
    # Both circles contribute: the outer arc and the hole's arc inside the ball.
    assert np.isnan(curves[0]).any() and np.isnan(curves[-1]).any()


@pytest.mark.parametrize("args, match", [
    ((1.0, [0, 0], 2.5, [1, 0]), "Crescent.hole_radius.*leaves part of the ball"),
    ((0.0, [0, 0], 1.0, [1, 0]), "Crescent.radius"),
    ((1.0, [0, 0], -1.0, [1, 0]), "Crescent.hole_radius"),
    ((1.0, [0, 0], 1.0, [1, 0, 0]), "one length"),
])
def test_bad_crescents_are_refused_naming_the_argument(args, match):
    with pytest.raises(ValueError, match=match):
        Crescent(*args)


def test_a_concentric_crescent_runs_bit_for_bit_as_a_ring():
    positions = np.stack(np.meshgrid(np.arange(4) * 1.5, np.arange(4) * 1.5), -1).reshape(-1, 2) - [6.0, 2.0]
    runs = []
    for shape in (rt.Ring(1.0, 4.0), Crescent(4.0, [0.0, 0.0], 1.0, [0.0, 0.0])):
        runs.append(rt.simulate(rt.Scenario(positions, rt.Region([shape])), t_end=2.0, dt=0.01))
    assert np.array_equal(runs[0].x, runs[1].x) and np.array_equal(runs[0].zeta, runs[1].zeta)
    # An off-centre hole over some of the robots changes the run, and only through them at first.
    hole = Crescent(4.0, [0.0, 0.0], 1.2, [-3.75, -1.25])
    assert (hole.constraints(positions)[:, 1] > 0).sum() == 4
    off = rt.simulate(rt.Scenario(positions, rt.Region([hole])), 2.0, 0.01)
    assert not np.array_equal(off.x[-1], runs[0].x[-1])
