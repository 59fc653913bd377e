//! The evaluation of every agent's law at one (t, state): T and T' from the state, the neighbour
//! list brought up to date, then the law per agent ([`law::agent_terms`]), BLOCK agents at a time in
//! lanes ([`super::kernel`]) and the rest, and any block that fails, one by one. A failure is the
//! lowest-numbered failing agent's: a collision |T_i - T_j| <= min_distance, or the first
//! non-finite quantity on the way to the rate.

use super::kernel::{on_path, PathKernel};
use super::outcome::ChunkOutcome;
use super::{Block, ClosedLoop, Extremes, Workspace, AGENT_CHUNK, BLOCK};
use crate::error::{Error, Result};
use crate::lanes::{self, Lanes};
use crate::law::{self, AgentInputs, AgentTerms, Gains, PairSums};
use crate::motion::Frame;
use crate::plant::{self, Model, PlantParams};
use crate::state::AgentState;
use nalgebra::SVector;
use rayon::prelude::*;
use std::ops::Range;

/// What every chunk of an [`ClosedLoop::evaluate_into`] shares: T, T' and the list in `ws`, prepared
/// for (t, state).
#[derive(Clone, Copy)]
struct Evaluation<'a, const D: usize, const P: usize> {
    ws: &'a Workspace<D>,
    frame: &'a Frame<D>,
    t: f64,
    state: &'a [AgentState<D, P>],
}

impl<const D: usize, const P: usize> ClosedLoop<D, P> {
    /// Evaluates every agent at (t, state) and stores `keep(i, terms)` in `out[i]`; returns the
    /// extremes over agents.
    ///
    /// On failure the error is the one of the lowest-numbered failing agent.
    pub fn evaluate_into<T: Send>(
        &self,
        ws: &mut Workspace<D>,
        t: f64,
        state: &[AgentState<D, P>],
        out: &mut [T],
        keep: impl Fn(usize, &AgentTerms<D, P>) -> T + Sync,
    ) -> Result<Extremes> {
        debug_assert_eq!(state.len(), out.len());
        let frame = self.region.motion().frame(t);
        self.prepare(ws, &frame, state)?;
        let ws = &*ws;
        let path = lanes::cpu_path();
        let evaluation = Evaluation { ws, frame: &frame, t, state };
        // Fixed chunks with a plain loop inside: rayon's per-item plumbing costs as much as a
        // short agent's maths.
        out.par_chunks_mut(AGENT_CHUNK)
            .enumerate()
            .map(|(c, out)| {
                let shared = ChunkOfEvaluation { evaluation: &evaluation, first: c * AGENT_CHUNK, keep: &keep };
                on_path::<D, P, EvaluateKernel<'_, D, P, T, _>>(path, self, &shared, out)
            })
            .reduce(ChunkOutcome::new, ChunkOutcome::merged)
            .result()
            .map(|(extremes, _)| extremes)
    }

