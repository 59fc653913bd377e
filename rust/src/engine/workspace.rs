//! The evaluation's workspace: T_i = A (x_i - x_o) and T_i' = A' (x_i - x_o) + A (x_i' - x_o') of
//! every agent by slot, the Verlet neighbour list over them, the caches an RK4 step carries between
//! its passes, and the renumbering of the slots into the cell order of T when the list is found
//! scattered in memory (a permutation of the slots: it changes no bit of any result).

use super::{ClosedLoop, AGENT_CHUNK};
use crate::error::Result;
use crate::motion::Frame;
use crate::neighbours::{Drift, NeighbourList, Numbering};
use crate::state::AgentState;
use nalgebra::{SMatrix, SVector};
use rayon::prelude::*;

/// Slots further apart than this hold T, T' about 256 KiB apart or more (beyond a core's L2 cache):
/// a list with many such pairs is renumbered (see [`Workspace`]).
const FAR_SLOTS: usize = 1 << 14;

/// The agent in `slot` under the slot table `order` (empty: agent k in slot k; see [`Workspace`]).
#[inline(always)]
pub(super) fn agent_in(order: &[u32], slot: usize) -> usize {
    if order.is_empty() {
        slot
    } else {
        order[slot] as usize
    }
}

/// Reusable buffers of one evaluation: T, T' per agent and the neighbour list.
///
/// Everything here and in [`Rk4Buffers`](super::Rk4Buffers) is stored by slot, not by agent number: agent `order[k]`
/// is in slot k. When the neighbour list is rebuilt at the start of an evaluation or step and found
/// scattered in memory, the agents are renumbered into the cell order of T (agents near in space get
/// slots near in memory, so the pair sums' gathers stay in cache). The state, the results and every
/// agent number reported stay in the caller's order; the rows' order is by agent number, so the
/// renumbering changes no bit of any result.
#[derive(Debug, Clone)]
pub struct Workspace<const D: usize> {
    /// the agent in each slot (empty: agent k in slot k, until the first renumbering)
    pub(super) order: Vec<u32>,
    /// each agent's slot (the inverse of `order`; empty with it)
    slot_of: Vec<u32>,
    /// whether rebuilds renumber the slots
    renumbering: bool,
    /// renumber at every rebuild, scattered or not (tests)
    #[cfg(test)]
    always_renumber: bool,
    /// T_i = A (x_i - x_o)
    pub(super) transformed: Vec<SVector<f64, D>>,
    /// T_i' = A' dx_i + A dx_i'
    pub(super) transformed_rate: Vec<SVector<f64, D>>,
    pub(super) neighbours: NeighbourList<D>,
    /// T and T' of the next RK4 stage, written while the current one is evaluated
    pub(super) next_transformed: Vec<SVector<f64, D>>,
    pub(super) next_transformed_rate: Vec<SVector<f64, D>>,
    /// d_i(t) of every agent at `disturbance_time`: the two mid stages share one time, and a step's
    /// end is the next step's start, so each sin is computed once
    pub(super) disturbance: Vec<f64>,
    pub(super) disturbance_time: f64,
    /// (t, drift): `next_transformed` and `next_transformed_rate` hold T, T' at t of the state the
    /// last RK4 step left, with their drift since the list's build
    pub(super) carried: Option<(f64, Drift<D>)>,
}

impl<const D: usize> Workspace<D> {
    /// `skin`: the Verlet skin of the neighbour list, in T-space.
    pub fn new(skin: f64) -> Self {
        Self {
            order: vec![],
            slot_of: vec![],
            renumbering: true,
            #[cfg(test)]
            always_renumber: false,
            transformed: vec![],
            transformed_rate: vec![],
            neighbours: NeighbourList::new(skin),
            next_transformed: vec![],
            next_transformed_rate: vec![],
            disturbance: vec![],
            disturbance_time: f64::NAN,
            carried: None,
        }
    }

    /// Reserves T and T' for `n` agents, so that a run that cannot fit fails before it starts; puts
    /// agent k back in slot k if the slots were numbered for another number of agents.
    pub fn reserve(&mut self, n: usize) -> Result<()> {
        crate::error::reserve_len("T(t)", &mut self.transformed, n)?;
        crate::error::reserve_len("T'(t)", &mut self.transformed_rate, n)?;
        if !self.order.is_empty() && self.order.len() != n {
            self.identity_slots();
        }
        Ok(())
    }

    /// Agent k in slot k (no buffer needed).
    fn identity_slots(&mut self) {
        self.order = Vec::new();
        self.slot_of = Vec::new();
        self.neighbours.forget();
        self.disturbance_time = f64::NAN;
        self.carried = None;
    }

    /// Forgets the T, T' the last RK4 step left for the next one: to be called whenever the state
    /// the steps advance is changed other than by [`ClosedLoop::rk4_step`].
    pub fn forget_carried(&mut self) {
        self.carried = None;
    }

