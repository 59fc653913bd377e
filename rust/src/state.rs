//! The closed-loop state of one agent, and its time derivative (same shape).

use nalgebra::{SVector, Vector2};

/// x_i, x_i', theta_hat_i = [M_hat, eta_hat], beta_hat_i, delta_i. A derivative is stored in the same
/// struct: (x', x'', theta_hat', beta_hat', delta').
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentState<const D: usize> {
    pub x: SVector<f64, D>,
    pub v: SVector<f64, D>,
    pub theta_hat: Vector2<f64>,
    pub beta_hat: f64,
    pub delta: f64,
}

impl<const D: usize> AgentState<D> {
    pub fn zero() -> Self {
        Self { x: SVector::zeros(), v: SVector::zeros(), theta_hat: Vector2::zeros(), beta_hat: 0.0, delta: 0.0 }
    }

    /// self + h * rate
    #[inline]
    pub fn advanced(&self, h: f64, rate: &Self) -> Self {
        Self {
            x: self.x + rate.x * h,
            v: self.v + rate.v * h,
            theta_hat: self.theta_hat + rate.theta_hat * h,
            beta_hat: self.beta_hat + rate.beta_hat * h,
            delta: self.delta + rate.delta * h,
        }
    }

    /// The RK4 combination self + h/6 (k1 + 2 k2 + 2 k3 + k4).
    #[inline]
    pub fn rk4_combined(&self, h: f64, k: [&Self; 4]) -> Self {
        let w = h / 6.0;
        let mix = |f: fn(&Self) -> f64| f(k[0]) + 2.0 * f(k[1]) + 2.0 * f(k[2]) + f(k[3]);
        Self {
            x: self.x + (k[0].x + 2.0 * k[1].x + 2.0 * k[2].x + k[3].x) * w,
            v: self.v + (k[0].v + 2.0 * k[1].v + 2.0 * k[2].v + k[3].v) * w,
            theta_hat: self.theta_hat + (k[0].theta_hat + 2.0 * k[1].theta_hat + 2.0 * k[2].theta_hat + k[3].theta_hat) * w,
            beta_hat: self.beta_hat + mix(|s| s.beta_hat) * w,
            delta: self.delta + mix(|s| s.delta) * w,
        }
    }

    #[inline]
    pub fn is_finite(&self) -> bool {
        // Indexing without short-circuits compiles to a few branch-free compares; nalgebra's
        // iterators cost several times more here, on the hot path.
        let mut finite = self.beta_hat.is_finite() & self.delta.is_finite();
        finite &= self.theta_hat[0].is_finite() & self.theta_hat[1].is_finite();
        for k in 0..D {
            finite &= self.x[k].is_finite() & self.v[k].is_finite();
        }
        finite
    }
}
