//! The closed-loop state of one agent, and its time derivative (same shape).
//!
//! Theory: docs/theory.md, sections 1 and 8.

use crate::lanes::{self, Lanes, Real};
use nalgebra::SVector;

/// x_i, x_i', theta_hat_i (the plant's p parameters in P >= p slots, [M_hat, eta_hat] for Appendix C's
/// plant; the unused slots stay 0), beta_hat_i, delta_i. A derivative is stored in the same struct:
/// (x', x'', theta_hat', beta_hat', delta'). `R` = [`Lanes`] holds W agents, one per lane.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct AgentState<const D: usize, const P: usize = 2, R = f64> {
    /// x_i (or x_i' in a rate)
    pub x: SVector<R, D>,
    /// x_i' (or x_i'')
    pub v: SVector<R, D>,
    /// theta_hat_i in the plant's layout [mass, damping, drag] (or its rate)
    pub theta_hat: SVector<R, P>,
    /// beta_hat_i (or its rate)
    pub beta_hat: R,
    /// delta_i (or its rate)
    pub delta: R,
}

impl<const D: usize, const P: usize, R: Real> AgentState<D, P, R> {
    /// self + h * rate
    #[inline(always)]
    pub fn advanced(&self, h: R, rate: &Self) -> Self {
        Self {
            x: crate::lanes::add_scaled(&self.x, &rate.x, h),
            v: crate::lanes::add_scaled(&self.v, &rate.v, h),
            theta_hat: crate::lanes::add_scaled(&self.theta_hat, &rate.theta_hat, h),
            beta_hat: self.beta_hat + rate.beta_hat * h,
            delta: self.delta + rate.delta * h,
        }
    }
}

impl<const D: usize, const P: usize, const W: usize> AgentState<D, P, Lanes<W>> {
    /// The states of W agents, agent l in lane l.
    #[inline(always)]
    pub fn gather(agent: impl Fn(usize) -> AgentState<D, P>) -> Self {
        let agents: [AgentState<D, P>; W] = std::array::from_fn(agent);
        Self {
            x: lanes::gather(|l| agents[l].x),
            v: lanes::gather(|l| agents[l].v),
            theta_hat: lanes::gather(|l| agents[l].theta_hat),
            beta_hat: Lanes::from_fn(|l| agents[l].beta_hat),
            delta: Lanes::from_fn(|l| agents[l].delta),
        }
    }

    /// Puts `agent` in lane l.
    #[inline(always)]
    pub fn set_lane(&mut self, l: usize, agent: &AgentState<D, P>) {
        for r in 0..D {
            self.x[r].0[l] = agent.x[r];
            self.v[r].0[l] = agent.v[r];
        }
        for k in 0..P {
            self.theta_hat[k].0[l] = agent.theta_hat[k];
        }
        self.beta_hat.0[l] = agent.beta_hat;
        self.delta.0[l] = agent.delta;
    }

    /// Whether every value of every lane is finite (0 x is 0 exactly when x is finite).
    #[inline(always)]
    pub fn all_finite(&self) -> bool {
        let zero = Lanes::splat(0.0);
        let mut probe = self.beta_hat * zero + self.delta * zero;
        for r in 0..D {
            probe += self.x[r] * zero + self.v[r] * zero;
        }
        for k in 0..P {
            probe += self.theta_hat[k] * zero;
        }
        // Every lane +-0 (no NaN): the OR of their bits without the sign bit is 0 (no branch per lane).
        probe.0.iter().fold(0u64, |bits, z| bits | z.to_bits()) << 1 == 0
    }

    /// The state in lane l.
    #[inline(always)]
    pub fn lane(&self, l: usize) -> AgentState<D, P> {
        AgentState {
            x: lanes::lane_of(&self.x, l),
            v: lanes::lane_of(&self.v, l),
            theta_hat: lanes::lane_of(&self.theta_hat, l),
            beta_hat: self.beta_hat.lane(l),
            delta: self.delta.lane(l),
        }
    }
}

