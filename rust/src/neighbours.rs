//! Neighbour search in T-space: parry's BVH broadphase over the agents' boxes, its self-overlap
//! traversal, then an exact distance test, kept as a Verlet list with a skin.
//!
//! The list holds every pair closer than R + skin when it was built. It stays valid until some agent
//! has moved more than skin / 2 in T-space since then (two agents then close at most `skin`), so the
//! exact q < R^2 test on the listed pairs finds exactly the pairs a fresh search would. T-space moves
//! also when only A(t) changes, which is why the check is on T and not on x.

use nalgebra::SVector;
use rayon::prelude::*;

/// A Verlet neighbour list in compressed-row form: agent i's candidates are
/// `neighbours[offsets[i]..offsets[i+1]]`, sorted ascending, and the relation is symmetric.
#[derive(Debug, Clone, Default)]
pub struct NeighbourList<const D: usize> {
    skin: f64,
    cutoff: f64,
    reference: Vec<SVector<f64, D>>,
    offsets: Vec<u32>,
    neighbours: Vec<u32>,
    pairs: Vec<(u32, u32)>,
    builds: usize,
}

impl<const D: usize> NeighbourList<D> {
    /// A list that will hold pairs within `range + skin`.
    pub fn new(skin: f64) -> Self {
        Self { skin, ..Default::default() }
    }

    /// Candidates of agent i, ascending.
    #[inline]
    pub fn of(&self, i: usize) -> &[u32] {
        &self.neighbours[self.offsets[i] as usize..self.offsets[i + 1] as usize]
    }

    /// How many times the list was built from scratch.
    pub fn builds(&self) -> usize {
        self.builds
    }

    /// Candidate pairs (i < j) of the current list.
    pub fn pair_count(&self) -> usize {
        self.neighbours.len() / 2
    }

    /// Makes the list valid for `points` and interaction `range`, rebuilding only when needed.
    /// Returns whether it rebuilt.
    pub fn update(&mut self, points: &[SVector<f64, D>], range: f64) -> bool {
        let cutoff = range + self.skin;
        if self.reference.len() == points.len() && self.cutoff == cutoff && !self.moved_too_far(points) {
            return false;
        }
        self.rebuild(points, cutoff);
        true
    }

    fn moved_too_far(&self, points: &[SVector<f64, D>]) -> bool {
        let limit = 0.25 * self.skin * self.skin;
        points.par_iter().zip(self.reference.par_iter()).with_min_len(4096).any(|(p, r)| !((p - r).norm_squared() <= limit))
    }

    fn rebuild(&mut self, points: &[SVector<f64, D>], cutoff: f64) {
        self.cutoff = cutoff;
        self.reference.clear();
        self.reference.extend_from_slice(points);
        self.pairs.clear();
        candidate_pairs(points, cutoff, &mut self.pairs);

        // Compressed rows, each sorted so that gathering over neighbours has one fixed order.
        let n = points.len();
        self.offsets.clear();
        self.offsets.resize(n + 1, 0);
        for &(a, b) in &self.pairs {
            self.offsets[a as usize + 1] += 1;
            self.offsets[b as usize + 1] += 1;
        }
        for i in 0..n {
            self.offsets[i + 1] += self.offsets[i];
        }
        self.neighbours.clear();
        self.neighbours.resize(self.offsets[n] as usize, 0);
        let mut fill: Vec<u32> = self.offsets[..n].to_vec();
        for &(a, b) in &self.pairs {
            self.neighbours[fill[a as usize] as usize] = b;
            fill[a as usize] += 1;
            self.neighbours[fill[b as usize] as usize] = a;
            fill[b as usize] += 1;
        }
        let offsets = &self.offsets;
        let mut rows: Vec<&mut [u32]> = Vec::with_capacity(n);
        let mut rest: &mut [u32] = &mut self.neighbours;
        for i in 0..n {
            let (row, tail) = rest.split_at_mut((offsets[i + 1] - offsets[i]) as usize);
            rows.push(row);
            rest = tail;
        }
        rows.par_iter_mut().with_min_len(1024).for_each(|row| row.sort_unstable());
        self.builds += 1;
    }
}

