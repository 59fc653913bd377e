//! The integrators that advance the closed loop over a run's grid t_k = k dt, behind one interface
//! ([`Integrator`]): the simulation reserves and budgets it, advances it one grid step at a time
//! and records between the steps, whichever [`Method`] it runs.
//!
//! - `rk4`: classical RK4 with the fixed step dt, y <- y + dt/6 (k1 + 2 k2 + 2 k3 + k4), in the
//!   engine's fused passes ([`crate::engine`]);
//! - `dopri5`: Dormand-Prince 5(4) with error control and dense output over a flat state, and
//!   `adaptive`: the closed loop under it, interpolated onto the grid;
//! - `sampled`: the sampled-data loop, the law evaluated every h = period_steps dt on measured
//!   states and held (zero-order hold) while RK4 integrates the plant alone.
//!
//! The extremes of a run ([`RunExtremes`]) fold the evaluations at the states a method steps
//! through: every RK4 step's start, every accepted Dormand-Prince step, every sampled tick.
//! Theory: docs/theory.md, sections 11-13.

mod adaptive;
pub mod dopri5;
mod rk4;
mod sampled;

pub use dopri5::Dopri5State;
pub use rk4::Rk4;
pub use sampled::{keyed_gaussian, SampledData};

use crate::engine::{ClosedLoop, Extremes, Rk4Buffers, Workspace};
use crate::error::{check_non_negative, check_positive, Error, Result};
use crate::live::EstimateRates;
use crate::state::AgentState;
use adaptive::Adaptive;
use nalgebra::SVector;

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
    /// min over agents, obstacles and steps of d_o(x_i), its time and (robot, obstacle)
    pub closest_obstacle: (f64, f64, (usize, usize)),
}

impl RunExtremes {
    /// Nothing observed yet.
    pub fn none() -> Self {
        Self {
            peak_tau: (f64::NEG_INFINITY, f64::NAN, usize::MAX),
            closest: (f64::INFINITY, f64::NAN, (usize::MAX, usize::MAX)),
            worst_violation: (f64::NEG_INFINITY, f64::NAN),
            // Its time is infinite, not NaN, while nothing is observed: a run without obstacles
            // never observes one, and its extremes must still compare equal to themselves.
            closest_obstacle: (f64::INFINITY, f64::INFINITY, (usize::MAX, usize::MAX)),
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
        if e.closest_obstacle.0 < self.closest_obstacle.0 {
            self.closest_obstacle = (e.closest_obstacle.0, t, e.closest_obstacle.1);
        }
    }
}

/// One step of a run's grid: from t_k = k dt to t_(k+1), in a run that ends at t_end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridStep {
    /// k
    pub step: usize,
    /// the grid's spacing
    pub dt: f64,
    /// the run's last grid time
    pub t_end: f64,
}

impl GridStep {
    /// t_k and t_(k+1), each a whole multiple of dt (so that step k ends exactly at (k + 1) dt).
    pub fn times(&self) -> (f64, f64) {
        (self.step as f64 * self.dt, (self.step + 1) as f64 * self.dt)
    }
}

/// What a checkpoint keeps of an integrator between two grid steps (RK4 keeps nothing: its stages
/// are recomputed at each step), owned for [`Integrator::resumed`] and borrowed from
/// [`Integrator::saved`].
#[derive(Debug, Clone)]
pub struct Held<V, I, R> {
    /// Dormand-Prince's accepted step beyond t_end, observed once a continuation reaches it
    pub deferred: Option<(f64, Extremes)>,
    /// Dormand-Prince's state ([`Dopri5State`]: scalars, counts, vectors), once started
    pub dopri5: Option<([f64; 7], [usize; 3], [V; 5])>,
    /// the sampled loop's last tick, held input, estimates' rates and commands in flight
    /// ([`SampledData::held`])
    pub sampled: Option<(Option<usize>, I, R, I)>,
}

/// An integrator's [`Held`] state, borrowed.
pub type Saved<'a, const D: usize, const P: usize = 2> = Held<&'a [f64], &'a [SVector<f64, D>], &'a [EstimateRates<P>]>;
/// An integrator's [`Held`] state, owned.
pub type Restored<const D: usize, const P: usize = 2> = Held<Vec<f64>, Vec<SVector<f64, D>>, Vec<EstimateRates<P>>>;

/// What the closed loop is advanced with, and what it keeps between grid steps.
#[derive(Debug, Clone)]
pub enum Integrator<const D: usize, const P: usize = 2> {
    /// RK4's buffers
    Rk4(Rk4<D, P>),
    /// the Dormand-Prince run
    Dopri5(Box<Adaptive>),
    /// the sampled-data loop's stepper
    Sampled(SampledData<D, P>),
}

impl<const D: usize, const P: usize> Integrator<D, P> {
    /// The integrator of `method` for `n` agents from grid step `step`, every buffer it allocates
    /// ahead reserved.
    pub fn new(method: Method, n: usize, step: usize) -> Result<Self> {
        Ok(match method {
            Method::Rk4 => {
                let mut rk4 = Rk4::new();
                rk4.reserve(n)?;
                Integrator::Rk4(rk4)
            }
            Method::Dopri5 { rtol, atol } => Integrator::Dopri5(Box::new(Adaptive::new(rtol, atol))),
            Method::Sampled { period_steps, measurement_noise, latency, seed } => {
                if !step.is_multiple_of(period_steps) {
                    return Err(Error::invalid(
                        "control_period",
                        format!("a period whose ticks include the current step {step}"),
                        period_steps,
                    ));
                }
                Integrator::Sampled(SampledData::new(period_steps, measurement_noise, latency, seed, n)?)
            }
        })
    }

