//! The obstacles' broadphase: parry's BVH (`parry2d-f64` / `parry3d-f64`) over each obstacle's
//! bounding box B_o, built once with the field (the obstacles are static). For a point x it gives
//!
//! - the obstacles that can be within R_o of x: those with L_o(x) < R_o, where
//!
//!   ```text
//!   L_o(x) = (1 - EPS) |x - B_o| - EPS (1 + |x|_inf + S),    S = max_o |B_o|_inf,
//!   ```
//!
//!   |x - B_o| is the distance from x to the box and EPS = 1e-6; every obstacle with L_o(x) >= R_o
//!   is farther than R_o, so it adds nothing to U_O and is not violated (r_o < R_o);
//! - the nearest obstacle: a best-first search that skips a subtree when L(x) of its box is at
//!   least the nearest distance found so far, and keeps the first (lowest-numbered) of equals.
//!
//! L_o is below the computed d_o(x) as long as d_o(x) differs from the exact distance d by less
//! than EPS (1 + |x|_inf + S + d), since |x - B_o| <= d (rounding leaves d_o(x) within a few 1e-16
//! of that scale), so what is skipped is farther than the bound it is skipped for, strictly:
//! the sum over the candidates in index order and the nearest obstacle are those of every obstacle.
//!
//! A query walks O(log K) nodes for K obstacles and tests the few obstacles near x. It holds no
//! memory of its own: the candidates go into a fixed array of [`CAPACITY`] (a point near more
//! obstacles than that is summed over every obstacle instead), and parry's traversal stack is a
//! fixed array of 32 entries that stays on the stack for a tree of depth at most 32, which
//! [`Broadphase::new`] requires (a deeper tree, or fewer than [`SMALLEST`] obstacles, and the
//! field sums over every obstacle). The tree's memory is checked against what the process can
//! still get before it is built ([`crate::memory::check_budget`]), as the neighbour search's is.

use super::Obstacle;
use crate::error::Result;
use nalgebra::SVector;
use std::cell::Cell;

/// The relative margin of the lower bound L_o (module doc).
const EPS: f64 = 1e-6;

/// The most candidates one query collects.
pub(super) const CAPACITY: usize = 64;

/// The fewest obstacles the field builds a tree for (below, a sum over every obstacle is cheaper).
pub(super) const SMALLEST: usize = 8;

/// The deepest tree whose traversal stays within parry's fixed stack of 32 entries.
const DEEPEST: u32 = 32;

/// The largest |x|_inf the tree is asked about (beyond, squares of distances could overflow and the
/// field sums over every obstacle); the inputs' bound ([`crate::error::MAGNITUDE`]).
const FARTHEST: f64 = 1e100;

/// The candidates of one query: obstacle indices in a fixed array.
pub(super) struct Candidates {
    len: usize,
    items: [u32; CAPACITY],
}

impl Candidates {
    pub(super) fn new() -> Self {
        Self { len: 0, items: [0; CAPACITY] }
    }

    /// Adds `o`; false when the array is full.
    fn push(&mut self, o: u32) -> bool {
        if self.len == CAPACITY {
            return false;
        }
        self.items[self.len] = o;
        self.len += 1;
        true
    }

    /// The candidates in increasing order.
    pub(super) fn sorted(&mut self) -> &[u32] {
        let items = &mut self.items[..self.len];
        items.sort_unstable();
        items
    }
}

#[derive(Debug, Clone)]
enum Tree {
    Flat(parry2d_f64::partitioning::Bvh),
    Solid(parry3d_f64::partitioning::Bvh),
}

/// parry's BVH over the obstacles' bounding boxes, with the scale S of the bound's margin.
#[derive(Debug, Clone)]
pub(super) struct Broadphase {
    tree: Tree,
    scale: f64,
}

/// The lower bound L(x) for a box (lo, hi) (module doc), the margin `slack` = EPS (1 + |x| + S).
#[inline(always)]
fn lower_bound<const D: usize>(x: &SVector<f64, D>, lo: &[f64], hi: &[f64], slack: f64) -> f64 {
    let mut q = 0.0;
    for k in 0..D {
        let gap = (lo[k] - x[k]).max(x[k] - hi[k]).max(0.0);
        q += gap * gap;
    }
    (1.0 - EPS) * q.sqrt() - slack
}

