"""regiontrack.obstacles against independent references: shapely in 2-D, closed forms and scipy's hull
in 3-D (tests/reference.py), U_O's gradient by finite differences of U_O and its Hessian by finite
differences of the gradient; bad obstacles refused naming the argument."""
from __future__ import annotations

import numpy as np
import pytest

import reference as ref
import regiontrack as rt
import regiontrack.obstacles as ob

shapely = pytest.importorskip("shapely")

RNG = np.random.default_rng(31)


def hexagon():
    a = np.linspace(0.0, 2.0 * np.pi, 6, endpoint=False) + 0.1
    return np.stack([0.3 + 1.2 * np.cos(a), -0.2 + 0.9 * np.sin(a)], axis=1)


def obstacles_2d():
    return [
        ob.Sphere(0.7, [0.4, -0.3]),
        ob.Box([0.8, 0.3], [-0.2, 0.5], angle=0.6),
        ob.Capsule([-1.0, 0.2], [1.1, 0.7], 0.25),
        ob.ConvexPolygon(hexagon()),
        ob.ConvexPolygon(hexagon()[::-1]),  # clockwise
    ]


def tetrahedron():
    return np.array([[0.0, 0.0, 0.0], [1.5, 0.1, 0.0], [0.2, 1.2, 0.1], [0.3, 0.4, 1.3]])


def cube_corners(center, half):
    signs = np.array([[1.0 if (k >> j) & 1 else -1.0 for j in range(3)] for k in range(8)])
    return np.asarray(center) + signs * np.asarray(half)


def obstacles_3d():
    return [
        ob.Sphere(0.7, [0.4, -0.3, 0.2]),
        ob.Box([0.8, 0.3, 0.5], [-0.2, 0.5, 0.1]),
        ob.Capsule([-1.0, 0.2, 0.3], [1.1, 0.7, -0.4], 0.25),
        ob.ConvexHull(cube_corners([0.2, -0.3, 0.5], [0.7, 0.4, 1.1])),
        # A tetrahedron with an interior point and a repeated vertex: the hull drops both.
        ob.ConvexHull(np.concatenate([tetrahedron(), [[0.4, 0.4, 0.3]], tetrahedron()[:1]])),
    ]


@pytest.mark.parametrize("k", range(5))
def test_2d_distances_match_shapely(k):
    obstacle = obstacles_2d()[k]
    x = RNG.uniform(-3.0, 3.0, (2000, 2))
    got = obstacle.distance(x)
    expected = shapely.distance(ref.shapely_geometry(obstacle.to_dict()), shapely.points(x))
    # A disc's or a capsule's arcs are polygons in shapely: within (1 - cos(pi / 8192)) r of the arc.
    tolerance = 1e-7 if obstacle.kind in ("sphere", "capsule") else 1e-12
    np.testing.assert_allclose(got, expected, rtol=0, atol=tolerance)
    assert (got == 0).any() and (got > 1.0).any(), "points inside and far outside"
    # Inside exactly where shapely says (away from the boundary).
    inside = shapely.contains(ref.shapely_geometry(obstacle.to_dict()), shapely.points(x))
    assert np.all(got[inside] == 0.0)


@pytest.mark.parametrize("k", range(5))
def test_3d_distances_match_closed_forms(k):
    obstacle = obstacles_3d()[k]
    x = RNG.uniform(-3.0, 3.0, (2000, 3))
    got = obstacle.distance(x)
    np.testing.assert_allclose(got, ref.obstacle_distance(obstacle.to_dict(), x), rtol=0, atol=1e-9)
    assert (got == 0).any() and (got > 1.0).any()


def test_hull_vertices_and_faces():
    hull = obstacles_3d()[4]
    assert sorted(map(tuple, hull.vertices)) == sorted(map(tuple, tetrahedron()))
    assert len(hull.faces) == 4 and all(len(f) == 3 for f in hull.faces)
    cube = obstacles_3d()[3]
    assert len(cube.vertices) == 8 and len(cube.faces) == 6 and all(len(f) == 4 for f in cube.faces)


