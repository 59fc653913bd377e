//! A closed loop with its state: runs of steps (RK4, Dormand-Prince 5(4) with dense output, or the
//! sampled-data loop of [`live`](crate::live)) with recording and running extremes, resumable after an error or an interrupt
//! from the last good state. Theory: docs/theory.md, sections 11-13.

use crate::dopri5::{Dopri5, System};
use crate::engine::{ClosedLoop, Extremes, Rk4Buffers, Workspace};
use crate::error::{check_non_negative, check_positive, Error, Result};
use crate::integrator::Rk4;
use crate::law::AgentTerms;
use crate::live::SampledData;
use crate::recording::{Fields, Recording, Snapshot};
use crate::state::{self, AgentState};

mod checkpoint;

/// How a run advances the closed loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Method {
    /// classical RK4 with the fixed step dt
    Rk4,
    /// Dormand-Prince 5(4) with error control; dt is the recording grid and the first step's guess
    Dopri5 {
        /// relative tolerance
        rtol: f64,
        /// absolute tolerance
        atol: f64,
    },
    /// the sampled-data loop: the controller runs every `period_steps` steps of dt on measured
    /// states and holds its input (zero-order hold) while RK4 integrates the plant
    Sampled {
        /// control period h / dt, a whole number >= 1
        period_steps: usize,
        /// standard deviation of the Gaussian noise on the x and v the controller sees
        measurement_noise: f64,
        /// whole control periods between a measurement and its input's actuation
        latency: usize,
        /// seed of the measurement noise
        seed: u64,
    },
}

impl Method {
    /// The sampled-data loop with control period h, a whole multiple of dt (to within rounding).
    pub fn sampled(control_period: f64, dt: f64, measurement_noise: f64, latency: usize, seed: u64) -> Result<Self> {
        check_positive("control_period", control_period)?;
        let ratio = control_period / dt;
        let period_steps = ratio.round();
        if !(period_steps >= 1.0 && (ratio - period_steps).abs() <= 1e-9 * period_steps && period_steps <= 1e12) {
            return Err(Error::invalid(
                "control_period",
                format!("a whole multiple of dt = {dt}"),
                format!("{control_period} = {ratio} dt"),
            ));
        }
        Method::Sampled { period_steps: period_steps as usize, measurement_noise, latency, seed }.checked()
    }

    /// Validates a method's parameters.
    pub fn checked(self) -> Result<Self> {
        match self {
            Method::Rk4 => {}
            Method::Dopri5 { rtol, atol } => {
                check_non_negative("rtol", rtol)?;
                check_non_negative("atol", atol)?;
                if rtol == 0.0 && atol == 0.0 {
                    return Err(Error::invalid("rtol", "rtol > 0 or atol > 0", "both 0"));
                }
            }
            Method::Sampled { period_steps, measurement_noise, .. } => {
                if period_steps == 0 {
                    return Err(Error::invalid("control_period", "a whole multiple >= 1 of dt", 0));
                }
                check_non_negative("measurement_noise", measurement_noise)?;
            }
        }
        Ok(self)
    }
}

/// What one run is asked for: round(t_end / dt) steps of size dt (step k at time k dt), recording
/// every `record_every`, by `method`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plan {
    dt: f64,
    total_steps: usize,
    record_every: usize,
    fields: Fields,
    method: Method,
}

/// The most steps one run may take.
pub const MAX_STEPS: f64 = 1e12;

impl Plan {
    /// A plan of RK4 steps; t_end >= 0, dt > 0, both finite, at most [`MAX_STEPS`] steps,
    /// record_every >= 1.
    pub fn new(t_end: f64, dt: f64, record_every: usize, fields: Fields) -> Result<Self> {
        check_positive("dt", dt)?;
        if !(t_end.is_finite() && t_end >= 0.0) {
            return Err(Error::invalid("t_end", "a finite number >= 0", t_end));
        }
        let steps = (t_end / dt).round();
        if !(steps <= MAX_STEPS) {
            return Err(Error::invalid(
                "t_end / dt",
                format!("at most {MAX_STEPS:e} steps"),
                format!("{steps:e} (t_end = {t_end}, dt = {dt})"),
            ));
        }
        if record_every == 0 {
            return Err(Error::invalid("record_every", "an integer >= 1", 0));
        }
        Ok(Self { dt, total_steps: steps as usize, record_every, fields, method: Method::Rk4 })
    }

