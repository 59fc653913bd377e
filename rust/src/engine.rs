//! The closed-loop engine: a swarm's region, potentials and per-agent parameters, and the parallel
//! evaluation of the control law ([`law`]) for every agent. This is the only module that
//! knows about chunks, threads and lanes: its fused RK4 passes run blocks of [`BLOCK`] agents through
//! the law in SIMD lanes, compiled per CPU path ([`lanes`]). Theory: docs/theory.md,
//! sections 5-7 and 17 (lanes).
//!
//! Determinism: every agent gathers over its own neighbours in the list's fixed order, agents are split
//! into fixed chunks, and a lane does exactly the scalar law's operations, so results are bitwise the
//! same for any number of threads and any CPU path.

use crate::error::{check_finite, check_non_negative, check_positive, Error, Result};
use crate::lanes::{self, CpuPath, Lanes, Real};
use crate::law::{self, AgentInputs, AgentTerms, Gains, LawInputs, PairSums};
use crate::motion::Frame;
use crate::neighbours::{Drift, NeighbourList, Numbering};
use crate::plant::{self, PlantParams};
use crate::potentials::{CollisionPotential, RegionPotential};
use crate::region::Region;
use crate::state::AgentState;
use nalgebra::{SMatrix, SVector, Vector2};
use rayon::prelude::*;
use std::ops::Range;

/// Agents per parallel task.
pub(crate) const AGENT_CHUNK: usize = 512;

/// Idle rounds of a kept worker between two offers of its core to other threads.
const KEPT_SPINS: u32 = 16;

/// Runs `steps` (a run of steps of `agents` robots, each several parallel passes) on a worker of the
/// thread pool, with every other worker kept awake until it returns when a pass has work for more
/// than one of them (more than one chunk of [`AGENT_CHUNK`] robots).
///
/// Why: between two passes (and at a pass's end, waiting for the last chunk) an idle rayon worker
/// yields 32 times and then sleeps on a futex, and the next pass wakes it again. On a virtual
/// machine a sleeping vCPU is one the host may give away, so each wake-up costs the host's scheduling
/// latency: `perf` put 5-10 % of a 2-D run at 2e4 agents in `try_to_wake_up`, and two threads ran
/// the passes only 1.0-1.4x faster than one. Kept awake, a worker spins between passes and runs any
/// job that is offered (`rayon::yield_now` steals like an idle worker), so the passes are split
/// exactly as before. Which worker runs which chunk never changes a result. A run of one chunk per
/// pass (up to 512 robots, the seed's experiments) gives the other workers nothing to do, so they are
/// left to sleep rather than spin for the whole run.
pub fn run_on_busy_pool<R: Send>(agents: usize, steps: impl FnOnce() -> R + Send) -> R {
    use std::sync::atomic::{AtomicBool, Ordering};
    /// Tells the kept workers to stop, also when `steps` unwinds.
    struct Release<'a>(&'a AtomicBool);
    impl Drop for Release<'_> {
        fn drop(&mut self) {
            self.0.store(true, Ordering::Release);
        }
    }
    if agents <= AGENT_CHUNK {
        return rayon::scope(|_| steps());
    }
    let done = AtomicBool::new(false);
    let done = &done;
    rayon::scope(|scope| {
        let here = rayon::current_thread_index();
        scope.spawn_broadcast(move |_, worker| {
            if Some(worker.index()) == here {
                return;
            }
            let mut idle = 0u32;
            while !done.load(Ordering::Acquire) {
                if rayon::yield_now() == Some(rayon::Yield::Executed) {
                    idle = 0;
                } else {
                    idle = idle.wrapping_add(1);
                    // Now and then the core is offered to other threads (a no-op when no other
                    // thread is ready): with more workers than cores, a spinning worker would
                    // otherwise hold a core from one with work for a whole time slice.
                    if idle.is_multiple_of(KEPT_SPINS) {
                        std::thread::yield_now();
                    } else {
                        std::hint::spin_loop();
                    }
                }
            }
        });
        let _release = Release(done);
        steps()
    })
}

/// Slots further apart than this hold T, T' about 256 KiB apart or more (beyond a core's L2 cache):
/// a list with many such pairs is renumbered (see [`Workspace`]).
const FAR_SLOTS: usize = 1 << 14;

/// The agent in `slot` under the slot table `order` (empty: agent k in slot k; see [`Workspace`]).
#[inline(always)]
fn agent_in(order: &[u32], slot: usize) -> usize {
    if order.is_empty() {
        slot
    } else {
        order[slot] as usize
    }
}

/// One per-agent parameter: a single value shared by every agent (8 bytes at any N), or one each.
#[derive(Debug, Clone, PartialEq)]
pub enum PerAgent {
    /// every agent has this value
    Uniform(f64),
    /// agent i has `values[i]`
    Each(Vec<f64>),
}

impl PerAgent {
    /// A column from one value per agent, kept as one value when all are equal (bitwise).
    pub fn from_values(values: Vec<f64>) -> Self {
        match values.first() {
            Some(&first) if values.iter().all(|v| v.to_bits() == first.to_bits()) => PerAgent::Uniform(first),
            _ => PerAgent::Each(values),
        }
    }

    /// Agent i's value.
    #[inline(always)]
    pub fn at(&self, i: usize) -> f64 {
        match self {
            PerAgent::Uniform(v) => *v,
            PerAgent::Each(values) => values[i],
        }
    }

    fn len_for(&self, n: usize) -> usize {
        match self {
            PerAgent::Uniform(_) => n,
            PerAgent::Each(values) => values.len(),
        }
    }

