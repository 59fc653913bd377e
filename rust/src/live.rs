//! The control law of [`law`] as a real controller runs it: at a fixed rate, on measured
//! states, holding its estimates in discrete time; and the sampled-data loop that simulates one.
//!
//! - [`SwarmController`]: a base station's controller of every robot. It finds the neighbours itself
//!   (the simulator's cell-list broadphase, kept as a Verlet list) and returns every robot's input.
//! - [`RobotController`]: one robot's on-board controller, given the neighbours it can see.
//! - [`SampledData`]: the simulator's stepper for a sampled-data loop: the input computed at each tick
//!   from a (noisy) measurement, held (zero-order hold) while RK4 integrates the plant, delivered
//!   `latency` periods late.
//!
//! Exactness: for the same inputs, [`RobotController`] returns bitwise what [`SwarmController`]
//! returns for its robot, whatever the order of the neighbours it is given and however many beyond
//! its sensing range, because both sum the pair terms over the in-range neighbours in one canonical
//! order that does not depend on indices ([`CanonicalPairs`]): by q = |dT|^2, then the components of
//! dT, then those of dT'. Neighbours with equal keys have equal terms, so ties cannot change the sum.
//!
//! The estimate rule over one control period h ([`advance_estimates`]), from the rates of the last
//! command: theta_hat += h theta_hat', beta_hat += h beta_hat' (explicit Euler), and
//! delta = delta_min + (delta - delta_min) exp(-k_delta h), the exact solution of
//! delta' = -k_delta (delta - delta_min). The disturbance acts on the plant, not on the controller:
//! the controllers return tau only.
//!
//! Theory: docs/theory.md, section 13 (sampled-data).

use crate::engine::{ClosedLoop, Extremes, Workspace, AGENT_CHUNK};
use crate::error::{check_finite, check_non_negative, check_positive, filled, reserve, Error, Result};
use crate::law::{self, AgentInputs, AgentTerms, Gains, PairSums};
use crate::motion::Frame;
use crate::neighbours::NeighbourList;
use crate::plant::{self, PlantParams};
use crate::potentials::CollisionPotential;
use crate::state::AgentState;
use nalgebra::{SVector, Vector2};
use rayon::prelude::*;
use std::cmp::Ordering;
use std::sync::atomic::{AtomicBool, Ordering as AtomicOrdering};

/// One robot's estimates, held by its controller: theta_hat = [M_hat, eta_hat], beta_hat, delta.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimates {
    /// theta_hat = [M_hat, eta_hat]
    pub theta_hat: Vector2<f64>,
    /// beta_hat
    pub beta_hat: f64,
    /// delta
    pub delta: f64,
}

impl Estimates {
    /// The estimates of a closed-loop state.
    pub fn of<const D: usize>(agent: &AgentState<D>) -> Self {
        Self { theta_hat: agent.theta_hat, beta_hat: agent.beta_hat, delta: agent.delta }
    }

    fn is_finite(&self) -> bool {
        self.theta_hat[0].is_finite()
            & self.theta_hat[1].is_finite()
            & self.beta_hat.is_finite()
            & self.delta.is_finite()
    }

    /// Finite, beta_hat >= 0 and delta >= 0 (the rules of a scenario's initial estimates); robot `i`
    /// is named in the error.
    fn check(&self, i: usize) -> Result<()> {
        for (name, value, least) in [
            ("theta_hat", self.theta_hat[0], f64::NEG_INFINITY),
            ("theta_hat", self.theta_hat[1], f64::NEG_INFINITY),
            ("beta_hat", self.beta_hat, 0.0),
            ("delta", self.delta, 0.0),
        ] {
            if !(value.is_finite() && value >= least) {
                let expected = if least == 0.0 { "finite values >= 0" } else { "finite values" };
                return Err(Error::invalid(name, expected, format!("{value:?} at robot {i}")));
            }
        }
        Ok(())
    }
}

/// theta_hat' and beta_hat' of one robot from its last command (delta's decay needs no rate).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EstimateRates {
    /// theta_hat'
    pub theta_hat: Vector2<f64>,
    /// beta_hat'
    pub beta_hat: f64,
}

impl EstimateRates {
    fn of<const D: usize>(terms: &AgentTerms<D>) -> Self {
        Self { theta_hat: terms.rate.theta_hat, beta_hat: terms.rate.beta_hat }
    }
}

/// The estimates after one control period `h` (the module doc's rule):
/// theta_hat + h theta_hat', beta_hat + h beta_hat', delta_min + (delta - delta_min) exp(-k_delta h).
#[inline]
pub fn advance_estimates(gains: &Gains, estimates: &Estimates, rates: &EstimateRates, h: f64) -> Estimates {
    Estimates {
        theta_hat: estimates.theta_hat + rates.theta_hat * h,
        beta_hat: estimates.beta_hat + rates.beta_hat * h,
        delta: gains.delta_min + (estimates.delta - gains.delta_min) * (-gains.k_delta * h).exp(),
    }
}

/// T = A (x - x_o) and T' = A' (x - x_o) + A (x' - x_o'), written as the engine writes them.
#[inline(always)]
fn transform<const D: usize>(
    frame: &Frame<D>,
    x: &SVector<f64, D>,
    v: &SVector<f64, D>,
) -> (SVector<f64, D>, SVector<f64, D>) {
    let dx = x - frame.center;
    (frame.a * dx, frame.a_rate * dx + frame.a * (v - frame.center_rate))
}

/// Row `i` of a row-major array of D columns.
#[inline(always)]
fn row<const D: usize>(values: &[f64], i: usize) -> SVector<f64, D> {
    SVector::from_column_slice(&values[i * D..(i + 1) * D])
}

/// Checks that `values` holds `rows` rows of D finite numbers.
fn check_rows<const D: usize>(name: &str, values: &[f64], rows: usize) -> Result<()> {
    if values.len() != rows * D {
        return Err(Error::invalid(
            name,
            format!("{rows} rows of {D} values (row-major)"),
            format!("{} values", values.len()),
        ));
    }
    match values.iter().position(|v| !v.is_finite()) {
        Some(k) => {
            Err(Error::invalid(name, "finite values", format!("{:?} at row {}, column {}", values[k], k / D, k % D)))
        }
        None => Ok(()),
    }
}

/// A neighbour in range as one robot sees it: q = |dT|^2, dT = T_i - T_j, dT' = T_i' - T_j', and
/// where it came from (for an error message only).
#[derive(Debug, Clone, Copy)]
struct Pair<const D: usize> {
    q: f64,
    offset: SVector<f64, D>,
    rate: SVector<f64, D>,
    source: usize,
}

/// Lexicographic order of two vectors' components (total order on floats).
fn lexicographic<const D: usize>(a: &SVector<f64, D>, b: &SVector<f64, D>) -> Ordering {
    for k in 0..D {
        match a[k].total_cmp(&b[k]) {
            Ordering::Equal => continue,
            unequal => return unequal,
        }
    }
    Ordering::Equal
}

/// The canonical order of the pair sum: q, then dT, then dT'. Index-free, so every robot's sum is
/// the same whoever lists its neighbours and in whatever order.
fn canonical<const D: usize>(a: &Pair<D>, b: &Pair<D>) -> Ordering {
    a.q.total_cmp(&b.q).then_with(|| lexicographic(&a.offset, &b.offset)).then_with(|| lexicographic(&a.rate, &b.rate))
}