    /// This plan advanced by `method` instead.
    pub fn with_method(self, method: Method) -> Result<Self> {
        Ok(Self { method: method.checked()?, ..self })
    }

    /// The step (RK4, sampled) or recording grid (dopri5) dt.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// round(t_end / dt).
    pub fn total_steps(&self) -> usize {
        self.total_steps
    }

    /// Every how many steps a state is recorded.
    pub fn record_every(&self) -> usize {
        self.record_every
    }

    /// The recorded per-agent fields.
    pub fn fields(&self) -> Fields {
        self.fields
    }

    /// How the loop is advanced.
    pub fn method(&self) -> Method {
        self.method
    }
}

/// Extremes over every step of a run (every accepted step for dopri5), with when and who; the first
/// occurrence wins ties.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunExtremes {
    /// max over agents and steps of |tau_i|, its time and agent
    pub peak_tau: (f64, f64, usize),
    /// min over steps of the smallest pairwise T-distance, its time and pair
    pub closest: (f64, f64, (usize, usize)),
    /// max over agents and steps of max_l f_l(T_i), and its time
    pub worst_violation: (f64, f64),
}

impl RunExtremes {
    /// Nothing observed yet.
    pub fn none() -> Self {
        Self {
            peak_tau: (f64::NEG_INFINITY, f64::NAN, usize::MAX),
            closest: (f64::INFINITY, f64::NAN, (usize::MAX, usize::MAX)),
            worst_violation: (f64::NEG_INFINITY, f64::NAN),
        }
    }

    /// Folds in one evaluation's extremes at time t.
    pub fn fold(&mut self, t: f64, e: &Extremes) {
        if e.peak_tau.0 > self.peak_tau.0 {
            self.peak_tau = (e.peak_tau.0, t, e.peak_tau.1);
        }
        let distance = e.closest_squared.0.sqrt();
        if distance < self.closest.0 {
            self.closest = (distance, t, e.closest_squared.1);
        }
        if e.worst_violation.0 > self.worst_violation.0 {
            self.worst_violation = (e.worst_violation.0, t);
        }
    }
}

/// The Dormand-Prince run in progress: the integrator and the flat buffers its right-hand side uses.
#[derive(Debug, Clone)]
struct Adaptive {
    integrator: Dopri5,
    /// the state at the next record time, interpolated
    dense: Vec<f64>,
}

/// A closed loop, its current state and its recording.
#[derive(Debug, Clone)]
pub struct Simulation<const D: usize> {
    closed_loop: ClosedLoop<D>,
    initial: Vec<AgentState<D>>,
    state: Vec<AgentState<D>>,
    step: usize,
    plan: Option<Plan>,
    recording: Recording<D>,
    rk4: Rk4<D>,
    adaptive: Option<Adaptive>,
    sampled: Option<SampledData<D>>,
    /// dopri5's accepted step beyond t_end, observed once a continuation reaches it
    deferred: Option<(f64, Extremes)>,
    ws: Workspace<D>,
    snapshots: Vec<Snapshot<D>>,
    /// the extremes of the initial state at t = 0 while `snapshots` still holds its terms (from the
    /// check of `new`), so that the first record of step 0 needs no evaluation of its own
    initial_snapshots: Option<Extremes>,
    extremes: RunExtremes,
    evaluations: usize,
    /// the last step recorded (the recording itself may have been handed over)
    last_recorded: Option<usize>,
}

