//! Neighbour search in T-space: parry's BVH (`parry2d-f64` / `parry3d-f64`) over small clusters of
//! agents gives the candidate pairs, an exact distance test keeps those closer than the cutoff, and
//! they are kept as a Verlet list with a skin.
//!
//! The broadphase ([`candidate_pairs`]): the agents are put in [`locality_order`] (a Z-order curve
//! over cells of side >= c), and each run of [`LEAF`] consecutive agents is one leaf of parry's BVH,
//! with the bounding box of its points grown by c/2 on every side (rounded outward). A pair closer
//! than c differs by less than c in every coordinate, so the leaves holding it overlap: the pairs of
//! one leaf and those of every pair of overlapping leaves (parry's self-traversal,
//! `traverse_bvtt_single_tree`) are tested exactly, |T_i - T_j|^2 < c^2. The order only decides
//! which agents share a leaf, never which pairs are found. The traversal and the tests run on the
//! calling thread: lists filled in parallel tasks, allocated on the pool's workers, raise the peak
//! memory of a run of 10^6 agents past its budget of 512 bytes an agent. parry allocates its tree itself and cannot
//! fail softly, so its memory is checked against what the process can still get before it is built
//! ([`crate::memory::check_budget`]); every buffer of our own is reserved fallibly.
//!
//! The list holds every pair closer than the cutoff c = R + skin when it was built, at T_ref under
//! the transformation A_ref. It stays valid while no pair left out can have come within R. For any
//! matrix M, T_i - T_j = M (T_ref,i - T_ref,j) + (e_i - e_j) with e_i = T_i - M T_ref,i, so a pair
//! left out (|T_ref,i - T_ref,j| >= c) has
//!
//! ```text
//! |T_i - T_j| >= sigma_min(M) c - |e_i - e_j| >= sigma_min(M) c - diag(box around all e_i),
//! ```
//!
//! and the list is kept while that bound is >= R for M = I (agents that ride along with the region
//! keep their T) or for M = A A_ref^-1 (agents that stay put in x while the region moves:
//! e_i = A (dx_i - dx_ref,i)), with sigma_min(M) >= 1 / (1 + |A_ref A^-1 - I|_F). Taking the box
//! diagonal rather than twice the largest |e_i| lets a common drift of the whole swarm cancel, as it
//! does in every pair's separation. The exact q < R^2 test on the listed pairs then finds exactly the
//! pairs a fresh search would.
//!
//! Theory: docs/theory.md, section 6 (verlet).

use crate::error::{reserve, Error, Result};
use crate::lanes::{Lanes, Real};
use nalgebra::{SMatrix, SVector};
use rayon::prelude::*;

/// Agents per parallel task of the validity check.
const CHECK_CHUNK: usize = 4096;

/// The Verlet skin of the simulator's and the live controller's lists, as a fraction of the sensing
/// range R: wide enough to reuse a list for many steps or ticks, narrow enough not to list many pairs
/// out of range.
pub const SKIN_FRACTION: f64 = 0.3;

/// A Verlet neighbour list in compressed-row form: agent i's candidates are
/// `neighbours[offsets[i]..offsets[i+1]]`, nearest first at the build (ties by the agents' numbers,
/// [`Numbering`]), and the relation is symmetric. The rows are followed by as many padding entries
/// (0) as the longest row holds, so that entry m of any row's start, for m below the longest row's
/// length, is in the list (the engine's lanes read a block's rows that way, without a bound per
/// lane).
#[derive(Debug, Clone)]
pub struct NeighbourList<const D: usize> {
    skin: f64,
    cutoff: f64,
    /// T at the last build
    reference: Vec<SVector<f64, D>>,
    /// A and A^-1 at the last build
    reference_a: SMatrix<f64, D, D>,
    reference_a_inv: SMatrix<f64, D, D>,
    offsets: Vec<u32>,
    neighbours: Vec<u32>,
    builds: usize,
}

impl<const D: usize> NeighbourList<D> {
    /// A list that will hold pairs within `range + skin`.
    pub fn new(skin: f64) -> Self {
        Self {
            skin,
            cutoff: 0.0,
            reference: vec![],
            reference_a: SMatrix::identity(),
            reference_a_inv: SMatrix::identity(),
            offsets: vec![0],
            neighbours: vec![],
            builds: 0,
        }
    }

    /// Candidates of agent i, nearest first at the last build (ties by number).
    #[inline]
    pub fn of(&self, i: usize) -> &[u32] {
        &self.neighbours[self.offsets[i] as usize..self.offsets[i + 1] as usize]
    }

    /// The compressed rows: agent i's candidates are `list[offsets[i]..offsets[i + 1]]`. The list
    /// goes on past the last row by the longest row's length (padding entries 0), and every entry,
    /// padding included, is below [`NeighbourList::point_count`] (the padding is there only when
    /// there are points).
    #[inline]
    pub fn rows(&self) -> (&[u32], &[u32]) {
        (&self.offsets, &self.neighbours)
    }

    /// The number of points (rows) the list was built for. Every entry of every row is below it: a
    /// build counts each pair's entries into `offsets[a + 1]`, `offsets[b + 1]`, which are checked
    /// indices, and an emptied list has no entries. The engine's lanes rely on this to gather
    /// without a bounds check per lane.
    #[inline]
    pub fn point_count(&self) -> usize {
        self.offsets.len() - 1
    }

