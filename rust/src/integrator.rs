//! One classical RK4 step of the whole closed-loop state.

use crate::controller::{ClosedLoop, Workspace, AGENT_CHUNK};
use crate::error::{Error, Result};
use crate::state::AgentState;
use rayon::prelude::*;

/// The four stage rates and the stage state, kept between steps so a step allocates nothing.
#[derive(Debug, Clone, Default)]
pub struct Rk4<const D: usize> {
    rates: [Vec<AgentState<D>>; 4],
    stage: Vec<AgentState<D>>,
}

impl<const D: usize> Rk4<D> {
    pub fn new() -> Self {
        Self { rates: Default::default(), stage: vec![] }
    }

    /// Advances `state` from t to `t_next` = t + dt with
    /// k1 = f(t, y), k2 = f(t + dt/2, y + dt/2 k1), k3 = f(t + dt/2, y + dt/2 k2), k4 = f(t_next, y + dt k3),
    /// y <- y + dt/6 (k1 + 2 k2 + 2 k3 + k4). `t_next` is passed so that step k ends exactly at k dt.
    /// On error `state` is left as it was.
    pub fn step(
        &mut self,
        closed_loop: &ClosedLoop<D>,
        ws: &mut Workspace<D>,
        t: f64,
        t_next: f64,
        state: &mut Vec<AgentState<D>>,
    ) -> Result<()> {
        let n = state.len();
        for r in self.rates.iter_mut() {
            r.resize(n, AgentState::zero());
        }
        self.stage.resize(n, AgentState::zero());
        let dt = t_next - t;
        let t_mid = t + 0.5 * dt;
        let [k1, k2, k3, k4] = &mut self.rates;

        closed_loop.rates(ws, t, state, k1)?;
        advance_into(&mut self.stage, state, 0.5 * dt, k1);
        closed_loop.rates(ws, t_mid, &self.stage, k2)?;
        advance_into(&mut self.stage, state, 0.5 * dt, k2);
        closed_loop.rates(ws, t_mid, &self.stage, k3)?;
        advance_into(&mut self.stage, state, dt, k3);
        closed_loop.rates(ws, t_next, &self.stage, k4)?;

        let (k1, k2, k3, k4) = (&*k1, &*k2, &*k3, &*k4);
        let finite = (self.stage.par_chunks_mut(AGENT_CHUNK), state.par_chunks(AGENT_CHUNK), k1.par_chunks(AGENT_CHUNK), k2.par_chunks(AGENT_CHUNK), k3.par_chunks(AGENT_CHUNK), k4.par_chunks(AGENT_CHUNK))
            .into_par_iter()
            .map(|(out, y, k1, k2, k3, k4)| {
                let mut finite = true;
                for i in 0..out.len() {
                    out[i] = y[i].rk4_combined(dt, [&k1[i], &k2[i], &k3[i], &k4[i]]);
                    finite &= out[i].is_finite();
                }
                finite
            })
            .reduce(|| true, |a, b| a & b);
        if !finite {
            let agent = self.stage.iter().position(|a| !a.is_finite()).unwrap_or(0);
            return Err(Error::NonFinite { what: "state", agent, time: t_next });
        }
        std::mem::swap(state, &mut self.stage);
        Ok(())
    }
}

fn advance_into<const D: usize>(out: &mut [AgentState<D>], from: &[AgentState<D>], h: f64, rate: &[AgentState<D>]) {
    (out.par_chunks_mut(AGENT_CHUNK), from.par_chunks(AGENT_CHUNK), rate.par_chunks(AGENT_CHUNK)).into_par_iter().for_each(|(o, y, k)| {
        for i in 0..o.len() {
            o[i] = y[i].advanced(h, &k[i]);
        }
    });
}