impl<const D: usize> Simulation<D> {
    /// Checks the initial state: finite, one per agent, beta_hat >= 0 and delta >= 0, and no pair at
    /// or inside min_distance in T-space at t = 0.
    pub fn new(mut closed_loop: ClosedLoop<D>, initial: Vec<AgentState<D>>) -> Result<Self> {
        if !(D == 2 || D == 3) {
            return Err(Error::invalid("positions", "2 or 3 columns (the dimension)", D));
        }
        if initial.is_empty() {
            return Err(Error::invalid("positions", "at least one agent", "0 agents"));
        }
        if initial.len() != closed_loop.len() {
            return Err(Error::invalid(
                "positions",
                format!("{} agents, as many as the parameters", closed_loop.len()),
                initial.len(),
            ));
        }
        if let Some(i) = initial.iter().position(|a| !a.is_finite()) {
            return Err(Error::invalid(
                "initial state",
                "finite positions, velocities and estimates",
                format!("a non-finite value at agent {i}"),
            ));
        }
        // The robust term -beta_hat^2 s / (beta_hat |s| + delta) is singular for beta_hat < 0.
        if let Some(i) = initial.iter().position(|a| a.beta_hat < 0.0) {
            return Err(Error::invalid(format!("beta_hat[{i}]"), "a number >= 0", initial[i].beta_hat));
        }
        if let Some(i) = initial.iter().position(|a| a.delta < 0.0) {
            return Err(Error::invalid(format!("delta[{i}]"), "a number >= 0", initial[i].delta));
        }
        let ws = Workspace::new(crate::neighbours::SKIN_FRACTION * closed_loop.collision().sensing_range());
        closed_loop.anchor_estimates(&initial)?;
        let state = crate::error::filled("the state", initial.len(), AgentState::zero())?;
        let mut sim = Self {
            closed_loop,
            state,
            initial,
            step: 0,
            plan: None,
            recording: Recording::default(),
            rk4: Rk4::new(),
            adaptive: None,
            sampled: None,
            deferred: None,
            ws,
            snapshots: vec![],
            initial_snapshots: None,
            extremes: RunExtremes::none(),
            evaluations: 0,
            last_recorded: None,
        };
        sim.state.copy_from_slice(&sim.initial);
        // The check evaluates what the record of step 0 keeps, which that record then reuses.
        match sim.evaluate_snapshots(0.0) {
            Ok(extremes) => sim.initial_snapshots = Some(extremes),
            Err(e) => {
                return Err(match e {
                    Error::Collision { first, second, distance, min_distance, .. } => Error::invalid(
                        "positions",
                        format!("agents farther apart than min_distance = {min_distance} in T-space at t = 0"),
                        format!("agents {first} and {second} at T-distance {distance}"),
                    ),
                    Error::NonFinite { agent, what, .. } => Error::invalid(
                        "initial state",
                        "finite control terms at t = 0 (check the gains, masses and the region's size)",
                        format!("a non-finite {what} at agent {agent}"),
                    ),
                    other => other,
                })
            }
        }
        Ok(sim)
    }

    /// The closed loop.
    pub fn closed_loop(&self) -> &ClosedLoop<D> {
        &self.closed_loop
    }

    /// The current state.
    pub fn state(&self) -> &[AgentState<D>] {
        &self.state
    }

    /// Number of steps taken so far; the state is at time `step * dt`.
    pub fn step_index(&self) -> usize {
        self.step
    }

    /// The current time, step * dt.
    pub fn time(&self) -> f64 {
        self.plan.map_or(0.0, |p| self.step as f64 * p.dt)
    }

    /// The current (or last) run's plan.
    pub fn plan(&self) -> Option<Plan> {
        self.plan
    }

    /// What has been recorded.
    pub fn recording(&self) -> &Recording<D> {
        &self.recording
    }

    /// Hands the recording over (Python moves its buffers into arrays without copying); the
    /// simulation keeps recording into an empty one.
    pub fn take_recording(&mut self) -> Recording<D> {
        std::mem::take(&mut self.recording)
    }