impl<const D: usize> AgentState<D> {
    /// The seed's initial estimates at rest at the origin: M_hat = 0.5, eta_hat = 0, beta_hat = 0,
    /// delta = 10.
    pub const SEED: AgentState<D> = AgentState {
        x: SVector::from_array_storage(nalgebra::ArrayStorage([[0.0; D]; 1])),
        v: SVector::from_array_storage(nalgebra::ArrayStorage([[0.0; D]; 1])),
        theta_hat: SVector::from_array_storage(nalgebra::ArrayStorage([[0.5, 0.0]])),
        beta_hat: 0.0,
        delta: 10.0,
    };
}

impl<const D: usize, const P: usize> AgentState<D, P> {
    /// All zeros.
    pub fn zero() -> Self {
        Self { x: SVector::zeros(), v: SVector::zeros(), theta_hat: SVector::zeros(), beta_hat: 0.0, delta: 0.0 }
    }

    /// Whether every value is finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        // Indexing without short-circuits compiles to a few branch-free compares; nalgebra's
        // iterators cost several times more here, on the hot path.
        let mut finite = self.beta_hat.is_finite() & self.delta.is_finite();
        for k in 0..P {
            finite &= self.theta_hat[k].is_finite();
        }
        for k in 0..D {
            finite &= self.x[k].is_finite() & self.v[k].is_finite();
        }
        finite
    }
}

/// f64 values per agent state: x, v (D each), theta_hat (P), beta_hat, delta.
pub const fn width(d: usize, p: usize) -> usize {
    2 * d + p + 2
}

/// The states as one flat f64 slice, agent after agent (x, v, theta_hat, beta_hat, delta).
pub fn as_flat<const D: usize, const P: usize>(states: &[AgentState<D, P>]) -> &[f64] {
    const { assert!(std::mem::size_of::<AgentState<D, P>>() == 8 * width(D, P)) };
    // SAFETY: AgentState is repr(C) of nalgebra vectors of f64 (repr(C) arrays), so it is exactly
    // width(D, P) f64 values with f64 alignment and no padding (asserted above).
    unsafe { std::slice::from_raw_parts(states.as_ptr().cast::<f64>(), states.len() * width(D, P)) }
}

/// [`as_flat`], mutable.
pub fn as_flat_mut<const D: usize, const P: usize>(states: &mut [AgentState<D, P>]) -> &mut [f64] {
    const { assert!(std::mem::size_of::<AgentState<D, P>>() == 8 * width(D, P)) };
    // SAFETY: as in `as_flat`; every bit pattern is a valid f64.
    unsafe { std::slice::from_raw_parts_mut(states.as_mut_ptr().cast::<f64>(), states.len() * width(D, P)) }
}

/// A flat slice (a whole number of agents) as states.
pub fn from_flat<const D: usize, const P: usize>(flat: &[f64]) -> &[AgentState<D, P>] {
    const { assert!(std::mem::size_of::<AgentState<D, P>>() == 8 * width(D, P)) };
    assert_eq!(flat.len() % width(D, P), 0, "a whole number of agents");
    // SAFETY: same layout and alignment as `as_flat`, in the other direction.
    unsafe { std::slice::from_raw_parts(flat.as_ptr().cast::<AgentState<D, P>>(), flat.len() / width(D, P)) }
}

/// [`from_flat`], mutable.
pub fn from_flat_mut<const D: usize, const P: usize>(flat: &mut [f64]) -> &mut [AgentState<D, P>] {
    const { assert!(std::mem::size_of::<AgentState<D, P>>() == 8 * width(D, P)) };
    assert_eq!(flat.len() % width(D, P), 0, "a whole number of agents");
    // SAFETY: as in `from_flat`.
    unsafe { std::slice::from_raw_parts_mut(flat.as_mut_ptr().cast::<AgentState<D, P>>(), flat.len() / width(D, P)) }
}