/// One robot's neighbours within the sensing range, summed in the canonical order (module doc). The
/// buffer is kept between calls, so a warmed-up controller does not allocate.
#[derive(Debug, Clone, Default)]
pub struct CanonicalPairs<const D: usize> {
    pairs: Vec<Pair<D>>,
}

/// Why one robot's law could not be evaluated.
enum Refusal {
    /// the neighbour `source` (as pushed) is at q <= r^2, the nearest such
    Collision { source: usize, q: f64 },
    /// tau or an estimate's rate is not finite
    NonFinite,
}

impl<const D: usize> CanonicalPairs<D> {
    /// No pairs gathered yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Forgets the neighbours (keeps the buffer).
    pub fn clear(&mut self) {
        self.pairs.clear();
    }

    /// Adds neighbour `source` at dT = T_i - T_j with dT' = T_i' - T_j' if it is within the sensing
    /// range (q < R^2); one beyond it is ignored, as the law ignores it.
    pub fn push(
        &mut self,
        collision: &CollisionPotential,
        offset: SVector<f64, D>,
        rate: SVector<f64, D>,
        source: usize,
    ) -> Result<()> {
        let q = offset.norm_squared();
        if q >= collision.range_squared() {
            return Ok(());
        }
        if self.pairs.len() == self.pairs.capacity() {
            let more = self.pairs.len().max(16);
            reserve("a robot's neighbours in range", &mut self.pairs, more)?;
        }
        self.pairs.push(Pair { q, offset, rate, source });
        Ok(())
    }

    /// rho_i, rho_i' and the pair energy, summed with [`PairSums::add`] in the canonical order.
    /// `Err((source, q))`: the nearest neighbour at or inside the minimum distance.
    fn sum(&mut self, collision: &CollisionPotential) -> std::result::Result<PairSums<D>, (usize, f64)> {
        // An unstable sort allocates nothing; equal keys are equal terms, so it is deterministic.
        self.pairs.sort_unstable_by(canonical);
        let mut sums = PairSums::empty();
        for pair in &self.pairs {
            sums.add(collision, &pair.offset, &pair.rate).map_err(|q| (pair.source, q))?;
        }
        Ok(sums)
    }
}

/// What one robot's law needs besides its neighbours: its measured state, estimates and anchor.
struct Robot<'a, const D: usize> {
    gains: &'a Gains,
    plant: &'a PlantParams,
    x: SVector<f64, D>,
    v: SVector<f64, D>,
    estimates: &'a Estimates,
    /// theta_hat(0), the anchor of the sigma-modification
    anchor: &'a Vector2<f64>,
    /// T_i, T_i'
    position: SVector<f64, D>,
    position_rate: SVector<f64, D>,
}

/// tau_i and the estimates' rates of one robot (with `pairs` filled): the region terms at T_i, the
/// pair sums in canonical order and [`law::agent_terms`]. The controller does not know the
/// disturbance; it enters the law only through the plant's acceleration (unused here), so it is 0.
fn robot_command<const D: usize>(
    closed_loop: &ClosedLoop<D>,
    frame: &Frame<D>,
    robot: &Robot<'_, D>,
    pairs: &mut CanonicalPairs<D>,
) -> std::result::Result<(SVector<f64, D>, EstimateRates), Refusal> {
    let sums = pairs.sum(closed_loop.collision()).map_err(|(source, q)| Refusal::Collision { source, q })?;
    let region = law::region_terms(
        closed_loop.region().shapes(),
        closed_loop.potential(),
        robot.gains.k_g,
        &robot.position,
        &robot.position_rate,
    );
    let inputs = AgentInputs {
        gains: robot.gains,
        plant: robot.plant,
        region: &region,
        pairs: &sums,
        position_rate: robot.position_rate,
        disturbance: 0.0,
    };
    let agent = AgentState {
        x: robot.x,
        v: robot.v,
        theta_hat: robot.estimates.theta_hat,
        beta_hat: robot.estimates.beta_hat,
        delta: robot.estimates.delta,
    };
    let terms = law::agent_terms(frame, &agent, robot.anchor, &inputs);
    let rates = EstimateRates::of(&terms);
    let finite = terms.tau.iter().all(|v| v.is_finite())
        & rates.theta_hat[0].is_finite()
        & rates.theta_hat[1].is_finite()
        & rates.beta_hat.is_finite();
    if !finite {
        return Err(Refusal::NonFinite);
    }
    Ok((terms.tau, rates))
}

/// Checks that a controller can hold `initial`'s estimates for `closed_loop`'s robots.
fn initial_estimates<const D: usize>(closed_loop: &ClosedLoop<D>, initial: &[AgentState<D>]) -> Result<Vec<Estimates>> {
    if initial.len() != closed_loop.len() || initial.is_empty() {
        return Err(Error::invalid(
            "initial state",
            format!("{} robots, as many as the parameters (at least 1)", closed_loop.len()),
            initial.len(),
        ));
    }
    let mut estimates = Vec::new();
    reserve("the estimates", &mut estimates, initial.len())?;
    estimates.extend(initial.iter().map(Estimates::of));
    for (i, e) in estimates.iter().enumerate() {
        e.check(i)?;
    }
    Ok(estimates)
}

/// Every robot's state seen at one command: what the parallel rows read.
struct Measured<'a, const D: usize> {
    closed_loop: &'a ClosedLoop<D>,
    frame: &'a Frame<D>,
    t: f64,
    x: &'a [f64],
    v: &'a [f64],
    transformed: &'a [SVector<f64, D>],
    transformed_rate: &'a [SVector<f64, D>],
    neighbours: &'a NeighbourList<D>,
    estimates: &'a [Estimates],
    anchors: &'a [Vector2<f64>],
}

impl<const D: usize> Measured<'_, D> {
    /// Robot i's input and rates, its neighbours gathered from the list into `pairs`.
    #[inline(always)]
    fn row(&self, i: usize, pairs: &mut CanonicalPairs<D>) -> Result<(SVector<f64, D>, EstimateRates)> {
        let collision = self.closed_loop.collision();
        let (position, position_rate) = (self.transformed[i], self.transformed_rate[i]);
        pairs.clear();
        for &j in self.neighbours.of(i) {
            let j = j as usize;
            pairs.push(collision, position - self.transformed[j], position_rate - self.transformed_rate[j], j)?;
        }
        let (gains, plant) = self.closed_loop.params().agent(i);
        let robot = Robot {
            gains: &gains,
            plant: &plant,
            x: row(self.x, i),
            v: row(self.v, i),
            estimates: &self.estimates[i],
            anchor: &self.anchors[i],
            position,
            position_rate,
        };
        robot_command(self.closed_loop, self.frame, &robot, pairs).map_err(|refusal| match refusal {
            Refusal::Collision { source: j, q } => Error::Collision {
                first: i.min(j),
                second: i.max(j),
                time: self.t,
                distance: q.sqrt(),
                min_distance: collision.min_distance(),
            },
            Refusal::NonFinite => Error::NonFinite { what: "control input", agent: i, time: self.t },
        })
    }
}