    /// Checks every value against `rule`, naming `name[i]` for the first that fails.
    pub(crate) fn check(&self, name: &str, rule: fn(&str, f64) -> Result<f64>) -> Result<()> {
        match self {
            PerAgent::Uniform(v) => rule(name, *v).map(|_| ()),
            // The names are formatted only for an error: a million agents are checked here.
            PerAgent::Each(values) => match values.iter().position(|&v| rule("", v).is_err()) {
                Some(i) => rule(&format!("{name}[{i}]"), values[i]).map(|_| ()),
                None => Ok(()),
            },
        }
    }
}

/// The per-agent parameter columns, in the order of [`AgentParams::NAMES`].
#[derive(Debug, Clone, PartialEq)]
pub struct AgentParams {
    columns: Vec<PerAgent>,
    /// every column uniform: the values of every agent, precomputed
    uniform: Option<(Gains, PlantParams)>,
}

impl AgentParams {
    /// The parameters' names, the column order everywhere (bindings, Python, saved files).
    pub const NAMES: [&'static str; 13] = [
        "k_g",
        "k_s",
        "k_theta",
        "k_beta",
        "k_delta",
        "alpha",
        "sigma_theta",
        "sigma_beta",
        "delta_min",
        "mass",
        "damping",
        "disturbance_amplitude",
        "disturbance_frequency",
    ];

    /// The value rule of each column: gains >= 0, mass > 0, damping >= 0, disturbance finite.
    const RULES: [fn(&str, f64) -> Result<f64>; 13] = [
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_non_negative,
        check_positive,
        check_non_negative,
        check_finite,
        check_finite,
    ];

    /// Validates every column (one value each, or `n` values) against its rule.
    pub fn new(columns: Vec<PerAgent>, n: usize) -> Result<Self> {
        if columns.len() != Self::NAMES.len() {
            return Err(Error::invalid("agent parameters", format!("{} columns", Self::NAMES.len()), columns.len()));
        }
        for ((column, name), rule) in columns.iter().zip(Self::NAMES).zip(Self::RULES) {
            if column.len_for(n) != n {
                return Err(Error::invalid(name, format!("one value or {n}, one per agent"), column.len_for(n)));
            }
            column.check(name, rule)?;
        }
        let mut params = Self { columns, uniform: None };
        if params.columns.iter().all(|c| matches!(c, PerAgent::Uniform(_))) {
            params.uniform = Some((params.gains_of(0), params.plant_of(0)));
        }
        Ok(params)
    }

    /// Columns from one [`Gains`] and one [`PlantParams`] per agent.
    pub fn from_rows(gains: &[Gains], plant: &[PlantParams]) -> Result<Self> {
        if gains.len() != plant.len() {
            return Err(Error::invalid("mass", format!("{} values, one per agent", gains.len()), plant.len()));
        }
        let pick = |f: &dyn Fn(usize) -> f64| PerAgent::from_values((0..gains.len()).map(f).collect());
        let columns = vec![
            pick(&|i| gains[i].k_g),
            pick(&|i| gains[i].k_s),
            pick(&|i| gains[i].k_theta),
            pick(&|i| gains[i].k_beta),
            pick(&|i| gains[i].k_delta),
            pick(&|i| gains[i].alpha),
            pick(&|i| gains[i].sigma_theta),
            pick(&|i| gains[i].sigma_beta),
            pick(&|i| gains[i].delta_min),
            pick(&|i| plant[i].mass),
            pick(&|i| plant[i].damping),
            pick(&|i| plant[i].disturbance_amplitude),
            pick(&|i| plant[i].disturbance_frequency),
        ];
        Self::new(columns, gains.len())
    }

    /// The column called `name`.
    pub fn column(&self, name: &str) -> Option<&PerAgent> {
        Self::NAMES.iter().position(|&n| n == name).map(|k| &self.columns[k])
    }

    fn gains_of(&self, i: usize) -> Gains {
        let c = &self.columns;
        Gains {
            k_g: c[0].at(i),
            k_s: c[1].at(i),
            k_theta: c[2].at(i),
            k_beta: c[3].at(i),
            k_delta: c[4].at(i),
            alpha: c[5].at(i),
            sigma_theta: c[6].at(i),
            sigma_beta: c[7].at(i),
            delta_min: c[8].at(i),
        }
    }

    fn plant_of(&self, i: usize) -> PlantParams {
        let c = &self.columns;
        PlantParams {
            mass: c[9].at(i),
            damping: c[10].at(i),
            disturbance_amplitude: c[11].at(i),
            disturbance_frequency: c[12].at(i),
        }
    }

    /// Agent i's gains and plant.
    #[inline(always)]
    pub fn agent(&self, i: usize) -> (Gains, PlantParams) {
        match &self.uniform {
            Some(both) => *both,
            None => (self.gains_of(i), self.plant_of(i)),
        }
    }

    /// Bytes held for per-agent columns (uniform ones cost nothing per agent).
    pub fn per_agent_bytes(&self) -> usize {
        self.columns.iter().map(|c| if let PerAgent::Each(v) = c { 8 * v.len() } else { 0 }).sum()
    }
}

/// The extremes of one evaluation over agents: the largest |tau_i|, the nearest pair and the largest
/// constraint value, each with the lowest-numbered agent that attains it (so merging is exact and does
/// not depend on the order chunks finish in).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extremes {
    /// max_i |tau_i| and its i
    pub peak_tau: (f64, usize),
    /// min over listed pairs of |T_i - T_j|^2 and (i, j), i < j (infinite when no pair is listed)
    pub closest_squared: (f64, (usize, usize)),
    /// max_i max_l f_l(T_i) and its i
    pub worst_violation: (f64, usize),
}