    /// For a checkpoint: the neighbour list's build, T_ref of agents 0, 1, ... in turn (none before
    /// the first build) passed to `each`, and its cutoff, A_ref and A_ref^-1 returned.
    #[allow(clippy::type_complexity)]
    pub fn neighbour_build(
        &self,
        mut each: impl FnMut(&SVector<f64, D>),
    ) -> (f64, SMatrix<f64, D, D>, SMatrix<f64, D, D>) {
        let (_, reference) = self.neighbours.drift_reference(&SMatrix::identity());
        if self.slot_of.is_empty() || self.slot_of.len() == reference.len() {
            for i in 0..reference.len() {
                each(&reference[self.slot(i)]);
            }
        }
        self.neighbours.build_frame()
    }

    /// Puts back a checkpoint's neighbour list ([`NeighbourList::restore`]) with agent k in slot k.
    pub fn restore_neighbours(
        &mut self,
        reference: Vec<SVector<f64, D>>,
        frame: (f64, SMatrix<f64, D, D>, SMatrix<f64, D, D>),
        builds: usize,
    ) -> Result<()> {
        self.identity_slots();
        self.neighbours.restore(reference, frame, builds)
    }

    /// The agent in `slot`.
    #[inline(always)]
    pub(super) fn agent(&self, slot: usize) -> usize {
        agent_in(&self.order, slot)
    }

    /// Whether the disturbance cache holds d_i(t) of all `n` agents (an evaluation reads it by slot).
    #[inline(always)]
    pub(super) fn disturbance_cached(&self, t: f64, n: usize) -> bool {
        self.disturbance_time == t && self.disturbance.len() == n
    }

    /// The slot of agent `i`.
    #[inline(always)]
    pub(super) fn slot(&self, i: usize) -> usize {
        if self.slot_of.is_empty() {
            i
        } else {
            self.slot_of[i] as usize
        }
    }

    /// Whether the listed pairs are far apart in memory: more than a quarter of them more than
    /// [`FAR_SLOTS`] slots apart (their T, T' then miss the caches). Agents given in an order with
    /// locality (the presets' lattices) are left in it, at no cost in memory or indirection. (Tests
    /// can make every list count as scattered: small swarms never are.)
    fn scattered(&self) -> bool {
        #[cfg(test)]
        if self.always_renumber {
            return true;
        }
        let (offsets, list) = self.neighbours.rows();
        let n = offsets.len() - 1;
        let far: usize = (0..n)
            .into_par_iter()
            .with_min_len(4096)
            .map(|i| {
                list[offsets[i] as usize..offsets[i + 1] as usize]
                    .iter()
                    .filter(|&&j| (j as usize).abs_diff(i) > FAR_SLOTS)
                    .count()
            })
            .sum();
        4 * far > offsets[n] as usize
    }

    /// Whether neighbour rebuilds renumber the slots (on by default). Results are bitwise the same
    /// either way: this is for benchmarks of the locality it buys, and for the tests that show it.
    /// Turning it off puts every agent back in its own slot.
    pub fn set_renumbering(&mut self, on: bool) {
        self.renumbering = on;
        if !on && !self.order.is_empty() {
            self.identity_slots();
        }
    }

    /// The agent in each slot (see the type's doc); empty while agent k is in slot k.
    #[cfg(test)]
    pub(crate) fn order(&self) -> &[u32] {
        &self.order
    }

    /// Renumbers for a test: as if every list were scattered.
    #[cfg(test)]
    pub(crate) fn always_renumber(&mut self) {
        self.always_renumber = true;
    }

    /// Reserves everything an RK4 step needs besides the state buffers.
    pub fn reserve_for_steps(&mut self, n: usize) -> Result<()> {
        self.reserve(n)?;
        crate::error::reserve_len("T of the next RK4 stage", &mut self.next_transformed, n)?;
        crate::error::reserve_len("T' of the next RK4 stage", &mut self.next_transformed_rate, n)?;
        crate::error::reserve_len("the disturbance cache", &mut self.disturbance, n)
    }

    /// Bytes this workspace holds per agent when reserved for steps (for the memory budget): T, T'
    /// and those of the next stage, the disturbance, and the two slot tables of a renumbering.
    pub fn bytes_per_agent() -> usize {
        4 * std::mem::size_of::<SVector<f64, D>>() + 8 + 2 * 4
    }

    /// How many times the neighbour list was built from scratch.
    pub fn neighbour_builds(&self) -> usize {
        self.neighbours.builds()
    }
}

impl<const D: usize, const P: usize> ClosedLoop<D, P> {
    /// Computes T and T' of every agent and brings the neighbour list up to date; a rebuild that finds
    /// the list scattered renumbers the slots into the cell order of T (see [`Workspace`]).
    pub(super) fn prepare(&self, ws: &mut Workspace<D>, frame: &Frame<D>, state: &[AgentState<D, P>]) -> Result<()> {
        ws.carried = None;
        self.prepare_from(ws, frame, state, None)
    }