/// The controller of a whole swarm, run by a base station: region, gains, every robot's estimates.
///
/// `command` returns every robot's tau from measured positions and velocities using the estimates
/// held (it changes no estimate); `update` advances the estimates over one control period from the
/// rates of the last command. Buffers are kept between calls: once warmed up, a command allocates
/// only when the neighbour list is rebuilt (when robots have moved by more than the
/// skin) or a robot has more neighbours in range than ever before.
#[derive(Debug, Clone)]
pub struct SwarmController<const D: usize> {
    closed_loop: ClosedLoop<D>,
    /// theta_hat(0) of each robot (the scenario's), the anchor of the sigma-modification
    anchors: Vec<Vector2<f64>>,
    estimates: Vec<Estimates>,
    /// the estimates an update computes before it commits them
    next_estimates: Vec<Estimates>,
    /// the rates of the last command, and those of a command being computed
    rates: Vec<EstimateRates>,
    pending_rates: Vec<EstimateRates>,
    /// the time of the last command, if one came since the last update
    commanded_at: Option<f64>,
    /// the inputs of the last command, and those of a command being computed
    tau: Vec<SVector<f64, D>>,
    pending_tau: Vec<SVector<f64, D>>,
    transformed: Vec<SVector<f64, D>>,
    transformed_rate: Vec<SVector<f64, D>>,
    neighbours: NeighbourList<D>,
    /// one neighbour buffer per chunk of robots
    scratch: Vec<CanonicalPairs<D>>,
}

impl<const D: usize> SwarmController<D> {
    /// A controller of `closed_loop`'s robots holding `initial`'s estimates (x and v are not used:
    /// they come with each command).
    pub fn new(closed_loop: ClosedLoop<D>, initial: &[AgentState<D>]) -> Result<Self> {
        let estimates = initial_estimates(&closed_loop, initial)?;
        let n = estimates.len();
        let mut anchors = Vec::new();
        reserve("theta_hat(0)", &mut anchors, n)?;
        anchors.extend(initial.iter().map(|a| a.theta_hat));
        let chunks = n.div_ceil(AGENT_CHUNK);
        let skin = crate::neighbours::SKIN_FRACTION * closed_loop.collision().sensing_range();
        Ok(Self {
            anchors,
            next_estimates: estimates.clone(),
            estimates,
            rates: filled("the estimates' rates", n, EstimateRates::default())?,
            pending_rates: filled("the estimates' rates", n, EstimateRates::default())?,
            commanded_at: None,
            tau: filled("tau", n, SVector::zeros())?,
            pending_tau: filled("tau", n, SVector::zeros())?,
            transformed: filled("T", n, SVector::zeros())?,
            transformed_rate: filled("T'", n, SVector::zeros())?,
            neighbours: NeighbourList::new(skin),
            scratch: filled("the neighbour buffers", chunks, CanonicalPairs::new())?,
            closed_loop,
        })
    }

    /// Number of robots.
    pub fn len(&self) -> usize {
        self.estimates.len()
    }

    /// Whether there are no robots (never: a controller has at least one).
    pub fn is_empty(&self) -> bool {
        self.estimates.is_empty()
    }

    /// The closed loop (region, potentials, gains) this controller runs.
    pub fn closed_loop(&self) -> &ClosedLoop<D> {
        &self.closed_loop
    }

    /// Every robot's tau at time t from measured positions `x` and velocities `v` (row-major, N rows
    /// of D), with the estimates held. The estimates' rates are kept for the next [`update`](Self::update).
    /// On error nothing changes (a collision names the lowest-numbered robot that has one).
    pub fn command(&mut self, t: f64, x: &[f64], v: &[f64]) -> Result<&[SVector<f64, D>]> {
        check_finite("t", t)?;
        let n = self.len();
        check_rows::<D>("x", x, n)?;
        check_rows::<D>("v", v, n)?;
        let frame = self.closed_loop.region().motion().frame(t);
        let chunk = AGENT_CHUNK * D;
        (self.transformed.par_chunks_mut(AGENT_CHUNK), self.transformed_rate.par_chunks_mut(AGENT_CHUNK))
            .into_par_iter()
            .zip(x.par_chunks(chunk).zip(v.par_chunks(chunk)))
            .for_each(|((t_out, t_rate_out), (x, v))| {
                for k in 0..t_out.len() {
                    (t_out[k], t_rate_out[k]) = transform(&frame, &row(x, k), &row(v, k));
                }
            });
        let range = self.closed_loop.collision().sensing_range();
        self.neighbours.update(&self.transformed, &frame.a, &frame.a_inv, range)?;

        let measured = Measured {
            closed_loop: &self.closed_loop,
            frame: &frame,
            t,
            x,
            v,
            transformed: &self.transformed,
            transformed_rate: &self.transformed_rate,
            neighbours: &self.neighbours,
            estimates: &self.estimates,
            anchors: &self.anchors,
        };
        // As in the engine: fixed chunks, a plain loop inside, and a failure only raises a flag; the
        // error of the lowest-numbered failing robot is found again below.
        let failed = AtomicBool::new(false);
        (
            self.pending_tau.par_chunks_mut(AGENT_CHUNK),
            self.pending_rates.par_chunks_mut(AGENT_CHUNK),
            self.scratch.par_iter_mut(),
        )
            .into_par_iter()
            .enumerate()
            .for_each(|(c, (tau, rates, pairs))| {
                for k in 0..tau.len() {
                    match measured.row(c * AGENT_CHUNK + k, pairs) {
                        Ok((tau_i, rates_i)) => (tau[k], rates[k]) = (tau_i, rates_i),
                        Err(_) => failed.store(true, AtomicOrdering::Relaxed),
                    }
                }
            });
        if failed.into_inner() {
            for i in 0..n {
                measured.row(i, &mut self.scratch[0])?;
            }
        }
        std::mem::swap(&mut self.tau, &mut self.pending_tau);
        std::mem::swap(&mut self.rates, &mut self.pending_rates);
        self.commanded_at = Some(t);
        Ok(&self.tau)
    }

    /// The inputs of the last successful command.
    pub fn last_command(&self) -> &[SVector<f64, D>] {
        &self.tau
    }

    /// Whether a command came since the last update (an update needs one).
    pub fn commanded(&self) -> bool {
        self.commanded_at.is_some()
    }

    /// Advances every robot's estimates over one control period `dt` by [`advance_estimates`] with
    /// the rates of the last command. Needs a command since the last update; on error nothing changes.
    pub fn update(&mut self, dt: f64) -> Result<()> {
        check_positive("dt", dt)?;
        let Some(t) = self.commanded_at else {
            return Err(Error::invalid("update", "a command since the last update", "none"));
        };
        let closed_loop = &self.closed_loop;
        (
            self.next_estimates.par_chunks_mut(AGENT_CHUNK),
            self.estimates.par_chunks(AGENT_CHUNK),
            self.rates.par_chunks(AGENT_CHUNK),
        )
            .into_par_iter()
            .enumerate()
            .for_each(|(c, (next, now, rates))| {
                for k in 0..next.len() {
                    let (gains, _) = closed_loop.params().agent(c * AGENT_CHUNK + k);
                    next[k] = advance_estimates(&gains, &now[k], &rates[k], dt);
                }
            });
        if let Some(i) = self.next_estimates.iter().position(|e| !e.is_finite()) {
            return Err(Error::NonFinite { what: "estimate", agent: i, time: t + dt });
        }
        std::mem::swap(&mut self.estimates, &mut self.next_estimates);
        self.commanded_at = None;
        Ok(())
    }

