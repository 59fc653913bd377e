//! What one chunk of a parallel pass reports, merged over chunks in a way that does not depend on
//! the order they finish in: the [`Extremes`] of the evaluation (max_i |tau_i|, min over listed
//! pairs of |T_i - T_j|^2, max_i max_l f_l(T_i), ties to the lowest agent number), the
//! lowest-numbered failure, and the drift of the T it computed.

use crate::error::{Error, Result};
use crate::lanes;
use crate::law::AgentTerms;
use crate::neighbours::Drift;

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
    /// min over agents and obstacles of d_o(x_i) and (i, o) (infinite without obstacles)
    pub closest_obstacle: (f64, (usize, usize)),
}

impl Extremes {
    /// Nothing observed yet.
    pub fn none() -> Self {
        Self {
            peak_tau: (f64::NEG_INFINITY, usize::MAX),
            closest_squared: (f64::INFINITY, (usize::MAX, usize::MAX)),
            worst_violation: (f64::NEG_INFINITY, usize::MAX),
            closest_obstacle: (f64::INFINITY, (usize::MAX, usize::MAX)),
        }
    }

    /// Observes agent i's terms.
    #[inline(always)]
    pub fn observe<const D: usize, const P: usize>(&mut self, i: usize, terms: &AgentTerms<D, P>) {
        // |tau| as sqrt(tau . tau), the lanes' way (nalgebra's norm is the same value).
        let tau = lanes::dot(&terms.tau, &terms.tau).sqrt();
        self.observe_norm(i, tau, (terms.nearest_squared, terms.nearest_index), terms.violation);
        self.observe_obstacle(i, terms.nearest_obstacle);
    }

    /// Observes agent i's nearest obstacle (d_o(x_i), o).
    #[inline(always)]
    pub(super) fn observe_obstacle(&mut self, i: usize, (distance, o): (f64, usize)) {
        let closest = &self.closest_obstacle;
        if distance < closest.0 || (distance == closest.0 && (i, o) < closest.1) {
            self.closest_obstacle = (distance, (i, o));
        }
    }

    /// Observes agent i's |tau_i|, its nearest listed neighbour (q, j) and max_l f_l(T_i).
    #[inline(always)]
    pub(super) fn observe_norm(&mut self, i: usize, tau: f64, (nearest_squared, j): (f64, usize), violation: f64) {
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
            closest_obstacle: pick(self.closest_obstacle, other.closest_obstacle, false),
        }
    }
}

/// The outcome of one chunk of agents in a parallel pass: its extremes, its first failure and the
/// drift of the T it computed since the neighbour list's last build.
pub(super) struct ChunkOutcome<const D: usize> {
    pub(super) extremes: Extremes,
    pub(super) failure: Option<(usize, Error)>,
    pub(super) drift: Drift<D>,
}

impl<const D: usize> ChunkOutcome<D> {
    pub(super) fn new() -> Self {
        Self { extremes: Extremes::none(), failure: None, drift: Drift::none() }
    }

    /// Both chunks' outcomes: the extremes and drifts merged, the lowest-numbered failure kept.
    pub(super) fn merged(self, other: Self) -> Self {
        let failure = match (self.failure, other.failure) {
            (Some(a), Some(b)) => Some(if a.0 <= b.0 { a } else { b }),
            (a, b) => a.or(b),
        };
        Self { extremes: self.extremes.merged(other.extremes), failure, drift: self.drift.merged(&other.drift) }
    }

    /// Records agent i's failure, keeping the lowest-numbered one (a chunk's agents are not in
    /// number order once the slots are renumbered).
    pub(super) fn fail(&mut self, i: usize, e: Error) {
        if self.failure.as_ref().is_none_or(|(first, _)| i < *first) {
            self.failure = Some((i, e));
        }
    }

    pub(super) fn result(self) -> Result<(Extremes, Drift<D>)> {
        match self.failure {
            Some((_, e)) => Err(e),
            None => Ok((self.extremes, self.drift)),
        }
    }
}
