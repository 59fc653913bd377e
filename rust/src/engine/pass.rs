//! The classical RK4 step of the whole closed loop in four fused parallel passes. With
//! k1 = f(t, y), k2 = f(t + dt/2, y + dt/2 k1), k3 = f(t + dt/2, y + dt/2 k2), k4 = f(t_next, y + dt k3),
//! y <- y + dt/6 (((k1 + 2 k2) + 2 k3) + k4): each pass evaluates the law at one stage state, does
//! the RK4 bookkeeping of its agents ([`StageUpdate`]) and computes T, T' of their next stage state
//! and the neighbour list's drift, so that the next pass needs no pass of its own to prepare. Every
//! buffer is by slot, in blocks of [`BLOCK`] agents; a block runs through the lane kernel
//! ([`super::kernel`]), and a block that fails, one agent at a time.

use super::kernel::{on_path, PathKernel};
use super::outcome::ChunkOutcome;
use super::workspace::Workspace;
use super::{Block, ClosedLoop, Extremes, AGENT_CHUNK, BLOCK};
use crate::error::{Error, Result};
use crate::lanes::{self, Lanes, Real};
use crate::law::{self, Gains};
use crate::motion::Frame;
use crate::neighbours::Drift;
use crate::plant::{self, Model, PlantParams};
use crate::state::AgentState;
use nalgebra::{SMatrix, SVector};
use rayon::prelude::*;
use std::ops::Range;

/// How many blocks ahead a fused pass prefetches.
const PREFETCH_AHEAD: usize = 4;

/// The per-agent buffers of an RK4 step, in blocks of [`BLOCK`] slots: the running sum
/// k1 + 2 k2 + 2 k3, the stage state (after the last pass: y where the robots sit in their own slots
/// and the step was finished in the caller's state, the finished step where they are renumbered),
/// and, while the slots
/// are renumbered and memory allows, the step's start state y by slot (so that the passes after the
/// first load it as whole blocks instead of gathering it from the caller's order).
#[derive(Debug, Clone, Default)]
pub struct Rk4Buffers<const D: usize, const P: usize = 2> {
    sum: Vec<Block<D, P>>,
    stage: Vec<Block<D, P>>,
    start: Vec<Block<D, P>>,
}

impl<const D: usize, const P: usize> Rk4Buffers<D, P> {
    /// Reserves both buffers for `n` agents.
    pub fn reserve(&mut self, n: usize) -> Result<()> {
        let blocks = n.div_ceil(BLOCK);
        crate::error::reserve_len("the RK4 sum", &mut self.sum, blocks)?;
        crate::error::reserve_len("the RK4 stage", &mut self.stage, blocks)
    }

    /// Bytes per agent.
    pub fn bytes_per_agent() -> usize {
        2 * std::mem::size_of::<AgentState<D, P>>()
    }
}

/// What one fused RK4 pass does with agent i's rate k after evaluating it at the stage state.
#[derive(Debug, Clone, Copy)]
enum StageUpdate {
    /// sum = k, and T, T' of y + h k (the first stage, evaluated at y). The stage state y + h k
    /// itself is not stored: the second pass rebuilds it from the sum with the same bits, which saves
    /// the first pass a write stream of a whole state per robot (out of cache in a large swarm).
    First { h: f64 },
    /// evaluated at y + h sum (= y + h k1, rebuilt), then sum += 2 k, stage = y + h k (the second stage)
    Second { h: f64 },
    /// sum += 2 k, stage = y + h k (the third stage)
    Mid { h: f64 },
    /// stage = y + w (sum + k) (the last stage: the finished step, w = dt/6)
    Last { w: f64 },
}

