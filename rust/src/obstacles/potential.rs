//! The obstacle potential: for a robot at x and an obstacle o at distance d = d_o(x) (s = d^2),
//!
//! ```text
//! U_O(s) = k_o min(0, s - R_o^2)^2 / (s - r_o^2)^2,
//! U_O'(s) = 2 k_o (s - R_o^2)(R_o^2 - r_o^2) / (s - r_o^2)^3,
//! U_O''(s) = 2 k_o (R_o^2 - r_o^2)(3 R_o^2 - r_o^2 - 2 s) / (s - r_o^2)^4      (s < R_o^2),
//! ```
//!
//! R_o = obstacle_range, r_o = clearance < R_o: the seed's collision potential against a fixed body.
//! With grad s = 2 d grad d and Hess s = 2 grad d grad d^T + 2 d Hess d ([`super::Proximity`]),
//! grad U_O = U_O' grad s and Hess U_O = U_O'' grad s grad s^T + U_O' Hess s. An obstacle farther
//! than R_o adds nothing; a robot at d <= r_o has collided with it ([`Violation`]).
//!
//! The sum runs over the obstacles in their order, and with [`super::broadphase`] over only those
//! that can be within R_o of x (the others add exactly nothing), still in their order: the same
//! sum, bit for bit, as over every obstacle. The nearest obstacle is taken over every obstacle, in
//! range or not: among the candidates when one of them is within R_o (every other obstacle is
//! farther), else by the broadphase's nearest-obstacle search.

use super::broadphase::{Broadphase, Candidates};
use super::Obstacle;
use crate::error::{check_non_negative, check_positive, Error, Result};
use nalgebra::{SMatrix, SVector};

/// Static obstacles with the gain, range and clearance of their potential.
#[derive(Debug, Clone)]
pub struct ObstacleField<const D: usize> {
    obstacles: Vec<Obstacle<D>>,
    gain: f64,
    range: f64,
    clearance: f64,
    /// parry's BVH over the obstacles (None: the sums run over every obstacle)
    broadphase: Option<Broadphase>,
}

/// The sum over the obstacles of U_O and its derivatives at one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleTerms<const D: usize> {
    /// sum_o U_O
    pub potential: f64,
    /// sum_o dU_O/dx
    pub gradient: SVector<f64, D>,
    /// sum_o d^2 U_O / dx^2
    pub hessian: SMatrix<f64, D, D>,
    /// min_o d_o(x), the distance to the nearest obstacle (infinite when there is none)
    pub nearest: f64,
    /// the o of `nearest`, the first of equals (usize::MAX when there is none)
    pub nearest_index: usize,
}

/// A point at or inside the clearance of an obstacle: the lowest-numbered such obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Violation {
    /// the obstacle's index in the field
    pub obstacle: usize,
    /// d, at most the clearance
    pub distance: f64,
}

impl Violation {
    /// The error for robot `robot` at time `time`, with the field's clearance.
    pub fn error(&self, robot: usize, time: f64, clearance: f64) -> Error {
        Error::ObstacleCollision { robot, obstacle: self.obstacle, time, distance: self.distance, clearance }
    }
}

impl<const D: usize> ObstacleField<D> {
    /// The defaults of (k_o, obstacle_range, clearance): the seed's pair potential's gain, a range
    /// of 0.6 m and a clearance of 0.1 m (a robot's radius plus a margin, world lengths).
    pub const DEFAULTS: (f64, f64, f64) = (0.5, 0.6, 0.1);

    /// A field of `obstacles` with gain k_o >= 0, range R_o > 0 and clearance 0 <= r_o < R_o.
    pub fn new(obstacles: Vec<Obstacle<D>>, gain: f64, range: f64, clearance: f64) -> Result<Self> {
        check_non_negative("k_o", gain)?;
        check_positive("obstacle_range", range)?;
        check_non_negative("clearance", clearance)?;
        if !(clearance < range) {
            return Err(Error::invalid("clearance", format!("a clearance < obstacle_range = {range:?}"), clearance));
        }
        let broadphase = Broadphase::new(&obstacles)?;
        Ok(Self { obstacles, gain, range, clearance, broadphase })
    }

