//! A closed loop with its state: runs of grid steps t_k = k dt by one of the [`integrator`]s, with
//! recording and running extremes, resumable after an error or an interrupt from the last good
//! state. Theory: docs/theory.md, sections 11-13.
//!
//! [`integrator`]: crate::integrator

use crate::engine::{ClosedLoop, Extremes, Workspace};
use crate::error::{check_positive, Error, Result};
use crate::integrator::{GridStep, Integrator, Method, RunExtremes};
use crate::law::AgentTerms;
use crate::recording::{Fields, Recording, Snapshot};
use crate::state::AgentState;

mod checkpoint;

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

/// A closed loop, its current state and its recording.
#[derive(Debug, Clone)]
pub struct Simulation<const D: usize, const P: usize = 2> {
    closed_loop: ClosedLoop<D, P>,
    initial: Vec<AgentState<D, P>>,
    state: Vec<AgentState<D, P>>,
    step: usize,
    plan: Option<Plan>,
    recording: Recording<D, P>,
    /// what the current (or last) run advances with
    integrator: Option<Integrator<D, P>>,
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

impl<const D: usize, const P: usize> Simulation<D, P> {
    /// Checks the initial state: finite, one per agent, beta_hat >= 0 and delta >= 0, and no pair at
    /// or inside min_distance in T-space at t = 0.
    pub fn new(mut closed_loop: ClosedLoop<D, P>, initial: Vec<AgentState<D, P>>) -> Result<Self> {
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
            integrator: None,
            ws,
            snapshots: vec![],
            initial_snapshots: None,
            extremes: RunExtremes::none(),
            evaluations: 0,
            last_recorded: None,
        };
        sim.state.copy_from_slice(&sim.initial);
        // The check evaluates what the record of step 0 keeps, which that record then reuses. Only
        // its passes run on the engine's pool: the run's buffers are allocated on the calling thread
        // (docs/engine.md, "Where memory is allocated").
        match crate::engine::pool::install(|| sim.evaluate_snapshots(0.0)) {
            Ok(extremes) => sim.initial_snapshots = Some(extremes),
            Err(e) => {
                return Err(match e {
                    Error::Collision { first, second, distance, min_distance, .. } => Error::invalid(
                        "positions",
                        format!("agents farther apart than min_distance = {min_distance} in T-space at t = 0"),
                        format!("agents {first} and {second} at T-distance {distance}"),
                    ),
                    Error::ObstacleCollision { robot, obstacle, distance, clearance, .. } => Error::invalid(
                        "positions",
                        format!("robots farther than clearance = {clearance} from every obstacle at t = 0"),
                        format!("robot {robot} at distance {distance} from obstacle {obstacle}"),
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
    pub fn closed_loop(&self) -> &ClosedLoop<D, P> {
        &self.closed_loop
    }

    /// The current state.
    pub fn state(&self) -> &[AgentState<D, P>] {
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
    pub fn recording(&self) -> &Recording<D, P> {
        &self.recording
    }

    /// Hands the recording over (Python moves its buffers into arrays without copying); the
    /// simulation keeps recording into an empty one.
    pub fn take_recording(&mut self) -> Recording<D, P> {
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
        self.integrator.as_ref().map_or((0, 0), Integrator::adaptive_steps)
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
        self.integrator = None;
        self.extremes = RunExtremes::none();
        self.evaluations = 0;
        self.last_recorded = None;
    }

    /// Puts the simulation at step `step` of a run with time step `dt`, in `state` (for unpickling);
    /// nothing is recorded. A refused call changes nothing.
    pub fn restore(&mut self, dt: f64, step: usize, state: Vec<AgentState<D, P>>) -> Result<()> {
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
    pub fn evaluate(&mut self, t: f64, state: &[AgentState<D, P>]) -> Result<Vec<AgentTerms<D, P>>> {
        crate::error::check_finite("t", t)?;
        if state.len() != self.closed_loop.len() {
            return Err(Error::invalid("x", format!("{} agents", self.closed_loop.len()), state.len()));
        }
        let mut out = crate::error::filled("the evaluated terms", state.len(), AgentTerms::placeholder())?;
        self.closed_loop.evaluate_into(&mut self.ws, t, state, &mut out, |_, terms| *terms)?;
        Ok(out)
    }

    /// The Lyapunov function V (B5) at (t, state).
    pub fn lyapunov(&mut self, t: f64, state: &[AgentState<D, P>]) -> Result<f64> {
        let terms = self.evaluate(t, state)?;
        Ok(terms.iter().enumerate().map(|(i, term)| self.closed_loop.lyapunov_part(i, &state[i], term)).sum())
    }

    /// The bytes a run of `plan` from the current step would hold, part by part.
    fn budget(&self, plan: &Plan, records: usize) -> Vec<(&'static str, usize)> {
        let n = self.state.len();
        let state_bytes = n * std::mem::size_of::<AgentState<D, P>>();
        vec![
            ("the state and initial state", 2 * state_bytes),
            ("the integrator's buffers", Integrator::<D, P>::bytes(plan.method, n)),
            ("T, T' and the neighbour list", n * (Workspace::<D>::bytes_per_agent() + 20 * 8)),
            ("the recording", Recording::<D, P>::bytes_for(records, n, plan.fields)),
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
            // An RK4 run's integrator holds nothing of the loop's state: another method may go on.
            if old.method != plan.method && old.method != Method::Rk4 {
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
        let n = self.state.len();
        // The integrator goes on with a continued run of its method; any other run gets a new one.
        let same = continuing && self.plan.is_some_and(|old| old.method == plan.method);
        let integrator = match self.integrator.take() {
            Some(Integrator::Rk4(mut rk4)) if plan.method == Method::Rk4 => {
                rk4.reserve(n)?;
                Integrator::Rk4(rk4)
            }
            Some(integrator) if same => integrator,
            old => {
                self.integrator = old;
                Integrator::new(plan.method, n, self.step)?
            }
        };
        // Reserve into a fresh recording when the layout changes, so the old one survives a refusal.
        if keep_recording {
            self.recording.reserve(records, self.state.len(), plan.fields)?;
        } else {
            let mut fresh = Recording::default();
            fresh.reserve(records, self.state.len(), plan.fields)?;
            self.recording = fresh;
            self.last_recorded = None;
        }
        self.integrator = Some(integrator);
        self.ws.reserve_for_steps(n)?;
        self.plan = Some(plan);
        // A new recording starts with the current state; a continued one records it only if it is a
        // step the plan records and was not recorded before the run stopped.
        let due = self.step.is_multiple_of(plan.record_every) || self.step == plan.total_steps;
        if self.last_recorded.is_none() || (due && self.last_recorded != Some(self.step)) {
            // A run with nothing left to step observes its only state here.
            let last = self.step == plan.total_steps;
            crate::engine::pool::install(|| self.record(last))?;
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
        let t_end = plan.total_steps as f64 * plan.dt;
        while taken < max_steps && self.step < plan.total_steps {
            let grid = GridStep { step: self.step, dt: plan.dt, t_end };
            let integrator = self.integrator.as_mut().expect("start() sets up the integrator");
            self.evaluations +=
                integrator.advance(&self.closed_loop, &mut self.ws, grid, &mut self.state, &mut self.extremes)?;
            self.step += 1;
            taken += 1;
            let last = self.step == plan.total_steps;
            if self.step.is_multiple_of(plan.record_every) || last {
                self.record(last && self.integrator.as_ref().is_some_and(Integrator::observes_end))?;
            }
        }
        Ok(taken)
    }

    /// Runs the whole plan at once.
    pub fn run(&mut self, plan: Plan) -> Result<&Recording<D, P>> {
        self.start(plan)?;
        self.advance(usize::MAX)?;
        Ok(&self.recording)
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
        if let Some(held) = self.integrator.as_ref().and_then(Integrator::held_input) {
            for (snapshot, tau) in self.snapshots.iter_mut().zip(held) {
                snapshot.tau = *tau;
            }
        }
        self.recording.push(self.step, t, plan.fields, &self.state, &self.snapshots);
        self.last_recorded = Some(self.step);
        Ok(())
    }
}