/// What every chunk of a fused RK4 pass reads.
struct Pass<'a, const D: usize, const P: usize> {
    ws: &'a Workspace<D>,
    /// the step's start state (in the agents' order, not the slots'); empty when the chunks hold
    /// it (`Chunk::own_y`)
    y: &'a [AgentState<D, P>],
    /// the stage's time and frame
    t: f64,
    frame: &'a Frame<D>,
    /// the frame T, T' of the next stage are computed in
    next_frame: &'a Frame<D>,
    update: StageUpdate,
    /// whether the extremes are observed (the step's first pass)
    observe: bool,
    /// whether the disturbance cache holds d_i(t)
    cached: bool,
    /// M and T_ref of the neighbour list's drift under `next_frame`, when it has a reference
    drift: Option<(SMatrix<f64, D, D>, &'a [SVector<f64, D>])>,
    /// whether y is kept by slot in the chunks' `start` (written for every slot by the first pass,
    /// in lanes or one by one)
    start_kept: bool,
}

impl<const D: usize, const P: usize> Pass<'_, D, P> {
    fn first(&self) -> bool {
        matches!(self.update, StageUpdate::First { .. })
    }
}

impl<const D: usize, const P: usize> Chunk<'_, D, P> {
    /// y of agent i, in slot `first + k`.
    #[inline(always)]
    fn y<'s>(&'s self, pass: &'s Pass<'_, D, P>, k: usize, i: usize) -> &'s AgentState<D, P> {
        if self.own_y.is_empty() {
            &pass.y[i]
        } else {
            &self.own_y[k]
        }
    }
}

/// One chunk's part of the buffers a fused pass writes; slot `first + k` is at index k (lane k % BLOCK
/// of block k / BLOCK).
struct Chunk<'a, const D: usize, const P: usize> {
    first: usize,
    sum: &'a mut [Block<D, P>],
    stage: &'a mut [Block<D, P>],
    /// y by slot (empty unless the pass keeps it)
    start: &'a mut [Block<D, P>],
    /// y of the chunk's own agents, when agent i is in slot i and the pass is the last: it writes
    /// the finished step there in place, and y to `stage` in its stead (empty otherwise)
    own_y: &'a mut [AgentState<D, P>],
    next_t: &'a mut [SVector<f64, D>],
    next_t_rate: &'a mut [SVector<f64, D>],
    dist: &'a mut [f64],
}

/// What every lane group of a chunk shares: the frames in every lane, and the gains and plant when
/// every agent has the same.
struct LaneConstants<const D: usize, const P: usize, const W: usize> {
    frame: Frame<D, Lanes<W>>,
    next_frame: Frame<D, Lanes<W>>,
    uniform: Option<(Gains<Lanes<W>>, PlantParams<Lanes<W>, P>)>,
    /// M of the neighbour list's drift
    frame_change: Option<SMatrix<Lanes<W>, D, D>>,
}

impl<const D: usize, const P: usize, const W: usize> LaneConstants<D, P, W> {
    #[inline(always)]
    fn new(cl: &ClosedLoop<D, P>, pass: &Pass<'_, D, P>) -> Self {
        Self {
            frame: pass.frame.splat(),
            next_frame: pass.next_frame.splat(),
            uniform: cl.params.uniform.map(|(g, p)| (g.splat(), p.splat())),
            frame_change: pass.drift.as_ref().map(|(m, _)| m.map(Lanes::splat)),
        }
    }
}

