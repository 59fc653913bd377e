"""Geometry in one place: the shapes' constraints and outlines, Motion.frame, and what plot.py draws
from them, checked against the Rust core's own records and the independent NumPy reference."""
import math

import numpy as np
import pytest

import reference
import regiontrack as rt
import regiontrack.plot as plot


def _swirl(n):
    """A motion that moves, stretches and turns (two segments, so the rates jump at t = 2)."""
    center = np.zeros((3, n))
    center[:, 0] = [0.0, 1.5, 2.0]
    center[:, 1] = [0.0, -0.5, 1.0]
    scale = np.ones((3, n))
    scale[:, 0] = [1.0, 1.4, 0.8]
    scale[:, 1] = [1.0, 0.7, 1.1]
    return rt.Motion(center=rt.Keyframes([0.0, 2.0, 5.0], center), scale=rt.Keyframes([0.0, 2.0, 5.0], scale),
                     angle=rt.Keyframes([0.0, 2.0, 5.0], [0.0, 0.6, -0.4]))


REGIONS = {
    "ball": lambda n: [rt.Ball(3.0, center=[0.4] * n)],
    "ellipsoid": lambda n: [rt.Ellipsoid([3.5, 2.0, 2.5][:n], center=[-0.3] * n)],
    "ring_and_halfspace": lambda n: [rt.Ring(1.0, 3.5), rt.Halfspace([0.3, 1.0, 0.2][:n], 1.5)],
    "ellipsoid_and_ball": lambda n: [rt.Ellipsoid([4.0, 2.5, 3.0][:n]), rt.Ball(3.0, center=[1.0] + [0.0] * (n - 1))],
}


