//! Obstacles against closed forms and finite differences.

use super::*;
use nalgebra::{Vector2, Vector3};

/// Points from a small LCG in [-s, s]^D.
fn cloud<const D: usize>(n: usize, seed: u64, s: f64) -> Vec<SVector<f64, D>> {
    let mut state = seed;
    let mut next = move || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n).map(|_| SVector::from_fn(|_, _| s * (2.0 * next() - 1.0))).collect()
}

fn obstacles_2d() -> Vec<Obstacle<2>> {
    let hexagon: Vec<Vector2<f64>> = (0..6)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 6.0 + 0.1;
            Vector2::new(0.3 + 1.2 * a.cos(), -0.2 + 0.9 * a.sin())
        })
        .collect();
    vec![
        Obstacle::sphere(0.7, &[0.4, -0.3]).unwrap(),
        Obstacle::cuboid(&[0.8, 0.3], &[-0.2, 0.5], 0.6).unwrap(),
        Obstacle::capsule(&[-1.0, 0.2], &[1.1, 0.7], 0.25).unwrap(),
        Obstacle::convex_polygon(&hexagon).unwrap(),
    ]
}

fn obstacles_3d() -> Vec<Obstacle<3>> {
    let tetrahedron = [
        Vector3::new(0.0, 0.0, 0.0),
        Vector3::new(1.5, 0.1, 0.0),
        Vector3::new(0.2, 1.2, 0.1),
        Vector3::new(0.3, 0.4, 1.3),
    ];
    vec![
        Obstacle::sphere(0.7, &[0.4, -0.3, 0.2]).unwrap(),
        Obstacle::cuboid(&[0.8, 0.3, 0.5], &[-0.2, 0.5, 0.1], 0.0).unwrap(),
        Obstacle::capsule(&[-1.0, 0.2, 0.3], &[1.1, 0.7, -0.4], 0.25).unwrap(),
        Obstacle::convex_hull(&tetrahedron).unwrap(),
    ]
}

/// grad d and Hess d against central differences of d and grad d at points outside every region
/// boundary by more than the step, checked where both sides of the step agree on the feature.
fn check_derivatives<const D: usize>(obstacle: &Obstacle<D>, points: &[SVector<f64, D>]) -> usize {
    let h = 1e-6;
    let mut checked = 0;
    for x in points {
        let at = obstacle.proximity(x);
        if at.distance < 1e-3 {
            continue;
        }
        let mut ok = true;
        let mut numeric_hessian = SMatrix::<f64, D, D>::zeros();
        let mut numeric_gradient = SVector::<f64, D>::zeros();
        for k in 0..D {
            let e = axis::<D>(k, h);
            let (plus, minus) = (obstacle.proximity(&(x + e)), obstacle.proximity(&(x - e)));
            // A step across a feature boundary (where Hess d jumps) is skipped.
            let smooth = ((plus.hessian - at.hessian).norm() + (minus.hessian - at.hessian).norm()) < 1e-3;
            ok &= smooth;
            numeric_gradient[k] = (plus.distance - minus.distance) / (2.0 * h);
            numeric_hessian.set_column(k, &((plus.gradient - minus.gradient) / (2.0 * h)));
        }
        if !ok {
            continue;
        }
        let scale = 1.0 + at.hessian.norm();
        assert!((numeric_gradient - at.gradient).norm() < 1e-6, "{obstacle:?} at {x:?}: grad d");
        assert!((numeric_hessian - at.hessian).norm() < 1e-5 * scale, "{obstacle:?} at {x:?}: Hess d");
        assert!((at.gradient.norm() - 1.0).abs() < 1e-12);
        checked += 1;
    }
    checked
}

#[test]
fn distance_gradient_and_hessian_match_finite_differences() {
    for obstacle in obstacles_2d() {
        let checked = check_derivatives(&obstacle, &cloud::<2>(400, 1, 3.0));
        assert!(checked > 200, "{obstacle:?}: {checked} points");
    }
    for obstacle in obstacles_3d() {
        let checked = check_derivatives(&obstacle, &cloud::<3>(400, 2, 3.0));
        assert!(checked > 200, "{obstacle:?}: {checked} points");
    }
}