    /// [`ClosedLoop::prepare`], with T, T' and their drift `carried` over from the last RK4 step's last
    /// pass (in `next_transformed`) when they are those of `state` under `frame`.
    pub(super) fn prepare_from(
        &self,
        ws: &mut Workspace<D>,
        frame: &Frame<D>,
        state: &[AgentState<D, P>],
        carried: Option<Drift<D>>,
    ) -> Result<()> {
        ws.reserve(state.len())?;
        let drift = match carried {
            Some(drift) => {
                std::mem::swap(&mut ws.transformed, &mut ws.next_transformed);
                std::mem::swap(&mut ws.transformed_rate, &mut ws.next_transformed_rate);
                drift
            }
            None => {
                ws.transformed.resize(state.len(), SVector::zeros());
                ws.transformed_rate.resize(state.len(), SVector::zeros());
                // The list's check grows its drift here, where T is computed, instead of in a pass
                // of its own.
                Self::transform_slots(ws, frame, state, true)
            }
        };
        let range = self.collision.sensing_range();
        let numbering = Numbering { numbers: &ws.order };
        let rebuilt =
            ws.neighbours.update_with_drift(&ws.transformed, &frame.a, &frame.a_inv, range, &drift, numbering)?;
        // The scatter is measured only after a rebuild (a pass over the list).
        if rebuilt && ws.renumbering && ws.scattered() {
            let cell_order = crate::neighbours::locality_order(&ws.transformed, ws.neighbours.cutoff_for(range))?;
            if cell_order.iter().enumerate().any(|(k, &old)| k as u32 != old) {
                // Built again in the new slots (this happens only for a list found scattered).
                Self::renumber(ws, frame, state, cell_order)?;
                let numbering = Numbering { numbers: &ws.order };
                ws.neighbours.forget();
                ws.neighbours.update_with_drift(&ws.transformed, &frame.a, &frame.a_inv, range, &drift, numbering)?;
            }
        }
        Ok(())
    }

    /// T_k, T_k' of the agent in every slot k under `frame`; with `track`, their drift since the
    /// neighbour list's build.
    fn transform_slots(ws: &mut Workspace<D>, frame: &Frame<D>, state: &[AgentState<D, P>], track: bool) -> Drift<D> {
        let (frame_change, reference) = ws.neighbours.drift_reference(&frame.a);
        let tracked = track && reference.len() == state.len();
        let order = &ws.order;
        (ws.transformed.par_chunks_mut(AGENT_CHUNK), ws.transformed_rate.par_chunks_mut(AGENT_CHUNK))
            .into_par_iter()
            .enumerate()
            .map(|(c, (t, t_rate))| {
                let mut drift = Drift::none();
                for (k, (t, t_rate)) in t.iter_mut().zip(t_rate.iter_mut()).enumerate() {
                    let slot = c * AGENT_CHUNK + k;
                    let agent = &state[agent_in(order, slot)];
                    (*t, *t_rate) = frame.transform(&agent.x, &agent.v);
                    if tracked {
                        drift.grow(t, &reference[slot], &frame_change);
                    }
                }
                drift
            })
            .reduce(Drift::none, |a, b| a.merged(&b))
    }

    /// Moves the agent of old slot `cell_order[k]` to slot k and recomputes T, T' in the new order
    /// (the same transform of the same states: the same bits, moved).
    fn renumber(
        ws: &mut Workspace<D>,
        frame: &Frame<D>,
        state: &[AgentState<D, P>],
        mut cell_order: Vec<u32>,
    ) -> Result<()> {
        let mut slot_of = crate::error::filled("the agents' slots", cell_order.len(), 0u32)?;
        for old in cell_order.iter_mut() {
            *old = ws.agent(*old as usize) as u32;
        }
        for (slot, &agent) in cell_order.iter().enumerate() {
            slot_of[agent as usize] = slot as u32;
        }
        (ws.order, ws.slot_of) = (cell_order, slot_of);
        Self::transform_slots(ws, frame, state, false);
        // The cache is by slot.
        ws.disturbance_time = f64::NAN;
        Ok(())
    }

    /// Makes the next stage's T, T' current and the neighbour list valid for them (their drift was
    /// grown by the pass that computed them).
    pub(super) fn next_stage(&self, ws: &mut Workspace<D>, frame: &Frame<D>, drift: &Drift<D>) -> Result<()> {
        std::mem::swap(&mut ws.transformed, &mut ws.next_transformed);
        std::mem::swap(&mut ws.transformed_rate, &mut ws.next_transformed_rate);
        let range = self.collision.sensing_range();
        // Not renumbered mid-step: the RK4 buffers hold the step's stages by slot.
        let numbering = Numbering { numbers: &ws.order };
        ws.neighbours.update_with_drift(&ws.transformed, &frame.a, &frame.a_inv, range, drift, numbering)?;
        Ok(())
    }
}
