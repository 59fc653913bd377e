//! What a run keeps: the chosen per-agent fields at the recorded steps, and per-step diagnostics
//! (Lyapunov function, nearest pair, fraction inside) that cost nothing to keep.
//!
//! Theory: docs/theory.md, section 14 (diagnostics).

use crate::state::AgentState;
use nalgebra::SVector;

/// Which per-agent fields a run records. Time and the diagnostics are always recorded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fields {
    /// positions x_i
    pub x: bool,
    /// velocities x_i'
    pub v: bool,
    /// inputs tau_i
    pub tau: bool,
    /// zeta_i = alpha_i xi_i + rho_i
    pub zeta: bool,
    /// theta_hat_i = [M_hat_i, eta_hat_i]
    pub theta_hat: bool,
    /// beta_hat_i
    pub beta_hat: bool,
    /// delta_i
    pub delta: bool,
}

impl Fields {
    /// Every field.
    pub const ALL: Fields =
        Fields { x: true, v: true, tau: true, zeta: true, theta_hat: true, beta_hat: true, delta: true };
    /// No per-agent field (time and the diagnostics only).
    pub const NONE: Fields =
        Fields { x: false, v: false, tau: false, zeta: false, theta_hat: false, beta_hat: false, delta: false };
    /// The fields' names, in the order Python lists them.
    pub const NAMES: [&'static str; 7] = ["x", "v", "tau", "zeta", "theta_hat", "beta_hat", "delta"];

    /// Turns on the field called `name`; false if there is no such field.
    pub fn enable(&mut self, name: &str) -> bool {
        let flag = match name {
            "x" => &mut self.x,
            "v" => &mut self.v,
            "tau" => &mut self.tau,
            "zeta" => &mut self.zeta,
            "theta_hat" => &mut self.theta_hat,
            "beta_hat" => &mut self.beta_hat,
            "delta" => &mut self.delta,
            _ => return false,
        };
        *flag = true;
        true
    }
}

impl Default for Fields {
    fn default() -> Self {
        Self::ALL
    }
}

/// The terms of one agent that a recorded step keeps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapshot<const D: usize> {
    /// tau_i
    pub tau: SVector<f64, D>,
    /// zeta_i
    pub zeta: SVector<f64, D>,
    /// agent i's part of V
    pub lyapunov: f64,
    /// min_j |T_i - T_j|^2 over listed neighbours
    pub nearest_squared: f64,
    /// every constraint holds at T_i
    pub inside: bool,
    /// max_l f_l(T_i)
    pub violation: f64,
}

impl<const D: usize> Default for Snapshot<D> {
    fn default() -> Self {
        Self {
            tau: SVector::zeros(),
            zeta: SVector::zeros(),
            lyapunov: 0.0,
            nearest_squared: f64::INFINITY,
            inside: false,
            violation: f64::INFINITY,
        }
    }
}

/// Recorded steps, each field laid out (steps, agents) in push order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording<const D: usize, const P: usize = 2> {
    /// the step number k of each record (time k dt)
    pub steps: Vec<usize>,
    /// the time of each record
    pub t: Vec<f64>,
    /// x_i, (records, agents)
    pub x: Vec<SVector<f64, D>>,
    /// x_i'
    pub v: Vec<SVector<f64, D>>,
    /// tau_i
    pub tau: Vec<SVector<f64, D>>,
    /// zeta_i
    pub zeta: Vec<SVector<f64, D>>,
    /// theta_hat_i
    pub theta_hat: Vec<SVector<f64, P>>,
    /// beta_hat_i
    pub beta_hat: Vec<f64>,
    /// delta_i
    pub delta: Vec<f64>,
    /// V (B5) at each recorded step
    pub lyapunov: Vec<f64>,
    /// min |T_i - T_j| over pairs within R + skin (infinite when no pair is that close)
    pub nearest_distance: Vec<f64>,
    /// fraction of agents with every constraint satisfied
    pub inside_fraction: Vec<f64>,
    /// max over agents and constraints of f_l(T_i): <= 0 when every agent is inside
    pub max_violation: Vec<f64>,
}