#[test]
fn every_feature_region_is_reached_and_its_hessian_is_the_projector() {
    // A unit cube as a box and as a hull: face, edge and vertex regions, Hess d^2 = 2 u u^T + 2 d Hess d
    // = 2 n n^T, 2 (I - e e^T), 2 I.
    let corners: Vec<Vector3<f64>> =
        (0..8).map(|k| Vector3::new((k & 1) as f64, (k >> 1 & 1) as f64, (k >> 2 & 1) as f64)).collect();
    let hull = Obstacle::convex_hull(&corners).unwrap();
    let cube = Obstacle::cuboid(&[0.5, 0.5, 0.5], &[0.5, 0.5, 0.5], 0.0).unwrap();
    let hess_d2 = |p: &Proximity<3>| p.gradient * p.gradient.transpose() * 2.0 + p.hessian * (2.0 * p.distance);
    let i3 = SMatrix::<f64, 3, 3>::identity();
    let cases = [
        (Vector3::new(0.3, 0.6, 1.7), 0.7, Vector3::z() * Vector3::z().transpose() * 2.0),
        (Vector3::new(1.3, 0.4, 1.4), 0.5, (i3 - Vector3::y() * Vector3::y().transpose()) * 2.0),
        (Vector3::new(1.3, -0.4, 1.2), (0.09f64 + 0.16 + 0.04).sqrt(), i3 * 2.0),
    ];
    for obstacle in [&hull, &cube] {
        for (x, d, hessian) in &cases {
            let p = obstacle.proximity(x);
            assert!((p.distance - d).abs() < 1e-12, "{} at {x:?}: d = {}", obstacle.kind(), p.distance);
            assert!((hess_d2(&p) - hessian).norm() < 1e-9, "{} at {x:?}", obstacle.kind());
        }
        assert_eq!(obstacle.proximity(&Vector3::new(0.5, 0.2, 0.9)), Proximity::inside());
    }
}

#[test]
fn distances_match_closed_forms() {
    // 2-D: a square polygon and a rotated box against each other; a disc and a capsule in closed form.
    let angle = 0.4f64;
    let (s, c) = angle.sin_cos();
    let rotate = |p: Vector2<f64>| Vector2::new(c * p.x - s * p.y + 0.3, s * p.x + c * p.y - 0.1);
    let square: Vec<_> =
        [(-1.0, -0.5), (1.0, -0.5), (1.0, 0.5), (-1.0, 0.5)].iter().map(|&(x, y)| rotate(Vector2::new(x, y))).collect();
    let polygon = Obstacle::convex_polygon(&square).unwrap();
    let clockwise: Vec<_> = square.iter().rev().copied().collect();
    let polygon_cw = Obstacle::convex_polygon(&clockwise).unwrap();
    let rotated = Obstacle::cuboid(&[1.0, 0.5], &[0.3, -0.1], angle).unwrap();
    let disc = Obstacle::sphere(0.6, &[0.1, 0.2]).unwrap();
    let capsule = Obstacle::capsule(&[-0.5, 0.0], &[0.7, 0.9], 0.2).unwrap();
    for x in cloud::<2>(500, 3, 3.0) {
        let box_distance = {
            let local = Vector2::new(c * (x.x - 0.3) + s * (x.y + 0.1), -s * (x.x - 0.3) + c * (x.y + 0.1));
            Vector2::new((local.x.abs() - 1.0).max(0.0), (local.y.abs() - 0.5).max(0.0)).norm()
        };
        assert!((rotated.distance(&x) - box_distance).abs() < 1e-12);
        assert!((polygon.distance(&x) - box_distance).abs() < 1e-9, "{x:?}");
        assert!((polygon_cw.distance(&x) - box_distance).abs() < 1e-9, "{x:?}");
        assert!((disc.distance(&x) - ((x - Vector2::new(0.1, 0.2)).norm() - 0.6).max(0.0)).abs() < 1e-12);
        let (a, b) = (Vector2::new(-0.5, 0.0), Vector2::new(0.7, 0.9));
        let t = ((x - a).dot(&(b - a)) / (b - a).norm_squared()).clamp(0.0, 1.0);
        let segment = (x - a - (b - a) * t).norm();
        assert!((capsule.distance(&x) - (segment - 0.2).max(0.0)).abs() < 1e-12);
    }
    // 3-D: the hull of a box's corners against the box, and a regular tetrahedron inside out.
    let half = Vector3::new(0.7, 0.4, 1.1);
    let center = Vector3::new(0.2, -0.3, 0.5);
    let corners: Vec<Vector3<f64>> = (0..8)
        .map(|k| center + half.component_mul(&Vector3::new(sign(k & 1), sign(k >> 1 & 1), sign(k >> 2 & 1))))
        .collect();
    let hull = Obstacle::convex_hull(&corners).unwrap();
    let cuboid = Obstacle::cuboid(half.as_slice(), center.as_slice(), 0.0).unwrap();
    for x in cloud::<3>(500, 4, 3.0) {
        let closed = (x - center).abs().zip_map(&half, |a, h| (a - h).max(0.0)).norm();
        assert!((cuboid.distance(&x) - closed).abs() < 1e-12);
        assert!((hull.distance(&x) - closed).abs() < 1e-9, "{x:?}: {} vs {closed}", hull.distance(&x));
    }
    assert_eq!(hull.vertices().len(), 8);
    assert_eq!(hull.faces().len(), 6);
}