    /// How many times the list was built from scratch.
    pub fn builds(&self) -> usize {
        self.builds
    }

    /// What a checkpoint keeps of the list: the cutoff, A_ref and A_ref^-1 of the last build (T_ref
    /// is [`NeighbourList::drift_reference`]'s).
    pub fn build_frame(&self) -> (f64, SMatrix<f64, D, D>, SMatrix<f64, D, D>) {
        (self.cutoff, self.reference_a, self.reference_a_inv)
    }

    /// The list a build at `reference` (T_ref, agent k numbered k) with this cutoff and A_ref made,
    /// built again: the same rows in the same order (they depend on T_ref, the cutoff and the
    /// numbers only), so the pair sums keep their bits; `builds` is the count to go on from. An
    /// empty `reference` is a list never built.
    pub fn restore(
        &mut self,
        reference: Vec<SVector<f64, D>>,
        frame: (f64, SMatrix<f64, D, D>, SMatrix<f64, D, D>),
        builds: usize,
    ) -> Result<()> {
        self.forget();
        if !reference.is_empty() {
            self.rebuild(&reference, frame.0, Numbering::default()).inspect_err(|_| self.forget())?;
            (self.reference, self.reference_a, self.reference_a_inv) = (reference, frame.1, frame.2);
        }
        self.builds = builds;
        Ok(())
    }

    /// Makes the list valid for agents at `transformed` = A (x - x_o) for interaction `range`,
    /// rebuilding only when the bound in the module doc fails. Returns whether it rebuilt; an
    /// allocation failure is an error and leaves the list empty (to be rebuilt on the next call).
    /// Agent i is numbered i (rows' ties go by index).
    pub fn update(
        &mut self,
        transformed: &[SVector<f64, D>],
        a: &SMatrix<f64, D, D>,
        a_inv: &SMatrix<f64, D, D>,
        range: f64,
    ) -> Result<bool> {
        let drift = self.drift_of(transformed, a);
        self.update_with_drift(transformed, a, a_inv, range, &drift, Numbering::default())
    }

    /// M = A A_ref^-1 for the transformation `a` (what [`Drift::grow`] needs), and the reference
    /// positions T_ref (empty before the first build).
    pub fn drift_reference(&self, a: &SMatrix<f64, D, D>) -> (SMatrix<f64, D, D>, &[SVector<f64, D>]) {
        (a * self.reference_a_inv, &self.reference)
    }

    /// [`NeighbourList::update`] with the agents' [`Drift`] since the last build already grown (under
    /// [`NeighbourList::drift_reference`] of this `a`): no pass over the agents unless it rebuilds.
    /// `numbering` says which agent each entry of `transformed` is.
    pub fn update_with_drift(
        &mut self,
        transformed: &[SVector<f64, D>],
        a: &SMatrix<f64, D, D>,
        a_inv: &SMatrix<f64, D, D>,
        range: f64,
        drift: &Drift<D>,
        numbering: Numbering<'_>,
    ) -> Result<bool> {
        if !self.needs_rebuild(transformed.len(), a_inv, range, drift) {
            return Ok(false);
        }
        let cutoff = self.cutoff_for(range);
        if let Err(e) = self.rebuild(transformed, cutoff, numbering) {
            self.forget();
            return Err(e);
        }
        self.reference.clear();
        reserve("the neighbour list's reference positions", &mut self.reference, transformed.len())?;
        self.reference.extend_from_slice(transformed);
        self.reference_a = *a;
        self.reference_a_inv = *a_inv;
        Ok(true)
    }

    /// The [`Drift`] of `transformed` since the last build, in a pass of its own (none without a
    /// reference of the same agents: the list is then rebuilt anyway). (A NaN T is caught as a
    /// non-finite state before any pair is looked at.)
    fn drift_of(&self, transformed: &[SVector<f64, D>], a: &SMatrix<f64, D, D>) -> Drift<D> {
        let (frame_change, reference) = self.drift_reference(a);
        if reference.len() != transformed.len() {
            return Drift::none();
        }
        (transformed.par_chunks(CHECK_CHUNK), reference.par_chunks(CHECK_CHUNK))
            .into_par_iter()
            .map(|(t, t_ref)| {
                let mut drift = Drift::none();
                for (t, t_ref) in t.iter().zip(t_ref) {
                    drift.grow(t, t_ref, &frame_change);
                }
                drift
            })
            .reduce(Drift::none, |a, b| a.merged(&b))
    }

    /// Whether the bound of the module doc keeps every left-out pair beyond `range`.
    fn holds(&self, a_inv: &SMatrix<f64, D, D>, range: f64, drift: &Drift<D>) -> bool {
        let shrink = 1.0 / (1.0 + (self.reference_a * a_inv - SMatrix::<f64, D, D>::identity()).norm());
        // Written so that a NaN anywhere means "rebuild".
        self.cutoff - drift.riding.diagonal() >= range || shrink * self.cutoff - drift.staying.diagonal() >= range
    }

    /// Whether [`NeighbourList::update_with_drift`] would rebuild for these arguments.
    pub fn needs_rebuild(&self, len: usize, a_inv: &SMatrix<f64, D, D>, range: f64, drift: &Drift<D>) -> bool {
        !(self.reference.len() == len && self.cutoff == self.cutoff_for(range) && self.holds(a_inv, range, drift))
    }