    /// Every robot's estimates.
    pub fn estimates(&self) -> &[Estimates] {
        &self.estimates
    }

    /// Replaces every robot's estimates (finite, beta_hat >= 0, delta >= 0). The rates of the last
    /// command belonged to the old estimates, so the next update needs a new command.
    pub fn set_estimates(&mut self, estimates: &[Estimates]) -> Result<()> {
        if estimates.len() != self.len() {
            return Err(Error::invalid("estimates", format!("{} robots", self.len()), estimates.len()));
        }
        for (i, e) in estimates.iter().enumerate() {
            e.check(i)?;
        }
        self.estimates.copy_from_slice(estimates);
        self.commanded_at = None;
        Ok(())
    }
}

/// The controller of one robot, for its on-board computer: its gains, its estimates, and the
/// neighbours it can see at each command. For the same inputs it returns bitwise what
/// [`SwarmController`] returns for this robot (module doc).
#[derive(Debug, Clone)]
pub struct RobotController<const D: usize> {
    closed_loop: ClosedLoop<D>,
    index: usize,
    gains: Gains,
    plant: PlantParams,
    anchor: Vector2<f64>,
    estimates: Estimates,
    rates: EstimateRates,
    commanded_at: Option<f64>,
    pairs: CanonicalPairs<D>,
}

impl<const D: usize> RobotController<D> {
    /// The controller of robot `index` of `closed_loop`, holding its estimates of `initial`.
    pub fn new(closed_loop: ClosedLoop<D>, initial: &[AgentState<D>], index: usize) -> Result<Self> {
        if index >= closed_loop.len() {
            return Err(Error::invalid("i", format!("a robot index in [0, {})", closed_loop.len()), index));
        }
        let estimates = initial_estimates(&closed_loop, initial)?[index];
        let (gains, plant) = closed_loop.params().agent(index);
        Ok(Self {
            index,
            gains,
            plant,
            anchor: initial[index].theta_hat,
            estimates,
            rates: EstimateRates::default(),
            commanded_at: None,
            pairs: CanonicalPairs::new(),
            closed_loop,
        })
    }

    /// The robot's number in the scenario.
    pub fn index(&self) -> usize {
        self.index
    }

    /// The robot's tau at time t from its measured x, v and its neighbours' (row-major, K rows of D,
    /// any order; those at |T_i - T_j| >= sensing range are ignored). The rates are kept for the next
    /// update. A collision names this robot and, as `second`, the neighbour's row in `neighbour_x`.
    /// On error nothing changes.
    pub fn command(
        &mut self,
        t: f64,
        x: &[f64],
        v: &[f64],
        neighbour_x: &[f64],
        neighbour_v: &[f64],
    ) -> Result<SVector<f64, D>> {
        check_finite("t", t)?;
        check_rows::<D>("x", x, 1)?;
        check_rows::<D>("v", v, 1)?;
        let rows = neighbour_x.len() / D;
        if !neighbour_x.len().is_multiple_of(D) {
            return Err(Error::invalid(
                "neighbour_x",
                format!("rows of {D} values"),
                format!("{} values", neighbour_x.len()),
            ));
        }
        check_rows::<D>("neighbour_x", neighbour_x, rows)?;
        check_rows::<D>("neighbour_v", neighbour_v, rows)?;
        let frame = self.closed_loop.region().motion().frame(t);
        let (x, v) = (row::<D>(x, 0), row::<D>(v, 0));
        let (position, position_rate) = transform(&frame, &x, &v);
        let collision = *self.closed_loop.collision();
        self.pairs.clear();
        for k in 0..rows {
            let (other, other_rate) = transform(&frame, &row(neighbour_x, k), &row(neighbour_v, k));
            self.pairs.push(&collision, position - other, position_rate - other_rate, k)?;
        }
        let robot = Robot {
            gains: &self.gains,
            plant: &self.plant,
            x,
            v,
            estimates: &self.estimates,
            anchor: &self.anchor,
            position,
            position_rate,
        };
        let (tau, rates) =
            robot_command(&self.closed_loop, &frame, &robot, &mut self.pairs).map_err(|refusal| match refusal {
                Refusal::Collision { source, q } => Error::Collision {
                    first: self.index,
                    second: source,
                    time: t,
                    distance: q.sqrt(),
                    min_distance: collision.min_distance(),
                },
                Refusal::NonFinite => Error::NonFinite { what: "control input", agent: self.index, time: t },
            })?;
        self.rates = rates;
        self.commanded_at = Some(t);
        Ok(tau)
    }

    /// Whether a command came since the last update (an update needs one).
    pub fn commanded(&self) -> bool {
        self.commanded_at.is_some()
    }

    /// Advances the estimates over one control period `dt` ([`advance_estimates`], the rates of the
    /// last command). Needs a command since the last update; on error nothing changes.
    pub fn update(&mut self, dt: f64) -> Result<()> {
        check_positive("dt", dt)?;
        let Some(t) = self.commanded_at else {
            return Err(Error::invalid("update", "a command since the last update", "none"));
        };
        let next = advance_estimates(&self.gains, &self.estimates, &self.rates, dt);
        if !next.is_finite() {
            return Err(Error::NonFinite { what: "estimate", agent: self.index, time: t + dt });
        }
        self.estimates = next;
        self.commanded_at = None;
        Ok(())
    }

    /// The robot's estimates.
    pub fn estimates(&self) -> &Estimates {
        &self.estimates
    }

    /// Replaces the estimates (finite, beta_hat >= 0, delta >= 0); the next update needs a new command.
    pub fn set_estimates(&mut self, estimates: Estimates) -> Result<()> {
        estimates.check(self.index)?;
        self.estimates = estimates;
        self.commanded_at = None;
        Ok(())
    }
}