    /// The run's extremes over every step so far.
    pub fn extremes(&self) -> RunExtremes {
        self.extremes
    }

    /// Closed-loop evaluations the integrators made (recording's evaluations not counted).
    pub fn evaluations(&self) -> usize {
        self.evaluations
    }

    /// Dormand-Prince steps accepted and rejected so far.
    pub fn adaptive_steps(&self) -> (usize, usize) {
        self.adaptive.as_ref().map_or((0, 0), |d| (d.integrator.accepted_steps(), d.integrator.rejected_steps()))
    }

    /// How many times the neighbour list was built from scratch.
    pub fn neighbour_builds(&self) -> usize {
        self.ws.neighbour_builds()
    }

    /// Whether neighbour rebuilds renumber the engine's slots for locality (on by default; results
    /// are bitwise the same either way, see [`Workspace`]).
    pub fn set_renumbering(&mut self, on: bool) {
        self.ws.set_renumbering(on);
    }

    /// The agent in each of the engine's slots (empty while agent k is in slot k).
    #[cfg(test)]
    pub(crate) fn slot_order(&self) -> &[u32] {
        self.ws.order()
    }

    /// Renumbers at every rebuild, however local the list (tests: small swarms are never scattered).
    #[cfg(test)]
    pub(crate) fn always_renumber(&mut self) {
        self.ws.always_renumber();
    }

    /// Back to the initial state with an empty recording.
    pub fn reset(&mut self) {
        self.state.copy_from_slice(&self.initial);
        self.initial_snapshots = None;
        self.ws.forget_carried();
        self.step = 0;
        self.plan = None;
        self.recording = Recording::default();
        self.adaptive = None;
        self.sampled = None;
        self.deferred = None;
        self.extremes = RunExtremes::none();
        self.evaluations = 0;
        self.last_recorded = None;
    }

    /// Puts the simulation at step `step` of a run with time step `dt`, in `state` (for unpickling);
    /// nothing is recorded. A refused call changes nothing.
    pub fn restore(&mut self, dt: f64, step: usize, state: Vec<AgentState<D>>) -> Result<()> {
        check_positive("dt", dt)?;
        if state.len() != self.state.len() {
            return Err(Error::invalid("state", format!("{} agents", self.state.len()), state.len()));
        }
        if let Some(i) = state.iter().position(|a| !a.is_finite()) {
            return Err(Error::invalid("state", "finite values", format!("a non-finite value at agent {i}")));
        }
        self.reset();
        self.state = state;
        self.step = step;
        self.plan = Some(Plan { dt, total_steps: step, record_every: 1, fields: Fields::ALL, method: Method::Rk4 });
        Ok(())
    }

    /// Every controller term of every agent at an arbitrary (t, state).
    pub fn evaluate(&mut self, t: f64, state: &[AgentState<D>]) -> Result<Vec<AgentTerms<D>>> {
        crate::error::check_finite("t", t)?;
        if state.len() != self.closed_loop.len() {
            return Err(Error::invalid("x", format!("{} agents", self.closed_loop.len()), state.len()));
        }
        let mut out = crate::error::filled("the evaluated terms", state.len(), AgentTerms::placeholder())?;
        self.closed_loop.evaluate_into(&mut self.ws, t, state, &mut out, |_, terms| *terms)?;
        Ok(out)
    }

    /// The Lyapunov function V (B5) at (t, state).
    pub fn lyapunov(&mut self, t: f64, state: &[AgentState<D>]) -> Result<f64> {
        let terms = self.evaluate(t, state)?;
        Ok(terms.iter().enumerate().map(|(i, term)| self.closed_loop.lyapunov_part(i, &state[i], term)).sum())
    }

