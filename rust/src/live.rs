//! The control law of [`law`] as a real controller runs it: at a fixed rate, on measured
//! states, holding its estimates in discrete time (the simulator's sampled-data loop,
//! [`crate::integrator::SampledData`], runs the same rule).
//!
//! - [`SwarmController`]: a base station's controller of every robot. It finds the neighbours itself
//!   (the simulator's cell-list broadphase, kept as a Verlet list) and returns every robot's input.
//! - [`RobotController`]: one robot's on-board controller, given the neighbours it can see.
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

use crate::engine::{ClosedLoop, AGENT_CHUNK};
use crate::error::{check_finite, check_positive, filled, reserve, Error, Result};
use crate::law::{self, AgentInputs, AgentTerms, Gains, PairSums};
use crate::motion::Frame;
use crate::neighbours::NeighbourList;
use crate::plant::PlantParams;
use crate::potentials::CollisionPotential;
use crate::state::AgentState;
use nalgebra::SVector;
use rayon::prelude::*;
use std::cmp::Ordering;
use std::sync::atomic::{AtomicBool, Ordering as AtomicOrdering};

/// The time of the last command, which an update over a control period `dt` > 0 needs (one since
/// the last update).
fn command_time(commanded_at: Option<f64>, dt: f64) -> Result<f64> {
    check_positive("dt", dt)?;
    commanded_at.ok_or_else(|| Error::invalid("update", "a command since the last update", "none"))
}

/// One robot's estimates, held by its controller: theta_hat (the plant's layout, in P slots),
/// beta_hat, delta.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimates<const P: usize = 2> {
    /// theta_hat, [M_hat, eta_hat] for Appendix C's plant
    pub theta_hat: SVector<f64, P>,
    /// beta_hat
    pub beta_hat: f64,
    /// delta
    pub delta: f64,
}

impl<const P: usize> Estimates<P> {
    /// The estimates of a closed-loop state.
    pub fn of<const D: usize>(agent: &AgentState<D, P>) -> Self {
        Self { theta_hat: agent.theta_hat, beta_hat: agent.beta_hat, delta: agent.delta }
    }

    fn is_finite(&self) -> bool {
        self.theta_hat.iter().fold(true, |all, x| all & x.is_finite())
            & self.beta_hat.is_finite()
            & self.delta.is_finite()
    }

    /// Finite, beta_hat >= 0 and delta >= 0 (the rules of a scenario's initial estimates); robot `i`
    /// is named in the error.
    fn check(&self, i: usize) -> Result<()> {
        let theta = self.theta_hat.iter().map(|&x| ("theta_hat", x, f64::NEG_INFINITY));
        for (name, value, least) in theta.chain([("beta_hat", self.beta_hat, 0.0), ("delta", self.delta, 0.0)]) {
            if !(value.is_finite() && value >= least) {
                let expected = if least == 0.0 { "finite values >= 0" } else { "finite values" };
                return Err(Error::invalid(name, expected, format!("{value:?} at robot {i}")));
            }
        }
        Ok(())
    }
}

/// theta_hat' and beta_hat' of one robot from its last command (delta's decay needs no rate).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateRates<const P: usize = 2> {
    /// theta_hat'
    pub theta_hat: SVector<f64, P>,
    /// beta_hat'
    pub beta_hat: f64,
}

impl<const P: usize> Default for EstimateRates<P> {
    fn default() -> Self {
        Self { theta_hat: SVector::zeros(), beta_hat: 0.0 }
    }
}

impl<const P: usize> EstimateRates<P> {
    pub(crate) fn of<const D: usize>(terms: &AgentTerms<D, P>) -> Self {
        Self { theta_hat: terms.rate.theta_hat, beta_hat: terms.rate.beta_hat }
    }
}