/// splitmix64's output function: a 64-bit mix with full avalanche.
#[inline]
fn splitmix64(z: u64) -> u64 {
    let z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    let z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A standard normal number keyed by (seed, tick, agent, component): the same for any thread count
/// or order of evaluation. Box-Muller, z = sqrt(-2 ln u1) cos(2 pi u2), with u1 in (0, 1] and u2 in
/// [0, 1) from two splitmix64 hashes of the key.
pub fn keyed_gaussian(seed: u64, tick: u64, agent: u64, component: u64) -> f64 {
    let key = splitmix64(splitmix64(splitmix64(splitmix64(seed) ^ tick) ^ agent) ^ component);
    let unit = |bits: u64| (bits >> 11) as f64 / (1u64 << 53) as f64;
    let u1 = 1.0 - unit(key);
    let u2 = unit(splitmix64(key));
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// One classical RK4 step of agent i's plant alone, x' = v, v' = (tau - eta v - d(t)) / M with tau
/// held and d(t) = a sin(w (i+1) t) at each stage time, summed as [`crate::integrator::Rk4`] sums.
#[inline(always)]
fn plant_step<const D: usize>(
    p: &PlantParams,
    i: usize,
    (t, t_next): (f64, f64),
    (x, v): (&SVector<f64, D>, &SVector<f64, D>),
    tau: &SVector<f64, D>,
) -> (SVector<f64, D>, SVector<f64, D>) {
    let dt = t_next - t;
    let t_mid = t + 0.5 * dt;
    let acceleration =
        |t: f64, v: &SVector<f64, D>| plant::acceleration(p, tau, v, plant::disturbance(p, plant::number(i), t));
    let k1 = (*v, acceleration(t, v));
    let v2 = v + k1.1 * (0.5 * dt);
    let k2 = (v2, acceleration(t_mid, &v2));
    let v3 = v + k2.1 * (0.5 * dt);
    let k3 = (v3, acceleration(t_mid, &v3));
    let v4 = v + k3.1 * dt;
    let k4 = (v4, acceleration(t_next, &v4));
    let w = dt / 6.0;
    let sum_x = (k1.0 + k2.0 * 2.0) + k3.0 * 2.0;
    let sum_v = (k1.1 + k2.1 * 2.0) + k3.1 * 2.0;
    (x + (sum_x + k4.0) * w, v + (sum_v + k4.1) * w)
}

/// The sampled-data loop's stepper: the controller runs every `period_steps` simulation steps on a
/// measurement of the state (seeded Gaussian noise on x and v), its input is held (zero-order hold)
/// and reaches the plant `latency` periods later (zero input before the first command arrives),
/// and its estimates advance at the end of each period by [`advance_estimates`].
#[derive(Debug, Clone)]
pub struct SampledData<const D: usize> {
    period_steps: usize,
    measurement_noise: f64,
    latency: usize,
    seed: u64,
    /// the state the controller sees at a tick
    measured: Vec<AgentState<D>>,
    /// tau and the estimates' rates computed at the last tick
    commands: Vec<(SVector<f64, D>, EstimateRates)>,
    /// the estimates' rates in force for the current period
    rates: Vec<EstimateRates>,
    /// the input held on the plant, and the one a tick is about to apply
    applied: Vec<SVector<f64, D>>,
    pending: Vec<SVector<f64, D>>,
    /// `latency` blocks of N: block k % latency holds the command of tick k until tick k + latency
    queue: Vec<SVector<f64, D>>,
    /// the state after a step, before it is committed
    next: Vec<AgentState<D>>,
    /// the step of the last tick
    last_tick: Option<usize>,
}

impl<const D: usize> SampledData<D> {
    /// A stepper for `n` agents; every buffer is reserved here (an OutOfMemory error otherwise).
    pub fn new(period_steps: usize, measurement_noise: f64, latency: usize, seed: u64, n: usize) -> Result<Self> {
        if period_steps == 0 {
            return Err(Error::invalid("control_period", "a whole multiple >= 1 of dt", "0 steps"));
        }
        check_non_negative("measurement_noise", measurement_noise)?;
        let queued = latency
            .checked_mul(n)
            .ok_or_else(|| Error::invalid("latency", "a number of periods whose commands fit in memory", latency))?;
        Ok(Self {
            period_steps,
            measurement_noise,
            latency,
            seed,
            measured: filled("the measured state", n, AgentState::zero())?,
            commands: filled("the commands", n, (SVector::zeros(), EstimateRates::default()))?,
            rates: filled("the estimates' rates", n, EstimateRates::default())?,
            applied: filled("the held input", n, SVector::zeros())?,
            pending: filled("the held input", n, SVector::zeros())?,
            queue: filled("the commands in flight (latency)", queued, SVector::zeros())?,
            next: filled("the next state", n, AgentState::zero())?,
            last_tick: None,
        })
    }

    /// Simulation steps per control period.
    pub fn period_steps(&self) -> usize {
        self.period_steps
    }

    /// Advances `state` by one simulation step of size dt from step index `step` (t = step dt).
    ///
    /// At a tick (step % period_steps == 0, tick k = step / period_steps) the controller measures
    /// the state (x and v plus noise of std `measurement_noise`, keyed by (seed, k, agent, component)
    /// with components 0..D of x then D..2D of v), computes tau and the estimates' rates with the law
    /// (`closed_loop.evaluate_into`) and queues tau; the input of tick k - latency (zero when k <
    /// latency) is then held. One RK4 step of the plant alone follows (true parameters, the
    /// disturbance at each stage time). At the end of a period ((step + 1) % period_steps == 0) the
    /// estimates in `state`, which are the controller's, advance by [`advance_estimates`] over
    /// h = period_steps dt. Steps must follow one another from a tick; a run started again from step
    /// 0 starts afresh (every command in flight is replaced before it is read). On error nothing
    /// changes.
    pub fn step(
        &mut self,
        closed_loop: &ClosedLoop<D>,
        ws: &mut Workspace<D>,
        step: usize,
        dt: f64,
        state: &mut Vec<AgentState<D>>,
    ) -> Result<Option<Extremes>> {
        let n = state.len();
        if n != self.applied.len() || n != closed_loop.len() {
            return Err(Error::invalid("state", format!("{} agents", self.applied.len()), n));
        }
        let period_start = step - step % self.period_steps;
        let tick = step == period_start;
        if !tick && self.last_tick != Some(period_start) {
            return Err(Error::invalid(
                "step",
                format!("a step of a period whose tick (step {period_start}) this stepper took"),
                step,
            ));
        }
        let (t, t_next) = (step as f64 * dt, (step + 1) as f64 * dt);
        let k = step / self.period_steps;
        let mut observed = None;
        if tick {
            self.measure(state, k as u64);
            observed = Some(closed_loop.evaluate_into(ws, t, &self.measured, &mut self.commands, |_, terms| {
                (terms.tau, EstimateRates::of(terms))
            })?);
            let (commands, queue, latency) = (&self.commands, &self.queue, self.latency);
            let block = if latency > 0 { (k % latency) * n } else { 0 };
            for (i, pending) in self.pending.iter_mut().enumerate() {
                *pending = match latency {
                    0 => commands[i].0,
                    l if k >= l => queue[block + i],
                    _ => SVector::zeros(),
                };
            }
        }
        let held = if tick { &self.pending } else { &self.applied };
        let period_end = (step + 1).is_multiple_of(self.period_steps);
        let h = self.period_steps as f64 * dt;
        let tick_rates: Option<&[(SVector<f64, D>, EstimateRates)]> = if tick { Some(&self.commands) } else { None };
        let held_rates = &self.rates;
        (self.next.par_chunks_mut(AGENT_CHUNK), state.par_chunks(AGENT_CHUNK), held.par_chunks(AGENT_CHUNK))
            .into_par_iter()
            .enumerate()
            .for_each(|(c, (next, now, tau))| {
                for m in 0..next.len() {
                    let i = c * AGENT_CHUNK + m;
                    let (gains, plant_params) = closed_loop.params().agent(i);
                    let (x, v) = plant_step(&plant_params, i, (t, t_next), (&now[m].x, &now[m].v), &tau[m]);
                    let mut estimates = Estimates::of(&now[m]);
                    if period_end {
                        let rates = tick_rates.map_or(&held_rates[i], |r| &r[i].1);
                        estimates = advance_estimates(&gains, &estimates, rates, h);
                    }
                    next[m] = AgentState {
                        x,
                        v,
                        theta_hat: estimates.theta_hat,
                        beta_hat: estimates.beta_hat,
                        delta: estimates.delta,
                    };
                }
            });
        if let Some(i) = self.next.iter().position(|a| !a.is_finite()) {
            return Err(Error::NonFinite { what: "state", agent: i, time: t_next });
        }
        if tick {
            if self.latency > 0 {
                let block = (k % self.latency) * n;
                for (slot, command) in self.queue[block..block + n].iter_mut().zip(&self.commands) {
                    *slot = command.0;
                }
            }
            std::mem::swap(&mut self.applied, &mut self.pending);
            for (rates, command) in self.rates.iter_mut().zip(&self.commands) {
                *rates = command.1;
            }
            self.last_tick = Some(step);
            // The input the plant gets is the held one (late by the latency): its peak is the run's.
            if let Some(extremes) = observed.as_mut() {
                extremes.peak_tau = (f64::NEG_INFINITY, usize::MAX);
                for (i, tau) in self.applied.iter().enumerate() {
                    if tau.norm() > extremes.peak_tau.0 {
                        extremes.peak_tau = (tau.norm(), i);
                    }
                }
            }
        }
        std::mem::swap(state, &mut self.next);
        Ok(observed)
    }

    /// The inputs tau_i held on the plant during the last step (for the run's peak |tau| and the
    /// recording).
    pub fn applied(&self) -> &[SVector<f64, D>] {
        &self.applied
    }

    /// What a checkpoint keeps of the loop between two steps: the step of the last tick, the input
    /// held on the plant, the estimates' rates in force for the period and the commands in flight
    /// (the latency queue). The measurement noise is keyed by (seed, tick, agent, component), so no
    /// generator state exists beyond the seed.
    #[allow(clippy::type_complexity)]
    pub fn held(&self) -> (Option<usize>, &[SVector<f64, D>], &[EstimateRates], &[SVector<f64, D>]) {
        (self.last_tick, &self.applied, &self.rates, &self.queue)
    }

    /// Puts back what [`SampledData::held`] gave (of a loop with this one's parameters and agents):
    /// the next step is bitwise the one the saved loop would have taken. A refused call changes
    /// nothing.
    pub fn restore_held(
        &mut self,
        last_tick: Option<usize>,
        applied: Vec<SVector<f64, D>>,
        rates: Vec<EstimateRates>,
        queue: Vec<SVector<f64, D>>,
    ) -> Result<()> {
        let n = self.applied.len();
        if applied.len() != n || rates.len() != n || queue.len() != self.queue.len() {
            return Err(Error::invalid(
                "the sampled loop's state",
                format!("{n} held inputs and rates and {} queued commands", self.queue.len()),
                format!("{}, {} and {}", applied.len(), rates.len(), queue.len()),
            ));
        }
        if let Some(tick) = last_tick.filter(|t| !t.is_multiple_of(self.period_steps)) {
            return Err(Error::invalid("the sampled loop's last tick", "a multiple of the control period", tick));
        }
        let finite = applied.iter().chain(&queue).all(|v| v.iter().all(|x| x.is_finite()))
            && rates.iter().all(|r| r.theta_hat.iter().all(|x| x.is_finite()) && r.beta_hat.is_finite());
        if !finite {
            return Err(Error::invalid("the sampled loop's state", "finite inputs and rates", "a non-finite value"));
        }
        (self.last_tick, self.applied, self.rates, self.queue) = (last_tick, applied, rates, queue);
        Ok(())
    }

    /// The state the controller sees at tick k: x and v plus keyed noise, the estimates as they are.
    fn measure(&mut self, state: &[AgentState<D>], k: u64) {
        let (std, seed) = (self.measurement_noise, self.seed);
        (self.measured.par_chunks_mut(AGENT_CHUNK), state.par_chunks(AGENT_CHUNK))
            .into_par_iter()
            .enumerate()
            .for_each(|(c, (measured, now))| {
                for m in 0..measured.len() {
                    let mut seen = now[m];
                    if std > 0.0 {
                        let i = (c * AGENT_CHUNK + m) as u64;
                        for d in 0..D {
                            seen.x[d] += std * keyed_gaussian(seed, k, i, d as u64);
                            seen.v[d] += std * keyed_gaussian(seed, k, i, (D + d) as u64);
                        }
                    }
                    measured[m] = seen;
                }
            });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrator::Rk4;

    /// The preset swarm of 25 robots on a unit lattice (sensing range 1: about half the lattice pairs
    /// interact), with velocities so that every term of the law is active.
    fn swarm() -> (ClosedLoop<2>, Vec<AgentState<2>>) {
        let sim = crate::presets::swarm::<2>(25, 7).unwrap();
        let mut initial = sim.state().to_vec();
        for (i, a) in initial.iter_mut().enumerate() {
            a.v = SVector::<f64, 2>::new(0.1 * ((i % 3) as f64 - 1.0), 0.05 * ((i % 4) as f64 - 1.5));
            a.theta_hat = Vector2::new(0.5 + 0.01 * i as f64, 0.1);
            a.beta_hat = 0.02 * i as f64;
        }
        (sim.closed_loop().clone(), initial)
    }

    fn flat(rows: impl Iterator<Item = SVector<f64, 2>>) -> Vec<f64> {
        rows.flat_map(|r| [r[0], r[1]]).collect()
    }

    #[test]
    fn a_robot_controller_returns_its_row_of_the_swarm_controller_bitwise_whatever_the_neighbour_order() {
        let (closed_loop, initial) = swarm();
        let (x, v) = (flat(initial.iter().map(|a| a.x)), flat(initial.iter().map(|a| a.v)));
        let mut swarm_ctrl = SwarmController::new(closed_loop.clone(), &initial).unwrap();
        // t = 20 s: the region stretches and turns, so A' and A'' are not zero.
        let tau = swarm_ctrl.command(20.0, &x, &v).unwrap().to_vec();
        swarm_ctrl.update(0.01).unwrap();
        let mut interacting = 0;
        for i in 0..initial.len() {
            let mut robot = RobotController::new(closed_loop.clone(), &initial, i).unwrap();
            // Every other robot, far ones included, listed backwards and rotated by i.
            let mut others: Vec<usize> = (0..initial.len()).filter(|&j| j != i).rev().collect();
            let turn = i % others.len();
            others.rotate_left(turn);
            let frame = closed_loop.region().motion().frame(20.0);
            interacting += others.iter().filter(|&&j| (frame.a * (initial[i].x - initial[j].x)).norm() < 1.0).count();
            let nx = flat(others.iter().map(|&j| initial[j].x));
            let nv = flat(others.iter().map(|&j| initial[j].v));
            let tau_i = robot.command(20.0, &x[2 * i..2 * i + 2], &v[2 * i..2 * i + 2], &nx, &nv).unwrap();
            assert_eq!(tau_i, tau[i], "robot {i}");
            robot.update(0.01).unwrap();
            assert_eq!(robot.estimates(), &swarm_ctrl.estimates()[i], "robot {i}");
        }
        assert!(interacting > 10, "the test needs neighbours in range");
    }

    #[test]
    fn the_swarm_controller_is_the_engine_law_up_to_the_order_of_the_pair_sum() {
        let (closed_loop, initial) = swarm();
        let (x, v) = (flat(initial.iter().map(|a| a.x)), flat(initial.iter().map(|a| a.v)));
        let mut ctrl = SwarmController::new(closed_loop.clone(), &initial).unwrap();
        let tau = ctrl.command(20.0, &x, &v).unwrap().to_vec();
        let mut terms = vec![AgentTerms::placeholder(); initial.len()];
        let mut ws = Workspace::new(0.3);
        closed_loop.evaluate_into(&mut ws, 20.0, &initial, &mut terms, |_, t| *t).unwrap();
        for (i, term) in terms.iter().enumerate() {
            assert!((tau[i] - term.tau).norm() <= 1e-13 * (1.0 + term.tau.norm()), "robot {i}");
        }
        ctrl.update(0.5).unwrap();
        for (i, (term, e)) in terms.iter().zip(ctrl.estimates()).enumerate() {
            let expected = initial[i].theta_hat + term.rate.theta_hat * 0.5;
            assert!((e.theta_hat - expected).norm() <= 1e-13 * (1.0 + expected.norm()), "robot {i}");
            assert!((e.beta_hat - (initial[i].beta_hat + 0.5 * term.rate.beta_hat)).abs() <= 1e-13);
            assert_eq!(e.delta, initial[i].delta * (-0.5 * Gains::SEED.k_delta).exp());
        }
    }

    #[test]
    fn a_command_changes_no_estimate_an_update_needs_one_and_a_refused_call_changes_nothing() {
        let (closed_loop, initial) = swarm();
        let (x, v) = (flat(initial.iter().map(|a| a.x)), flat(initial.iter().map(|a| a.v)));
        let mut ctrl = SwarmController::new(closed_loop, &initial).unwrap();
        assert!(ctrl.update(0.01).is_err());
        let before = ctrl.estimates().to_vec();
        let first = ctrl.command(1.0, &x, &v).unwrap().to_vec();
        assert_eq!(ctrl.command(1.0, &x, &v).unwrap(), &first[..]);
        assert_eq!(ctrl.estimates(), &before[..]);
        // Two robots on top of each other: a collision, and the last command's rates survive it.
        let mut crowded = x.clone();
        crowded[2..4].copy_from_slice(&x[0..2]);
        assert!(matches!(ctrl.command(1.0, &crowded, &v), Err(Error::Collision { first: 0, second: 1, .. })));
        let mut bad = x.clone();
        bad[7] = f64::NAN;
        assert!(matches!(ctrl.command(1.0, &bad, &v), Err(Error::InvalidArgument { .. })));
        assert_eq!(ctrl.last_command(), &first[..]);
        ctrl.update(0.01).unwrap();
        assert!(ctrl.update(0.01).is_err(), "a second update without a command");
        assert_ne!(ctrl.estimates(), &before[..]);
    }

    /// The sampled-data loop written out by hand: tick k measures (with the same keyed noise),
    /// evaluates the law, sends tau_k, which acts from tick k + latency; textbook RK4 of the plant;
    /// Euler and exact decay of the estimates at the end of each period.
    fn hand_written_loop(
        closed_loop: &ClosedLoop<2>,
        initial: &[AgentState<2>],
        (dt, steps, period, latency, noise, seed): (f64, usize, usize, usize, f64, u64),
    ) -> (Vec<AgentState<2>>, Vec<SVector<f64, 2>>) {
        let n = initial.len();
        let mut state = initial.to_vec();
        let mut ws = Workspace::new(0.3);
        let mut sent: Vec<Vec<SVector<f64, 2>>> = vec![];
        let (mut held, mut rates) = (vec![SVector::zeros(); n], vec![(Vector2::zeros(), 0.0); n]);
        for step in 0..steps {
            let t = step as f64 * dt;
            if step % period == 0 {
                let k = (step / period) as u64;
                let mut measured = state.clone();
                for (i, m) in measured.iter_mut().enumerate() {
                    for d in 0..2 {
                        m.x[d] += noise * keyed_gaussian(seed, k, i as u64, d as u64);
                        m.v[d] += noise * keyed_gaussian(seed, k, i as u64, 2 + d as u64);
                    }
                }
                let mut terms = vec![AgentTerms::placeholder(); n];
                closed_loop.evaluate_into(&mut ws, t, &measured, &mut terms, |_, t| *t).unwrap();
                sent.push(terms.iter().map(|t| t.tau).collect());
                rates = terms.iter().map(|t| (t.rate.theta_hat, t.rate.beta_hat)).collect();
                let k = k as usize;
                held = if k >= latency { sent[k - latency].clone() } else { vec![SVector::zeros(); n] };
            }
            for (i, a) in state.iter_mut().enumerate() {
                let (gains, p) = closed_loop.params().agent(i);
                let f = |t: f64, v: SVector<f64, 2>| {
                    let d = p.disturbance_amplitude * (p.disturbance_frequency * (i + 1) as f64 * t).sin();
                    (held[i] - v * p.damping - SVector::repeat(d)) / p.mass
                };
                let (v1, a1) = (a.v, f(t, a.v));
                let v2 = a.v + a1 * (dt / 2.0);
                let a2 = f(t + dt / 2.0, v2);
                let v3 = a.v + a2 * (dt / 2.0);
                let a3 = f(t + dt / 2.0, v3);
                let v4 = a.v + a3 * dt;
                let a4 = f(t + dt, v4);
                a.x += (v1 + v2 * 2.0 + v3 * 2.0 + v4) * (dt / 6.0);
                a.v += (a1 + a2 * 2.0 + a3 * 2.0 + a4) * (dt / 6.0);
                if (step + 1) % period == 0 {
                    let h = period as f64 * dt;
                    a.theta_hat += rates[i].0 * h;
                    a.beta_hat += rates[i].1 * h;
                    a.delta = gains.delta_min + (a.delta - gains.delta_min) * (-gains.k_delta * h).exp();
                }
            }
        }
        (state, held)
    }

    fn run_sampled(
        closed_loop: &ClosedLoop<2>,
        initial: &[AgentState<2>],
        (dt, steps, period, latency, noise, seed): (f64, usize, usize, usize, f64, u64),
    ) -> (Vec<AgentState<2>>, Vec<SVector<f64, 2>>) {
        let mut sampled = SampledData::<2>::new(period, noise, latency, seed, initial.len()).unwrap();
        let mut ws = Workspace::new(0.3);
        let mut state = initial.to_vec();
        for step in 0..steps {
            sampled.step(closed_loop, &mut ws, step, dt, &mut state).unwrap();
        }
        (state, sampled.applied().to_vec())
    }

    fn max_difference(a: &[AgentState<2>], b: &[AgentState<2>]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(a, b)| {
                let parts = [
                    (a.x - b.x).amax(),
                    (a.v - b.v).amax(),
                    (a.theta_hat - b.theta_hat).amax(),
                    (a.beta_hat - b.beta_hat).abs(),
                    (a.delta - b.delta).abs(),
                ];
                parts.into_iter().fold(0.0, f64::max)
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn the_sampled_loop_is_the_hand_written_loop() {
        let (closed_loop, initial) = swarm();
        for case in [(0.01, 300, 1, 0, 0.0, 0), (0.01, 301, 3, 2, 0.01, 11), (0.005, 200, 4, 1, 0.02, 5)] {
            let (sampled, applied) = run_sampled(&closed_loop, &initial, case);
            let (by_hand, held) = hand_written_loop(&closed_loop, &initial, case);
            let difference = max_difference(&sampled, &by_hand);
            assert!(difference < 1e-12, "{case:?}: {difference:e}");
            let input_difference = applied.iter().zip(&held).map(|(a, b)| (a - b).amax()).fold(0.0, f64::max);
            assert!(input_difference < 1e-12, "{case:?}: {input_difference:e}");
            assert!(max_difference(&sampled, &initial) > 1e-2, "the swarm moved");
        }
    }

    #[test]
    fn the_swarm_controller_driving_the_plant_is_the_simulators_sampled_loop_to_1e_12_over_5_s() {
        // The lattice shrunk to spacing 0.85: four neighbours in range, so the two orders of the pair
        // sum (the engine's by index, the controller's canonical one) round differently.
        let (closed_loop, mut initial) = swarm();
        let center = initial.iter().map(|a| a.x).sum::<SVector<f64, 2>>() / initial.len() as f64;
        for a in initial.iter_mut() {
            a.x = center + (a.x - center) * 0.85;
        }
        let (h, ticks) = (0.01, 500);
        let (sampled, _) = run_sampled(&closed_loop, &initial, (h, ticks, 1, 0, 0.0, 0));
        let mut ctrl = SwarmController::new(closed_loop.clone(), &initial).unwrap();
        let mut state = initial.clone();
        for k in 0..ticks {
            let (x, v) = (flat(state.iter().map(|a| a.x)), flat(state.iter().map(|a| a.v)));
            let tau = ctrl.command(k as f64 * h, &x, &v).unwrap().to_vec();
            ctrl.update(h).unwrap();
            for (i, a) in state.iter_mut().enumerate() {
                let (_, p) = closed_loop.params().agent(i);
                (a.x, a.v) = plant_step(&p, i, (k as f64 * h, (k + 1) as f64 * h), (&a.x, &a.v), &tau[i]);
                let e = ctrl.estimates()[i];
                (a.theta_hat, a.beta_hat, a.delta) = (e.theta_hat, e.beta_hat, e.delta);
            }
        }
        let difference = max_difference(&sampled, &state);
        assert!(difference < 1e-12, "{difference:e}");
        assert!(max_difference(&sampled, &initial) > 0.1, "the swarm moved");
    }

    #[test]
    fn the_sampled_loop_approaches_the_continuous_loop_at_first_order_in_the_period() {
        let (closed_loop, initial) = swarm();
        let (dt, steps) = (1e-3, 2000);
        let mut continuous = initial.clone();
        let (mut rk4, mut ws) = (Rk4::new(), Workspace::new(0.3));
        for step in 0..steps {
            rk4.step(&closed_loop, &mut ws, step as f64 * dt, (step + 1) as f64 * dt, &mut continuous).unwrap();
        }
        let errors: Vec<f64> = [5, 10, 20]
            .iter()
            .map(|&period| {
                max_difference(&run_sampled(&closed_loop, &initial, (dt, steps, period, 0, 0.0, 0)).0, &continuous)
            })
            .collect();
        for pair in errors.windows(2) {
            let order = (pair[1] / pair[0]).log2();
            assert!((0.8..1.2).contains(&order), "errors {errors:?}: order {order}");
        }
    }

    #[test]
    fn latency_holds_zero_input_until_the_first_command_arrives_then_each_command_latency_periods_late() {
        let (closed_loop, initial) = swarm();
        let (period, latency, dt) = (2, 3, 0.01);
        let mut sampled = SampledData::<2>::new(period, 0.0, latency, 0, initial.len()).unwrap();
        let (mut ws, mut ws_law) = (Workspace::new(0.3), Workspace::new(0.3));
        let mut state = initial.clone();
        let mut commands: Vec<Vec<SVector<f64, 2>>> = vec![];
        for step in 0..30 {
            let tick = step / period;
            if step % period == 0 {
                let mut tau = vec![SVector::zeros(); initial.len()];
                closed_loop.evaluate_into(&mut ws_law, step as f64 * dt, &state, &mut tau, |_, t| t.tau).unwrap();
                commands.push(tau);
            }
            sampled.step(&closed_loop, &mut ws, step, dt, &mut state).unwrap();
            if tick < latency {
                assert!(sampled.applied().iter().all(|t| *t == SVector::<f64, 2>::zeros()), "step {step}");
            } else {
                assert_eq!(sampled.applied(), &commands[tick - latency][..], "step {step}");
            }
        }
    }

    #[test]
    fn a_run_started_again_from_step_0_starts_afresh() {
        let (closed_loop, initial) = swarm();
        let mut sampled = SampledData::<2>::new(3, 0.01, 2, 5, initial.len()).unwrap();
        let mut ws = Workspace::new(0.3);
        let mut run = |sampled: &mut SampledData<2>, steps: usize| {
            let mut state = initial.clone();
            for step in 0..steps {
                sampled.step(&closed_loop, &mut ws, step, 0.01, &mut state).unwrap();
            }
            state
        };
        let first = run(&mut sampled, 50);
        assert_ne!(run(&mut sampled, 49), first);
        assert_eq!(run(&mut sampled, 50), first, "the commands in flight of the last run are not used");
    }

    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        let (closed_loop, initial) = swarm();
        let case = (0.01, 120, 3, 1, 0.01, 99);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| run_sampled(&closed_loop, &initial, case))
        };
        assert_eq!(run(1), run(3));
    }

    #[test]
    fn the_keyed_noise_is_standard_normal_and_depends_on_every_part_of_its_key() {
        let draws: Vec<f64> = (0..200_000u64).map(|k| keyed_gaussian(1, k / 1000, k % 1000, k % 4)).collect();
        let n = draws.len() as f64;
        let mean = draws.iter().sum::<f64>() / n;
        let variance = draws.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / n;
        let within_one = draws.iter().filter(|z| z.abs() < 1.0).count() as f64 / n;
        // Standard errors: 1/sqrt(n) = 0.0022 for the mean, sqrt(2/n) = 0.0032 for the variance.
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((variance - 1.0).abs() < 0.015, "{variance}");
        assert!((within_one - 0.682_689).abs() < 0.005, "{within_one}");
        let base = keyed_gaussian(1, 2, 3, 0);
        for other in [
            keyed_gaussian(2, 2, 3, 0),
            keyed_gaussian(1, 3, 3, 0),
            keyed_gaussian(1, 2, 4, 0),
            keyed_gaussian(1, 2, 3, 1),
        ] {
            assert_ne!(base, other);
        }
    }

    #[test]
    fn bad_arguments_are_refused_and_a_step_must_follow_its_tick() {
        assert!(matches!(SampledData::<2>::new(0, 0.0, 0, 0, 4), Err(Error::InvalidArgument { .. })));
        assert!(matches!(SampledData::<2>::new(1, -0.1, 0, 0, 4), Err(Error::InvalidArgument { .. })));
        assert!(matches!(SampledData::<2>::new(1, f64::NAN, 0, 0, 4), Err(Error::InvalidArgument { .. })));
        assert!(SampledData::<2>::new(1, 0.0, usize::MAX, 0, 4).is_err());
        let (closed_loop, initial) = swarm();
        let mut sampled = SampledData::<2>::new(4, 0.0, 0, 0, initial.len()).unwrap();
        let mut ws = Workspace::new(0.3);
        let mut state = initial.clone();
        assert!(sampled.step(&closed_loop, &mut ws, 1, 0.01, &mut state).is_err(), "no tick taken yet");
        assert_eq!(state, initial);
        sampled.step(&closed_loop, &mut ws, 0, 0.01, &mut state).unwrap();
        assert!(sampled.step(&closed_loop, &mut ws, 5, 0.01, &mut state).is_err(), "step 4 was a tick");
        assert!(sampled.step(&closed_loop, &mut ws, 1, 0.01, &mut state[..3].to_vec()).is_err());
    }
}