    /// The bytes a run of `plan` from the current step would hold, part by part.
    fn budget(&self, plan: &Plan, records: usize) -> Vec<(&'static str, usize)> {
        let n = self.state.len();
        let state_bytes = n * std::mem::size_of::<AgentState<D>>();
        let integrator = match plan.method {
            Method::Rk4 => n * Rk4Buffers::<D>::bytes_per_agent(),
            // 12 state-length buffers inside the integrator, its interpolation buffer.
            Method::Dopri5 { .. } => 13 * state_bytes,
            Method::Sampled { latency, .. } => {
                n * (Rk4Buffers::<D>::bytes_per_agent() + (latency + 3) * 8 * D + 8 * 4) + 2 * state_bytes
            }
        };
        vec![
            ("the state and initial state", 2 * state_bytes),
            ("the integrator's buffers", integrator),
            ("T, T' and the neighbour list", n * (Workspace::<D>::bytes_per_agent() + 20 * 8)),
            ("the recording", Recording::<D>::bytes_for(records, n, plan.fields)),
        ]
    }

    /// Starts (or continues) a run. A simulation that has taken steps continues from its state if the
    /// new plan has the same dt and method; otherwise it must be `reset` first. Checks the whole run's
    /// memory budget and reserves the recording first: a refused call changes nothing.
    pub fn start(&mut self, plan: Plan) -> Result<()> {
        let continuing = self.step > 0;
        if let (Some(old), true) = (self.plan, continuing) {
            if old.dt != plan.dt {
                return Err(Error::invalid(
                    "dt",
                    format!("the dt of the run being continued ({}); call reset() to start over", old.dt),
                    plan.dt,
                ));
            }
            if old.method != plan.method
                && !(old.method == Method::Rk4 && self.adaptive.is_none() && self.sampled.is_none())
            {
                return Err(Error::invalid(
                    "method",
                    format!("the method of the run being continued ({:?}); call reset() to start over", old.method),
                    format!("{:?}", plan.method),
                ));
            }
            if self.step > plan.total_steps {
                return Err(Error::invalid(
                    "t_end",
                    format!("at least the current time {}", self.time()),
                    plan.total_steps as f64 * plan.dt,
                ));
            }
        }
        let keep_recording =
            self.plan.is_some_and(|old| old.fields == plan.fields && old.record_every == plan.record_every);
        let records = (plan.total_steps - self.step.min(plan.total_steps)) / plan.record_every + 2;
        crate::memory::check_budget(&self.budget(&plan, records))?;
        // Reserve into a fresh recording when the layout changes, so the old one survives a refusal.
        if keep_recording {
            self.recording.reserve(records, self.state.len(), plan.fields)?;
        } else {
            let mut fresh = Recording::default();
            fresh.reserve(records, self.state.len(), plan.fields)?;
            self.recording = fresh;
            self.last_recorded = None;
        }
        let n = self.state.len();
        match plan.method {
            Method::Rk4 => self.rk4.reserve(n)?,
            Method::Dopri5 { .. } => {}
            Method::Sampled { period_steps, measurement_noise, latency, seed } => {
                if self.sampled.is_none() {
                    if !self.step.is_multiple_of(period_steps) {
                        return Err(Error::invalid(
                            "control_period",
                            format!("a period whose ticks include the current step {}", self.step),
                            period_steps,
                        ));
                    }
                    self.sampled = Some(SampledData::new(period_steps, measurement_noise, latency, seed, n)?);
                }
            }
        }
        self.ws.reserve_for_steps(n)?;
        self.plan = Some(plan);
        // A new recording starts with the current state; a continued one records it only if it is a
        // step the plan records and was not recorded before the run stopped.
        let due = self.step.is_multiple_of(plan.record_every) || self.step == plan.total_steps;
        if self.last_recorded.is_none() || (due && self.last_recorded != Some(self.step)) {
            // A run with nothing left to step observes its only state here.
            self.record(self.step == plan.total_steps)?;
        }
        Ok(())
    }

    /// Whether the plan's last step has been taken.
    pub fn finished(&self) -> bool {
        self.plan.is_some_and(|p| self.step >= p.total_steps)
    }