def hulls():
    """The hulls of obstacles_3d() and the hull of 12 random points (triangular faces only)."""
    rng = np.random.default_rng(41)
    return obstacles_3d()[3:5] + [ob.ConvexHull(rng.normal(0.0, 0.6, (12, 3)) + [0.1, 0.2, -0.1])]


@pytest.mark.parametrize("k", range(3))
def test_hull_distance_and_derivatives_match_the_reference_closed_form(k):
    hull = hulls()[k]
    corners = np.asarray(hull.to_dict()["points"], float)
    # Points all round and points close to the hull, inside it among them.
    x = np.concatenate([RNG.uniform(-3.0, 3.0, (2000, 3)),
                        RNG.uniform(corners.min(axis=0) - 0.3, corners.max(axis=0) + 0.3, (1000, 3))])
    d, gradient, hessian = ref.hull_distance_terms(hull.to_dict()["points"], x)
    # The core's distance and the reference's two (facets and features; the nearest triangle).
    np.testing.assert_allclose(hull.distance(x), d, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d, ref.obstacle_distance(hull.to_dict(), x), rtol=0, atol=1e-12)
    assert (d == 0).sum() > 20 and (d > 1.0).sum() > 100
    # The reference's own gradient and Hessian by central differences of its distance and gradient.
    h = 1e-6
    columns = [ref.hull_distance_terms(hull.to_dict()["points"], x + h * e) for e in np.eye(3)]
    back = [ref.hull_distance_terms(hull.to_dict()["points"], x - h * e) for e in np.eye(3)]
    numeric_gradient = np.stack([(p[0] - m[0]) / (2 * h) for p, m in zip(columns, back)], axis=1)
    numeric_hessian = np.stack([(p[1] - m[1]) / (2 * h) for p, m in zip(columns, back)], axis=2)
    outside = d > 1e-3
    np.testing.assert_allclose(numeric_gradient[outside], gradient[outside], rtol=0, atol=1e-6)
    scale = 1.0 + np.abs(hessian[outside]).max(axis=(1, 2))
    error = np.abs(numeric_hessian - hessian).max(axis=(1, 2))[outside] / scale
    # A step across a feature boundary (where the Hessian jumps) is the only exception allowed.
    assert np.mean(error < 1e-5) > 0.97, np.sort(error)[-10:]
    # Every kind of feature is reached: faces (Hess d = 0), edges and vertices (rank 1 and 2).
    ranks = np.linalg.matrix_rank(hessian[outside], tol=1e-9)
    assert {0, 1, 2} <= set(ranks.tolist())
    # The core's obstacle terms of the hull against the reference's closed forms.
    near = x[(d > POTENTIAL["clearance"] + 1e-3) & (d < POTENTIAL["obstacle_range"])]
    assert len(near) > 100
    got = ob.potential_terms([hull], near, **POTENTIAL)
    expected = ref.obstacle_terms([hull.to_dict()], near, **POTENTIAL)
    for g, e, name in zip(got, expected, ("U_O", "dU_O/dx", "d2U_O/dx2")):
        np.testing.assert_allclose(g, e, rtol=1e-9, atol=1e-9 * np.abs(e).max(), err_msg=name)


def test_distance_keeps_the_points_shape():
    disc = ob.Sphere(1.0, [0.0, 0.0])
    assert disc.distance([3.0, 0.0]).shape == ()
    assert disc.distance([3.0, 0.0]) == 2.0
    grid = np.zeros((4, 5, 2)) + [0.0, 2.5]
    np.testing.assert_array_equal(disc.distance(grid), np.full((4, 5), 1.5))


POTENTIAL = dict(k_o=0.7, obstacle_range=0.9, clearance=0.1)


