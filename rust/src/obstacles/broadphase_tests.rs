//! The broadphase against the sum over every obstacle: bitwise the same terms, nearest obstacle and
//! violation at random points of rooms of a few hundred obstacles of every kind.

use super::*;
use nalgebra::Vector3;

/// A small LCG's uniform numbers in [0, 1) (no rand dependency).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    fn between(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }

    fn point<const D: usize>(&mut self, half_side: f64) -> SVector<f64, D> {
        SVector::from_fn(|_, _| self.between(-half_side, half_side))
    }
}

/// `count` obstacles of every kind of dimension D, scattered in [-side/2, side/2]^D.
fn room<const D: usize>(count: usize, side: f64, seed: u64) -> Vec<Obstacle<D>> {
    let mut rng = Lcg(seed);
    (0..count)
        .map(|o| {
            let c: SVector<f64, D> = rng.point(side / 2.0);
            match o % 4 {
                0 => Obstacle::sphere(rng.between(0.05, 0.3), c.as_slice()).unwrap(),
                1 => {
                    let h: Vec<f64> = (0..D).map(|_| rng.between(0.05, 0.3)).collect();
                    let angle = if D == 2 { rng.between(-3.0, 3.0) } else { 0.0 };
                    Obstacle::cuboid(&h, c.as_slice(), angle).unwrap()
                }
                2 => {
                    let b = c + rng.point::<D>(0.6);
                    Obstacle::capsule(c.as_slice(), b.as_slice(), rng.between(0.05, 0.2)).unwrap()
                }
                _ if D == 2 => {
                    // A regular polygon of 3 to 7 vertices, turned and scaled at random.
                    let (n, r, turn) = (3 + o % 5, rng.between(0.1, 0.4), rng.between(0.0, 6.0));
                    let vertices: Vec<SVector<f64, D>> = (0..n)
                        .map(|k| {
                            let a = turn + std::f64::consts::TAU * k as f64 / n as f64;
                            SVector::from_fn(|i, _| c[i] + r * [a.cos(), a.sin()][i])
                        })
                        .collect();
                    Obstacle::convex_polygon(&vertices).unwrap()
                }
                _ => {
                    let points: Vec<SVector<f64, D>> = (0..8).map(|_| c + rng.point::<D>(0.3)).collect();
                    Obstacle::convex_hull(&points).unwrap()
                }
            }
        })
        .collect()
}

fn bits<const D: usize>(t: &ObstacleTerms<D>) -> Vec<u64> {
    let mut out = vec![t.potential.to_bits(), t.nearest.to_bits(), t.nearest_index as u64];
    out.extend(t.gradient.iter().map(|v| v.to_bits()));
    out.extend(t.hessian.iter().map(|v| v.to_bits()));
    out
}

/// What the points reached: (in range of two or more obstacles, nearest beyond the range, inside a
/// clearance).
#[derive(Default, Debug)]
struct Reached {
    several: usize,
    beyond: usize,
    violated: usize,
}

/// The broadphase's terms at each point are bitwise those of the sum over every obstacle, and the
/// nearest obstacle is the first of the smallest d over every obstacle.
fn check_field<const D: usize>(field: &ObstacleField<D>, points: &[SVector<f64, D>]) -> Reached {
    assert!(field.has_broadphase());
    let every = field.clone().without_broadphase();
    let mut reached = Reached::default();
    for x in points {
        let (fast, slow) = (field.terms(x), every.terms(x));
        match (fast, slow) {
            (Ok(fast), Ok(slow)) => {
                assert_eq!(bits(&fast), bits(&slow), "{x:?}");
                let distances: Vec<f64> = field.obstacles().iter().map(|o| o.distance(x)).collect();
                let nearest = distances.iter().copied().fold(f64::INFINITY, f64::min);
                let index = distances.iter().position(|&d| d == nearest).unwrap();
                assert_eq!((fast.nearest, fast.nearest_index), (nearest, index), "{x:?}");
                let in_range = distances.iter().filter(|&&d| d < field.range()).count();
                reached.several += (in_range >= 2) as usize;
                reached.beyond += (nearest >= field.range()) as usize;
            }
            (Err(fast), Err(slow)) => {
                assert_eq!((fast.obstacle, fast.distance.to_bits()), (slow.obstacle, slow.distance.to_bits()), "{x:?}");
                reached.violated += 1;
            }
            (fast, slow) => panic!("{x:?}: {fast:?} with the broadphase, {slow:?} without"),
        }
    }
    reached
}