impl<const D: usize, const P: usize> ClosedLoop<D, P> {
    /// One classical RK4 step from (t, state) to t_next, with
    /// k1 = f(t, y), k2 = f(t + dt/2, y + dt/2 k1), k3 = f(t + dt/2, y + dt/2 k2), k4 = f(t_next, y + dt k3),
    /// y <- y + dt/6 (((k1 + 2 k2) + 2 k3) + k4), in four fused parallel passes: each evaluates the law,
    /// does the RK4 bookkeeping of its agents and computes T and T' of their next stage state. Returns
    /// the extremes of the evaluation at (t, y) (the step's start). On error `state` is left as it was.
    ///
    /// The last pass's T, T' (of the finished state at t_next) are kept in `ws` for the next step,
    /// which starts from them if it starts at t_next and nothing else has used `ws` since. A caller
    /// that changes `state` between two steps must call [`Workspace::forget_carried`] first
    /// ([`crate::Simulation`] does).
    pub fn rk4_step(
        &self,
        ws: &mut Workspace<D>,
        buffers: &mut Rk4Buffers<D, P>,
        t: f64,
        t_next: f64,
        state: &mut [AgentState<D, P>],
    ) -> Result<Extremes> {
        let n = state.len();
        ws.reserve_for_steps(n)?;
        buffers.reserve(n)?;
        let zero = AgentState {
            x: SVector::zeros(),
            v: SVector::zeros(),
            theta_hat: SVector::zeros(),
            beta_hat: Lanes::splat(0.0),
            delta: Lanes::splat(0.0),
        };
        buffers.sum.resize(n.div_ceil(BLOCK), zero);
        buffers.stage.resize(n.div_ceil(BLOCK), zero);
        ws.next_transformed.resize(n, SVector::zeros());
        ws.next_transformed_rate.resize(n, SVector::zeros());
        ws.disturbance.resize(n, 0.0);
        let dt = t_next - t;
        let t_mid = t + 0.5 * dt;
        let (start, mid, end) =
            (self.region.motion().frame(t), self.region.motion().frame(t_mid), self.region.motion().frame(t_next));

        // The last step's last pass computed T, T' of this state under this frame, unless the state
        // or the workspace has been used otherwise since (which forgets them).
        let carried =
            ws.carried.take().and_then(|(at, drift)| (at == t && ws.next_transformed.len() == n).then_some(drift));
        self.prepare_from(ws, &start, state, carried)?;
        // y by slot only for renumbered slots (in the caller's order it is read as it is) and only
        // if it fits: without it the passes gather y from the caller's order, with the same bits.
        let blocks = n.div_ceil(BLOCK);
        if !ws.order.is_empty() && crate::error::reserve_len("the RK4 start state", &mut buffers.start, blocks).is_ok()
        {
            buffers.start.resize(blocks, zero);
        } else {
            buffers.start = Vec::new();
        }
        let (extremes, drift) =
            self.fused_pass(ws, buffers, state, (t, &start), &mid, StageUpdate::First { h: 0.5 * dt }, true)?;
        self.next_stage(ws, &mid, &drift)?;
        let (_, drift) =
            self.fused_pass(ws, buffers, state, (t_mid, &mid), &mid, StageUpdate::Second { h: 0.5 * dt }, false)?;
        self.next_stage(ws, &mid, &drift)?;
        let (_, drift) = self.fused_pass(ws, buffers, state, (t_mid, &mid), &end, StageUpdate::Mid { h: dt }, false)?;
        self.next_stage(ws, &end, &drift)?;
        let in_place = ws.order.is_empty();
        let (_, drift) =
            self.fused_pass(ws, buffers, state, (t_next, &end), &end, StageUpdate::Last { w: dt / 6.0 }, false)?;
        // With agent i in slot i the last pass wrote the finished step into `state` itself (and
        // restored it if the pass failed).
        if !in_place {
            let (stage, slots) = (&buffers.stage, &*ws);
            state.par_chunks_mut(AGENT_CHUNK).enumerate().for_each(|(c, agents)| {
                for (k, agent) in agents.iter_mut().enumerate() {
                    let slot = slots.slot(c * AGENT_CHUNK + k);
                    *agent = stage[slot / BLOCK].lane(slot % BLOCK);
                }
            });
        }
        // The T, T' computed in the last pass are those of the new state at t_next: the next step
        // starts from them instead of computing them again.
        ws.carried = Some((t_next, drift));
        Ok(extremes)
    }

    /// state[i] = lane i % BLOCK of block i / BLOCK of `blocks` (agent i in slot i).
    fn copy_out(blocks: &[Block<D, P>], state: &mut [AgentState<D, P>]) {
        state.par_chunks_mut(AGENT_CHUNK).zip(blocks.par_chunks(AGENT_CHUNK / BLOCK)).for_each(|(agents, blocks)| {
            for (agents, block) in agents.chunks_mut(BLOCK).zip(blocks) {
                for (l, agent) in agents.iter_mut().enumerate() {
                    *agent = block.lane(l);
                }
            }
        });
    }

