//! The robot's plant and its linear parametrisation (the seed's eq. (1)):
//!
//! ```text
//! M(x) x'' + C(x, x') x' + D(x, x') x' + g(x) + tau_d = tau,
//! Y(x, x', xr', xr'') theta = M(x) xr'' + C(x, x') xr' + D(x, x') xr' + g(x),
//! ```
//!
//! with the plants of [`model::Plant`]: the mass-damper family (Appendix C's M x'' + eta x', per axis,
//! with quadratic drag, under gravity) and 2-D ground robots on a terrain of Gaussian hills. theta is
//! laid out [mass (1 or n), damping (1 or n), drag (0, 1 or n)]; a state stores it in P >= p slots
//! (the unused ones stay 0).
//!
//! Theory: docs/theory.md, sections 1, 7 and 18.

pub mod mass_damper;
pub mod model;
pub mod terrain;

pub use mass_damper::MassDamper;
pub use model::{Model, Plant};
pub use terrain::{Hill, Terrain};

use crate::lanes::{Lanes, Real};
use crate::sine;
use nalgebra::SVector;

/// The true plant parameters theta of one agent (in its plant's layout, P slots) and its disturbance
/// (`R` = [`Lanes`]: W agents').
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantParams<R = f64, const P: usize = 2> {
    /// theta_i, the true parameters: [mass, damping, drag] in the plant's layout
    pub theta: SVector<R, P>,
    /// a
    pub disturbance_amplitude: R,
    /// w
    pub disturbance_frequency: R,
}

impl<const P: usize> PlantParams<f64, P> {
    /// These parameters in every lane of `R`.
    #[inline(always)]
    pub fn splat<R: Real>(&self) -> PlantParams<R, P> {
        PlantParams {
            theta: self.theta.map(R::splat),
            disturbance_amplitude: R::splat(self.disturbance_amplitude),
            disturbance_frequency: R::splat(self.disturbance_frequency),
        }
    }
}

impl<const W: usize, const P: usize> PlantParams<Lanes<W>, P> {
    /// Agent l's parameters in lane l.
    #[inline(always)]
    pub fn gather(of: impl Fn(usize) -> PlantParams<f64, P>) -> Self {
        let p: [PlantParams<f64, P>; W] = std::array::from_fn(of);
        PlantParams {
            theta: SVector::from_fn(|k, _| Lanes::from_fn(|l| p[l].theta[k])),
            disturbance_amplitude: Lanes::from_fn(|l| p[l].disturbance_amplitude),
            disturbance_frequency: Lanes::from_fn(|l| p[l].disturbance_frequency),
        }
    }
}

impl PlantParams {
    /// The seed's plant and disturbance (Appendix C): M = 1 kg, eta = 0.5 N s/m, a = 0.1 N, w = 1 rad/s.
    pub const SEED: PlantParams = PlantParams::mass_damper(1.0, 0.5, 0.1, 1.0);

    /// Appendix C's plant M x'' + eta x' with theta = [M, eta] and the disturbance a sin(w i t) 1_n.
    pub const fn mass_damper(mass: f64, damping: f64, amplitude: f64, frequency: f64) -> Self {
        PlantParams {
            theta: SVector::from_array_storage(nalgebra::ArrayStorage([[mass, damping]])),
            disturbance_amplitude: amplitude,
            disturbance_frequency: frequency,
        }
    }

    /// M_i of Appendix C's plant (theta[0]).
    pub fn mass(&self) -> f64 {
        self.theta[0]
    }

    /// eta_i of Appendix C's plant (theta[1]).
    pub fn damping(&self) -> f64 {
        self.theta[1]
    }
}

/// d in tau_d,i = d 1_n = a sin(w i t) 1_n, with the agent's 1-based `number` i (one agent, or W
/// agents in lanes: [`sine::sin`] gives the same bits either way).
#[inline(always)]
pub fn disturbance<R: Real, const P: usize>(p: &PlantParams<R, P>, number: R, t: f64) -> R {
    p.disturbance_amplitude * sine::sin(p.disturbance_frequency * number * R::splat(t))
}

/// The 1-based number i of the agent at `index`, as the disturbance uses it.
#[inline(always)]
pub fn number(index: usize) -> f64 {
    index as f64 + 1.0
}