    /// Agents `first ..` of an evaluation, into `out`: whole blocks of BLOCK agents in lanes
    /// (`LANES`), the rest one by one. A block that fails in any way is redone one by one, which
    /// names the failure as the scalar path does; the chunk stops at its first failing agent. `AVX` and
    /// `AVX512` as in [`PathKernel::run`].
    #[inline(always)]
    fn evaluate_chunk<
        const LANES: bool,
        const AVX: bool,
        const AVX512: bool,
        T,
        F: Fn(usize, &AgentTerms<D, P>) -> T,
        M: Model<D>,
        const OBSTACLES: bool,
    >(
        &self,
        model: M,
        evaluation: &Evaluation<'_, D, P>,
        first: usize,
        out: &mut [T],
        keep: &F,
    ) -> ChunkOutcome<D> {
        let Evaluation { ws, frame, t, state } = *evaluation;
        let mut outcome = ChunkOutcome::<D>::new();
        let mut k = 0;
        if LANES {
            let frame_lanes: Frame<D, Lanes<BLOCK>> = frame.splat();
            let uniform = self.params.uniform.map(|(g, p)| (g.splat(), p.splat()));
            while k + BLOCK <= out.len() {
                let Some(terms) =
                    self.lane_terms::<AVX, AVX512, M, OBSTACLES>(model, evaluation, &frame_lanes, &uniform, first + k)
                else {
                    break;
                };
                for (l, terms) in terms.iter().enumerate() {
                    outcome.extremes.observe(first + k + l, terms);
                    out[k + l] = keep(first + k + l, terms);
                }
                k += BLOCK;
            }
        }
        while k < out.len() {
            let i = first + k;
            match self.agent_terms(model, ws, frame, t, state, i) {
                Ok(terms) => {
                    outcome.extremes.observe(i, &terms);
                    out[k] = keep(i, &terms);
                }
                Err(e) => {
                    outcome.failure = Some((i, e));
                    break;
                }
            }
            k += 1;
        }
        outcome
    }

    /// [`ClosedLoop::agent_terms`] of agents i0 .. i0 + BLOCK in lanes, bit for bit: the same law on
    /// the same inputs, each pair sum in its row's order. None when anything fails (a collision, a
    /// non-finite rate); the caller then goes on one agent at a time, which names the failure.
    #[inline(always)]
    fn lane_terms<const AVX: bool, const AVX512: bool, M: Model<D>, const OBSTACLES: bool>(
        &self,
        model: M,
        evaluation: &Evaluation<'_, D, P>,
        frame: &Frame<D, Lanes<BLOCK>>,
        uniform: &Option<(Gains<Lanes<BLOCK>>, PlantParams<Lanes<BLOCK>, P>)>,
        i0: usize,
    ) -> Option<[AgentTerms<D, P>; BLOCK]> {
        const W: usize = BLOCK;
        let Evaluation { ws, t, state, .. } = *evaluation;
        let agents: [usize; W] = std::array::from_fn(|l| i0 + l);
        let slots: [usize; W] = std::array::from_fn(|l| ws.slot(i0 + l));
        // Through memory in lane form, as in the fused pass; a run of records when the agents sit in
        // their own slots.
        let own = if ws.order.is_empty() {
            let run = |records: &[SVector<f64, D>]| -> SVector<Lanes<W>, D> {
                lanes::gather_run::<AVX, W, D>(records[i0..i0 + W].try_into().expect("a whole block"))
            };
            (run(&ws.transformed), run(&ws.transformed_rate))
        } else {
            (
                lanes::gather::<W, D>(|l| ws.transformed[slots[l]]),
                lanes::gather::<W, D>(|l| ws.transformed_rate[slots[l]]),
            )
        };
        let own = std::hint::black_box(&own);
        let mut gathered = None;
        let params = self.lane_params(uniform, &agents, &mut gathered);
        let offsets = ws.neighbours.rows().0;
        let rows: [Range<usize>; W] =
            std::array::from_fn(|l| offsets[slots[l]] as usize..offsets[slots[l] + 1] as usize);
        let (position, position_rate) = (&own.0, &own.1);
        let (region, violation) =
            law::region_terms(self.region.shapes(), self.potential, params.0.k_g, position, position_rate);
        let pairs = self.lane_pair_sums::<W, true, true, AVX512>(ws, rows, position, position_rate)?;
        let disturbance = if ws.disturbance_cached(t, state.len()) {
            Lanes::from_fn(|l| ws.disturbance[slots[l]])
        } else {
            plant::disturbance(params.1, Lanes::from_fn(|l| plant::number(i0 + l)), t)
        };
        let block: &[AgentState<D, P>; W] = state[i0..i0 + W].try_into().expect("a whole block");
        let agent = Block::<D, P>::gather(|l| block[l]);
        let obstacles = self.lane_obstacles::<OBSTACLES>(&agent.x, &agent.v).ok()?;
        let obstacle = obstacles.as_ref().map(|o| o.inputs);
        let inputs = self.lane_inputs(model, params, &region, &pairs, position_rate, disturbance, &agents, obstacle);
        let out = law::closed_loop(frame, &agent, &inputs);
        if !out.rate.all_finite() {
            return None;
        }
        Some(std::array::from_fn(|l| AgentTerms {
            zeta: lanes::lane_of(&out.zeta, l),
            reference_velocity: lanes::lane_of(&out.reference_velocity, l),
            reference_acceleration: lanes::lane_of(&out.reference_acceleration, l),
            sliding_variable: lanes::lane_of(&out.sliding_variable, l),
            tau: lanes::lane_of(&out.tau, l),
            rate: out.rate.lane(l),
            region_energy: region.energy.lane(l),
            pair_energy: pairs.energy.lane(l),
            nearest_squared: pairs.nearest_squared.lane(l),
            nearest_index: pairs.nearest_index[l],
            violation: violation.lane(l),
            obstacle_gradient: obstacles.as_ref().map_or_else(SVector::zeros, |o| o.terms[l].gradient),
            obstacle_energy: obstacles.as_ref().map_or(0.0, |o| o.terms[l].potential),
            nearest_obstacle: obstacles
                .as_ref()
                .map_or((f64::INFINITY, usize::MAX), |o| (o.terms[l].nearest, o.terms[l].nearest_index)),
        }))
    }