    /// One fused pass of [`ClosedLoop::rk4_step`]: evaluates every agent at the stage state (`y` for
    /// the first pass, y + h sum for the second, `buffers.stage` after: see [`StageUpdate`]), updates the sum and the stage, and writes T, T' of the
    /// new stage state under `next_frame`. Agent i reads only its own stage state and the neighbours'
    /// current T, T', so the stage is updated in place. Each chunk runs on the CPU path of
    /// [`lanes::cpu_path`]; every path gives bitwise the same result.
    #[allow(clippy::too_many_arguments)]
    fn fused_pass(
        &self,
        ws: &mut Workspace<D>,
        buffers: &mut Rk4Buffers<D, P>,
        state: &mut [AgentState<D, P>],
        (t, frame): (f64, &Frame<D>),
        next_frame: &Frame<D>,
        update: StageUpdate,
        observe: bool,
    ) -> Result<(Extremes, Drift<D>)> {
        // The disturbance at t is computed in this pass unless the cache holds it already.
        let cached = ws.disturbance_time == t;
        let mut disturbance = std::mem::take(&mut ws.disturbance);
        let mut next_t = std::mem::take(&mut ws.next_transformed);
        let mut next_t_rate = std::mem::take(&mut ws.next_transformed_rate);
        let (frame_change, reference) = ws.neighbours.drift_reference(&next_frame.a);
        let n = state.len();
        let drift = (reference.len() == n).then_some((frame_change, reference));
        let start_kept = !buffers.start.is_empty();
        let chunks = n.div_ceil(AGENT_CHUNK);
        let start: Vec<&mut [Block<D, P>]> = if start_kept {
            buffers.start.chunks_mut(AGENT_CHUNK / BLOCK).collect()
        } else {
            (0..chunks).map(|_| <&mut [Block<D, P>]>::default()).collect()
        };
        // The last pass with agent i in slot i finishes the step in place: each chunk owns its
        // agents' states, and keeps each agent's y in the stage in its stead (restored below if the
        // pass fails). Every chunk runs every one of its agents, failed or not, so after the pass
        // every slot's stage holds y. (A panic in the pass, a bug, would leave the state part
        // finished.)
        let in_place = matches!(update, StageUpdate::Last { .. }) && ws.order.is_empty();
        let (y, own_y): (&[AgentState<D, P>], Vec<&mut [AgentState<D, P>]>) = if in_place {
            (&[], state.chunks_mut(AGENT_CHUNK).collect())
        } else {
            (&*state, (0..chunks).map(|_| <&mut [AgentState<D, P>]>::default()).collect())
        };
        let pass = Pass { ws: &*ws, y, t, frame, next_frame, update, observe, cached, drift, start_kept };
        let path = lanes::cpu_path();
        let outcome = (
            buffers.sum.par_chunks_mut(AGENT_CHUNK / BLOCK),
            buffers.stage.par_chunks_mut(AGENT_CHUNK / BLOCK),
            start,
            own_y,
            next_t.par_chunks_mut(AGENT_CHUNK),
            next_t_rate.par_chunks_mut(AGENT_CHUNK),
            disturbance.par_chunks_mut(AGENT_CHUNK),
        )
            .into_par_iter()
            .enumerate()
            .map(|(c, (sum, stage, start, own_y, next_t, next_t_rate, dist))| {
                let first = c * AGENT_CHUNK;
                let mut chunk = Chunk { first, sum, stage, start, own_y, next_t, next_t_rate, dist };
                on_path::<D, P, PassKernel<'_, '_, D, P>>(path, self, &pass, &mut chunk)
            })
            .reduce(ChunkOutcome::new, ChunkOutcome::merged);
        if in_place && outcome.failure.is_some() {
            Self::copy_out(&buffers.stage, state);
        }
        ws.disturbance = disturbance;
        ws.next_transformed = next_t;
        ws.next_transformed_rate = next_t_rate;
        // A failed pass may have filled only part of the cache.
        ws.disturbance_time = if outcome.failure.is_none() { t } else { f64::NAN };
        outcome.result()
    }