    /// Takes up to `max_steps` steps of the plan (grid steps of dt for dopri5), recording as it goes.
    /// On error the state stays at the last good step and everything recorded so far is kept.
    pub fn advance(&mut self, max_steps: usize) -> Result<usize> {
        // The steps run on a worker of the thread pool, so that each parallel pass is split among
        // the workers from there rather than sent to the pool from outside and waited for (a
        // wake-up and a sleep of the calling thread per pass, several per step), and the other
        // workers are kept awake between the passes.
        crate::engine::run_on_busy_pool(self.state.len(), || self.advance_here(max_steps))
    }

    fn advance_here(&mut self, max_steps: usize) -> Result<usize> {
        let plan = self.plan.ok_or_else(|| Error::invalid("plan", "start() before advance()", "no plan"))?;
        let mut taken = 0;
        while taken < max_steps && self.step < plan.total_steps {
            let (t, t_next) = (self.step as f64 * plan.dt, (self.step + 1) as f64 * plan.dt);
            match plan.method {
                Method::Rk4 => {
                    let extremes = self.rk4.step(&self.closed_loop, &mut self.ws, t, t_next, &mut self.state)?;
                    self.evaluations += 4;
                    self.extremes.fold(t, &extremes);
                }
                Method::Dopri5 { rtol, atol } => self.adaptive_to(t_next, plan, rtol, atol)?,
                Method::Sampled { .. } => {
                    let sampled = self.sampled.as_mut().expect("start() sets up the sampled loop");
                    if let Some(extremes) =
                        sampled.step(&self.closed_loop, &mut self.ws, self.step, plan.dt, &mut self.state)?
                    {
                        self.evaluations += 1;
                        self.extremes.fold(t, &extremes);
                    }
                }
            }
            self.step += 1;
            taken += 1;
            let last = self.step == plan.total_steps;
            if self.step.is_multiple_of(plan.record_every) || last {
                // The last state of an RK4 or sampled run is no step's start: observe it here.
                // (The sampled loop observes at its ticks only: its input is held in between.)
                self.record(last && plan.method == Method::Rk4)?;
            }
        }
        Ok(taken)
    }

    /// Runs the whole plan at once.
    pub fn run(&mut self, plan: Plan) -> Result<&Recording<D>> {
        self.start(plan)?;
        self.advance(usize::MAX)?;
        Ok(&self.recording)
    }

    /// Dormand-Prince steps until the integrator has passed `t_target`, then the state there from the
    /// dense output. No step is forced onto a record time, t_end included: a run continued to a later
    /// t_end takes exactly the steps one longer run would. An accepted step that ends beyond t_end is
    /// observed for the run's extremes only once a continuation reaches its time.
    fn adaptive_to(&mut self, t_target: f64, plan: Plan, rtol: f64, atol: f64) -> Result<()> {
        let t_end = plan.total_steps as f64 * plan.dt;
        let n_flat = self.state.len() * state::width(D);
        if let Some((t, extremes)) = self.deferred.take_if(|(t, _)| *t <= t_end) {
            self.extremes.fold(t, &extremes);
        }
        let mut system = LoopSystem {
            closed_loop: &self.closed_loop,
            ws: &mut self.ws,
            pending: (f64::NAN, Extremes::none()),
            extremes: &mut self.extremes,
            t_end,
            deferred: &mut self.deferred,
        };
        if self.adaptive.is_none() {
            let mut integrator = Dopri5::new(rtol, atol)?;
            let t0 = self.step as f64 * plan.dt;
            integrator.start(&mut system, t0, state::as_flat(&self.state), plan.dt).map_err(memory_named)?;
            let dense = crate::error::filled("the dense-output state", n_flat, 0.0)?;
            self.adaptive = Some(Adaptive { integrator, dense });
        }
        let adaptive = self.adaptive.as_mut().expect("set above");
        while adaptive.integrator.t() < t_target {
            if let Err(e) = adaptive.integrator.step(&mut system, f64::INFINITY) {
                return Err(match e {
                    Error::InvalidArgument { name, .. } if name == "rtol" => Error::NonFinite {
                        what: "step size (the tolerance cannot be met: the solution is stiff or singular here)",
                        agent: 0,
                        time: adaptive.integrator.t(),
                    },
                    other => other,
                });
            }
        }
        adaptive.integrator.dense(t_target, &mut adaptive.dense);
        if t_target == adaptive.integrator.t() {
            adaptive.dense.copy_from_slice(adaptive.integrator.y());
        }
        self.evaluations = adaptive.integrator.evaluations();
        self.state.copy_from_slice(state::from_flat(&adaptive.dense));
        Ok(())
    }