    /// The cutoff c = range + skin a build for interaction `range` uses.
    pub fn cutoff_for(&self, range: f64) -> f64 {
        range + self.skin
    }

    /// Empties the list: the next update rebuilds it.
    pub fn forget(&mut self) {
        self.reference.clear();
        self.neighbours.clear();
        self.offsets.clear();
        self.offsets.push(0);
    }

    fn rebuild(&mut self, points: &[SVector<f64, D>], cutoff: f64, numbering: Numbering<'_>) -> Result<()> {
        self.cutoff = cutoff;
        // The pair list lives only while the rows are built: at a million agents it is the largest
        // buffer here. Every buffer of the search is reserved fallibly.
        let mut pairs = Vec::new();
        candidate_pairs(points, cutoff, &mut pairs)?;

        // Compressed rows, each in one fixed order: nearest first at the build (ties by the agents'
        // numbers, so the order does not depend on where the agents are stored), so that the pairs
        // still in range tend to come first and the engine's lanes, which walk eight rows slot by
        // slot, find later slots out of range in every lane more often.
        let n = points.len();
        self.offsets.clear();
        reserve("the neighbour list's row offsets", &mut self.offsets, n + 1)?;
        self.offsets.resize(n + 1, 0);
        for &(a, b) in &pairs {
            self.offsets[a as usize + 1] += 1;
            self.offsets[b as usize + 1] += 1;
        }
        for i in 0..n {
            self.offsets[i + 1] += self.offsets[i];
        }
        let longest = (0..n).map(|i| self.offsets[i + 1] - self.offsets[i]).max().unwrap_or(0);
        self.neighbours.clear();
        let padded = self.offsets[n] as usize + longest as usize;
        reserve("the neighbour list", &mut self.neighbours, padded)?;
        self.neighbours.resize(padded, 0);
        let mut fill: Vec<u32> = Vec::new();
        reserve("the neighbour list's row cursors", &mut fill, n)?;
        fill.extend_from_slice(&self.offsets[..n]);
        for &(a, b) in &pairs {
            self.neighbours[fill[a as usize] as usize] = b;
            fill[a as usize] += 1;
            self.neighbours[fill[b as usize] as usize] = a;
            fill[b as usize] += 1;
        }
        drop((pairs, fill));
        let offsets = &self.offsets;
        let mut rows: Vec<&mut [u32]> = Vec::new();
        reserve("the neighbour list's rows", &mut rows, n)?;
        let mut rest: &mut [u32] = &mut self.neighbours;
        for i in 0..n {
            let (row, tail) = rest.split_at_mut((offsets[i + 1] - offsets[i]) as usize);
            rows.push(row);
            rest = tail;
        }
        let numbers = numbering.numbers;
        let number = |j: u32| if numbers.is_empty() { j } else { numbers[j as usize] };
        rows.par_iter_mut().enumerate().with_min_len(1024).for_each(|(i, row)| {
            let at = points[i];
            // q >= 0, so its bits order as its value does.
            // (q, number, entry): the number decides ties, the entry is what the row holds.
            let key = |j: u32| ((points[j as usize] - at).norm_squared().to_bits(), number(j), j);
            // A short row is sorted with its keys computed once, on the stack.
            const SHORT: usize = 32;
            if row.len() <= SHORT {
                let mut keyed = [(0u64, 0u32, 0u32); SHORT];
                let keyed = &mut keyed[..row.len()];
                for (slot, &j) in keyed.iter_mut().zip(row.iter()) {
                    *slot = key(j);
                }
                keyed.sort_unstable();
                for (j, &(_, _, k)) in row.iter_mut().zip(keyed.iter()) {
                    *j = k;
                }
            } else {
                row.sort_unstable_by_key(|&j| key(j));
            }
        });
        self.builds += 1;
        Ok(())
    }
}

/// Which agent each entry of the list's points is: entry k is agent `numbers[k]` (empty: agent k).
/// Rows' ties go by these numbers, so the rows' order does not depend on where agents are stored.
#[derive(Debug, Default, Clone, Copy)]
pub struct Numbering<'a> {
    /// the agent of each entry
    pub numbers: &'a [u32],
}

/// The boxes of the module doc around e_i = T_i - T_ref,i (agents riding along with the region) and
/// e_i = T_i - M T_ref,i with M = A A_ref^-1 (agents staying put), grown agent by agent where T is
/// computed (the engine's passes), so that checking the list needs no pass of its own. Min and max
/// are exact, so boxes grown in any order and merged are the same (up to the sign of a bound that is
/// zero, which the diagonal, the only thing read from them, does not see). With `R` = [`Lanes<W>`] lane l
/// holds the boxes of the agents seen in lane l, grown W agents at a time ([`Drift::folded`] merges
/// the lanes).
#[derive(Debug, Clone, Copy)]
pub struct Drift<const D: usize, R = f64> {
    riding: Bounds<D, R>,
    staying: Bounds<D, R>,
}

impl<const D: usize, R: Real> Drift<D, R> {
    /// No agent yet.
    #[inline(always)]
    pub fn none() -> Self {
        Self { riding: Bounds::empty(), staying: Bounds::empty() }
    }