    /// The same field summing over every obstacle at every point (no broadphase), for comparison.
    pub fn without_broadphase(mut self) -> Self {
        self.broadphase = None;
        self
    }

    /// Whether [`ObstacleField::terms`] uses the broadphase (module doc).
    pub fn has_broadphase(&self) -> bool {
        self.broadphase.is_some()
    }

    /// The obstacles.
    pub fn obstacles(&self) -> &[Obstacle<D>] {
        &self.obstacles
    }

    /// r_o
    pub fn clearance(&self) -> f64 {
        self.clearance
    }

    /// k_o
    pub fn gain(&self) -> f64 {
        self.gain
    }

    /// R_o
    pub fn range(&self) -> f64 {
        self.range
    }

    /// (U_O, U_O', U_O'') at s = d^2 for r_o^2 < s < R_o^2 (module doc).
    pub fn energy(&self, s: f64) -> (f64, f64, f64) {
        let (range2, clear2) = (self.range * self.range, self.clearance * self.clearance);
        let active = s - range2;
        let inv_gap = 1.0 / (s - clear2);
        let inv_gap2 = inv_gap * inv_gap;
        let scale = 2.0 * self.gain * (range2 - clear2);
        (
            self.gain * active * active * inv_gap2,
            scale * active * inv_gap2 * inv_gap,
            scale * (3.0 * range2 - clear2 - 2.0 * s) * inv_gap2 * inv_gap2,
        )
    }

    /// The sum of U_O, its gradient and its Hessian over the obstacles within R_o of x, or the
    /// first obstacle whose clearance x is at or inside.
    pub fn terms(&self, x: &SVector<f64, D>) -> std::result::Result<ObstacleTerms<D>, Violation> {
        if let Some(broadphase) = &self.broadphase {
            let mut candidates = Candidates::new();
            if broadphase.within(x, self.range, &mut candidates) {
                let mut terms = self.sum(x, candidates.sorted().iter().map(|&o| o as usize))?;
                if !(terms.nearest <= self.range) {
                    // Every obstacle left out is farther than R_o, so that the nearest can be any.
                    let seed = (terms.nearest, terms.nearest_index);
                    (terms.nearest, terms.nearest_index) =
                        broadphase.nearest(x, seed, |o| self.obstacles[o].distance(x));
                }
                return Ok(terms);
            }
        }
        self.sum(x, 0..self.obstacles.len())
    }

    /// [`ObstacleField::terms`] over the obstacles numbered `indices`, in increasing order.
    fn sum(
        &self,
        x: &SVector<f64, D>,
        indices: impl Iterator<Item = usize>,
    ) -> std::result::Result<ObstacleTerms<D>, Violation> {
        let mut terms = ObstacleTerms {
            potential: 0.0,
            gradient: SVector::zeros(),
            hessian: SMatrix::zeros(),
            nearest: f64::INFINITY,
            nearest_index: usize::MAX,
        };
        for o in indices {
            let near = self.obstacles[o].proximity(x);
            let d = near.distance;
            if !(d > self.clearance) {
                return Err(Violation { obstacle: o, distance: d });
            }
            if d < terms.nearest {
                terms.nearest = d;
                terms.nearest_index = o;
            }
            if d >= self.range {
                continue;
            }
            let (u, du, ddu) = self.energy(d * d);
            let grad_s = near.gradient * (2.0 * d);
            let hess_s = near.gradient * near.gradient.transpose() * 2.0 + near.hessian * (2.0 * d);
            terms.potential += u;
            terms.gradient += grad_s * du;
            terms.hessian += grad_s * grad_s.transpose() * ddu + hess_s * du;
        }
        Ok(terms)
    }
}