    /// One chunk of a fused pass, a whole block of BLOCK agents at a time in lanes (`LANES`) and the
    /// rest one by one (all one by one without `LANES`). A block that fails in any way is redone one
    /// by one, which finds the same failure the scalar path reports (a law error before a state
    /// error); after a failure the chunk's remaining agents go one by one too, so that the failure
    /// kept is the lowest-numbered agent's whatever the slots' order. `AVX` and `AVX512` as in
    /// [`PathKernel::run`].
    #[inline(always)]
    fn pass_chunk<const LANES: bool, const AVX: bool, const AVX512: bool, M: Model<D>, const OBSTACLES: bool>(
        &self,
        model: M,
        pass: &Pass<'_, D, P>,
        chunk: &mut Chunk<'_, D, P>,
    ) -> ChunkOutcome<D> {
        let mut outcome = ChunkOutcome::new();
        let n = chunk.next_t.len();
        let mut k = 0;
        if LANES {
            let lanes = LaneConstants::<D, P, BLOCK>::new(self, pass);
            // The blocks' drift, lane by lane: folded into the outcome's once, at the chunk's end.
            // Reached through `black_box`, so that the boxes stay whole lane values in memory: as a
            // plain local they were split into pairs of lanes, each loaded, grown and stored apart.
            let mut lane_drift_boxes = Drift::<D, Lanes<BLOCK>>::none();
            let lane_drift = std::hint::black_box(&mut lane_drift_boxes);
            while k + BLOCK <= n {
                self.prefetch_block(pass, chunk, k + PREFETCH_AHEAD * BLOCK);
                if outcome.failure.is_some()
                    || !self.lane_block::<AVX, AVX512, M, OBSTACLES>(
                        model,
                        pass,
                        &lanes,
                        chunk,
                        k,
                        &mut outcome,
                        lane_drift,
                    )
                {
                    for l in 0..BLOCK {
                        self.scalar_agent(model, pass, chunk, k + l, &mut outcome);
                    }
                }
                k += BLOCK;
            }
            outcome.drift = outcome.drift.merged(&lane_drift.folded());
        }
        while k < n {
            self.scalar_agent(model, pass, chunk, k, &mut outcome);
            k += 1;
        }
        outcome
    }

    /// Prefetches what the block of slots `chunk.first + k ..` reads and writes in a fused pass.
    #[inline(always)]
    fn prefetch_block(&self, pass: &Pass<'_, D, P>, chunk: &Chunk<'_, D, P>, k: usize) {
        let (s0, b) = (chunk.first + k, k / BLOCK);
        let ws = pass.ws;
        lanes::prefetch(&ws.transformed, s0, BLOCK);
        lanes::prefetch(&ws.transformed_rate, s0, BLOCK);
        lanes::prefetch(chunk.next_t, k, BLOCK);
        lanes::prefetch(chunk.next_t_rate, k, BLOCK);
        lanes::prefetch(chunk.sum, b, 1);
        if !pass.first() {
            // The third and fourth passes read the stage; the second writes it without reading it
            // (the first does neither).
            lanes::prefetch(chunk.stage, b, 1);
        }
        if pass.start_kept && !pass.first() {
            lanes::prefetch(chunk.start, b, 1);
        } else if !chunk.own_y.is_empty() {
            lanes::prefetch(chunk.own_y, k, BLOCK);
        } else if ws.order.is_empty() {
            lanes::prefetch(pass.y, s0, BLOCK);
        }
        if let Some((_, reference)) = &pass.drift {
            lanes::prefetch(reference, s0, BLOCK);
        }
        lanes::prefetch(chunk.dist, k, BLOCK);
        lanes::prefetch(ws.neighbours.rows().0, s0, BLOCK + 1);
    }