    /// Adds an agent at T with reference position T_ref; `frame_change` = M.
    #[inline(always)]
    pub fn grow(&mut self, t: &SVector<R, D>, t_ref: &SVector<R, D>, frame_change: &SMatrix<R, D, D>) {
        self.riding.grow(&(t - t_ref));
        self.staying.grow(&(t - crate::lanes::plane_block_mat_vec(frame_change, t_ref)));
    }

    /// Both sets of agents.
    #[inline(always)]
    pub fn merged(self, other: &Self) -> Self {
        Self { riding: self.riding.merged(&other.riding), staying: self.staying.merged(&other.staying) }
    }
}

impl<const D: usize, const W: usize> Drift<D, Lanes<W>> {
    /// The boxes of the agents of every lane.
    pub fn folded(&self) -> Drift<D> {
        let lane = |b: &Bounds<D, Lanes<W>>, l: usize| Bounds {
            min: crate::lanes::lane_of(&b.min, l),
            max: crate::lanes::lane_of(&b.max, l),
        };
        (0..W).fold(Drift::none(), |drift, l| {
            drift.merged(&Drift { riding: lane(&self.riding, l), staying: lane(&self.staying, l) })
        })
    }
}

/// An axis-aligned box, grown point by point (`R` = [`Lanes<W>`]: W boxes).
#[derive(Debug, Clone, Copy)]
struct Bounds<const D: usize, R = f64> {
    min: SVector<R, D>,
    max: SVector<R, D>,
}

impl<const D: usize, R: Real> Bounds<D, R> {
    #[inline(always)]
    fn empty() -> Self {
        Self {
            min: crate::lanes::from_fn(|_, _| R::splat(f64::INFINITY)),
            max: crate::lanes::from_fn(|_, _| R::splat(f64::NEG_INFINITY)),
        }
    }

    /// Grows the box to hold p. A NaN coordinate leaves it unchanged, as `f64::min` and `max` would
    /// (the box starts at +-infinity, so it never holds a NaN itself); written as one comparison and
    /// select per bound, which is a single min/max instruction in lanes instead of three.
    #[inline(always)]
    fn grow(&mut self, p: &SVector<R, D>) {
        for k in 0..D {
            self.min[k] = self.min[k].lowered_to(p[k]);
            self.max[k] = self.max[k].raised_to(p[k]);
        }
    }

    #[inline(always)]
    fn merged(mut self, other: &Self) -> Self {
        for k in 0..D {
            self.min[k] = self.min[k].min(other.min[k]);
            self.max[k] = self.max[k].max(other.max[k]);
        }
        self
    }
}

impl<const D: usize> Bounds<D> {
    /// Length of the diagonal: an upper bound on the distance between any two points inside.
    fn diagonal(&self) -> f64 {
        let mut d2 = 0.0;
        for k in 0..D {
            let side = self.max[k] - self.min[k];
            d2 += side * side;
        }
        d2.sqrt()
    }
}

/// Agents per leaf of the broadphase's BVH: fewer leaves make the tree cheaper to build and to
/// traverse, more agents per leaf more pairs to test in each pair of overlapping leaves.
pub const LEAF: usize = 8;
// A leaf's members are the bits of a u32 ([`LeafPoints`]).
const _: () = assert!(LEAF <= 32);

/// Bits of a cell coordinate in the Z-order key, per dimension (2 x 16 or 3 x 10 bits, so that the
/// key and the agent's index share one u64).
const fn key_bits(dim: usize) -> u32 {
    if dim == 2 {
        16
    } else {
        10
    }
}

/// The agents with a finite T, sorted along a Z-order (Morton) curve: each entry is the key of the
/// agent's cell in the high 32 bits and its index in the low 32 (so the order is total and depends
/// only on the points). The cells are cubes of side h = max(c, span / 2^bits), cell k =
/// floor((p_k - lo_k) / h), so that every cell coordinate fits in [`key_bits`] bits. Agents with a
/// NaN or infinite coordinate are left out: they are closer than c to no one.
fn sorted_keys<const D: usize>(points: &[SVector<f64, D>], cutoff: f64) -> Result<Vec<u64>> {
    let finite = |p: &SVector<f64, D>| p.iter().all(|c| c.is_finite());
    let mut lo = SVector::<f64, D>::repeat(f64::INFINITY);
    let mut hi = SVector::<f64, D>::repeat(f64::NEG_INFINITY);
    for p in points.iter().filter(|p| finite(p)) {
        lo = lo.zip_map(p, f64::min);
        hi = hi.zip_map(p, f64::max);
    }
    let bits = key_bits(D);
    let last = ((1u64 << bits) - 1) as f64;
    // (hi - lo) may overflow to infinity: the cells are then infinite and every key 0 (or, for an
    // infinite quotient, clamped), which only makes the leaves larger.
    let span = (hi - lo).max();
    let side = cutoff.max(span / last);
    let mut keys: Vec<u64> = Vec::new();
    reserve("the broadphase's agent order", &mut keys, points.len())?;
    keys.extend(points.iter().enumerate().filter(|(_, p)| finite(p)).map(|(i, p)| {
        let mut key = 0u64;
        for k in 0..D {
            // NaN (inf / inf) casts to 0.
            let cell = ((p[k] - lo[k]) / side).floor().clamp(0.0, last) as u64;
            key |= spread(cell, D) << k;
        }
        (key << 32) | i as u64
    }));
    keys.par_sort_unstable();
    Ok(keys)
}