/// The estimates after one control period `h` (the module doc's rule):
/// theta_hat + h theta_hat', beta_hat + h beta_hat', delta_min + (delta - delta_min) exp(-k_delta h).
#[inline]
pub fn advance_estimates<const P: usize>(
    gains: &Gains,
    estimates: &Estimates<P>,
    rates: &EstimateRates<P>,
    h: f64,
) -> Estimates<P> {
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
    /// the robot is at or inside an obstacle's clearance
    Obstacle(crate::obstacles::Violation),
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
struct Robot<'a, const D: usize, const P: usize> {
    gains: &'a Gains,
    plant: &'a PlantParams<f64, P>,
    x: SVector<f64, D>,
    v: SVector<f64, D>,
    estimates: &'a Estimates<P>,
    /// theta_hat(0), the anchor of the sigma-modification
    anchor: &'a SVector<f64, P>,
    /// T_i, T_i'
    position: SVector<f64, D>,
    position_rate: SVector<f64, D>,
}

/// tau_i and the estimates' rates of one robot (with `pairs` filled): the region terms at T_i, the
/// pair sums in canonical order, the obstacle potential at the measured x_i (if the scenario has
/// obstacles) and [`law::agent_terms`]. The controller does not know the
/// disturbance; it enters the law only through the plant's acceleration (unused here), so it is 0.
fn robot_command<const D: usize, const P: usize>(
    closed_loop: &ClosedLoop<D, P>,
    frame: &Frame<D>,
    robot: &Robot<'_, D, P>,
    pairs: &mut CanonicalPairs<D>,
) -> std::result::Result<(SVector<f64, D>, EstimateRates<P>), Refusal> {
    let sums = pairs.sum(closed_loop.collision()).map_err(|(source, q)| Refusal::Collision { source, q })?;
    let region = law::region_terms(
        closed_loop.region().shapes(),
        closed_loop.potential(),
        robot.gains.k_g,
        &robot.position,
        &robot.position_rate,
    );
    let obstacle = match closed_loop.obstacles() {
        None => None,
        Some(field) => Some(field.terms(&robot.x).map_err(Refusal::Obstacle)?),
    };
    let inputs = AgentInputs {
        gains: robot.gains,
        model: closed_loop.plant(),
        plant: robot.plant,
        region: &region,
        pairs: &sums,
        position_rate: robot.position_rate,
        disturbance: 0.0,
        obstacle: obstacle.as_ref(),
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
        & rates.theta_hat.iter().fold(true, |all, x| all & x.is_finite())
        & rates.beta_hat.is_finite();
    if !finite {
        return Err(Refusal::NonFinite);
    }
    Ok((terms.tau, rates))
}

/// Checks that a controller can hold `initial`'s estimates for `closed_loop`'s robots.
fn initial_estimates<const D: usize, const P: usize>(
    closed_loop: &ClosedLoop<D, P>,
    initial: &[AgentState<D, P>],
) -> Result<Vec<Estimates<P>>> {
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
struct Measured<'a, const D: usize, const P: usize> {
    closed_loop: &'a ClosedLoop<D, P>,
    frame: &'a Frame<D>,
    t: f64,
    x: &'a [f64],
    v: &'a [f64],
    transformed: &'a [SVector<f64, D>],
    transformed_rate: &'a [SVector<f64, D>],
    neighbours: &'a NeighbourList<D>,
    estimates: &'a [Estimates<P>],
    anchors: &'a [SVector<f64, P>],
}

impl<const D: usize, const P: usize> Measured<'_, D, P> {
    /// Robot i's input and rates, its neighbours gathered from the list into `pairs`.
    #[inline(always)]
    fn row(&self, i: usize, pairs: &mut CanonicalPairs<D>) -> Result<(SVector<f64, D>, EstimateRates<P>)> {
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
            Refusal::Obstacle(v) => v.error(i, self.t, self.closed_loop.obstacles().map_or(0.0, |f| f.clearance())),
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
pub struct SwarmController<const D: usize, const P: usize = 2> {
    closed_loop: ClosedLoop<D, P>,
    /// theta_hat(0) of each robot (the scenario's), the anchor of the sigma-modification
    anchors: Vec<SVector<f64, P>>,
    estimates: Vec<Estimates<P>>,
    /// the estimates an update computes before it commits them
    next_estimates: Vec<Estimates<P>>,
    /// the rates of the last command, and those of a command being computed
    rates: Vec<EstimateRates<P>>,
    pending_rates: Vec<EstimateRates<P>>,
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

impl<const D: usize, const P: usize> SwarmController<D, P> {
    /// A controller of `closed_loop`'s robots holding `initial`'s estimates (x and v are not used:
    /// they come with each command).
    pub fn new(closed_loop: ClosedLoop<D, P>, initial: &[AgentState<D, P>]) -> Result<Self> {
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
    pub fn closed_loop(&self) -> &ClosedLoop<D, P> {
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
        let t = command_time(self.commanded_at, dt)?;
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
    pub fn estimates(&self) -> &[Estimates<P>] {
        &self.estimates
    }

    /// Replaces every robot's estimates (finite, beta_hat >= 0, delta >= 0). The rates of the last
    /// command belonged to the old estimates, so the next update needs a new command.
    pub fn set_estimates(&mut self, estimates: &[Estimates<P>]) -> Result<()> {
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
pub struct RobotController<const D: usize, const P: usize = 2> {
    closed_loop: ClosedLoop<D, P>,
    index: usize,
    gains: Gains,
    plant: PlantParams<f64, P>,
    anchor: SVector<f64, P>,
    estimates: Estimates<P>,
    rates: EstimateRates<P>,
    commanded_at: Option<f64>,
    pairs: CanonicalPairs<D>,
}

impl<const D: usize, const P: usize> RobotController<D, P> {
    /// The controller of robot `index` of `closed_loop`, holding its estimates of `initial`.
    pub fn new(closed_loop: ClosedLoop<D, P>, initial: &[AgentState<D, P>], index: usize) -> Result<Self> {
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

    /// The closed loop (region, gains, plant) the controller serves.
    pub fn closed_loop(&self) -> &ClosedLoop<D, P> {
        &self.closed_loop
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
                Refusal::Obstacle(v) => {
                    v.error(self.index, t, self.closed_loop.obstacles().map_or(0.0, |f| f.clearance()))
                }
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
        let t = command_time(self.commanded_at, dt)?;
        let next = advance_estimates(&self.gains, &self.estimates, &self.rates, dt);
        if !next.is_finite() {
            return Err(Error::NonFinite { what: "estimate", agent: self.index, time: t + dt });
        }
        self.estimates = next;
        self.commanded_at = None;
        Ok(())
    }

    /// The robot's estimates.
    pub fn estimates(&self) -> &Estimates<P> {
        &self.estimates
    }

    /// Replaces the estimates (finite, beta_hat >= 0, delta >= 0); the next update needs a new command.
    pub fn set_estimates(&mut self, estimates: Estimates<P>) -> Result<()> {
        estimates.check(self.index)?;
        self.estimates = estimates;
        self.commanded_at = None;
        Ok(())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::engine::Workspace;

    /// The preset swarm of 25 robots on a unit lattice (sensing range 1: about half the lattice pairs
    /// interact), with velocities so that every term of the law is active.
    pub(crate) fn swarm() -> (ClosedLoop<2>, Vec<AgentState<2>>) {
        let sim = crate::presets::swarm::<2>(25, 7).unwrap();
        let mut initial = sim.state().to_vec();
        for (i, a) in initial.iter_mut().enumerate() {
            a.v = SVector::<f64, 2>::new(0.1 * ((i % 3) as f64 - 1.0), 0.05 * ((i % 4) as f64 - 1.5));
            a.theta_hat = nalgebra::Vector2::new(0.5 + 0.01 * i as f64, 0.1);
            a.beta_hat = 0.02 * i as f64;
        }
        (sim.closed_loop().clone(), initial)
    }

    pub(crate) fn flat(rows: impl Iterator<Item = SVector<f64, 2>>) -> Vec<f64> {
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
}