/// Pushes every pair (i < j) with |p_i - p_j| < cutoff: boxes of half-width cutoff/2 around the
/// points go into parry's BVH, its self-overlap traversal yields the overlapping boxes, and the exact
/// distance test keeps the pairs.
pub fn candidate_pairs<const D: usize>(points: &[SVector<f64, D>], cutoff: f64, out: &mut Vec<(u32, u32)>) {
    let cutoff2 = cutoff * cutoff;
    let mut keep = |a: u32, b: u32| {
        if (points[a as usize] - points[b as usize]).norm_squared() < cutoff2 {
            out.push((a.min(b), a.max(b)));
        }
    };
    let half = 0.5 * cutoff;
    // parry has one crate per dimension; D is 2 or 3, checked where a scenario is built.
    match D {
        2 => {
            use parry2d_f64::bounding_volume::Aabb;
            use parry2d_f64::math::Point;
            use parry2d_f64::partitioning::{Bvh, BvhBuildStrategy, BvhWorkspace};
            let boxes: Vec<Aabb> = points
                .iter()
                .map(|p| Aabb::new(Point::new(p[0] - half, p[1] - half), Point::new(p[0] + half, p[1] + half)))
                .collect();
            let bvh = Bvh::from_leaves(BvhBuildStrategy::Binned, &boxes);
            bvh.traverse_bvtt_single_tree::<false>(&mut BvhWorkspace::default(), &mut keep);
        }
        3 => {
            use parry3d_f64::bounding_volume::Aabb;
            use parry3d_f64::math::Point;
            use parry3d_f64::partitioning::{Bvh, BvhBuildStrategy, BvhWorkspace};
            let boxes: Vec<Aabb> = points
                .iter()
                .map(|p| {
                    Aabb::new(Point::new(p[0] - half, p[1] - half, p[2] - half), Point::new(p[0] + half, p[1] + half, p[2] + half))
                })
                .collect();
            let bvh = Bvh::from_leaves(BvhBuildStrategy::Binned, &boxes);
            bvh.traverse_bvtt_single_tree::<false>(&mut BvhWorkspace::default(), &mut keep);
        }
        _ => unreachable!("agents are 2-D or 3-D"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn cloud(n: usize, seed: u64) -> Vec<Vector3<f64>> {
        // A small LCG keeps the test free of a rand dependency.
        let mut s = seed;
        let mut next = move || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n).map(|_| Vector3::new(8.0 * next(), 8.0 * next(), 8.0 * next())).collect()
    }

    fn brute(points: &[Vector3<f64>], cutoff: f64) -> Vec<(u32, u32)> {
        let mut out = vec![];
        for i in 0..points.len() {
            for j in i + 1..points.len() {
                if (points[i] - points[j]).norm() < cutoff {
                    out.push((i as u32, j as u32));
                }
            }
        }
        out
    }

    #[test]
    fn broadphase_finds_exactly_the_brute_force_pairs() {
        let points = cloud(600, 7);
        let mut found = vec![];
        candidate_pairs(&points, 1.0, &mut found);
        found.sort_unstable();
        assert_eq!(found, brute(&points, 1.0));
        assert!(!found.is_empty());
    }

    #[test]
    fn verlet_list_covers_every_pair_until_it_rebuilds() {
        let mut points = cloud(400, 3);
        let mut list = NeighbourList::new(0.4);
        assert!(list.update(&points, 1.0));
        for step in 0..30 {
            // Every third agent drifts relative to the others, so pairs form and break.
            for (k, p) in points.iter_mut().enumerate() {
                p.x += 0.04 * (k % 3) as f64 - 0.02 * (step % 2) as f64;
            }
            list.update(&points, 1.0);
            let mut listed = vec![];
            for i in 0..points.len() {
                for &j in list.of(i) {
                    if (i as u32) < j && (points[i] - points[j as usize]).norm() < 1.0 {
                        listed.push((i as u32, j));
                    }
                }
            }
            assert_eq!(listed, brute(&points, 1.0), "step {step}");
        }
        assert!(list.builds() > 1 && list.builds() < 30);
    }
}