impl Extremes {
    /// Nothing observed yet.
    pub fn none() -> Self {
        Self {
            peak_tau: (f64::NEG_INFINITY, usize::MAX),
            closest_squared: (f64::INFINITY, (usize::MAX, usize::MAX)),
            worst_violation: (f64::NEG_INFINITY, usize::MAX),
        }
    }

    /// Observes agent i's terms.
    #[inline(always)]
    pub fn observe<const D: usize>(&mut self, i: usize, terms: &AgentTerms<D>) {
        // |tau| as sqrt(tau . tau), the lanes' way (nalgebra's norm is the same value).
        let tau = lanes::dot(&terms.tau, &terms.tau).sqrt();
        self.observe_norm(i, tau, (terms.nearest_squared, terms.nearest_index), terms.violation);
    }

    /// Observes agent i's |tau_i|, its nearest listed neighbour (q, j) and max_l f_l(T_i).
    #[inline(always)]
    fn observe_norm(&mut self, i: usize, tau: f64, (nearest_squared, j): (f64, usize), violation: f64) {
        // Ties go to the lower number, so the agents may be observed in any order.
        let pair = (i.min(j), i.max(j));
        if tau > self.peak_tau.0 || (tau == self.peak_tau.0 && i < self.peak_tau.1) {
            self.peak_tau = (tau, i);
        }
        let closest = &self.closest_squared;
        if nearest_squared < closest.0 || (nearest_squared == closest.0 && pair < closest.1) {
            self.closest_squared = (nearest_squared, pair);
        }
        if violation > self.worst_violation.0 || (violation == self.worst_violation.0 && i < self.worst_violation.1) {
            self.worst_violation = (violation, i);
        }
    }

    /// Both sets of agents' extremes; ties go to the lower agent number.
    pub fn merged(self, other: Self) -> Self {
        fn pick<K: PartialOrd + Copy>(a: (f64, K), b: (f64, K), larger: bool) -> (f64, K) {
            let better = if larger { b.0 > a.0 } else { b.0 < a.0 };
            if better || (b.0 == a.0 && b.1 < a.1) {
                b
            } else {
                a
            }
        }
        Self {
            peak_tau: pick(self.peak_tau, other.peak_tau, true),
            closest_squared: pick(self.closest_squared, other.closest_squared, false),
            worst_violation: pick(self.worst_violation, other.worst_violation, true),
        }
    }
}

/// What every chunk of an [`ClosedLoop::evaluate_into`] shares: T, T' and the list in `ws`, prepared
/// for (t, state).
#[derive(Clone, Copy)]
struct Evaluation<'a, const D: usize> {
    ws: &'a Workspace<D>,
    frame: &'a Frame<D>,
    t: f64,
    state: &'a [AgentState<D>],
}

/// The outcome of one chunk of agents in a parallel pass: its extremes, its first failure and the
/// drift of the T it computed since the neighbour list's last build.
struct ChunkOutcome<const D: usize> {
    extremes: Extremes,
    failure: Option<(usize, Error)>,
    drift: Drift<D>,
}

impl<const D: usize> ChunkOutcome<D> {
    fn new() -> Self {
        Self { extremes: Extremes::none(), failure: None, drift: Drift::none() }
    }

    /// Both chunks' outcomes: the extremes and drifts merged, the lowest-numbered failure kept.
    fn merged(self, other: Self) -> Self {
        let failure = match (self.failure, other.failure) {
            (Some(a), Some(b)) => Some(if a.0 <= b.0 { a } else { b }),
            (a, b) => a.or(b),
        };
        Self { extremes: self.extremes.merged(other.extremes), failure, drift: self.drift.merged(&other.drift) }
    }

    /// Records agent i's failure, keeping the lowest-numbered one (a chunk's agents are not in
    /// number order once the slots are renumbered).
    fn fail(&mut self, i: usize, e: Error) {
        if self.failure.as_ref().is_none_or(|(first, _)| i < *first) {
            self.failure = Some((i, e));
        }
    }

    fn result(self) -> Result<(Extremes, Drift<D>)> {
        match self.failure {
            Some((_, e)) => Err(e),
            None => Ok((self.extremes, self.drift)),
        }
    }
}

/// Agents per block of the RK4 buffers: agent i is lane i % BLOCK of block i / BLOCK, so that W = BLOCK
/// agents' values load and store as whole SIMD registers.
pub const BLOCK: usize = 8;

/// How many blocks ahead a fused pass prefetches.
const PREFETCH_AHEAD: usize = 4;

/// BLOCK agents' states, one per lane.
pub type Block<const D: usize> = AgentState<D, Lanes<BLOCK>>;

/// The per-agent buffers of an RK4 step, in blocks of [`BLOCK`] slots: the running sum
/// k1 + 2 k2 + 2 k3, the stage state (after the last pass: y where the robots sit in their own slots
/// and the step was finished in the caller's state, the finished step where they are renumbered),
/// and, while the slots
/// are renumbered and memory allows, the step's start state y by slot (so that the passes after the
/// first load it as whole blocks instead of gathering it from the caller's order).
#[derive(Debug, Clone, Default)]
pub struct Rk4Buffers<const D: usize> {
    sum: Vec<Block<D>>,
    stage: Vec<Block<D>>,
    start: Vec<Block<D>>,
}

impl<const D: usize> Rk4Buffers<D> {
    /// Reserves both buffers for `n` agents.
    pub fn reserve(&mut self, n: usize) -> Result<()> {
        let blocks = n.div_ceil(BLOCK);
        crate::error::reserve_len("the RK4 sum", &mut self.sum, blocks)?;
        crate::error::reserve_len("the RK4 stage", &mut self.stage, blocks)
    }