macro_rules! tree_queries {
    ($build:ident, $within:ident, $nearest:ident, $parry:ident, $dim:literal) => {
        fn $build<const D: usize>(bounds: &[(SVector<f64, D>, SVector<f64, D>)]) -> Result<$parry::partitioning::Bvh> {
            use std::mem::size_of;
            use $parry::bounding_volume::Aabb;
            use $parry::math::Vector;
            use $parry::partitioning::{Bvh, BvhBuildStrategy, BvhNode, BvhNodeIndex, BvhNodeWide};
            // What `Bvh::from_iter` holds at once, as for the neighbour search's tree
            // (crate::neighbours): the leaf nodes, the wide nodes and their depth-first copy, a
            // parent per wide node and an optional index per leaf.
            let per_leaf = size_of::<BvhNode>()
                + 2 * size_of::<BvhNodeWide>()
                + size_of::<BvhNodeIndex>()
                + size_of::<Option<BvhNodeIndex>>();
            crate::memory::check_budget(&[("the obstacles' BVH (parry)", bounds.len().saturating_mul(per_leaf))])?;
            let vector = |p: &SVector<f64, D>| Vector::from_array(std::array::from_fn::<f64, $dim, _>(|k| p[k]));
            Ok(Bvh::from_iter(
                BvhBuildStrategy::Binned,
                bounds.iter().enumerate().map(|(o, (lo, hi))| (o, Aabb::new(vector(lo), vector(hi)))),
            ))
        }

        /// Pushes every obstacle with L_o(x) < reach; false when `out` filled up first.
        fn $within<const D: usize>(
            bvh: &$parry::partitioning::Bvh,
            x: &SVector<f64, D>,
            reach: f64,
            slack: f64,
            out: &mut Candidates,
        ) -> bool {
            use $parry::partitioning::TraversalAction;
            let mut fits = true;
            bvh.traverse(|node| {
                let (lo, hi) = (node.mins().to_array(), node.maxs().to_array());
                if !(lower_bound(x, &lo, &hi, slack) < reach) {
                    return TraversalAction::Prune;
                }
                if let Some(o) = node.leaf_data() {
                    if !out.push(o) {
                        fits = false;
                        return TraversalAction::EarlyExit;
                    }
                }
                TraversalAction::Continue
            });
            fits
        }

        /// The nearest obstacle (d, o) from `seed` (one obstacle's (d, o), or (inf, usize::MAX)),
        /// the first of equals, d_o from `distance`.
        fn $nearest<const D: usize>(
            bvh: &$parry::partitioning::Bvh,
            x: &SVector<f64, D>,
            slack: f64,
            seed: (f64, usize),
            distance: impl Fn(usize) -> f64,
        ) -> (f64, usize) {
            let best = Cell::new(seed);
            bvh.find_best(
                seed.0,
                |node, _| {
                    let (lo, hi) = (node.mins().to_array(), node.maxs().to_array());
                    lower_bound(x, &lo, &hi, slack)
                },
                |o, _| {
                    let o = o as usize;
                    let d = distance(o);
                    let (nearest, index) = best.get();
                    if d < nearest || (d == nearest && o < index) {
                        best.set((d, o));
                    }
                    Some(d)
                },
            );
            best.get()
        }
    };
}
tree_queries!(build_2d, within_2d, nearest_2d, parry2d_f64, 2);
tree_queries!(build_3d, within_3d, nearest_3d, parry3d_f64, 3);

impl Broadphase {
    /// The tree over `obstacles`, or None when a sum over every obstacle is used instead (fewer
    /// than [`SMALLEST`] obstacles, more than u32 can number, or a tree deeper than 32).
    pub(super) fn new<const D: usize>(obstacles: &[Obstacle<D>]) -> Result<Option<Self>> {
        if obstacles.len() < SMALLEST || obstacles.len() > u32::MAX as usize {
            return Ok(None);
        }
        let mut bounds = vec![];
        crate::error::reserve("the obstacles' bounding boxes", &mut bounds, obstacles.len())?;
        bounds.extend(obstacles.iter().map(Obstacle::bounds));
        let scale = bounds.iter().flat_map(|(lo, hi)| lo.iter().chain(hi.iter())).fold(0.0f64, |m, c| m.max(c.abs()));
        // parry has one crate per dimension; D is 2 or 3, checked where an obstacle is built.
        let (tree, depth) = match D {
            2 => {
                let bvh = build_2d(&bounds)?;
                let depth = bvh.subtree_depth(0);
                (Tree::Flat(bvh), depth)
            }
            _ => {
                let bvh = build_3d(&bounds)?;
                let depth = bvh.subtree_depth(0);
                (Tree::Solid(bvh), depth)
            }
        };
        Ok((depth <= DEEPEST).then_some(Self { tree, scale }))
    }

    /// EPS (1 + |x|_inf + S), or None for a point the tree is not asked about (not finite, or
    /// beyond [`FARTHEST`]).
    fn slack<const D: usize>(&self, x: &SVector<f64, D>) -> Option<f64> {
        if !x.iter().all(|c| c.abs() <= FARTHEST) {
            return None;
        }
        Some(EPS * (1.0 + x.amax() + self.scale))
    }

    /// Every obstacle that can be within `reach` of x into `out` (module doc), in no particular
    /// order; false when the tree cannot answer for x or `out` filled up (then sum over every
    /// obstacle).
    pub(super) fn within<const D: usize>(&self, x: &SVector<f64, D>, reach: f64, out: &mut Candidates) -> bool {
        let Some(slack) = self.slack(x) else { return false };
        match &self.tree {
            Tree::Flat(bvh) => within_2d(bvh, x, reach, slack, out),
            Tree::Solid(bvh) => within_3d(bvh, x, reach, slack, out),
        }
    }

    /// The nearest obstacle (d, o) to x, the first of equals, starting from `seed` (d_o(x) and o
    /// of one obstacle, or (inf, usize::MAX)); d_o(x) from `distance`. Only for an x that
    /// [`Broadphase::within`] answered for.
    pub(super) fn nearest<const D: usize>(
        &self,
        x: &SVector<f64, D>,
        seed: (f64, usize),
        distance: impl Fn(usize) -> f64,
    ) -> (f64, usize) {
        let Some(slack) = self.slack(x) else { return seed };
        match &self.tree {
            Tree::Flat(bvh) => nearest_2d(bvh, x, slack, seed, distance),
            Tree::Solid(bvh) => nearest_3d(bvh, x, slack, seed, distance),
        }
    }
}