/// The low bits of `v` spread out to every `dim`-th bit (bit b goes to bit dim * b).
fn spread(v: u64, dim: usize) -> u64 {
    let mut out = 0;
    for b in 0..key_bits(dim) as usize {
        out |= ((v >> b) & 1) << (dim * b);
    }
    out
}

/// The points' indices along the broadphase's Z-order curve ([`sorted_keys`]), those with a
/// non-finite coordinate last: points near in space are near in this order (the engine renumbers
/// its agents by it, for locality).
pub fn locality_order<const D: usize>(points: &[SVector<f64, D>], cutoff: f64) -> Result<Vec<u32>> {
    let keys = sorted_keys(points, cutoff)?;
    let mut order = Vec::new();
    reserve("the agents' locality order", &mut order, points.len())?;
    order.extend(keys.iter().map(|&k| k as u32));
    drop(keys);
    if order.len() < points.len() {
        order
            .extend(points.iter().enumerate().filter(|(_, p)| !p.iter().all(|c| c.is_finite())).map(|(i, _)| i as u32));
    }
    Ok(order)
}

/// Pushes every pair (i < j) with |p_i - p_j| < `cutoff` onto `out`, each once, in an order that
/// depends only on the points (module doc: parry's BVH over leaves of [`LEAF`] agents).
pub fn candidate_pairs<const D: usize>(
    points: &[SVector<f64, D>],
    cutoff: f64,
    out: &mut Vec<(u32, u32)>,
) -> Result<()> {
    let keys = sorted_keys(points, cutoff)?;
    let mut pairs = Pairs { points, cutoff2: cutoff * cutoff, out, failed: false };
    for leaf in keys.chunks(LEAF) {
        let members = LeafPoints::of(points, leaf);
        for (a, &i) in leaf.iter().enumerate() {
            // Only the members after i: each pair once, j in the leaf's order.
            pairs.push_hits(i as u32, &members, !0u32 << (a + 1));
        }
    }
    if keys.len() > LEAF {
        // parry has one crate per dimension; D is 2 or 3, checked where a scenario is built.
        match D {
            2 => bvh_pairs_2d(&keys, cutoff, &mut pairs)?,
            3 => bvh_pairs_3d(&keys, cutoff, &mut pairs)?,
            _ => unreachable!("agents are 2-D or 3-D"),
        }
    }
    if pairs.failed {
        let bytes = 2 * pairs.out.len() * std::mem::size_of::<(u32, u32)>();
        return Err(Error::OutOfMemory { what: "the broadphase's pair list".into(), bytes });
    }
    Ok(())
}

/// The bounding box of a leaf's points: (lo, hi), exact (min and max round nothing).
fn leaf_bounds<const D: usize>(points: &[SVector<f64, D>], leaf: &[u64]) -> (SVector<f64, D>, SVector<f64, D>) {
    let mut lo = SVector::<f64, D>::repeat(f64::INFINITY);
    let mut hi = SVector::<f64, D>::repeat(f64::NEG_INFINITY);
    for &i in leaf {
        let p = &points[i as u32 as usize];
        lo = lo.zip_map(p, f64::min);
        hi = hi.zip_map(p, f64::max);
    }
    (lo, hi)
}

/// The pairs of points in overlapping leaves, through parry's BVH of crate `$parry`.
///
/// A pair listed has |fl(p_i - p_j)|_k < c in every coordinate k (were it >= c, its square and the
/// sum of squares would be >= fl(c^2): rounding is monotonic), hence exactly |p_i - p_j|_k < c. Each
/// leaf's box [next_down(lo - c/2), next_up(hi + c/2)] holds [p - c/2, p + c/2] of each of its
/// points exactly, and two such intervals of points less than c apart overlap, so the boxes of the
/// leaves holding such a pair overlap (parry's test is inclusive). Within a pair of leaves (a, b),
/// a point of a is tested against b's points only when fl(p_k - lo_b,k) > -c and fl(p_k - hi_b,k) < c
/// in every k, which every point of a listed pair passes (p_k - lo_b,k >= p_k - p_j,k, rounded
/// monotonically).
macro_rules! bvh_pairs {
    ($name:ident, $parry:ident, $dim:literal) => {
        fn $name<const D: usize>(keys: &[u64], cutoff: f64, pairs: &mut Pairs<'_, D>) -> Result<()> {
            use std::mem::size_of;
            use $parry::bounding_volume::Aabb;
            use $parry::math::Vector;
            use $parry::partitioning::{Bvh, BvhBuildStrategy, BvhNode, BvhNodeIndex, BvhNodeWide, BvhWorkspace};
            // What `Bvh::from_iter` holds at once: the leaf nodes it sorts, the tree's wide nodes and
            // their copy in depth-first order (`refit`), a parent per wide node and an optional index
            // per leaf.
            let per_leaf = size_of::<BvhNode>()
                + 2 * size_of::<BvhNodeWide>()
                + size_of::<BvhNodeIndex>()
                + size_of::<Option<BvhNodeIndex>>();
            let leaves = keys.len().div_ceil(LEAF);
            crate::memory::check_budget(&[("the neighbour search's BVH (parry)", leaves * per_leaf)])?;
            let leaf = |g: u32| &keys[g as usize * LEAF..keys.len().min((g as usize + 1) * LEAF)];
            let half = 0.5 * cutoff;
            let vector = |p: &SVector<f64, D>| Vector::from_array(std::array::from_fn::<f64, $dim, _>(|k| p[k]));
            let points = pairs.points;
            let bvh = Bvh::from_iter(
                BvhBuildStrategy::Binned,
                keys.chunks(LEAF).enumerate().map(|(g, members)| {
                    let (lo, hi) = leaf_bounds(points, members);
                    let (lo, hi) = (lo.map(|v| (v - half).next_down()), hi.map(|v| (v + half).next_up()));
                    (g, Aabb::new(vector(&lo), vector(&hi)))
                }),
            );
            bvh.traverse_bvtt_single_tree::<false>(&mut BvhWorkspace::default(), &mut |a, b| {
                let (a, b) = (leaf(a), leaf(b));
                let (lo, hi) = leaf_bounds(points, b);
                let members = LeafPoints::of(points, b);
                for &i in a {
                    let p = &points[i as u32 as usize];
                    if (0..D).all(|k| p[k] - lo[k] > -cutoff && p[k] - hi[k] < cutoff) {
                        pairs.push_hits(i as u32, &members, !0u32);
                    }
                }
            });
            Ok(())
        }
    };
}
bvh_pairs!(bvh_pairs_2d, parry2d_f64, 2);
bvh_pairs!(bvh_pairs_3d, parry3d_f64, 3);