    /// What a checkpoint keeps of this integrator ([`Held`]).
    pub fn saved(&self) -> Saved<'_, D, P> {
        match self {
            Integrator::Rk4(_) => Held { deferred: None, dopri5: None, sampled: None },
            Integrator::Dopri5(adaptive) => {
                let (deferred, dopri5) = adaptive.saved();
                Held { deferred: deferred.copied(), dopri5, sampled: None }
            }
            Integrator::Sampled(sampled) => Held { deferred: None, dopri5: None, sampled: Some(sampled.held()) },
        }
    }

    /// The integrator of `method` for `n` agents that [`Integrator::saved`] gave: its next grid step
    /// is bitwise the one the saved integrator would have taken. Refuses a state of another method.
    pub fn resumed(method: Method, n: usize, held: Restored<D, P>) -> Result<Self> {
        let foreign =
            |what: &str| Error::invalid("the integrator's state", format!("no {what} in a run of {method:?}"), "one");
        match method {
            Method::Rk4 | Method::Sampled { .. } if held.deferred.is_some() || held.dopri5.is_some() => {
                Err(foreign("Dormand-Prince state"))
            }
            Method::Rk4 | Method::Dopri5 { .. } if held.sampled.is_some() => Err(foreign("sampled loop's state")),
            Method::Rk4 => Integrator::new(method, n, 0),
            Method::Dopri5 { rtol, atol } => {
                let dopri5 = held.dopri5.map(|(scalars, counts, vectors)| Dopri5State { scalars, counts, vectors });
                Ok(Integrator::Dopri5(Box::new(Adaptive::resumed(rtol, atol, held.deferred, dopri5)?)))
            }
            Method::Sampled { period_steps, measurement_noise, latency, seed } => {
                let (last_tick, applied, rates, queue) = held.sampled.ok_or_else(|| {
                    Error::invalid("the integrator's state", "the sampled loop's state in a sampled run", "none")
                })?;
                let mut sampled = SampledData::new(period_steps, measurement_noise, latency, seed, n)?;
                sampled.restore_held(last_tick, applied, rates, queue)?;
                Ok(Integrator::Sampled(sampled))
            }
        }
    }

    /// The bytes `method`'s buffers hold for `n` agents (for the memory budget).
    pub fn bytes(method: Method, n: usize) -> usize {
        let state_bytes = n * std::mem::size_of::<AgentState<D, P>>();
        match method {
            Method::Rk4 => n * Rk4Buffers::<D, P>::bytes_per_agent(),
            // 12 state-length buffers inside the integrator, its interpolation buffer.
            Method::Dopri5 { .. } => 13 * state_bytes,
            Method::Sampled { latency, .. } => {
                n * (Rk4Buffers::<D, P>::bytes_per_agent() + (latency + 3) * 8 * D + 8 * 4) + 2 * state_bytes
            }
        }
    }

    /// Advances `state` over one grid step; folds the evaluations it observes into `extremes` and
    /// returns how many evaluations of the closed loop it made. On error `state` stays at the last
    /// good grid point.
    pub fn advance(
        &mut self,
        closed_loop: &ClosedLoop<D, P>,
        ws: &mut Workspace<D>,
        grid: GridStep,
        state: &mut Vec<AgentState<D, P>>,
        extremes: &mut RunExtremes,
    ) -> Result<usize> {
        let (t, t_next) = grid.times();
        match self {
            Integrator::Rk4(rk4) => {
                let observed = rk4.step(closed_loop, ws, t, t_next, state)?;
                extremes.fold(t, &observed);
                Ok(4)
            }
            Integrator::Dopri5(adaptive) => adaptive.advance(closed_loop, ws, grid, state, extremes),
            Integrator::Sampled(sampled) => match sampled.step(closed_loop, ws, grid.step, grid.dt, state)? {
                Some(observed) => {
                    extremes.fold(t, &observed);
                    Ok(1)
                }
                None => Ok(0),
            },
        }
    }

    /// Whether the record of the state a run ends in observes its evaluation for the run's
    /// extremes: the last state of an RK4 run is no step's start. (Dormand-Prince observes its
    /// accepted steps, and the sampled loop its ticks only: its input is held in between.)
    pub fn observes_end(&self) -> bool {
        matches!(self, Integrator::Rk4(_))
    }

    /// The inputs tau_i held on the plant, where they are not the law at the true state (the
    /// sampled loop's).
    pub fn held_input(&self) -> Option<&[SVector<f64, D>]> {
        match self {
            Integrator::Sampled(sampled) => Some(sampled.applied()),
            _ => None,
        }
    }

    /// Dormand-Prince steps accepted and rejected so far ((0, 0) for the others).
    pub fn adaptive_steps(&self) -> (usize, usize) {
        match self {
            Integrator::Dopri5(adaptive) => adaptive.steps(),
            _ => (0, 0),
        }
    }
}