def _scenario(kind, n, seed):
    """A jittered lattice (nearest pairs ~1.0 apart, above min_distance 0.4 in T-space) straddling
    the region's boundary, with random initial velocities, so agents are inside and outside."""
    rng = np.random.default_rng(seed)
    side = 5 if n == 2 else 3
    positions = rt.scenarios.grid((side,) * n, 1.2, np.zeros(n)) + rng.uniform(-0.1, 0.1, (side ** n, n))
    positions *= 1.3  # the outer agents start outside
    region = rt.Region(REGIONS[kind](n), _swirl(n))
    return rt.Scenario(positions, region, velocities=rng.normal(0.0, 0.3, positions.shape))


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("kind", sorted(REGIONS))
def test_constraints_agree_with_the_core_records(kind, n):
    # The core records max_{i,l} f_l(T_i) and the fraction of agents with every f_l <= 0; the Python
    # shapes through Motion.frame must give the same numbers from the recorded positions.
    res = rt.simulate(_scenario(kind, n, seed=len(kind) + n), 5.0, 0.01, record_every=7)
    per_agent = plot.violations(res)
    assert per_agent.shape == res.x.shape[:2]
    np.testing.assert_allclose(per_agent.max(axis=1), res.max_violation, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal((per_agent <= 0).mean(axis=1), res.inside_fraction)
    assert 0 < res.inside_fraction[0] < 1  # the check saw agents on both sides


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("kind", sorted(REGIONS))
def test_constraints_match_the_reference(kind, n):
    rng = np.random.default_rng(7)
    shapes = REGIONS[kind](n)
    T = rng.normal(0.0, 3.0, (50, n))
    mine = np.concatenate([s.constraints(T) for s in shapes], axis=-1)
    theirs = np.stack([f for f, _grad, _hess in reference.constraints(rt.Region(shapes), T)], axis=-1)
    np.testing.assert_allclose(mine, theirs, rtol=1e-13, atol=1e-13)
    # vectorised over any leading axes
    np.testing.assert_array_equal(np.concatenate([s.constraints(T.reshape(5, 10, n)) for s in shapes], -1),
                                  mine.reshape(5, 10, -1))


SHAPES = [rt.Ball(2.5, center=[0.5, -1.0, 0.2]), rt.Ellipsoid([3.0, 1.5, 2.0], center=[0.2, 0.1, -0.4]),
          rt.Ring(1.0, 3.0, center=[-0.3, 0.4, 0.0]), rt.Halfspace([1.0, -2.0, 0.5], 0.7), rt.Ball(1.5)]


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("k", range(len(SHAPES)))
def test_outline_lies_on_the_boundary(k, n):
    shape = _in_dim(SHAPES[k], n)
    curves = shape.outline(n, points=97, extent=4.0, lines=6)
    assert curves and all(c.shape == (97, n) for c in curves)
    for curve in curves:
        f = shape.constraints(curve)
        np.testing.assert_allclose(f.max(axis=-1), 0.0, atol=1e-9)  # on the boundary, inside the others
    if n == 2 and shape.kind != "halfspace":
        assert all(np.array_equal(c[0], c[-1]) for c in curves)  # closed curves


def _in_dim(shape, n):
    """The same shape with its vectors cut to n components."""
    d = shape.to_dict()
    for key, val in d.items():
        if isinstance(val, list):
            d[key] = val[:n]
    return rt._shapes.shape_from_dict(d)


def test_outline_of_an_intersection():
    # Each shape's outline clipped by the others: what remains lies on the intersection's boundary.
    region = rt.Region([rt.Ring(2.0, 4.0), rt.Halfspace([0.0, 1.0], 3.0), rt.Ellipsoid([5.0, 3.5])])
    curves = plot.region_outline(region, 2, points=721)
    assert len(curves) == 4
    for curve in curves:
        finite = curve[np.isfinite(curve).all(axis=1)]
        assert len(finite) > 20
        f = np.concatenate([s.constraints(finite) for s in region.shapes], axis=-1)
        np.testing.assert_allclose(f.max(axis=-1), 0.0, atol=1e-9)
    # The ring's outer circle is cut by the line y = 3 and by the ellipse's top and bottom.
    outer = curves[0]
    assert np.isnan(outer[:, 1]).any() and np.nanmax(outer[:, 1]) <= 3.0 + 1e-9


def test_bounding_radius_holds_the_shape():
    for shape in SHAPES[:3] + SHAPES[4:]:
        for curve in shape.outline(3, points=61):
            assert np.linalg.norm(curve, axis=1).max() <= shape.bounding_radius() + 1e-12
    assert rt.Halfspace([0.0, 1.0], 2.0).bounding_radius() is None


@pytest.mark.parametrize("n", [2, 3])
def test_frame_matches_the_reference(n):
    motion = _swirl(n)
    for t in [-1.0, 0.0, 0.7, 2.0, 3.3, 5.0, 9.0]:
        A, x_o = motion.frame(t)
        tr = reference.transform(motion, t, n)
        assert A.shape == (n, n) and x_o.shape == (n,)
        np.testing.assert_allclose(A, tr["A"], rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(x_o, tr["x_o"], rtol=1e-14, atol=1e-15)
    # vectorised: a (2, 3) grid of times gives (2, 3, n, n) and (2, 3, n), each the scalar frame
    times = np.array([[0.1, 1.9, 2.5], [4.0, 6.0, -3.0]])
    A, x_o = motion.frame(times)
    assert A.shape == (2, 3, n, n) and x_o.shape == (2, 3, n)
    for idx in np.ndindex(times.shape):
        np.testing.assert_array_equal(A[idx], motion.frame(times[idx])[0])


def test_frame_derivative_matches_finite_differences():
    # d/dt of A (central differences inside a segment) is the reference's exact A' (SPEC: A').
    motion = _swirl(3)
    h = 1e-6
    for t in [0.5, 1.3, 3.1, 4.4]:
        numeric = (motion.frame(t + h)[0] - motion.frame(t - h)[0]) / (2 * h)
        np.testing.assert_allclose(numeric, reference.transform(motion, t, 3)["A_dot"], atol=1e-7)
        velocity = (motion.frame(t + h)[1] - motion.frame(t - h)[1]) / (2 * h)
        np.testing.assert_allclose(velocity, reference.transform(motion, t, 3)["x_o_dot"], atol=1e-7)


def test_frame_known_values_of_the_seed_motion():
    # At 40 s: x_o = (36, 0), s = (2, 0.5), phi = pi/2, so A = S^-1 R^T = [[0, 1/2], [-2, 0]].
    A, x_o = rt.scenarios.paper_motion(2).frame(40.0)
    np.testing.assert_allclose(A, [[0.0, 0.5], [-2.0, 0.0]], atol=1e-15)
    np.testing.assert_allclose(x_o, [36.0, 0.0])
    # 3-D: z is neither scaled nor turned
    A3, _ = rt.scenarios.paper_motion(3).frame(40.0)
    np.testing.assert_allclose(A3, [[0.0, 0.5, 0.0], [-2.0, 0.0, 0.0], [0.0, 0.0, 1.0]], atol=1e-15)
    # The identity for a motion with nothing given, in the dimension asked for.
    A0, x0 = rt.Motion().frame(3.0, n=3)
    np.testing.assert_array_equal(A0, np.eye(3))
    np.testing.assert_array_equal(x0, np.zeros(3))


def test_boundary_in_world_coordinates_uses_the_frame():
    # x = x_o + A^-1 T maps back through the reference's A onto the shape's own outline.
    region = rt.Region([rt.Ellipsoid([3.0, 2.0])], _swirl(2))
    (T,) = plot.region_outline(region, 2)
    for t in [0.0, 1.0, 3.7]:
        (x,) = plot.boundary(region, t, 2)
        tr = reference.transform(region.motion, t, 2)
        np.testing.assert_allclose((x - tr["x_o"]) @ tr["A"].T, T, atol=1e-12)


def test_bad_input_is_refused_with_the_argument_named():
    ball = rt.Ball(1.0, center=[0.0, 0.0])
    with pytest.raises(ValueError, match=r"Ball.constraints: T.*shape"):
        ball.constraints(np.zeros((4, 3)))
    with pytest.raises(TypeError, match="Ball.constraints: T"):
        ball.constraints("0, 0")
    with pytest.raises(ValueError, match="Ball.constraints: T.*finite"):
        ball.constraints([[np.nan, 0.0]])
    with pytest.raises(ValueError, match="Ball.constraints: T"):
        ball.constraints(1.0)
    with pytest.raises(ValueError, match="outline: n"):
        ball.outline(3)
    with pytest.raises(ValueError, match="outline: extent"):
        rt.Halfspace([0.0, 1.0], 1.0).outline(2, extent=-1.0)
    with pytest.raises(ValueError, match="Motion.frame: n"):
        rt.Motion(angle=rt.Keyframes([0.0, 1.0], [0.0, 1.0])).frame(0.5)
    with pytest.raises(ValueError, match="Motion.frame: n"):
        rt.scenarios.paper_motion(2).frame(0.5, n=3)
    with pytest.raises(TypeError, match="Motion.frame: t"):
        rt.scenarios.paper_motion(2).frame("1.0")
    with pytest.raises(ValueError, match="Motion.frame: t.*finite"):
        rt.scenarios.paper_motion(2).frame([0.0, math.inf])