    /// The agent in slot `chunk.first + k` of a fused pass through the `f64` law; a failure goes to
    /// `outcome`.
    #[inline(always)]
    fn scalar_agent<M: Model<D>>(
        &self,
        model: M,
        pass: &Pass<'_, D, P>,
        chunk: &mut Chunk<'_, D, P>,
        k: usize,
        outcome: &mut ChunkOutcome<D>,
    ) {
        let slot = chunk.first + k;
        let i = pass.ws.agent(slot);
        let (b, l) = (k / BLOCK, k % BLOCK);
        let y = *chunk.y(pass, k, i);
        let agent = match pass.update {
            StageUpdate::First { .. } => y,
            StageUpdate::Second { h } => y.advanced(h, &chunk.sum[b].lane(l)),
            StageUpdate::Mid { .. } | StageUpdate::Last { .. } => chunk.stage[b].lane(l),
        };
        // Finishing in place, the stage keeps y in the agent's stead, to be restored if the pass
        // fails, for this agent or another.
        let in_place = !chunk.own_y.is_empty();
        if in_place {
            chunk.stage[b].set_lane(l, &y);
        }
        // The copy of y by slot is whole after the first pass whichever path ran each slot (the CPU
        // path may change between passes), so the lanes of a later pass can read any block of it.
        if pass.first() && pass.start_kept {
            chunk.start[b].set_lane(l, &agent);
        }
        let d = self.stage_disturbance(pass, chunk, k);
        let terms = match self.agent_terms_at(model, pass.ws, pass.frame, pass.t, &agent, (i, slot), d) {
            Ok(terms) => terms,
            Err(e) => return outcome.fail(i, e),
        };
        if pass.observe {
            outcome.extremes.observe(i, &terms);
        }
        let (y, rate) = (&y, &terms.rate);
        let next = match pass.update {
            StageUpdate::First { h } => {
                chunk.sum[b].set_lane(l, rate);
                y.advanced(h, rate)
            }
            StageUpdate::Second { h } | StageUpdate::Mid { h } => {
                chunk.sum[b].set_lane(l, &chunk.sum[b].lane(l).advanced(2.0, rate));
                y.advanced(h, rate)
            }
            StageUpdate::Last { w } => {
                let next = y.advanced(w, &chunk.sum[b].lane(l).advanced(1.0, rate));
                if !next.is_finite() {
                    return outcome.fail(i, Error::NonFinite { what: "state", agent: i, time: pass.t });
                }
                next
            }
        };
        if in_place {
            chunk.own_y[k] = next;
        } else if !pass.first() {
            chunk.stage[b].set_lane(l, &next);
        }
        // The last pass's T, T' are those the next step starts from (carried over to it).
        let (t, t_rate) = pass.next_frame.transform(&next.x, &next.v);
        chunk.next_t[k] = t;
        chunk.next_t_rate[k] = t_rate;
        if let Some((frame_change, reference)) = &pass.drift {
            outcome.drift.grow(&t, &reference[slot], frame_change);
        }
    }

    /// d_i at the pass's time: from the cache, or computed and cached.
    #[inline(always)]
    fn stage_disturbance(&self, pass: &Pass<'_, D, P>, chunk: &mut Chunk<'_, D, P>, k: usize) -> f64 {
        if pass.cached {
            return chunk.dist[k];
        }
        let i = pass.ws.agent(chunk.first + k);
        let d = plant::disturbance(&self.params.agent(i).1, plant::number(i), pass.t);
        chunk.dist[k] = d;
        d
    }