    /// Bytes per agent.
    pub fn bytes_per_agent() -> usize {
        2 * std::mem::size_of::<AgentState<D>>()
    }
}

/// What one fused RK4 pass does with agent i's rate k after evaluating it at the stage state.
#[derive(Debug, Clone, Copy)]
enum StageUpdate {
    /// sum = k, and T, T' of y + h k (the first stage, evaluated at y). The stage state y + h k
    /// itself is not stored: the second pass rebuilds it from the sum with the same bits, which saves
    /// the first pass a write stream of a whole state per robot (out of cache at 3.2e5 robots).
    First { h: f64 },
    /// evaluated at y + h sum (= y + h k1, rebuilt), then sum += 2 k, stage = y + h k (the second stage)
    Second { h: f64 },
    /// sum += 2 k, stage = y + h k (the third stage)
    Mid { h: f64 },
    /// stage = y + w (sum + k) (the last stage: the finished step, w = dt/6)
    Last { w: f64 },
}

/// What every chunk of a fused RK4 pass reads.
struct Pass<'a, const D: usize> {
    ws: &'a Workspace<D>,
    /// the step's start state (in the agents' order, not the slots'); empty when the chunks hold
    /// it (`Chunk::own_y`)
    y: &'a [AgentState<D>],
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

impl<const D: usize> Pass<'_, D> {
    fn first(&self) -> bool {
        matches!(self.update, StageUpdate::First { .. })
    }
}

impl<const D: usize> Chunk<'_, D> {
    /// y of agent i, in slot `first + k`.
    #[inline(always)]
    fn y<'s>(&'s self, pass: &'s Pass<'_, D>, k: usize, i: usize) -> &'s AgentState<D> {
        if self.own_y.is_empty() {
            &pass.y[i]
        } else {
            &self.own_y[k]
        }
    }
}

/// One chunk's part of the buffers a fused pass writes; slot `first + k` is at index k (lane k % BLOCK
/// of block k / BLOCK).
struct Chunk<'a, const D: usize> {
    first: usize,
    sum: &'a mut [Block<D>],
    stage: &'a mut [Block<D>],
    /// y by slot (empty unless the pass keeps it)
    start: &'a mut [Block<D>],
    /// y of the chunk's own agents, when agent i is in slot i and the pass is the last: it writes
    /// the finished step there in place, and y to `stage` in its stead (empty otherwise)
    own_y: &'a mut [AgentState<D>],
    next_t: &'a mut [SVector<f64, D>],
    next_t_rate: &'a mut [SVector<f64, D>],
    dist: &'a mut [f64],
}

/// [`PairSums`] of W agents, one per lane (the energy is 0 unless summed).
struct LanePairSums<const D: usize, const W: usize> {
    rho: SVector<Lanes<W>, D>,
    rho_rate: SVector<Lanes<W>, D>,
    energy: Lanes<W>,
    nearest_squared: Lanes<W>,
    nearest_index: [usize; W],
}

/// What every lane group of a chunk shares: the frames in every lane, and the gains and plant when
/// every agent has the same.
struct LaneConstants<const D: usize, const W: usize> {
    frame: Frame<D, Lanes<W>>,
    next_frame: Frame<D, Lanes<W>>,
    uniform: Option<(Gains<Lanes<W>>, PlantParams<Lanes<W>>)>,
    /// M of the neighbour list's drift
    frame_change: Option<SMatrix<Lanes<W>, D, D>>,
}

impl<const D: usize, const W: usize> LaneConstants<D, W> {
    #[inline(always)]
    fn new(cl: &ClosedLoop<D>, pass: &Pass<'_, D>) -> Self {
        Self {
            frame: pass.frame.splat(),
            next_frame: pass.next_frame.splat(),
            uniform: cl.params.uniform.map(|(g, p)| (g.splat(), p.splat())),
            frame_change: pass.drift.as_ref().map(|(m, _)| m.map(Lanes::splat)),
        }
    }
}

/// The closed loop of N agents: region, potentials and every agent's gains and plant.
#[derive(Debug, Clone)]
pub struct ClosedLoop<const D: usize> {
    region: Region<D>,
    potential: RegionPotential,
    collision: CollisionPotential,
    params: AgentParams,
    n: usize,
    /// theta_hat(0) of each agent, the anchor of the sigma-modification (empty while no agent uses it)
    theta_anchor: Vec<Vector2<f64>>,
}

/// Reusable buffers of one evaluation: T, T' per agent and the neighbour list.
///
/// Everything here and in [`Rk4Buffers`] is stored by slot, not by agent number: agent `order[k]`
/// is in slot k. When the neighbour list is rebuilt at the start of an evaluation or step and found
/// scattered in memory, the agents are renumbered into the cell order of T (agents near in space get
/// slots near in memory, so the pair sums' gathers stay in cache). The state, the results and every
/// agent number reported stay in the caller's order; the rows' order is by agent number, so the
/// renumbering changes no bit of any result.
#[derive(Debug, Clone)]
pub struct Workspace<const D: usize> {
    /// the agent in each slot (empty: agent k in slot k, until the first renumbering)
    order: Vec<u32>,
    /// each agent's slot (the inverse of `order`; empty with it)
    slot_of: Vec<u32>,
    /// whether rebuilds renumber the slots
    renumbering: bool,
    /// renumber at every rebuild, scattered or not (tests)
    #[cfg(test)]
    always_renumber: bool,
    /// T_i = A (x_i - x_o)
    transformed: Vec<SVector<f64, D>>,
    /// T_i' = A' dx_i + A dx_i'
    transformed_rate: Vec<SVector<f64, D>>,
    neighbours: NeighbourList<D>,
    /// T and T' of the next RK4 stage, written while the current one is evaluated
    next_transformed: Vec<SVector<f64, D>>,
    next_transformed_rate: Vec<SVector<f64, D>>,
    /// d_i(t) of every agent at `disturbance_time`: the two mid stages share one time, and a step's
    /// end is the next step's start, so each sin is computed once
    disturbance: Vec<f64>,
    disturbance_time: f64,
    /// (t, drift): `next_transformed` and `next_transformed_rate` hold T, T' at t of the state the
    /// last RK4 step left, with their drift since the list's build
    carried: Option<(f64, Drift<D>)>,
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