/// The pair list being filled: the exact distance test, then a fallible push.
struct Pairs<'a, const D: usize> {
    points: &'a [SVector<f64, D>],
    cutoff2: f64,
    out: &'a mut Vec<(u32, u32)>,
    failed: bool,
}

impl<const D: usize> Pairs<'_, D> {
    /// Pushes (i, j) for every member j of `members` selected by `lanes` (bit m: member m) with
    /// |p_i - p_j|^2 < c^2, in the members' order. The squares are summed coordinate by coordinate
    /// from the first, as `norm_squared` sums them, so a pair is listed exactly when the one-pair
    /// test would list it; the members' distances are computed side by side, in whole registers.
    #[inline(always)]
    fn push_hits(&mut self, i: u32, members: &LeafPoints<D>, lanes: u32) {
        if self.failed {
            return;
        }
        let p = &self.points[i as usize];
        let mut q = [0.0; LEAF];
        for k in 0..D {
            for (m, q) in q.iter_mut().enumerate() {
                let d = p[k] - members.coordinates[k][m];
                *q = if k == 0 { d * d } else { *q + d * d };
            }
        }
        let mut hits = 0u32;
        for (m, &q) in q.iter().enumerate() {
            hits |= u32::from(q < self.cutoff2) << m;
        }
        hits &= lanes & members.present;
        while hits != 0 {
            let j = members.index[hits.trailing_zeros() as usize];
            hits &= hits - 1;
            if self.out.len() == self.out.capacity() && self.out.try_reserve(self.out.len().max(4096)).is_err() {
                self.failed = true;
                return;
            }
            self.out.push((i.min(j), i.max(j)));
        }
    }
}

/// A leaf's points by coordinate, [`LEAF`] slots (member m in slot m; the slots past the leaf's end
/// hold zeros and are never listed).
struct LeafPoints<const D: usize> {
    coordinates: [[f64; LEAF]; D],
    index: [u32; LEAF],
    /// bit m: slot m holds a member
    present: u32,
}

impl<const D: usize> LeafPoints<D> {
    /// The points of the agents of `leaf` (broadphase keys, the agent's index in the low 32 bits).
    fn of(points: &[SVector<f64, D>], leaf: &[u64]) -> Self {
        let mut members = Self { coordinates: [[0.0; LEAF]; D], index: [0; LEAF], present: 0 };
        for (m, &key) in leaf.iter().take(LEAF).enumerate() {
            let i = key as u32;
            let p = &points[i as usize];
            for k in 0..D {
                members.coordinates[k][m] = p[k];
            }
            members.index[m] = i;
            members.present |= 1 << m;
        }
        members
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector2, Vector3};