    /// The block of slots `chunk.first + k ..` (k a multiple of BLOCK) of a fused pass in BLOCK lanes:
    /// region terms, pair sums, the law, the RK4 update, the next stage's T, T' and the list's drift.
    /// False when anything in the block fails: nothing is then written but the disturbance cache, and
    /// the caller redoes the block one agent at a time.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn lane_block<const AVX: bool, const AVX512: bool, M: Model<D>, const OBSTACLES: bool>(
        &self,
        model: M,
        pass: &Pass<'_, D, P>,
        lanes: &LaneConstants<D, P, BLOCK>,
        chunk: &mut Chunk<'_, D, P>,
        k: usize,
        outcome: &mut ChunkOutcome<D>,
        lane_drift: &mut Drift<D, Lanes<BLOCK>>,
    ) -> bool {
        const W: usize = BLOCK;
        let (s0, b) = (chunk.first + k, k / BLOCK);
        let ws = pass.ws;
        let identity = ws.order.is_empty();
        let agent_of: [usize; W] = std::array::from_fn(|l| ws.agent(s0 + l));
        // `black_box` puts the gathered T, T' in memory in lane form, which makes the compiler
        // compute with them in whole registers. Otherwise it kept them in the records' component
        // pairs and computed the region terms and the law on them two values or one at a time.
        // They are read from there by reference (a copy out moved 2D lane values through memory
        // again), and the block's records are taken as one slice (one bounds check, not W).
        let own_t: &[SVector<f64, D>; W] = ws.transformed[s0..s0 + W].try_into().expect("a whole block");
        let own_t_rate: &[SVector<f64, D>; W] = ws.transformed_rate[s0..s0 + W].try_into().expect("a whole block");
        let own = (lanes::gather_run::<AVX, W, D>(own_t), lanes::gather_run::<AVX, W, D>(own_t_rate));
        let own = std::hint::black_box(&own);
        let (position, position_rate) = (&own.0, &own.1);
        let mut gathered = None;
        let params = self.lane_params(&lanes.uniform, &agent_of, &mut gathered);
        let (region, violation) =
            law::region_terms(self.region.shapes(), self.potential, params.0.k_g, position, position_rate);
        // The block's rows from one slice of the offsets: one bounds check, not one per lane. A loop,
        // not `array::from_fn`, which compiled to an out-of-line call per block.
        let offsets = &ws.neighbours.rows().0[s0..s0 + W + 1];
        let mut rows: [Range<usize>; W] = std::array::from_fn(|_| 0..0);
        for (l, row) in rows.iter_mut().enumerate() {
            *row = offsets[l] as usize..offsets[l + 1] as usize;
        }
        let pairs = if pass.observe {
            self.lane_pair_sums::<W, true, false, AVX512>(ws, rows, position, position_rate)
        } else {
            self.lane_pair_sums::<W, false, false, AVX512>(ws, rows, position, position_rate)
        };
        let Some(pairs) = pairs else {
            return false;
        };
        let disturbance = if pass.cached {
            let dist: &[f64; W] = chunk.dist[k..k + W].try_into().expect("a whole block");
            Lanes(*dist)
        } else {
            let d = plant::disturbance(params.1, Lanes::from_fn(|l| plant::number(agent_of[l])), pass.t);
            chunk.dist[k..k + W].copy_from_slice(&d.0);
            d
        };
        // Agents in their own slots load as one contiguous run; renumbered ones from the copy by slot
        // that the first pass makes.
        let y = if pass.start_kept && !pass.first() {
            chunk.start[b]
        } else {
            let y = if identity {
                let own_y = if chunk.own_y.is_empty() { &pass.y[s0..s0 + W] } else { &chunk.own_y[k..k + W] };
                let own_y: &[AgentState<D, P>; W] = own_y.try_into().expect("a whole block");
                Block::<D, P>::gather(|l| own_y[l])
            } else {
                Block::<D, P>::gather(|l| pass.y[agent_of[l]])
            };
            if pass.start_kept {
                chunk.start[b] = y;
            }
            y
        };
        let agent = match pass.update {
            StageUpdate::First { .. } => y,
            StageUpdate::Second { h } => y.advanced(Lanes::splat(h), &chunk.sum[b]),
            StageUpdate::Mid { .. } | StageUpdate::Last { .. } => chunk.stage[b],
        };
        let Ok(obstacles) = self.lane_obstacles::<OBSTACLES>(&agent.x, &agent.v) else {
            return false;
        };
        let obstacle = obstacles.as_ref().map(|o| o.inputs);
        let inputs = self.lane_inputs(model, params, &region, &pairs, position_rate, disturbance, &agent_of, obstacle);
        let out = law::closed_loop(&lanes.frame, &agent, &inputs);
        let rate = &out.rate;
        if !rate.all_finite() {
            return false;
        }
        let next = match pass.update {
            StageUpdate::First { h } | StageUpdate::Second { h } | StageUpdate::Mid { h } => {
                y.advanced(Lanes::splat(h), rate)
            }
            StageUpdate::Last { w } => {
                let next = y.advanced(Lanes::splat(w), &chunk.sum[b].advanced(Lanes::splat(1.0), rate));
                if !next.all_finite() {
                    return false;
                }
                next
            }
        };
        match pass.update {
            StageUpdate::First { .. } => chunk.sum[b] = *rate,
            StageUpdate::Second { .. } | StageUpdate::Mid { .. } => {
                chunk.sum[b] = chunk.sum[b].advanced(Lanes::splat(2.0), rate)
            }
            StageUpdate::Last { .. } => {}
        }
        if !chunk.own_y.is_empty() {
            // Finishing in place: y to the stage (see `scalar_agent`), the finished step to the state.
            chunk.stage[b] = y;
            for (l, agent) in chunk.own_y[k..k + W].iter_mut().enumerate() {
                *agent = next.lane(l);
            }
        } else if !pass.first() {
            chunk.stage[b] = next;
        }
        // Through memory in lane form, so that T, T' are computed in whole registers. Written
        // straight to the robots' records lane by lane, they were computed one lane at a time.
        let next_transformed = lanes.next_frame.transform(&next.x, &next.v);
        let next_transformed = std::hint::black_box(&next_transformed);
        let (t, t_rate) = (&next_transformed.0, &next_transformed.1);
        let next_t: &mut [SVector<f64, D>; W] = (&mut chunk.next_t[k..k + W]).try_into().expect("a whole block");
        lanes::scatter_run::<AVX, W, D>(t, next_t);
        let next_t_rate: &mut [SVector<f64, D>; W] =
            (&mut chunk.next_t_rate[k..k + W]).try_into().expect("a whole block");
        lanes::scatter_run::<AVX, W, D>(t_rate, next_t_rate);
        if let (Some((_, reference)), Some(frame_change)) = (&pass.drift, &lanes.frame_change) {
            // In lane form through memory too: gathered straight into the boxes' arithmetic, 3-D
            // records were shuffled across registers for each box.
            let reference: &[SVector<f64, D>; W] = reference[s0..s0 + W].try_into().expect("a whole block");
            // Grown as a copy read through `black_box` and stored whole: growing the boxes in place
            // compiled to a comparison and a masked store per bound, not one min or max.
            let mut grown = *std::hint::black_box(&*lane_drift);
            grown.grow(t, std::hint::black_box(&lanes::gather_run::<AVX, W, D>(reference)), frame_change);
            *lane_drift = grown;
        }
        if pass.observe {
            let tau_norm = lanes::dot(&out.tau, &out.tau).sqrt();
            for (l, &i) in agent_of.iter().enumerate() {
                let nearest = (pairs.nearest_squared.lane(l), pairs.nearest_index[l]);
                outcome.extremes.observe_norm(i, tau_norm.lane(l), nearest, violation.lane(l));
                if let Some(o) = &obstacles {
                    outcome.extremes.observe_obstacle(i, (o.terms[l].nearest, o.terms[l].nearest_index));
                }
            }
        }
        true
    }
}

/// A chunk of a fused pass, for [`on_path`]: the pass is shared, the chunk its own.
struct PassKernel<'a, 'c, const D: usize, const P: usize>(std::marker::PhantomData<(Pass<'a, D, P>, Chunk<'c, D, P>)>);

impl<'a, 'c, const D: usize, const P: usize> PathKernel<D, P> for PassKernel<'a, 'c, D, P> {
    type Shared = Pass<'a, D, P>;
    type Own = Chunk<'c, D, P>;
    type Output = ChunkOutcome<D>;
    // The fused pass is where the time goes.
    const EVERY_PLANT_KIND: bool = true;

    #[inline(always)]
    fn run<const LANES: bool, const AVX: bool, const AVX512: bool, M: Model<D>, const OBSTACLES: bool>(
        cl: &ClosedLoop<D, P>,
        model: M,
        pass: &Pass<'a, D, P>,
        chunk: &mut Chunk<'c, D, P>,
    ) -> ChunkOutcome<D> {
        cl.pass_chunk::<LANES, AVX, AVX512, M, OBSTACLES>(model, pass, chunk)
    }
}