def sample_outside(obstacles, dim, count, seed):
    """Points within the range of some obstacle and beyond every clearance, by rejection."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-2.5, 2.5, (20 * count, dim))
    d = np.stack([o.distance(x) for o in obstacles])
    keep = (d.min(axis=0) > POTENTIAL["clearance"] + 1e-3) & (d.min(axis=0) < POTENTIAL["obstacle_range"])
    return x[keep][:count]


@pytest.mark.parametrize("dim", [2, 3])
def test_potential_gradient_by_finite_differences_of_the_reference(dim):
    obstacles = obstacles_2d()[:4] if dim == 2 else obstacles_3d()[:4]
    x = sample_outside(obstacles, dim, 300, dim)
    u, gradient, hessian = ob.potential_terms(obstacles, x, **POTENTIAL)
    ref_u, ref_gradient = ref.obstacle_potential_and_gradient([o.to_dict() for o in obstacles], x, **POTENTIAL)
    # shapely's discs and capsules are not used here: the reference's are closed forms.
    np.testing.assert_allclose(u, ref_u, rtol=1e-9, atol=1e-12)
    scale = 1.0 + np.abs(ref_gradient).max(axis=1, keepdims=True)
    assert np.all(np.abs(gradient - ref_gradient) <= 1e-6 * scale)
    assert u.min() > 0 and np.abs(gradient).max() > 1.0
    np.testing.assert_allclose(hessian, np.swapaxes(hessian, 1, 2), rtol=0, atol=1e-9 * np.abs(hessian).max())


@pytest.mark.parametrize("dim", [2, 3])
def test_potential_hessian_by_finite_differences_of_the_gradient(dim):
    obstacles = obstacles_2d()[:4] if dim == 2 else obstacles_3d()[:4]
    x = sample_outside(obstacles, dim, 300, 10 + dim)
    h = 1e-6
    _, _, hessian = ob.potential_terms(obstacles, x, **POTENTIAL)
    columns = []
    for e in np.eye(dim):
        plus = ob.potential_terms(obstacles, x + h * e, **POTENTIAL)
        minus = ob.potential_terms(obstacles, x - h * e, **POTENTIAL)
        columns.append((plus[1] - minus[1]) / (2 * h))
    numeric = np.stack(columns, axis=2)
    error = np.abs(numeric - hessian).max(axis=(1, 2)) / (1.0 + np.abs(hessian).max(axis=(1, 2)))
    # A step across a feature boundary (where the Hessian jumps) is the only exception allowed.
    assert np.mean(error < 1e-6) > 0.97, np.sort(error)[-10:]


def test_potential_beyond_the_range_is_zero_and_the_clearance_is_refused():
    disc = ob.Sphere(1.0, [0.0, 0.0])
    u, gradient, hessian = ob.potential_terms([disc], [[2.5, 0.0], [1.3, 0.0]], k_o=2.0, obstacle_range=0.5,
                                              clearance=0.1)
    assert u[0] == 0 and not gradient[0].any() and not hessian[0].any()
    assert u[1] == pytest.approx(float(ref.obstacle_potential(0.3, 2.0, 0.5, 0.1)), rel=1e-12)
    with pytest.raises(rt.CollisionError, match=r"point 1 .* obstacle 1 \(sphere\).*clearance = 0.1"):
        ob.potential_terms([ob.Sphere(1.0, [5.0, 0.0]), disc], [[2.0, 0.0], [1.05, 0.0]], k_o=1.0,
                           obstacle_range=0.5, clearance=0.1)
    with pytest.raises(ValueError, match="clearance"):
        ob.potential_terms([disc], [[3.0, 0.0]], k_o=1.0, obstacle_range=0.5, clearance=0.5)
    with pytest.raises(ValueError, match="k_o"):
        ob.potential_terms([disc], [[3.0, 0.0]], k_o=-1.0, obstacle_range=0.5, clearance=0.1)
    with pytest.raises(ValueError, match="one dimension"):
        ob.potential_terms([disc, obstacles_3d()[0]], [[3.0, 0.0]], **POTENTIAL)
    with pytest.raises(TypeError, match="obstacles"):
        ob.potential_terms(disc, [[3.0, 0.0]], **POTENTIAL)


@pytest.mark.parametrize("make, match", [
    (lambda: ob.ConvexPolygon([[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]]),
     "ConvexPolygon.vertices.*non-convex.*vertex 2"),
    (lambda: ob.ConvexPolygon([[0, 0], [1, 0], [2, 0], [1, 1]]), "ConvexPolygon.vertices.*one line"),
    (lambda: ob.ConvexPolygon([[np.cos(a), np.sin(a)] for a in np.arange(5) * 4 * np.pi / 5]),
     "self-intersecting.*2 times"),
    (lambda: ob.ConvexPolygon([[0, 0], [1, 0]]), "ConvexPolygon.vertices.*at least 3"),
    (lambda: ob.ConvexPolygon([[0, 0, 0], [1, 0, 0], [0, 1, 0]]), "ConvexPolygon.vertices"),
    (lambda: ob.ConvexHull([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]), "ConvexHull.points.*degenerate.*plane"),
    (lambda: ob.ConvexHull([[k, 2 * k, 0] for k in range(5)]), "ConvexHull.points.*line"),
    (lambda: ob.ConvexHull([[0, 0], [1, 0], [0, 1]]), "ConvexHull.points"),
    (lambda: ob.Sphere(0.0, [0, 0]), "Sphere.radius"),
    (lambda: ob.Sphere(-1.0, [0, 0, 0]), "Sphere.radius"),
    (lambda: ob.Sphere(1.0, [0, 0, 0, 0]), "Sphere"),
    (lambda: ob.Sphere(1.0, [0, np.nan]), "Sphere.center"),
    (lambda: ob.Box([1.0, 0.0], [0, 0]), r"Box.half_extents\[1\]"),
    (lambda: ob.Box([1.0, 1.0, 1.0], [0, 0, 0], angle=0.2), "Box.angle.*axis-aligned"),
    (lambda: ob.Box([1.0, 1.0], [0, 0, 0]), "one length"),
    (lambda: ob.Capsule([0, 0], [1, 1], 0.0), "Capsule.radius"),
    (lambda: ob.Capsule([0, 0], [1, 1, 1], 0.3), "one length"),
])
def test_bad_obstacles_are_value_errors_naming_the_argument(make, match):
    with pytest.raises(ValueError, match=match):
        make()


@pytest.mark.parametrize("make", [
    lambda: ob.Sphere("1", [0, 0]),
    lambda: ob.Sphere(1.0, None),
    lambda: ob.Box([1.0, 1.0], [0, 0], angle="0"),
    lambda: ob.ConvexPolygon("square"),
])
def test_bad_types_are_type_errors(make):
    with pytest.raises(TypeError):
        make()


@pytest.mark.parametrize("obstacle", obstacles_2d() + obstacles_3d(), ids=lambda o: f"{o.kind}-{o.dim()}d")
def test_dict_round_trip_and_outline(obstacle):
    again = ob.from_dict(obstacle.to_dict())
    assert again == obstacle and repr(again) == repr(obstacle)
    x = RNG.uniform(-3, 3, (50, obstacle.dim()))
    np.testing.assert_array_equal(again.distance(x), obstacle.distance(x))
    curves = obstacle.outline()
    assert curves and all(c.ndim == 2 and c.shape[1] == obstacle.dim() for c in curves)
    # The outline lies on the boundary: distance 0 there, and points just outside it are near it.
    for c in curves:
        d = obstacle.distance(c)
        assert np.all(d < 1e-9), d.max()
    if obstacle.dim() == 2:
        assert all(np.array_equal(c[0], c[-1]) for c in curves), "2-D outlines are closed"


def test_from_dict_refuses_unknown_kinds_and_keys():
    with pytest.raises(ValueError, match="kind"):
        ob.from_dict({"kind": "cone"})
    with pytest.raises(ValueError, match="unknown keys"):
        ob.from_dict({"kind": "sphere", "radius": 1.0, "center": [0, 0], "colour": "red"})
