//! The lane kernel: the law's inputs for [`BLOCK`] agents at once, one per SIMD lane, shared by the
//! evaluation and the fused RK4 pass, and the dispatch of a chunk's work to the code compiled for
//! the CPU path ([`on_path`]).
//!
//! For each lane (agent i): its gains and plant ([`ClosedLoop::lane_params`]), the pair sums
//! rho_i = sum_j g(q_ij) (T_i - T_j) and rho_i' over the listed neighbours with
//! q_ij = |T_i - T_j|^2 < R^2, each lane's row in its own order ([`ClosedLoop::lane_pair_sums`]),
//! and with the region terms xi_i, xi_i' = H_G T_i' ([`crate::law::region_terms`]) the inputs of
//! [`crate::law::closed_loop`] ([`ClosedLoop::lane_inputs`]). A lane does exactly the scalar law's
//! operations in the same order, so each agent's result is the scalar path's bit for bit.

use super::{ClosedLoop, Workspace};
use crate::lanes::{self, CpuPath, Lanes, Real};
use crate::law::{self, Gains, LawInputs, ObstacleInputs};
use crate::obstacles::ObstacleTerms;
use crate::plant::{MassDamper, Model, Plant, PlantParams, Terrain};
use crate::potentials::RegionTerms;
use crate::state::AgentState;
use nalgebra::SVector;
use std::ops::Range;

/// Agents per block of the RK4 buffers: agent i is lane i % BLOCK of block i / BLOCK, so that W = BLOCK
/// agents' values load and store as whole SIMD registers.
pub const BLOCK: usize = 8;

/// BLOCK agents' states, one per lane.
pub type Block<const D: usize, const P: usize = 2> = AgentState<D, P, Lanes<BLOCK>>;

/// [`PairSums`] of W agents, one per lane (the energy is 0 unless summed).
pub(super) struct LanePairSums<const D: usize, const W: usize> {
    pub(super) rho: SVector<Lanes<W>, D>,
    pub(super) rho_rate: SVector<Lanes<W>, D>,
    pub(super) energy: Lanes<W>,
    pub(super) nearest_squared: Lanes<W>,
    pub(super) nearest_index: [usize; W],
}

/// BLOCK lane values.
type L = Lanes<BLOCK>;

/// The obstacle potential at BLOCK agents: each one's terms, and the law's inputs in lanes.
pub(super) struct LaneObstacles<const D: usize> {
    pub(super) terms: [ObstacleTerms<D>; BLOCK],
    pub(super) inputs: ObstacleInputs<L, D>,
}

/// The gains and plant of BLOCK agents in lanes, referenced (not copied: they are 13 lane values).
pub(super) type LaneParams<'a, const P: usize> = (&'a Gains<L>, &'a PlantParams<L, P>);

/// A chunk's work, written once over the CPU path's properties and compiled per path by
/// [`on_path`]. Its parts come as plain references (what every chunk reads, and the chunk's own
/// part, which it writes), so that the compiler knows the chunk's part is aliased by nothing else.
pub(super) trait PathKernel<const D: usize, const P: usize> {
    /// What every chunk reads.
    type Shared;
    /// The chunk's own part, which it writes.
    type Own: ?Sized;
    /// What the chunk reports.
    type Output;
    /// Whether every kind of plant gets a kernel of its own ([`with_model`]); without, only Appendix
    /// C's does, and the other plants run the general kernel (the same bits, fewer kernels to compile).
    const EVERY_PLANT_KIND: bool;
    /// The work: whole blocks in lanes with `LANES` (one agent at a time without); `AVX`: compiled
    /// for a path with AVX2, whose lanes may use its instructions directly ([`lanes::gather_run`]);
    /// `AVX512`: compiled for the AVX-512 path, whose pair loops read the neighbours one value at a
    /// time ([`lanes::load_alone`]). `model` is the closed loop's plant, or its kind when compiled
    /// for it ([`with_model`]); `OBSTACLES`: the closed loop may have obstacles (looked up at run time), which
    /// a kernel without it never reads ([`with_model`]).
    fn run<const LANES: bool, const AVX: bool, const AVX512: bool, M: Model<D>, const OBSTACLES: bool>(
        cl: &ClosedLoop<D, P>,
        model: M,
        shared: &Self::Shared,
        own: &mut Self::Own,
    ) -> Self::Output;
}