    /// The agent in `slot`.
    #[inline(always)]
    fn agent(&self, slot: usize) -> usize {
        agent_in(&self.order, slot)
    }

    /// Whether the disturbance cache holds d_i(t) of all `n` agents (an evaluation reads it by slot).
    #[inline(always)]
    fn disturbance_cached(&self, t: f64, n: usize) -> bool {
        self.disturbance_time == t && self.disturbance.len() == n
    }

    /// The slot of agent `i`.
    #[inline(always)]
    fn slot(&self, i: usize) -> usize {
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

impl<const D: usize> ClosedLoop<D> {
    /// A closed loop of `params`'s agents (validated by [`AgentParams::new`]).
    pub fn new(
        region: Region<D>,
        potential: RegionPotential,
        collision: CollisionPotential,
        params: AgentParams,
        n: usize,
    ) -> Result<Self> {
        if let Some(k) = (0..AgentParams::NAMES.len()).find(|&k| params.columns[k].len_for(n) != n) {
            return Err(Error::invalid(AgentParams::NAMES[k], format!("{n} values, one per agent"), "another count"));
        }
        Ok(Self { region, potential, collision, params, n, theta_anchor: vec![] })
    }

    /// A closed loop from one [`Gains`] and one [`PlantParams`] per agent.
    pub fn from_rows(
        region: Region<D>,
        potential: RegionPotential,
        collision: CollisionPotential,
        gains: &[Gains],
        plant: &[PlantParams],
    ) -> Result<Self> {
        let params = AgentParams::from_rows(gains, plant)?;
        Self::new(region, potential, collision, params, gains.len())
    }

    /// Number of agents.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether there are no agents.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The region.
    pub fn region(&self) -> &Region<D> {
        &self.region
    }

    /// The region potential's form.
    pub fn potential(&self) -> RegionPotential {
        self.potential
    }

    /// The collision potential.
    pub fn collision(&self) -> &CollisionPotential {
        &self.collision
    }

    /// The per-agent parameters.
    pub fn params(&self) -> &AgentParams {
        &self.params
    }

    /// Sets theta_hat(0) of every agent, the anchor of the sigma-modification; kept only when some
    /// agent has sigma_theta > 0.
    pub fn anchor_estimates(&mut self, initial: &[AgentState<D>]) -> Result<()> {
        let used = match self.params.column("sigma_theta") {
            Some(PerAgent::Uniform(s)) => *s != 0.0,
            _ => true,
        };
        self.theta_anchor.clear();
        if used {
            crate::error::reserve("theta_hat(0)", &mut self.theta_anchor, initial.len())?;
            self.theta_anchor.extend(initial.iter().map(|a| a.theta_hat));
        }
        Ok(())
    }

    /// Computes T and T' of every agent and brings the neighbour list up to date; a rebuild that finds
    /// the list scattered renumbers the slots into the cell order of T (see [`Workspace`]).
    fn prepare(&self, ws: &mut Workspace<D>, frame: &Frame<D>, state: &[AgentState<D>]) -> Result<()> {
        ws.carried = None;
        self.prepare_from(ws, frame, state, None)
    }

    /// [`ClosedLoop::prepare`], with T, T' and their drift `carried` over from the last RK4 step's last
    /// pass (in `next_transformed`) when they are those of `state` under `frame`.
    fn prepare_from(
        &self,
        ws: &mut Workspace<D>,
        frame: &Frame<D>,
        state: &[AgentState<D>],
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
    fn transform_slots(ws: &mut Workspace<D>, frame: &Frame<D>, state: &[AgentState<D>], track: bool) -> Drift<D> {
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
        state: &[AgentState<D>],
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

    /// Evaluates every agent at (t, state) and stores `keep(i, terms)` in `out[i]`; returns the
    /// extremes over agents.
    ///
    /// On failure the error is the one of the lowest-numbered failing agent.
    pub fn evaluate_into<T: Send>(
        &self,
        ws: &mut Workspace<D>,
        t: f64,
        state: &[AgentState<D>],
        out: &mut [T],
        keep: impl Fn(usize, &AgentTerms<D>) -> T + Sync,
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
            .map(|(c, chunk)| self.evaluate_chunk_on(path, &evaluation, c * AGENT_CHUNK, chunk, &keep))
            .reduce(ChunkOutcome::new, ChunkOutcome::merged)
            .result()
            .map(|(extremes, _)| extremes)
    }

    /// [`ClosedLoop::evaluate_chunk`] compiled for `path`'s instructions.
    fn evaluate_chunk_on<T, F: Fn(usize, &AgentTerms<D>) -> T>(
        &self,
        path: CpuPath,
        evaluation: &Evaluation<'_, D>,
        first: usize,
        out: &mut [T],
        keep: &F,
    ) -> ChunkOutcome<D> {
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx2")]
            fn avx2<const D: usize, T, F: Fn(usize, &AgentTerms<D>) -> T>(
                cl: &ClosedLoop<D>,
                evaluation: &Evaluation<'_, D>,
                first: usize,
                out: &mut [T],
                keep: &F,
            ) -> ChunkOutcome<D> {
                cl.evaluate_chunk::<true, true, false, T, F>(evaluation, first, out, keep)
            }
            #[target_feature(enable = "avx512f")]
            fn avx512<const D: usize, T, F: Fn(usize, &AgentTerms<D>) -> T>(
                cl: &ClosedLoop<D>,
                evaluation: &Evaluation<'_, D>,
                first: usize,
                out: &mut [T],
                keep: &F,
            ) -> ChunkOutcome<D> {
                cl.evaluate_chunk::<true, true, true, T, F>(evaluation, first, out, keep)
            }
            match path {
                // SAFETY: `cpu_path` returns these paths only where the CPU has the features.
                CpuPath::Avx2 => return unsafe { avx2(self, evaluation, first, out, keep) },
                CpuPath::Avx512 => return unsafe { avx512(self, evaluation, first, out, keep) },
                _ => {}
            }
        }
        match path {
            CpuPath::Scalar => self.evaluate_chunk::<false, false, false, T, F>(evaluation, first, out, keep),
            _ => self.evaluate_chunk::<true, false, false, T, F>(evaluation, first, out, keep),
        }
    }

    /// Agents `first ..` of an evaluation, into `out`: whole blocks of BLOCK agents in lanes
    /// (`LANES`), the rest one by one. A block that fails in any way is redone one by one, which
    /// names the failure as the scalar path does; the chunk stops at its first failing agent. `AVX` and
    /// `AVX512` as in [`ClosedLoop::pass_chunk`].
    #[inline(always)]
    fn evaluate_chunk<const LANES: bool, const AVX: bool, const AVX512: bool, T, F: Fn(usize, &AgentTerms<D>) -> T>(
        &self,
        evaluation: &Evaluation<'_, D>,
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
                let Some(terms) = self.lane_terms::<AVX, AVX512>(evaluation, &frame_lanes, &uniform, first + k) else {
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
            match self.agent_terms(ws, frame, t, state, i) {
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
    fn lane_terms<const AVX: bool, const AVX512: bool>(
        &self,
        evaluation: &Evaluation<'_, D>,
        frame: &Frame<D, Lanes<BLOCK>>,
        uniform: &Option<(Gains<Lanes<BLOCK>>, PlantParams<Lanes<BLOCK>>)>,
        i0: usize,
    ) -> Option<[AgentTerms<D>; BLOCK]> {
        const W: usize = BLOCK;
        let Evaluation { ws, t, state, .. } = *evaluation;
        let slots: [usize; W] = std::array::from_fn(|l| ws.slot(i0 + l));
        // Through memory in lane form, as in `lane_block`; a run of records when the agents sit in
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
        let (position, position_rate) = (&own.0, &own.1);
        let gathered;
        let (gains, plant) = match uniform {
            Some((gains, plant)) => (gains, plant),
            None => {
                let rows: [(Gains, PlantParams); W] = std::array::from_fn(|l| self.params.agent(i0 + l));
                gathered = (Gains::gather(|l| rows[l].0), PlantParams::gather(|l| rows[l].1));
                (&gathered.0, &gathered.1)
            }
        };
        let (region, violation) =
            law::region_terms(self.region.shapes(), self.potential, gains.k_g, position, position_rate);
        let offsets = ws.neighbours.rows().0;
        let rows: [Range<usize>; W] =
            std::array::from_fn(|l| offsets[slots[l]] as usize..offsets[slots[l] + 1] as usize);
        let pairs = self.lane_pair_sums::<W, true, true, AVX512>(ws, rows, position, position_rate)?;
        let disturbance = if ws.disturbance_cached(t, state.len()) {
            Lanes::from_fn(|l| ws.disturbance[slots[l]])
        } else {
            plant::disturbance(plant, Lanes::from_fn(|l| plant::number(i0 + l)), t)
        };
        let agents: &[AgentState<D>; W] = state[i0..i0 + W].try_into().expect("a whole block");
        let agent = Block::<D>::gather(|l| agents[l]);
        let inputs = LawInputs {
            gains,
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
                lanes::gather(|l| self.theta_anchor[i0 + l])
            },
        };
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
        }))
    }

    /// The closed-loop time derivative of every agent's state.
    pub fn rates(
        &self,
        ws: &mut Workspace<D>,
        t: f64,
        state: &[AgentState<D>],
        out: &mut [AgentState<D>],
    ) -> Result<Extremes> {
        self.evaluate_into(ws, t, state, out, |_, terms| terms.rate)
    }

    /// The law for agent i. Needs `prepare` to have run for this (t, state).
    #[inline(always)]
    fn agent_terms(
        &self,
        ws: &Workspace<D>,
        frame: &Frame<D>,
        t: f64,
        state: &[AgentState<D>],
        i: usize,
    ) -> Result<AgentTerms<D>> {
        let slot = ws.slot(i);
        let d = if ws.disturbance_cached(t, state.len()) {
            ws.disturbance[slot]
        } else {
            plant::disturbance(&self.params.agent(i).1, plant::number(i), t)
        };
        self.agent_terms_at(ws, frame, t, &state[i], (i, slot), d)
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

    /// theta_hat_i(0) (zero while no agent uses the sigma-modification).
    #[inline(always)]
    fn anchor(&self, i: usize) -> Vector2<f64> {
        self.theta_anchor.get(i).copied().unwrap_or_else(Vector2::zeros)
    }

    /// The law for agent i in `agent` (whose T, T' are `ws`'s in `slot`), with the disturbance
    /// d = d_i(t).
    #[inline(always)]
    fn agent_terms_at(
        &self,
        ws: &Workspace<D>,
        frame: &Frame<D>,
        t: f64,
        agent: &AgentState<D>,
        (i, slot): (usize, usize),
        disturbance: f64,
    ) -> Result<AgentTerms<D>> {
        let (gains, plant_params) = self.params.agent(i);
        // The state itself is not checked here: the integrators check every step's result, the
        // bindings every state they are given, and a non-finite stage state gives non-finite rates.
        let position_rate = ws.transformed_rate[slot];
        let region =
            law::region_terms(self.region.shapes(), self.potential, gains.k_g, &ws.transformed[slot], &position_rate);
        let pairs = self.pair_sums(ws, t, slot)?;
        let anchor = self.anchor(i);
        let inputs = AgentInputs {
            gains: &gains,
            plant: &plant_params,
            region: &region,
            pairs: &pairs,
            position_rate,
            disturbance,
        };
        let terms = law::agent_terms(frame, agent, &anchor, &inputs);
        if !terms.rate.is_finite() {
            // Name the first quantity on the way to the rate that overflowed.
            let finite = |v: &SVector<f64, D>| v.iter().all(|x| x.is_finite());
            let what = if !finite(&region.0.force) || !finite(&region.0.force_rate) {
                "region force xi or its rate xi' = H_G T' (the region potential overflowed)"
            } else if !finite(&pairs.rho) || !finite(&pairs.rho_rate) {
                "pair force rho (the collision potential overflowed)"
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
        buffers: &mut Rk4Buffers<D>,
        t: f64,
        t_next: f64,
        state: &mut [AgentState<D>],
    ) -> Result<Extremes> {
        let n = state.len();
        ws.reserve_for_steps(n)?;
        buffers.reserve(n)?;
        let zero = AgentState {
            x: SVector::zeros(),
            v: SVector::zeros(),
            theta_hat: Vector2::zeros(),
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
    fn copy_out(blocks: &[Block<D>], state: &mut [AgentState<D>]) {
        state.par_chunks_mut(AGENT_CHUNK).zip(blocks.par_chunks(AGENT_CHUNK / BLOCK)).for_each(|(agents, blocks)| {
            for (agents, block) in agents.chunks_mut(BLOCK).zip(blocks) {
                for (l, agent) in agents.iter_mut().enumerate() {
                    *agent = block.lane(l);
                }
            }
        });
    }

    /// Makes the next stage's T, T' current and the neighbour list valid for them (their drift was
    /// grown by the pass that computed them).
    fn next_stage(&self, ws: &mut Workspace<D>, frame: &Frame<D>, drift: &Drift<D>) -> Result<()> {
        std::mem::swap(&mut ws.transformed, &mut ws.next_transformed);
        std::mem::swap(&mut ws.transformed_rate, &mut ws.next_transformed_rate);
        let range = self.collision.sensing_range();
        // Not renumbered mid-step: the RK4 buffers hold the step's stages by slot.
        let numbering = Numbering { numbers: &ws.order };
        ws.neighbours.update_with_drift(&ws.transformed, &frame.a, &frame.a_inv, range, drift, numbering)?;
        Ok(())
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
        buffers: &mut Rk4Buffers<D>,
        state: &mut [AgentState<D>],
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
        let start: Vec<&mut [Block<D>]> = if start_kept {
            buffers.start.chunks_mut(AGENT_CHUNK / BLOCK).collect()
        } else {
            (0..chunks).map(|_| <&mut [Block<D>]>::default()).collect()
        };
        // The last pass with agent i in slot i finishes the step in place: each chunk owns its
        // agents' states, and keeps each agent's y in the stage in its stead (restored below if the
        // pass fails). Every chunk runs every one of its agents, failed or not, so after the pass
        // every slot's stage holds y. (A panic in the pass, a bug, would leave the state part
        // finished.)
        let in_place = matches!(update, StageUpdate::Last { .. }) && ws.order.is_empty();
        let (y, own_y): (&[AgentState<D>], Vec<&mut [AgentState<D>]>) = if in_place {
            (&[], state.chunks_mut(AGENT_CHUNK).collect())
        } else {
            (&*state, (0..chunks).map(|_| <&mut [AgentState<D>]>::default()).collect())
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
                self.pass_chunk_on(path, &pass, &mut chunk)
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

    /// [`ClosedLoop::pass_chunk`] compiled for `path`'s instructions.
    fn pass_chunk_on(&self, path: CpuPath, pass: &Pass<'_, D>, chunk: &mut Chunk<'_, D>) -> ChunkOutcome<D> {
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx2")]
            fn avx2<const D: usize>(
                cl: &ClosedLoop<D>,
                pass: &Pass<'_, D>,
                chunk: &mut Chunk<'_, D>,
            ) -> ChunkOutcome<D> {
                cl.pass_chunk::<true, true, false>(pass, chunk)
            }
            #[target_feature(enable = "avx512f")]
            fn avx512<const D: usize>(
                cl: &ClosedLoop<D>,
                pass: &Pass<'_, D>,
                chunk: &mut Chunk<'_, D>,
            ) -> ChunkOutcome<D> {
                cl.pass_chunk::<true, true, true>(pass, chunk)
            }
            match path {
                // SAFETY: `cpu_path` returns these paths only where the CPU has the features.
                CpuPath::Avx2 => return unsafe { avx2(self, pass, chunk) },
                CpuPath::Avx512 => return unsafe { avx512(self, pass, chunk) },
                _ => {}
            }
        }
        match path {
            CpuPath::Scalar => self.pass_chunk::<false, false, false>(pass, chunk),
            _ => self.pass_chunk::<true, false, false>(pass, chunk),
        }
    }

    /// One chunk of a fused pass, a whole block of BLOCK agents at a time in lanes (`LANES`) and the
    /// rest one by one (all one by one without `LANES`). A block that fails in any way is redone one
    /// by one, which finds the same failure the scalar path reports (a law error before a state
    /// error); after a failure the chunk's remaining agents go one by one too, so that the failure
    /// kept is the lowest-numbered agent's whatever the slots' order. `AVX`: compiled for a path with
    /// AVX2, whose lanes may use its instructions directly ([`lanes::gather_run`]); `AVX512`: compiled
    /// for the AVX-512 path, whose pair loops read the neighbours one value at a time
    /// ([`lanes::load_alone`]).
    #[inline(always)]
    fn pass_chunk<const LANES: bool, const AVX: bool, const AVX512: bool>(
        &self,
        pass: &Pass<'_, D>,
        chunk: &mut Chunk<'_, D>,
    ) -> ChunkOutcome<D> {
        let mut outcome = ChunkOutcome::new();
        let n = chunk.next_t.len();
        let mut k = 0;
        if LANES {
            let lanes = LaneConstants::<D, BLOCK>::new(self, pass);
            // The blocks' drift, lane by lane: folded into the outcome's once, at the chunk's end.
            // Reached through `black_box`, so that the boxes stay whole lane values in memory: as a
            // plain local they were split into pairs of lanes, each loaded, grown and stored apart.
            let mut lane_drift_boxes = Drift::<D, Lanes<BLOCK>>::none();
            let lane_drift = std::hint::black_box(&mut lane_drift_boxes);
            while k + BLOCK <= n {
                self.prefetch_block(pass, chunk, k + PREFETCH_AHEAD * BLOCK);
                if outcome.failure.is_some()
                    || !self.lane_block::<AVX, AVX512>(pass, &lanes, chunk, k, &mut outcome, lane_drift)
                {
                    for l in 0..BLOCK {
                        self.scalar_agent(pass, chunk, k + l, &mut outcome);
                    }
                }
                k += BLOCK;
            }
            outcome.drift = outcome.drift.merged(&lane_drift.folded());
        }
        while k < n {
            self.scalar_agent(pass, chunk, k, &mut outcome);
            k += 1;
        }
        outcome
    }

    /// Prefetches what the block of slots `chunk.first + k ..` reads and writes in a fused pass.
    #[inline(always)]
    fn prefetch_block(&self, pass: &Pass<'_, D>, chunk: &Chunk<'_, D>, k: usize) {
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
    fn scalar_agent(&self, pass: &Pass<'_, D>, chunk: &mut Chunk<'_, D>, k: usize, outcome: &mut ChunkOutcome<D>) {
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
        let terms = match self.agent_terms_at(pass.ws, pass.frame, pass.t, &agent, (i, slot), d) {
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
    fn stage_disturbance(&self, pass: &Pass<'_, D>, chunk: &mut Chunk<'_, D>, k: usize) -> f64 {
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
    fn lane_block<const AVX: bool, const AVX512: bool>(
        &self,
        pass: &Pass<'_, D>,
        lanes: &LaneConstants<D, BLOCK>,
        chunk: &mut Chunk<'_, D>,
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
        // Referenced, not copied: the splatted gains and plant are 13 lane values, which a copy per
        // block moved through memory.
        let gathered;
        let (gains, plant) = match &lanes.uniform {
            Some((gains, plant)) => (gains, plant),
            None => {
                let rows: [(Gains, PlantParams); W] = std::array::from_fn(|l| self.params.agent(agent_of[l]));
                gathered = (Gains::gather(|l| rows[l].0), PlantParams::gather(|l| rows[l].1));
                (&gathered.0, &gathered.1)
            }
        };
        let (region, violation) =
            law::region_terms(self.region.shapes(), self.potential, gains.k_g, position, position_rate);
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
            let d = plant::disturbance(plant, Lanes::from_fn(|l| plant::number(agent_of[l])), pass.t);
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
                let own_y: &[AgentState<D>; W] = own_y.try_into().expect("a whole block");
                Block::<D>::gather(|l| own_y[l])
            } else {
                Block::<D>::gather(|l| pass.y[agent_of[l]])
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
        let inputs = LawInputs {
            gains,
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
                lanes::gather(|l| self.theta_anchor[agent_of[l]])
            },
        };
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
            }
        }
        true
    }

    /// [`ClosedLoop::pair_sums`] of the W agents whose list rows are the entries `rows` of
    /// [`NeighbourList::rows`], in lanes:
    /// entry m of every lane's row at once (lanes whose row is shorter sit out), in each row's order,
    /// so each lane's sums are the scalar ones bit for bit. None when a pair has collided (the scalar
    /// path then names it). The pair energy is summed only with `ENERGY` (a fused pass does not report
    /// it), the nearest neighbour only with `NEAREST` (of the fused passes, only the observed one
    /// reports it).
    #[inline(always)]
    fn lane_pair_sums<const W: usize, const NEAREST: bool, const ENERGY: bool, const AVX512: bool>(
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
                // Checked, the row's bound and the index cost a compare and a branch or a select per
                // lane and entry: 4 % (2-D) to 6 % (3-D) of the pass's instructions.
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

    /// Agent i's part of the Lyapunov function (B5), see [`law::lyapunov_part`].
    pub fn lyapunov_part(&self, i: usize, agent: &AgentState<D>, terms: &AgentTerms<D>) -> f64 {
        let (gains, plant) = self.params.agent(i);
        law::lyapunov_part(&gains, &plant, agent, terms)
    }
}
