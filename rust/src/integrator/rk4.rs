//! The classical RK4 step of the whole closed-loop state, k1 = f(t, y), k2 = f(t + dt/2, y + dt/2 k1),
//! k3 = f(t + dt/2, y + dt/2 k2), k4 = f(t + dt, y + dt k3), y <- y + dt/6 (((k1 + 2 k2) + 2 k3) + k4),
//! in the engine's four fused parallel passes ([`ClosedLoop::rk4_step`]); this keeps their buffers
//! between steps. Theory: docs/theory.md, section 11 (rk4).

use crate::engine::{ClosedLoop, Extremes, Rk4Buffers, Workspace};
use crate::error::Result;
use crate::state::AgentState;

/// RK4's buffers, kept between steps so that a step allocates nothing.
#[derive(Debug, Clone, Default)]
pub struct Rk4<const D: usize, const P: usize = 2> {
    buffers: Rk4Buffers<D, P>,
}

impl<const D: usize, const P: usize> Rk4<D, P> {
    /// No buffers yet: the first step (or [`Rk4::reserve`]) reserves them.
    pub fn new() -> Self {
        Self::default()
    }

    /// Reserves the buffers for `n` agents.
    pub fn reserve(&mut self, n: usize) -> Result<()> {
        self.buffers.reserve(n)
    }

    /// Advances `state` from t to `t_next` = t + dt (`t_next` is passed so that step k ends exactly at
    /// k dt); returns the extremes of the evaluation at the step's start. On error `state` is left as
    /// it was. A caller that changes `state` between two steps calls [`Workspace::forget_carried`]
    /// first (see [`ClosedLoop::rk4_step`]).
    pub fn step(
        &mut self,
        closed_loop: &ClosedLoop<D, P>,
        ws: &mut Workspace<D>,
        t: f64,
        t_next: f64,
        state: &mut [AgentState<D, P>],
    ) -> Result<Extremes> {
        closed_loop.rk4_step(ws, &mut self.buffers, t, t_next, state)
    }
}