impl<const D: usize, const P: usize> Recording<D, P> {
    /// The per-step diagnostics every run records, in the order Python shows them.
    pub const DIAGNOSTICS: [&'static str; 4] = ["lyapunov", "nearest_distance", "inside_fraction", "max_violation"];

    /// Bytes `records` recorded steps of `agents` agents take with `fields`.
    pub fn bytes_for(records: usize, agents: usize, fields: Fields) -> usize {
        let widths = [
            (fields.x, D),
            (fields.v, D),
            (fields.tau, D),
            (fields.zeta, D),
            (fields.theta_hat, P),
            (fields.beta_hat, 1),
            (fields.delta, 1),
        ];
        let per_agent: usize = widths.iter().filter(|(on, _)| *on).map(|(_, w)| w).sum();
        records.saturating_mul(8).saturating_mul(agents.saturating_mul(per_agent).saturating_add(6))
    }

    /// Reserves room for `records` more recorded steps of `agents` agents, so that a plan whose
    /// recording cannot fit is refused before it runs instead of aborting the process half-way.
    pub fn reserve(&mut self, records: usize, agents: usize, fields: Fields) -> crate::Result<()> {
        let per_agent = records.checked_mul(agents);
        let refuse = || {
            crate::Error::invalid(
                "record_every",
                "a recording that fits in memory (record less often, or fewer fields)",
                format!("{records} records of {agents} agents"),
            )
        };
        let per_agent = per_agent.ok_or_else(refuse)?;
        fn room<T>(on: bool, v: &mut Vec<T>, n: usize) -> bool {
            !on || v.try_reserve_exact(n).is_ok()
        }
        let fits = room(true, &mut self.t, records)
            && room(true, &mut self.steps, records)
            && room(true, &mut self.lyapunov, records)
            && room(true, &mut self.nearest_distance, records)
            && room(true, &mut self.inside_fraction, records)
            && room(true, &mut self.max_violation, records)
            && room(fields.x, &mut self.x, per_agent)
            && room(fields.v, &mut self.v, per_agent)
            && room(fields.tau, &mut self.tau, per_agent)
            && room(fields.zeta, &mut self.zeta, per_agent)
            && room(fields.theta_hat, &mut self.theta_hat, per_agent)
            && room(fields.beta_hat, &mut self.beta_hat, per_agent)
            && room(fields.delta, &mut self.delta, per_agent);
        // A failed reservation leaves every buffer's contents as they were.
        if fits {
            Ok(())
        } else {
            Err(refuse())
        }
    }

    /// Number of records.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// Whether nothing is recorded.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// The step number of the last record.
    pub fn last_step(&self) -> Option<usize> {
        self.steps.last().copied()
    }

    /// Appends one record: the chosen fields of `state`, the terms of `snaps`, and the diagnostics
    /// (summed and reduced sequentially, so the same for any thread count).
    pub fn push(&mut self, step: usize, t: f64, fields: Fields, state: &[AgentState<D, P>], snaps: &[Snapshot<D>]) {
        self.steps.push(step);
        self.t.push(t);
        let extend = |on: bool, out: &mut Vec<_>, values: &mut dyn Iterator<Item = _>| {
            if on {
                out.extend(values);
            }
        };
        extend(fields.x, &mut self.x, &mut state.iter().map(|a| a.x));
        extend(fields.v, &mut self.v, &mut state.iter().map(|a| a.v));
        extend(fields.tau, &mut self.tau, &mut snaps.iter().map(|s| s.tau));
        extend(fields.zeta, &mut self.zeta, &mut snaps.iter().map(|s| s.zeta));
        if fields.theta_hat {
            self.theta_hat.extend(state.iter().map(|a| a.theta_hat));
        }
        if fields.beta_hat {
            self.beta_hat.extend(state.iter().map(|a| a.beta_hat));
        }
        if fields.delta {
            self.delta.extend(state.iter().map(|a| a.delta));
        }
        // Sequential sums: the same order for any number of threads.
        self.lyapunov.push(snaps.iter().map(|s| s.lyapunov).sum());
        self.nearest_distance.push(snaps.iter().map(|s| s.nearest_squared).fold(f64::INFINITY, f64::min).sqrt());
        self.max_violation.push(snaps.iter().map(|s| s.violation).fold(f64::NEG_INFINITY, f64::max));
        self.inside_fraction.push(snaps.iter().filter(|s| s.inside).count() as f64 / snaps.len() as f64);
    }
}
