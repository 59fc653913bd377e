//! nalgebra <-> parry (glam) vectors, for the dimension of an obstacle: parry has one crate per
//! dimension, and D is 2 or 3.

use nalgebra::SVector;

/// x as a 2-D parry vector (D = 2).
pub(super) fn flat<const D: usize>(x: &SVector<f64, D>) -> parry2d_f64::math::Vector {
    parry2d_f64::math::Vector::new(x[0], x[1])
}

/// x as a 3-D parry vector (D = 3).
pub(super) fn solid<const D: usize>(x: &SVector<f64, D>) -> parry3d_f64::math::Vector {
    parry3d_f64::math::Vector::new(x[0], x[1], x[2])
}

/// A 2-D parry vector as an SVector (D = 2).
pub(super) fn from_flat<const D: usize>(v: parry2d_f64::math::Vector) -> SVector<f64, D> {
    SVector::from_fn(|k, _| [v.x, v.y][k])
}

/// A 3-D parry vector as an SVector (D = 3).
pub(super) fn from_solid<const D: usize>(v: parry3d_f64::math::Vector) -> SVector<f64, D> {
    SVector::from_fn(|k, _| [v.x, v.y, v.z][k])
}