/// Runs the kernel `K` compiled for `path`'s instructions; every path gives bitwise the same result.
#[inline(always)]
pub(super) fn on_path<const D: usize, const P: usize, K: PathKernel<D, P>>(
    path: CpuPath,
    cl: &ClosedLoop<D, P>,
    shared: &K::Shared,
    own: &mut K::Own,
) -> K::Output {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2")]
        fn avx2<const D: usize, const P: usize, K: PathKernel<D, P>>(
            cl: &ClosedLoop<D, P>,
            shared: &K::Shared,
            own: &mut K::Own,
        ) -> K::Output {
            with_model::<D, P, K, true, true, false>(cl, shared, own)
        }
        #[target_feature(enable = "avx512f")]
        fn avx512<const D: usize, const P: usize, K: PathKernel<D, P>>(
            cl: &ClosedLoop<D, P>,
            shared: &K::Shared,
            own: &mut K::Own,
        ) -> K::Output {
            with_model::<D, P, K, true, true, true>(cl, shared, own)
        }
        match path {
            // SAFETY: `cpu_path` returns these paths only where the CPU has the features.
            CpuPath::Avx2 => return unsafe { avx2::<D, P, K>(cl, shared, own) },
            CpuPath::Avx512 => return unsafe { avx512::<D, P, K>(cl, shared, own) },
            _ => {}
        }
    }
    match path {
        CpuPath::Scalar => with_model::<D, P, K, false, false, false>(cl, shared, own),
        _ => with_model::<D, P, K, true, false, false>(cl, shared, own),
    }
}

/// Runs the kernel `K` with the closed loop's plant as its [`Model`]. Without obstacles, a plant
/// whose parameters fill exactly the P slots runs the kernel of its kind, compiled without the other
/// plants' branches and the obstacle term: [`MassDamper`] with or without gravity (P says per axis
/// and drag), [`Terrain`] in 2-D; a kernel without [`PathKernel::EVERY_PLANT_KIND`] has only Appendix
/// C's (`MassDamper<D, 2, false>`). Every other closed loop (among obstacles, or a plant in wider
/// slots) runs the general kernel, which matches the plant where it is used and looks the obstacles
/// up. Every kernel does the same arithmetic and gives the same bits.
#[inline(always)]
fn with_model<
    const D: usize,
    const P: usize,
    K: PathKernel<D, P>,
    const LANES: bool,
    const AVX: bool,
    const AVX512: bool,
>(
    cl: &ClosedLoop<D, P>,
    shared: &K::Shared,
    own: &mut K::Own,
) -> K::Output {
    if cl.obstacles.is_none() {
        match &cl.plant {
            &Plant::MassDamper { per_axis, drag, gravity }
                if per_axis == MassDamper::<D, P, false>::PER_AXIS && drag == MassDamper::<D, P, false>::DRAG =>
            {
                // Each `if const` leaves the kernels it does not take uncompiled.
                match gravity {
                    None => {
                        if const { K::EVERY_PLANT_KIND || P == 2 } {
                            let model = MassDamper::<D, P, false> { gravity: SVector::zeros() };
                            return K::run::<LANES, AVX, AVX512, _, false>(cl, model, shared, own);
                        }
                    }
                    Some(gravity) => {
                        if const { K::EVERY_PLANT_KIND } {
                            let model = MassDamper::<D, P, true> { gravity };
                            return K::run::<LANES, AVX, AVX512, _, false>(cl, model, shared, own);
                        }
                    }
                }
            }
            // Only the 2-D two-slot states hold the terrain's plant; no other needs its kernel.
            Plant::Terrain { hills, gravity } if const { K::EVERY_PLANT_KIND && D == 2 && P == 2 } => {
                let model = Terrain { hills, gravity: *gravity };
                return K::run::<LANES, AVX, AVX512, _, false>(cl, model, shared, own);
            }
            _ => {}
        }
    }
    K::run::<LANES, AVX, AVX512, &Plant<D>, true>(cl, &cl.plant, shared, own)
}

