//! A sphere (a disc in 2-D): parry's `Ball` about its centre. Its core is one point, the centre:
//! d = |x - c| - radius.

use super::parry_math::{flat, solid};
use super::{check_length, check_vector, Proximity};
use crate::error::Result;
use nalgebra::SVector;
use parry2d_f64::query::PointQuery as _;
use parry3d_f64::query::PointQuery as _;

#[derive(Debug, Clone)]
pub(super) struct Sphere<const D: usize> {
    center: SVector<f64, D>,
    radius: f64,
}

impl<const D: usize> Sphere<D> {
    pub(super) fn new(radius: f64, center: &[f64]) -> Result<Self> {
        let radius = check_length("Sphere.radius", radius)?;
        let center = check_vector::<D>("Sphere.center", center)?;
        Ok(Self { center, radius })
    }

    /// c -+ radius
    pub(super) fn bounds(&self) -> (SVector<f64, D>, SVector<f64, D>) {
        (self.center.add_scalar(-self.radius), self.center.add_scalar(self.radius))
    }

    pub(super) fn proximity(&self, x: &SVector<f64, D>) -> Proximity<D> {
        let local = x - self.center;
        let inside = match D {
            2 => parry2d_f64::shape::Ball::new(self.radius).project_local_point(flat(&local), true).is_inside,
            _ => parry3d_f64::shape::Ball::new(self.radius).project_local_point(solid(&local), true).is_inside,
        };
        if inside {
            return Proximity::inside();
        }
        Proximity::rounded(x, &self.center, self.radius, None)
    }
}