/// Points in the room, far from it, and next to obstacles (near several where they crowd).
fn points<const D: usize>(obstacles: &[Obstacle<D>], side: f64, seed: u64) -> Vec<SVector<f64, D>> {
    let mut rng = Lcg(seed);
    let mut out: Vec<SVector<f64, D>> = (0..3000).map(|_| rng.point(side / 2.0 + 1.0)).collect();
    out.extend((0..200).map(|_| rng.point::<D>(side) * 40.0));
    out.extend((0..200).map(|_| SVector::from_element(1e6) + rng.point::<D>(side)));
    for o in obstacles {
        let (lo, hi) = o.bounds();
        for _ in 0..3 {
            let t = rng.between(-0.3, 1.3);
            out.push(lo + (hi - lo) * t + rng.point::<D>(0.5));
        }
    }
    out
}

#[test]
fn the_broadphase_gives_bitwise_the_terms_of_every_obstacle_in_2d() {
    let side = 20.0;
    let obstacles = room::<2>(300, side, 1);
    let field = ObstacleField::new(obstacles.clone(), 0.5, 0.6, 0.05).unwrap();
    let reached = check_field(&field, &points(&obstacles, side, 2));
    assert!(reached.several > 50 && reached.beyond > 500 && reached.violated > 50, "{reached:?}");
}

#[test]
fn the_broadphase_gives_bitwise_the_terms_of_every_obstacle_in_3d() {
    let side = 8.0;
    let obstacles = room::<3>(300, side, 3);
    let field = ObstacleField::new(obstacles.clone(), 0.5, 0.6, 0.05).unwrap();
    let reached = check_field(&field, &points(&obstacles, side, 4));
    assert!(reached.several > 50 && reached.beyond > 500 && reached.violated > 50, "{reached:?}");
}

#[test]
fn a_point_near_more_obstacles_than_the_candidates_hold_and_far_points_get_every_obstacle_sum() {
    // 100 small discs within 0.5 of the origin: a point there has them all in range, beyond
    // broadphase::CAPACITY.
    let mut rng = Lcg(5);
    let crowd: Vec<Obstacle<3>> =
        (0..100).map(|_| Obstacle::sphere(0.01, rng.point::<3>(0.35).as_slice()).unwrap()).collect();
    assert!(crowd.len() > broadphase::CAPACITY);
    let field = ObstacleField::new(crowd, 0.5, 2.0, 0.001).unwrap();
    let at = [Vector3::new(0.0, 0.0, 1.2), Vector3::new(0.4, -0.6, 0.9), Vector3::new(1e101, 0.0, 0.0)];
    check_field(&field, &at);
    let terms = field.terms(&at[0]).unwrap();
    assert!(terms.potential > 0.0);
    // Non-finite points: what the sum over every obstacle gives.
    let every = field.clone().without_broadphase();
    for x in [Vector3::new(f64::NAN, 0.0, 0.0), Vector3::new(0.0, f64::INFINITY, 0.0)] {
        assert_eq!(format!("{:?}", field.terms(&x)), format!("{:?}", every.terms(&x)));
    }
    // Few obstacles: no tree.
    let few = ObstacleField::new(room::<2>(broadphase::SMALLEST - 1, 4.0, 6), 0.5, 0.6, 0.05).unwrap();
    assert!(!few.has_broadphase());
    assert!(ObstacleField::new(room::<2>(broadphase::SMALLEST, 4.0, 6), 0.5, 0.6, 0.05).unwrap().has_broadphase());
}
