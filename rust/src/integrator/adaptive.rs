//! The closed loop under Dormand-Prince ([`super::dopri5`]): its right-hand side is the engine's
//! rates over the flat state, the steps go on until the integrator has passed the next grid time
//! t_(k+1), and the state there comes from the dense output. No step is forced onto a grid time,
//! t_end included: a run continued to a later t_end takes exactly the steps one longer run would.
//! The run's extremes fold the evaluation at each accepted step's end; an accepted step that ends
//! beyond t_end is folded only once a continuation reaches its time.

use super::dopri5::{Dopri5, Dopri5State, System};
use super::{GridStep, RunExtremes};
use crate::engine::{ClosedLoop, Extremes, Workspace};
use crate::error::{Error, Result};
use crate::state::{self, AgentState};

/// A Dormand-Prince run of the closed loop.
#[derive(Debug, Clone)]
pub struct Adaptive {
    rtol: f64,
    atol: f64,
    /// the integrator once the first grid step has started it, and the state at the next grid
    /// time, interpolated
    started: Option<(Dopri5, Vec<f64>)>,
    /// the accepted step beyond t_end, observed once a continuation reaches it
    deferred: Option<(f64, Extremes)>,
    /// the integrator's evaluations already reported
    counted: usize,
}

impl Adaptive {
    /// A run with these tolerances, started by its first grid step.
    pub fn new(rtol: f64, atol: f64) -> Self {
        Self { rtol, atol, started: None, deferred: None, counted: 0 }
    }

    /// Steps accepted and rejected so far.
    pub fn steps(&self) -> (usize, usize) {
        self.started
            .as_ref()
            .map_or((0, 0), |(integrator, _)| (integrator.accepted_steps(), integrator.rejected_steps()))
    }

    /// What a checkpoint keeps of the run between two grid steps: the accepted step deferred
    /// beyond t_end, and the started integrator's state ([`Dopri5::saved`]; none before the first
    /// grid step). The interpolated state is recomputed at the next grid step.
    #[allow(clippy::type_complexity)]
    pub fn saved(&self) -> (Option<&(f64, Extremes)>, Option<([f64; 7], [usize; 3], [&[f64]; 5])>) {
        (self.deferred.as_ref(), self.started.as_ref().and_then(|(integrator, _)| integrator.saved()))
    }

    /// The run [`Adaptive::saved`] gave, with these tolerances (the integrator's must be the same):
    /// its next grid step is bitwise the one the saved run would have taken.
    pub fn resumed(
        rtol: f64,
        atol: f64,
        deferred: Option<(f64, Extremes)>,
        integrator: Option<Dopri5State>,
    ) -> Result<Self> {
        let mut run = Self { deferred, ..Self::new(rtol, atol) };
        if let Some(saved) = integrator {
            if saved.scalars[..2] != [rtol, atol] {
                return Err(Error::invalid(
                    "the Dormand-Prince state",
                    format!("the run's tolerances rtol {rtol}, atol {atol}"),
                    format!("rtol {}, atol {}", saved.scalars[0], saved.scalars[1]),
                ));
            }
            let integrator = Dopri5::resumed(saved)?;
            let dense = crate::error::filled("the dense-output state", integrator.y().len(), 0.0)?;
            run.counted = integrator.evaluations();
            run.started = Some((integrator, dense));
        }
        Ok(run)
    }

    /// Dormand-Prince steps until the integrator has passed t_(k+1), then `state` there from the
    /// dense output; returns the evaluations made since the last call that returned.
    pub fn advance<const D: usize, const P: usize>(
        &mut self,
        closed_loop: &ClosedLoop<D, P>,
        ws: &mut Workspace<D>,
        grid: GridStep,
        state: &mut [AgentState<D, P>],
        extremes: &mut RunExtremes,
    ) -> Result<usize> {
        let (t0, t_target) = grid.times();
        if let Some((t, observed)) = self.deferred.take_if(|(t, _)| *t <= grid.t_end) {
            extremes.fold(t, &observed);
        }
        let mut system = LoopSystem {
            closed_loop,
            ws,
            pending: (f64::NAN, Extremes::none()),
            extremes,
            t_end: grid.t_end,
            deferred: &mut self.deferred,
        };
        if self.started.is_none() {
            let mut integrator = Dopri5::new(self.rtol, self.atol)?;
            integrator.start(&mut system, t0, state::as_flat(state), grid.dt).map_err(memory_named)?;
            let dense = crate::error::filled("the dense-output state", state.len() * state::width(D, P), 0.0)?;
            self.started = Some((integrator, dense));
        }
        let (integrator, dense) = self.started.as_mut().expect("set above");
        while integrator.t() < t_target {
            if let Err(e) = integrator.step(&mut system, f64::INFINITY) {
                return Err(match e {
                    Error::InvalidArgument { name, .. } if name == "rtol" => Error::NonFinite {
                        what: "step size (the tolerance cannot be met: the solution is stiff or singular here)",
                        agent: 0,
                        time: integrator.t(),
                    },
                    other => other,
                });
            }
        }
        integrator.dense(t_target, dense);
        if t_target == integrator.t() {
            dense.copy_from_slice(integrator.y());
        }
        state.copy_from_slice(state::from_flat(dense));
        let made = integrator.evaluations() - self.counted;
        self.counted = integrator.evaluations();
        Ok(made)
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
struct LoopSystem<'a, const D: usize, const P: usize> {
    closed_loop: &'a ClosedLoop<D, P>,
    ws: &'a mut Workspace<D>,
    /// the extremes of the last observed evaluation, with its time, until its step is accepted
    pending: (f64, Extremes),
    extremes: &'a mut RunExtremes,
    /// the run's end: an accepted step beyond it is deferred
    t_end: f64,
    deferred: &'a mut Option<(f64, Extremes)>,
}

impl<const D: usize, const P: usize> System for LoopSystem<'_, D, P> {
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
