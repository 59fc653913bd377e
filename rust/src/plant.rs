//! The robot's plant and its linear parametrisation. The simulations use Appendix C's
//! M_i x'' + eta_i x' + tau_d,i = tau_i; a general plant M(x) x'' + C x' + D(x) x' + g(x) changes
//! only [`regressor_product`], [`regressor_transpose_product`] and [`acceleration`].
//!
//! Theory: docs/theory.md, sections 1 and 7.

use crate::lanes::{Lanes, Real};
use crate::sine;
use nalgebra::{SVector, Vector2};

/// The true plant parameters of one agent and its disturbance (`R` = [`Lanes`]: W agents').
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantParams<R = f64> {
    /// M_i
    pub mass: R,
    /// eta_i
    pub damping: R,
    /// a
    pub disturbance_amplitude: R,
    /// w
    pub disturbance_frequency: R,
}

impl PlantParams {
    /// These parameters in every lane of `R`.
    #[inline(always)]
    pub fn splat<R: Real>(&self) -> PlantParams<R> {
        PlantParams {
            mass: R::splat(self.mass),
            damping: R::splat(self.damping),
            disturbance_amplitude: R::splat(self.disturbance_amplitude),
            disturbance_frequency: R::splat(self.disturbance_frequency),
        }
    }
}

impl<const W: usize> PlantParams<Lanes<W>> {
    /// Agent l's parameters in lane l.
    #[inline(always)]
    pub fn gather(of: impl Fn(usize) -> PlantParams) -> Self {
        let p: [PlantParams; W] = std::array::from_fn(of);
        PlantParams {
            mass: Lanes::from_fn(|l| p[l].mass),
            damping: Lanes::from_fn(|l| p[l].damping),
            disturbance_amplitude: Lanes::from_fn(|l| p[l].disturbance_amplitude),
            disturbance_frequency: Lanes::from_fn(|l| p[l].disturbance_frequency),
        }
    }
}

impl PlantParams {
    /// The seed's plant and disturbance (Appendix C): M = 1 kg, eta = 0.5 N s/m, a = 0.1 N, w = 1 rad/s.
    pub const SEED: PlantParams =
        PlantParams { mass: 1.0, damping: 0.5, disturbance_amplitude: 0.1, disturbance_frequency: 1.0 };
}

/// d in tau_d,i = d 1_n = a sin(w i t) 1_n, with the agent's 1-based `number` i (one agent, or W
/// agents in lanes: [`sine::sin`] gives the same bits either way).
#[inline(always)]
pub fn disturbance<R: Real>(p: &PlantParams<R>, number: R, t: f64) -> R {
    p.disturbance_amplitude * sine::sin(p.disturbance_frequency * number * R::splat(t))
}

/// The 1-based number i of the agent at `index`, as the disturbance uses it.
#[inline(always)]
pub fn number(index: usize) -> f64 {
    index as f64 + 1.0
}

/// Y_i theta with Y_i = [xr'', xr'] and theta = [M, eta].
#[inline]
pub fn regressor_product<R: Real, const D: usize>(
    xr_ddot: &SVector<R, D>,
    xr_dot: &SVector<R, D>,
    theta: &Vector2<R>,
) -> SVector<R, D> {
    xr_ddot * theta[0] + xr_dot * theta[1]
}

/// Y_i^T s.
#[inline]
pub fn regressor_transpose_product<R: Real, const D: usize>(
    xr_ddot: &SVector<R, D>,
    xr_dot: &SVector<R, D>,
    s: &SVector<R, D>,
) -> Vector2<R> {
    Vector2::new(crate::lanes::dot(xr_ddot, s), crate::lanes::dot(xr_dot, s))
}

/// x'' = (tau - eta x' - tau_d) / M with tau_d = d 1_n.
#[inline]
pub fn acceleration<R: Real, const D: usize>(
    p: &PlantParams<R>,
    tau: &SVector<R, D>,
    velocity: &SVector<R, D>,
    disturbance: R,
) -> SVector<R, D> {
    (tau - velocity * p.damping).add_scalar(-disturbance) / p.mass
}