impl<const D: usize, const P: usize> ClosedLoop<D, P> {
    /// The gains and plant of the agents `agents` in lanes: the splatted `uniform` ones when every
    /// agent has the same, else gathered into `gathered`.
    #[inline(always)]
    pub(super) fn lane_params<'a>(
        &self,
        uniform: &'a Option<(Gains<L>, PlantParams<L, P>)>,
        agents: &[usize; BLOCK],
        gathered: &'a mut Option<(Gains<L>, PlantParams<L, P>)>,
    ) -> LaneParams<'a, P> {
        match uniform {
            Some((gains, plant)) => (gains, plant),
            None => {
                let rows: [(Gains, PlantParams<f64, P>); BLOCK] = std::array::from_fn(|l| self.params.agent(agents[l]));
                let (gains, plant) =
                    gathered.insert((Gains::gather(|l| rows[l].0), PlantParams::gather(|l| rows[l].1)));
                (gains, plant)
            }
        }
    }

    /// The law's inputs ([`law::closed_loop`]) for the agents `agents` in lanes: their gains and
    /// plant, region terms xi, xi', pair sums rho, rho', T' and disturbance d_i(t), and their anchors
    /// theta_hat_i(0).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub(super) fn lane_inputs<'a, M: Model<D>>(
        &'a self,
        model: M,
        (gains, plant): LaneParams<'a, P>,
        region: &RegionTerms<D, L>,
        pairs: &LanePairSums<D, BLOCK>,
        position_rate: &SVector<L, D>,
        disturbance: L,
        agents: &[usize; BLOCK],
        obstacle: Option<ObstacleInputs<L, D>>,
    ) -> LawInputs<'a, L, D, P, M> {
        LawInputs {
            gains,
            model,
            plant,
            region_force: region.force,
            region_force_rate: region.force_rate,
            rho: pairs.rho,
            rho_rate: pairs.rho_rate,
            position_rate: *position_rate,
            disturbance,
            theta_hat0: if self.theta_anchor.is_empty() {
                lanes::zeros()
            } else {
                lanes::gather(|l| self.theta_anchor[agents[l]])
            },
            obstacle,
        }
    }

    /// The obstacle potential's terms of BLOCK agents at `x` moving at `v` (in lanes), each
    /// agent's from the field's own query ([`crate::obstacles::ObstacleField::terms`]), and the
    /// law's inputs from them: g_O and H_O x', computed lane by lane as the scalar law computes
    /// them. None without obstacles (or without `OBSTACLES`); Err when a lane is at or inside a
    /// clearance: the block then goes one agent at a time, which names the collision.
    #[inline(always)]
    pub(super) fn lane_obstacles<const OBSTACLES: bool>(
        &self,
        x: &SVector<L, D>,
        v: &SVector<L, D>,
    ) -> Result<Option<LaneObstacles<D>>, ()> {
        let Some(field) = self.obstacles.as_ref().filter(|_| OBSTACLES) else {
            return Ok(None);
        };
        let none = ObstacleTerms {
            potential: 0.0,
            gradient: SVector::zeros(),
            hessian: nalgebra::SMatrix::zeros(),
            nearest: f64::INFINITY,
            nearest_index: usize::MAX,
        };
        let mut terms = [none; BLOCK];
        let mut rates = [SVector::<f64, D>::zeros(); BLOCK];
        for l in 0..BLOCK {
            terms[l] = field.terms(&lanes::lane_of(x, l)).map_err(|_| ())?;
            rates[l] = terms[l].hessian * lanes::lane_of(v, l);
        }
        let inputs = ObstacleInputs {
            gradient: lanes::gather(|l| terms[l].gradient),
            gradient_rate: lanes::gather(|l| rates[l]),
        };
        Ok(Some(LaneObstacles { terms, inputs }))
    }

    /// [`ClosedLoop::pair_sums`] of the W agents whose list rows are the entries `rows` of
    /// [`NeighbourList::rows`], in lanes:
    /// entry m of every lane's row at once (lanes whose row is shorter sit out), in each row's order,
    /// so each lane's sums are the scalar ones bit for bit. None when a pair has collided (the scalar
    /// path then names it). The pair energy is summed only with `ENERGY` (a fused pass does not report
    /// it), the nearest neighbour only with `NEAREST` (of the fused passes, only the observed one
    /// reports it).
    #[inline(always)]
    pub(super) fn lane_pair_sums<const W: usize, const NEAREST: bool, const ENERGY: bool, const AVX512: bool>(
        &self,
        ws: &Workspace<D>,
        rows: [Range<usize>; W],
        position: &SVector<Lanes<W>, D>,
        position_rate: &SVector<Lanes<W>, D>,
    ) -> Option<LanePairSums<D, W>> {
        let longest = rows.iter().map(|row| row.len()).max().unwrap_or(0);
        let list = ws.neighbours.rows().1;
        let (t, t_rate) = (&ws.transformed, &ws.transformed_rate);
        // Entry m < longest of each lane's row start is in the list, which goes on past its last
        // row by the longest row's length (`NeighbourList::rows`): a lane past its row's end reads
        // the next row's entries or the padding, and is masked out. Every entry, padding included,
        // is below the list's point count, so every j below is within T and T'.
        let last_start = rows.iter().map(|row| row.start).max().unwrap_or(0);
        assert!(last_start + longest <= list.len());
        assert!(ws.neighbours.point_count() <= t.len().min(t_rate.len()));
        let range2 = Lanes::splat(self.collision.range_squared());
        let min2 = Lanes::splat(self.collision.min_distance_squared());
        let mut rho: SVector<Lanes<W>, D> = lanes::zeros();
        let mut rho_rate: SVector<Lanes<W>, D> = lanes::zeros();
        let mut nearest = Lanes::splat(f64::INFINITY);
        // The row entry of each lane's nearest neighbour (-1: none yet); its j is looked up at the end.
        let mut nearest_entry = Lanes::splat(-1.0);
        let mut collided = Lanes::splat(0.0);
        let mut energy = Lanes::splat(0.0);
        // The rows' lengths in lanes: entry m is listed where m < length, one vector comparison (a
        // mask written lane by lane is stored piecewise and reloaded whole, which stalls). Through
        // u32 (the list's offsets are u32), which converts to f64 in whole registers; from usize the
        // conversion went one lane at a time.
        let lengths = Lanes::<W>::from_fn(|l| (rows[l].end - rows[l].start) as u32 as f64);
        for m in 0..longest {
            let mut other: SVector<Lanes<W>, D> = lanes::zeros();
            let listed = Lanes::splat(m as f64).lt(lengths);
            let mut j = [0usize; W];
            for l in 0..W {
                // SAFETY: rows[l].start + m < list.len() and j[l] < t.len(), asserted above.
                // Checked, the row's bound and the index would cost a compare and a branch or a select
                // per lane and entry, in the pass's innermost loop.
                j[l] = unsafe { *list.get_unchecked(rows[l].start + m) } as usize;
                let p = unsafe { t.get_unchecked(j[l]) };
                for r in 0..D {
                    other[r].0[l] = if AVX512 { lanes::load_alone(&p[r]) } else { p[r] };
                }
            }
            let offset = position - other;
            let q = lanes::dot(&offset, &offset);
            if NEAREST {
                let closer = listed * q.lt(nearest);
                nearest = closer.select_nonzero(q, nearest);
                nearest_entry = closer.select_nonzero(Lanes::splat(m as f64), nearest_entry);
            }
            let interacting = listed * q.lt(range2);
            collided += interacting * q.le(min2);
            if !interacting.any_nonzero() {
                continue;
            }
            // T' only for a slot with a pair in range (rows nearest first make later slots skip).
            // SAFETY: j[l] < t_rate.len(), asserted above.
            let relative_rate = position_rate
                - lanes::gather::<W, D>(|l| {
                    let p = unsafe { t_rate.get_unchecked(j[l]) };
                    if AVX512 {
                        SVector::from_fn(|r, _| lanes::load_alone(&p[r]))
                    } else {
                        *p
                    }
                });
            // The force factors are zeroed outside the interacting lanes (where they may be anything,
            // q being out of range or the entry not listed), and the sums then add the pair in every
            // lane: there it adds +-0 (0 times finite values), which leaves a sum's bits as they were
            // because a sum that starts at +0 is never -0 (x + y is -0 only if both are). That is
            // the scalar path's skipping bit for bit, with two selects instead of one per component.
            // A non-finite T or T' read by a lane that sits out makes a NaN instead, which the
            // block's finiteness check sends to the scalar path.
            let (g, g_prime) = self.collision.force_factors(q);
            let zero = Lanes::splat(0.0);
            let factors = (interacting.select_nonzero(g, zero), interacting.select_nonzero(g_prime, zero));
            let (force, jacobian_rate) = law::pair_force(factors, &offset, &relative_rate);
            if ENERGY {
                energy = interacting.select_nonzero(energy + self.collision.energy(q), energy);
            }
            rho += force;
            rho_rate += jacobian_rate;
        }
        if collided.any_nonzero() {
            return None;
        }
        // Looked up only where tracked, in a loop (`array::from_fn` compiled to an out-of-line call).
        let mut nearest_index = [usize::MAX; W];
        if NEAREST {
            for (l, index) in nearest_index.iter_mut().enumerate() {
                let entry = nearest_entry.lane(l);
                if entry >= 0.0 {
                    *index = ws.agent(list[rows[l].start + entry as usize] as usize);
                }
            }
        }
        Some(LanePairSums { rho, rho_rate, energy, nearest_squared: nearest, nearest_index })
    }
}