    /// Evaluates the current state at t into `snapshots`; returns the extremes over agents.
    fn evaluate_snapshots(&mut self, t: f64) -> Result<Extremes> {
        crate::error::reserve_len("the recorded terms", &mut self.snapshots, self.state.len())?;
        self.snapshots.resize(self.state.len(), Snapshot::default());
        let (closed_loop, state) = (&self.closed_loop, &self.state);
        closed_loop.evaluate_into(&mut self.ws, t, state, &mut self.snapshots, |i, terms| Snapshot {
            tau: terms.tau,
            zeta: terms.zeta,
            lyapunov: closed_loop.lyapunov_part(i, &state[i], terms),
            nearest_squared: terms.nearest_squared,
            inside: terms.inside(),
            violation: terms.violation,
        })
    }

    /// Records the current state; folds the recorded evaluation into the run's extremes when `observe`.
    fn record(&mut self, observe: bool) -> Result<()> {
        let plan = self.plan.expect("a plan is set before recording");
        let t = self.step as f64 * plan.dt;
        // Step 0 of the initial state was evaluated by the check of `new`, unless something has
        // been recorded or reset since.
        let extremes = match self.initial_snapshots.take() {
            Some(extremes) if self.step == 0 => extremes,
            _ => self.evaluate_snapshots(t)?,
        };
        if observe {
            self.extremes.fold(t, &extremes);
        }
        // The sampled loop's input is the held one, not the law at the true state.
        if let Some(sampled) = &self.sampled {
            for (snapshot, tau) in self.snapshots.iter_mut().zip(sampled.applied()) {
                snapshot.tau = *tau;
            }
        }
        self.recording.push(self.step, t, plan.fields, &self.state, &self.snapshots);
        self.last_recorded = Some(self.step);
        Ok(())
    }
}

/// A failed allocation inside the integrator's start is an out-of-memory error.
fn memory_named(e: Error) -> Error {
    match e {
        Error::InvalidArgument { name, got, .. } if name == "y0" => {
            Error::OutOfMemory { what: format!("the Dormand-Prince buffers ({got})"), bytes: 0 }
        }
        other => other,
    }
}

/// The closed loop as Dormand-Prince's right-hand side over the flat state.
struct LoopSystem<'a, const D: usize> {
    closed_loop: &'a ClosedLoop<D>,
    ws: &'a mut Workspace<D>,
    /// the extremes of the last observed evaluation, with its time, until its step is accepted
    pending: (f64, Extremes),
    extremes: &'a mut RunExtremes,
    /// the run's end: an accepted step beyond it is deferred
    t_end: f64,
    deferred: &'a mut Option<(f64, Extremes)>,
}

impl<const D: usize> System for LoopSystem<'_, D> {
    fn rates(&mut self, t: f64, y: &[f64], rate: &mut [f64], observe: bool) -> Result<()> {
        let extremes = self.closed_loop.rates(self.ws, t, state::from_flat(y), state::from_flat_mut(rate))?;
        if observe {
            self.pending = (t, extremes);
        }
        Ok(())
    }

    fn accept(&mut self) {
        if self.pending.0 <= self.t_end {
            self.extremes.fold(self.pending.0, &self.pending.1);
        } else {
            *self.deferred = Some(self.pending);
        }
    }
}