    /// The closed-loop time derivative of every agent's state.
    pub fn rates(
        &self,
        ws: &mut Workspace<D>,
        t: f64,
        state: &[AgentState<D, P>],
        out: &mut [AgentState<D, P>],
    ) -> Result<Extremes> {
        self.evaluate_into(ws, t, state, out, |_, terms| terms.rate)
    }

    /// The law for agent i. Needs `prepare` to have run for this (t, state).
    #[inline(always)]
    fn agent_terms<M: Model<D>>(
        &self,
        model: M,
        ws: &Workspace<D>,
        frame: &Frame<D>,
        t: f64,
        state: &[AgentState<D, P>],
        i: usize,
    ) -> Result<AgentTerms<D, P>> {
        let slot = ws.slot(i);
        let d = if ws.disturbance_cached(t, state.len()) {
            ws.disturbance[slot]
        } else {
            plant::disturbance(&self.params.agent(i).1, plant::number(i), t)
        };
        self.agent_terms_at(model, ws, frame, t, &state[i], (i, slot), d)
    }

    /// The sums of the agent in `slot` over its listed neighbours at T, T' of `ws`, or the collision
    /// (agents named by number).
    #[inline(always)]
    fn pair_sums(&self, ws: &Workspace<D>, t: f64, slot: usize) -> Result<PairSums<D>> {
        let (position, position_rate) = (ws.transformed[slot], ws.transformed_rate[slot]);
        let mut pairs = PairSums::empty();
        for &other in ws.neighbours.of(slot) {
            let other = other as usize;
            let offset = position - ws.transformed[other];
            let relative_rate = position_rate - ws.transformed_rate[other];
            let j = ws.agent(other);
            if let Err(q) = pairs.add_indexed(&self.collision, j, &offset, &relative_rate) {
                let i = ws.agent(slot);
                return Err(Error::Collision {
                    first: i.min(j),
                    second: i.max(j),
                    time: t,
                    distance: q.sqrt(),
                    min_distance: self.collision.min_distance(),
                });
            }
        }
        Ok(pairs)
    }