fn sign(bit: usize) -> f64 {
    if bit == 1 {
        1.0
    } else {
        -1.0
    }
}

/// The name an InvalidArgument error gives.
fn refused<T: std::fmt::Debug>(r: Result<T>) -> (String, String) {
    match r {
        Err(Error::InvalidArgument { name, got, .. }) => (name, got),
        other => panic!("expected an InvalidArgument, got {other:?}"),
    }
}

#[test]
fn bad_obstacles_are_refused_naming_the_argument() {
    let v2 = |p: &[(f64, f64)]| p.iter().map(|&(x, y)| Vector2::new(x, y)).collect::<Vec<_>>();
    let (name, got) =
        refused(Obstacle::convex_polygon(&v2(&[(0.0, 0.0), (2.0, 0.0), (1.0, 0.5), (2.0, 2.0), (0.0, 2.0)])));
    assert_eq!(name, "ConvexPolygon.vertices");
    assert!(got.contains("non-convex") && got.contains("vertex 2"), "{got}");
    let (_, got) = refused(Obstacle::convex_polygon(&v2(&[(0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (1.0, 1.0)])));
    assert!(got.contains("in one line"), "{got}");
    let star: Vec<Vector2<f64>> = (0..5)
        .map(|k| {
            let a = std::f64::consts::TAU * (2 * k) as f64 / 5.0;
            Vector2::new(a.cos(), a.sin())
        })
        .collect();
    let (_, got) = refused(Obstacle::convex_polygon(&star));
    assert!(got.contains("self-intersecting") && got.contains("2 times"), "{got}");
    assert!(refused(Obstacle::convex_polygon(&v2(&[(0.0, 0.0), (1.0, 0.0)]))).1.contains('2'));
    assert_eq!(
        refused(Obstacle::convex_polygon(&v2(&[(0.0, 0.0), (1.0, f64::NAN), (0.0, 1.0)]))).0,
        "ConvexPolygon.vertices[1][1]"
    );
    let flat = [
        Vector3::new(0.0, 0.0, 0.0),
        Vector3::new(1.0, 0.0, 0.0),
        Vector3::new(0.0, 1.0, 0.0),
        Vector3::new(1.0, 1.0, 0.0),
    ];
    let (name, got) = refused(Obstacle::convex_hull(&flat));
    assert_eq!(name, "ConvexHull.points");
    assert!(got.contains("degenerate") && got.contains("plane"), "{got}");
    let line: Vec<Vector3<f64>> = (0..5).map(|k| Vector3::new(k as f64, 2.0 * k as f64, 0.0)).collect();
    assert!(refused(Obstacle::convex_hull(&line)).1.contains("line"));
    assert!(refused(Obstacle::convex_hull(&[Vector3::zeros(); 6])).1.contains("coincide"));
    assert_eq!(refused(Obstacle::<3>::convex_polygon(&flat)).0, "ConvexPolygon.vertices");
    assert_eq!(
        refused(Obstacle::<2>::convex_hull(&v2(&[(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)]))).0,
        "ConvexHull.points"
    );
    assert_eq!(refused(Obstacle::<2>::sphere(0.0, &[0.0, 0.0])).0, "Sphere.radius");
    assert_eq!(refused(Obstacle::<2>::sphere(-1.0, &[0.0, 0.0])).0, "Sphere.radius");
    let (name, got) = refused(Obstacle::<2>::sphere(1.0, &[0.0, 0.0, 0.0]));
    assert_eq!((name.as_str(), got.as_str()), ("Sphere.center", "3 numbers"));
    assert_eq!(refused(Obstacle::<2>::cuboid(&[1.0, 0.0], &[0.0, 0.0], 0.0)).0, "Box.half_extents[1]");
    assert_eq!(refused(Obstacle::<3>::cuboid(&[1.0; 3], &[0.0; 3], 0.3)).0, "Box.angle");
    assert_eq!(refused(Obstacle::<3>::capsule(&[0.0; 3], &[1.0; 3], f64::INFINITY)).0, "Capsule.radius");
    assert_eq!(refused(Obstacle::<3>::capsule(&[0.0; 2], &[1.0; 3], 1.0)).0, "Capsule.a");
    assert_eq!(refused(Obstacle::<2>::from_parameters("cone", &[], &[])).0, "obstacle kind");
    assert_eq!(refused(Obstacle::<2>::from_parameters("sphere", &[1.0], &[])).0, "sphere parameters");
    let (field_error, _) = refused(ObstacleField::<2>::new(obstacles_2d(), 1.0, 0.5, 0.5));
    assert_eq!(field_error, "clearance");
    assert_eq!(refused(ObstacleField::<2>::new(vec![], -1.0, 0.5, 0.1)).0, "k_o");
    assert_eq!(refused(ObstacleField::<2>::new(vec![], 1.0, 0.0, 0.0)).0, "obstacle_range");
    // from_parameters gives the same obstacle as the constructor.
    let made = Obstacle::<3>::from_parameters("box", &[0.5, 0.6, 0.7, 1.0, 2.0, 3.0, 0.0], &[]).unwrap();
    let x = Vector3::new(3.0, -1.0, 0.5);
    assert_eq!(made.distance(&x), Obstacle::cuboid(&[0.5, 0.6, 0.7], &[1.0, 2.0, 3.0], 0.0).unwrap().distance(&x));
}

/// U_O summed over obstacles by central differences of U_O and of its gradient.
fn check_potential<const D: usize>(field: &ObstacleField<D>, points: &[SVector<f64, D>]) -> usize {
    let h = 1e-6;
    let mut checked = 0;
    for x in points {
        let Ok(at) = field.terms(x) else { continue };
        if at.potential == 0.0 {
            continue;
        }
        let mut ok = true;
        let mut gradient = SVector::<f64, D>::zeros();
        let mut hessian = SMatrix::<f64, D, D>::zeros();
        for k in 0..D {
            let e = axis::<D>(k, h);
            let (Ok(plus), Ok(minus)) = (field.terms(&(x + e)), field.terms(&(x - e))) else {
                ok = false;
                break;
            };
            let jump = (plus.hessian - at.hessian).norm() + (minus.hessian - at.hessian).norm();
            ok &= jump < 1e-3 * (1.0 + at.hessian.norm());
            gradient[k] = (plus.potential - minus.potential) / (2.0 * h);
            hessian.set_column(k, &((plus.gradient - minus.gradient) / (2.0 * h)));
        }
        if !ok {
            continue;
        }
        assert!((gradient - at.gradient).norm() < 1e-6 * (1.0 + at.gradient.norm()), "{x:?}: grad U_O");
        assert!((hessian - at.hessian).norm() < 1e-6 * (1.0 + at.hessian.norm()), "{x:?}: Hess U_O");
        checked += 1;
    }
    checked
}

#[test]
fn the_obstacle_potential_matches_finite_differences_and_refuses_the_clearance() {
    let flat = ObstacleField::new(obstacles_2d(), 0.7, 0.9, 0.1).unwrap();
    assert!(check_potential(&flat, &cloud::<2>(600, 5, 2.5)) > 100);
    let solid = ObstacleField::new(obstacles_3d(), 0.7, 0.9, 0.1).unwrap();
    assert!(check_potential(&solid, &cloud::<3>(600, 6, 2.5)) > 100);
    // U_O as the module doc's formula at one distance from a disc, and zero beyond the range.
    let disc = ObstacleField::new(vec![Obstacle::sphere(1.0, &[0.0, 0.0]).unwrap()], 2.0, 0.5, 0.1).unwrap();
    let at = disc.terms(&Vector2::new(1.3, 0.0)).unwrap();
    let (s, r2, c2) = (0.09, 0.25, 0.01);
    assert!((at.potential - 2.0 * (s - r2) * (s - r2) / ((s - c2) * (s - c2))).abs() < 1e-12);
    assert!(at.gradient.x < 0.0, "the potential falls away from the obstacle");
    assert_eq!(disc.terms(&Vector2::new(1.5, 0.0)).unwrap().potential, 0.0);
    assert_eq!(disc.terms(&Vector2::new(0.0, 1.6)).unwrap().gradient, Vector2::zeros());
    // At or inside the clearance: the obstacle is named.
    let two = ObstacleField::new(
        vec![Obstacle::sphere(1.0, &[5.0, 0.0]).unwrap(), Obstacle::sphere(1.0, &[0.0, 0.0]).unwrap()],
        1.0,
        0.5,
        0.1,
    )
    .unwrap();
    assert_eq!(two.terms(&Vector2::new(1.05, 0.0)).unwrap_err().obstacle, 1);
    let inside = two.terms(&Vector2::new(0.2, 0.0)).unwrap_err();
    assert_eq!((inside.obstacle, inside.distance), (1, 0.0));
    let message = inside.error(7, 1.5, two.clearance()).to_string();
    assert!(message.contains("robot 7") && message.contains("obstacle 1") && message.contains("t = 1.5"), "{message}");
}