    /// Points from a small LCG in a box of the given sides (no rand dependency).
    pub(crate) fn cloud<const D: usize>(n: usize, seed: u64, sides: [f64; D]) -> Vec<SVector<f64, D>> {
        let mut s = seed;
        let mut next = move || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n).map(|_| SVector::from_fn(|k, _| sides[k] * next())).collect()
    }

    /// Every pair closer than `cutoff`, by testing them all.
    pub(crate) fn brute<const D: usize>(points: &[SVector<f64, D>], cutoff: f64) -> Vec<(u32, u32)> {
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

    fn found<const D: usize>(points: &[SVector<f64, D>], cutoff: f64) -> Vec<(u32, u32)> {
        let mut out = vec![];
        candidate_pairs(points, cutoff, &mut out).unwrap();
        let listed = out.len();
        out.sort_unstable();
        out.dedup();
        assert_eq!(out.len(), listed, "a pair listed twice");
        out
    }

    #[test]
    fn finds_exactly_the_brute_force_pairs_in_2d_and_3d() {
        for seed in 0..4 {
            let flat = cloud(700, seed, [30.0, 12.0]);
            assert_eq!(found(&flat, 1.0), brute(&flat, 1.0));
            assert!(!brute(&flat, 1.0).is_empty());
            let solid = cloud(700, seed, [9.0, 7.0, 5.0]);
            assert_eq!(found(&solid, 1.3), brute(&solid, 1.3));
            assert!(!brute(&solid, 1.3).is_empty());
        }
        // Dense and sparse clouds, and sizes around a leaf's.
        for n in [2, LEAF - 1, LEAF, LEAF + 1, 3 * LEAF + 5] {
            let few = cloud(n, 11, [1.5, 1.5, 1.5]);
            assert_eq!(found(&few, 1.0), brute(&few, 1.0), "{n} points");
        }
        let dense = cloud(400, 12, [2.0, 2.0]);
        assert_eq!(found(&dense, 1.0), brute(&dense, 1.0));
    }

    #[test]
    fn pairs_at_the_cutoff_and_across_leaf_borders() {
        // A lattice of spacing exactly the cutoff: every lattice pair is at distance = c (left out),
        // and nudged copies sit just inside c.
        let mut points = vec![];
        for i in 0..12 {
            for j in 0..12 {
                points.push(Vector2::new(i as f64, j as f64));
                points.push(Vector2::new(i as f64 + 1.0 - 1e-12, j as f64 + 1e-12));
            }
        }
        assert_eq!(found(&points, 1.0), brute(&points, 1.0));
        assert!(!brute(&points, 1.0).is_empty());
        let far: Vec<_> = points.iter().map(|p| p + Vector2::new(1e6, -3e7)).collect();
        assert_eq!(found(&far, 1.0), brute(&far, 1.0));
        // Far from the origin the coordinates' rounding is a sizeable part of c (ulp 0.125 at 1e15):
        // pairs whose differences round to just under c must still be found.
        let mut rounded = vec![];
        for i in 0..40 {
            let x = 1e15 + 0.125 * i as f64;
            rounded.push(Vector2::new(x, 3.0));
            rounded.push(Vector2::new(x + 0.875, 3.0 + 0.125 * (i % 3) as f64));
        }
        assert_eq!(found(&rounded, 1.0), brute(&rounded, 1.0));
        assert!(!brute(&rounded, 1.0).is_empty());
    }

    #[test]
    fn a_huge_span_makes_large_cells_without_missing_pairs() {
        let mut points = cloud(300, 9, [5.0, 5.0, 5.0]);
        points.extend(cloud(300, 10, [5.0, 5.0, 5.0]).into_iter().map(|p| p + Vector3::new(1e15, 0.0, -1e13)));
        points.push(Vector3::new(f64::MAX, 0.0, 0.0));
        points.push(Vector3::new(-f64::MAX, 0.0, 0.0));
        points.push(Vector3::new(f64::MAX, 0.5, 0.0));
        assert_eq!(found(&points, 1.0), brute(&points, 1.0));
    }

    #[test]
    fn duplicates_few_points_and_nan_coordinates() {
        let same = vec![Vector2::new(0.5, 0.5); 5];
        assert_eq!(found(&same, 1.0).len(), 10);
        let many = vec![Vector3::new(0.5, 0.5, -2.0); 40];
        assert_eq!(found(&many, 1.0).len(), 40 * 39 / 2);
        assert!(found(&[Vector2::new(0.0, 0.0)], 1.0).is_empty());
        assert!(found::<2>(&[], 1.0).is_empty());
        let with_nan = vec![Vector2::new(0.0, 0.0), Vector2::new(f64::NAN, 0.1), Vector2::new(0.2, 0.0)];
        assert_eq!(found(&with_nan, 1.0), vec![(0, 2)]);
        let mut bad = cloud(200, 4, [6.0, 6.0]);
        bad[7].x = f64::INFINITY;
        bad[90].y = f64::NAN;
        bad[150] = Vector2::new(f64::NEG_INFINITY, f64::INFINITY);
        assert_eq!(found(&bad, 1.0), brute(&bad, 1.0));
    }

    #[test]
    fn the_order_of_the_pairs_and_the_locality_order_depend_only_on_the_points() {
        let points = cloud(2000, 3, [20.0, 20.0]);
        let (mut a, mut b) = (vec![], vec![]);
        candidate_pairs(&points, 1.0, &mut a).unwrap();
        candidate_pairs(&points, 1.0, &mut b).unwrap();
        assert_eq!(a, b);
        let order = locality_order(&points, 1.0).unwrap();
        assert_eq!(order, locality_order(&points, 1.0).unwrap());
        // A permutation along the Z-order curve of the cells of side 1 (the span is under 2^16).
        let mut sorted = order.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..2000).collect::<Vec<u32>>());
        let lo = points.iter().fold(Vector2::repeat(f64::INFINITY), |lo, p| lo.zip_map(p, f64::min));
        let key = |i: u32| {
            let cell = (points[i as usize] - lo).map(|c| c.floor() as u64);
            (spread(cell[0], 2) | spread(cell[1], 2) << 1, i)
        };
        assert!(order.windows(2).all(|w| key(w[0]) < key(w[1])));
        // Near in the order, near in space: consecutive points mostly share or neighbour a cell.
        let close = order.windows(2).filter(|w| (points[w[0] as usize] - points[w[1] as usize]).norm() < 3.0).count();
        assert!(close > 1500, "{close} of 1999 consecutive points within 3");
        // Non-finite points come last, in index order.
        let mut bad = points.clone();
        bad[5].x = f64::NAN;
        bad[2].y = f64::INFINITY;
        let order = locality_order(&bad, 1.0).unwrap();
        assert_eq!(&order[1998..], &[2, 5]);
    }

    #[test]
    fn z_order_spreads_bits() {
        assert_eq!(spread(0b1011, 2), 0b1000101);
        assert_eq!(spread(0b11, 3), 0b1001);
        assert_eq!(spread(u64::MAX, 2), 0x5555_5555);
        assert_eq!(spread(u64::MAX, 3).count_ones(), 10);
    }

    fn listed_in_range(list: &NeighbourList<3>, t: &[Vector3<f64>], range: f64) -> Vec<(u32, u32)> {
        let mut listed = vec![];
        for i in 0..t.len() {
            for &j in list.of(i) {
                if (i as u32) < j && (t[i] - t[j as usize]).norm() < range {
                    listed.push((i as u32, j));
                }
            }
        }
        listed.sort_unstable();
        listed
    }

    #[test]
    fn verlet_list_gives_the_fresh_pairs_while_agents_move_and_the_region_stretches() {
        let mut points = cloud(400, 3, [8.0; 3]);
        let mut list = NeighbourList::new(0.4);
        for step in 0..60 {
            // Every third agent drifts relative to the others, so pairs form and break, while A
            // stretches x and shrinks y as the seed's region does.
            for (k, p) in points.iter_mut().enumerate() {
                p.x += 0.04 * (k % 3) as f64 - 0.02 * (step % 2) as f64;
            }
            let s = step as f64;
            let a = Matrix3::from_diagonal(&Vector3::new(1.0 / (1.0 + s / 60.0), 1.0 / (1.0 - s / 150.0), 1.0));
            let a_inv = a.try_inverse().unwrap();
            let t: Vec<_> = points.iter().map(|p| a * p).collect();
            list.update(&t, &a, &a_inv, 1.0).unwrap();
            assert_eq!(listed_in_range(&list, &t, 1.0), brute(&t, 1.0), "step {step}");
            assert_padded(&list);
        }
        assert!(list.builds() > 1 && list.builds() < 40, "{} builds", list.builds());
        list.forget();
        assert_padded(&list);
    }

    /// The rows are followed by the longest row's length of padding, and every entry (padding
    /// included) names a point: what the engine's lanes read without a bound per lane.
    fn assert_padded(list: &NeighbourList<3>) {
        let (offsets, entries) = list.rows();
        let n = list.point_count();
        let longest = offsets.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(0) as usize;
        assert_eq!(entries.len(), offsets[n] as usize + longest);
        assert!(entries.iter().all(|&j| (j as usize) < n), "an entry names no point");
        assert!(n == 0 || longest > 0, "a cloud this dense has pairs");
    }

    #[test]
    fn drift_boxes_grown_in_lanes_are_those_grown_one_by_one_and_skip_a_nan_as_f64_min_does() {
        let points = cloud(64, 7, [8.0; 3]);
        let reference: Vec<Vector3<f64>> = points.iter().map(|p| p * 0.9).collect();
        let m = Matrix3::from_diagonal(&Vector3::new(1.1, 0.95, 1.0));
        let mut t = points.clone();
        t[5].y = f64::NAN;
        let mut one_by_one = Drift::<3>::none();
        let (mut low, mut high) = (Vector3::repeat(f64::INFINITY), Vector3::repeat(f64::NEG_INFINITY));
        for (p, r) in t.iter().zip(&reference) {
            one_by_one.grow(p, r, &m);
            let e = p - r;
            for k in 0..3 {
                low[k] = low[k].min(e[k]);
                high[k] = high[k].max(e[k]);
            }
        }
        assert_eq!((one_by_one.riding.min, one_by_one.riding.max), (low, high));
        assert!(low.iter().chain(high.iter()).all(|v| v.is_finite()));
        let mut in_lanes = Drift::<3, Lanes<8>>::none();
        let m_lanes = m.map(Lanes::splat);
        for b in 0..8 {
            let at = |v: &[Vector3<f64>]| crate::lanes::gather::<8, 3>(|l| v[8 * b + l]);
            in_lanes.grow(&at(&t), &at(&reference), &m_lanes);
        }
        let folded = in_lanes.folded();
        for (a, b) in [(folded.riding, one_by_one.riding), (folded.staying, one_by_one.staying)] {
            assert_eq!((a.min, a.max), (b.min, b.max));
        }
    }

    #[test]
    fn a_pure_stretch_of_a_still_swarm_rebuilds_rarely() {
        let points = cloud(300, 5, [8.0; 3]);
        let mut list = NeighbourList::new(0.3);
        for step in 0..100 {
            let a = Matrix3::from_diagonal(&Vector3::new(1.0 / (1.0 + step as f64 * 1e-3), 1.0, 1.0));
            let t: Vec<_> = points.iter().map(|p| a * p).collect();
            list.update(&t, &a, &a.try_inverse().unwrap(), 1.0).unwrap();
            assert_eq!(listed_in_range(&list, &t, 1.0), brute(&t, 1.0));
        }
        // sigma_min falls 0.1 % a step: the 0.3 skin lasts many steps.
        assert!(list.builds() <= 2, "{} builds", list.builds());
    }
}