    /// The law for agent i in `agent` (whose T, T' are `ws`'s in `slot`), with the disturbance
    /// d = d_i(t).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub(super) fn agent_terms_at<M: Model<D>>(
        &self,
        model: M,
        ws: &Workspace<D>,
        frame: &Frame<D>,
        t: f64,
        agent: &AgentState<D, P>,
        (i, slot): (usize, usize),
        disturbance: f64,
    ) -> Result<AgentTerms<D, P>> {
        let (gains, plant_params) = self.params.agent(i);
        // The state itself is not checked here: the integrators check every step's result, the
        // bindings every state they are given, and a non-finite stage state gives non-finite rates.
        let position_rate = ws.transformed_rate[slot];
        let region =
            law::region_terms(self.region.shapes(), self.potential, gains.k_g, &ws.transformed[slot], &position_rate);
        let pairs = self.pair_sums(ws, t, slot)?;
        let obstacle = match &self.obstacles {
            None => None,
            Some(field) => Some(field.terms(&agent.x).map_err(|v| v.error(i, t, field.clearance()))?),
        };
        let anchor = self.anchor(i);
        let inputs = AgentInputs {
            gains: &gains,
            model,
            plant: &plant_params,
            region: &region,
            pairs: &pairs,
            position_rate,
            disturbance,
            obstacle: obstacle.as_ref(),
        };
        let terms = law::agent_terms(frame, agent, &anchor, &inputs);
        if !terms.rate.is_finite() {
            // Name the first quantity on the way to the rate that overflowed.
            let finite = |v: &SVector<f64, D>| v.iter().all(|x| x.is_finite());
            let what = if !finite(&region.0.force) || !finite(&region.0.force_rate) {
                "region force xi or its rate xi' = H_G T' (the region potential overflowed)"
            } else if !finite(&pairs.rho) || !finite(&pairs.rho_rate) {
                "pair force rho (the collision potential overflowed)"
            } else if obstacle.is_some_and(|o| !finite(&o.gradient) || !o.hessian.iter().all(|h| h.is_finite())) {
                "obstacle force g_O or its Hessian (the obstacle potential overflowed)"
            } else if !finite(&terms.reference_acceleration) || !finite(&terms.reference_velocity) {
                "reference velocity or acceleration xr', xr'' (A(t) or zeta overflowed)"
            } else if !finite(&terms.tau) {
                "control input tau"
            } else {
                "closed-loop rate (the plant's acceleration or an estimate's rate)"
            };
            return Err(Error::NonFinite { what, agent: i, time: t });
        }
        Ok(terms)
    }
}

/// What one chunk of an evaluation reads: the evaluation, its first agent and what it keeps.
struct ChunkOfEvaluation<'a, const D: usize, const P: usize, F> {
    evaluation: &'a Evaluation<'a, D, P>,
    first: usize,
    keep: &'a F,
}

/// A chunk of an evaluation, for [`on_path`]: its outputs are its own.
struct EvaluateKernel<'a, const D: usize, const P: usize, T, F>(std::marker::PhantomData<(&'a (), T, F)>);

impl<'a, const D: usize, const P: usize, T, F: Fn(usize, &AgentTerms<D, P>) -> T + 'a> PathKernel<D, P>
    for EvaluateKernel<'a, D, P, T, F>
{
    type Shared = ChunkOfEvaluation<'a, D, P, F>;
    type Own = [T];
    type Output = ChunkOutcome<D>;
    // Compiled once per closure that keeps a part of the terms (the recorded terms, the adaptive
    // integrators' rates, the sampled loop's commands): Appendix C's plant has its own kernel, the
    // others run the general one.
    const EVERY_PLANT_KIND: bool = false;

    #[inline(always)]
    fn run<const LANES: bool, const AVX: bool, const AVX512: bool, M: Model<D>, const OBSTACLES: bool>(
        cl: &ClosedLoop<D, P>,
        model: M,
        shared: &ChunkOfEvaluation<'a, D, P, F>,
        out: &mut [T],
    ) -> ChunkOutcome<D> {
        cl.evaluate_chunk::<LANES, AVX, AVX512, T, F, M, OBSTACLES>(
            model,
            shared.evaluation,
            shared.first,
            out,
            shared.keep,
        )
    }
}
