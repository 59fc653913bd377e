//! A box: parry's `Cuboid` of half-extents h about its centre, rotated by an angle in 2-D
//! (x_local = R(angle)^T (x - c)) and axis-aligned in 3-D. parry's projection in the local frame is
//! exact clamping, and its feature says how many coordinates were clamped: one (a face of normal
//! +-e_k), two in 3-D (an edge along the third axis) or all (a vertex).

use super::parry_math::{flat, from_flat, from_solid, solid};
use super::{check_length, check_vector, Proximity};
use crate::error::{check_finite, Error, Result};
use nalgebra::{SMatrix, SVector};
use parry2d_f64::query::PointQuery as _;
use parry3d_f64::query::PointQuery as _;

#[derive(Debug, Clone)]
pub(super) struct Cuboid<const D: usize> {
    half_extents: SVector<f64, D>,
    center: SVector<f64, D>,
    /// R(angle): local to world (the identity in 3-D)
    rotation: SMatrix<f64, D, D>,
}

/// Where parry's projection of a local point lies: on the face of normal `sign` e_axis, on the edge
/// along `axis` (3-D), or at a vertex.
enum Feature {
    Face { axis: usize, sign: f64 },
    Edge { axis: usize },
    Vertex,
}

impl<const D: usize> Cuboid<D> {
    pub(super) fn new(half_extents: &[f64], center: &[f64], angle: f64) -> Result<Self> {
        let half_extents = check_vector::<D>("Box.half_extents", half_extents)?;
        for (k, &h) in half_extents.iter().enumerate() {
            check_length(&format!("Box.half_extents[{k}]"), h)?;
        }
        let center = check_vector::<D>("Box.center", center)?;
        check_finite("Box.angle", angle)?;
        let mut rotation = SMatrix::<f64, D, D>::identity();
        if D == 2 {
            let (s, c) = angle.sin_cos();
            rotation[(0, 0)] = c;
            rotation[(0, 1)] = -s;
            rotation[(1, 0)] = s;
            rotation[(1, 1)] = c;
        } else if angle != 0.0 {
            return Err(Error::invalid("Box.angle", "0 in 3-D (boxes are axis-aligned there)", angle));
        }
        Ok(Self { half_extents, center, rotation })
    }

    /// c -+ |R| h (|R| entrywise): the box's extent along each world axis
    pub(super) fn bounds(&self) -> (SVector<f64, D>, SVector<f64, D>) {
        let reach = self.rotation.abs() * self.half_extents;
        (self.center - reach, self.center + reach)
    }

    pub(super) fn proximity(&self, x: &SVector<f64, D>) -> Proximity<D> {
        let local = self.rotation.transpose() * (x - self.center);
        let (inside, z, feature) = match D {
            2 => {
                use parry2d_f64::shape::{Cuboid, FeatureId};
                let (projection, id) =
                    Cuboid::new(flat(&self.half_extents)).project_local_point_and_get_feature(flat(&local));
                let feature = match id {
                    FeatureId::Face(i) => Feature::Face { axis: i as usize % 2, sign: if i < 2 { 1.0 } else { -1.0 } },
                    _ => Feature::Vertex,
                };
                (projection.is_inside, from_flat::<D>(projection.point), feature)
            }
            _ => {
                use parry3d_f64::shape::{Cuboid, FeatureId};
                let (projection, id) =
                    Cuboid::new(solid(&self.half_extents)).project_local_point_and_get_feature(solid(&local));
                let feature = match id {
                    FeatureId::Face(i) => Feature::Face { axis: i as usize % 3, sign: if i < 3 { 1.0 } else { -1.0 } },
                    // The low two bits are the axis the edge runs along.
                    FeatureId::Edge(code) => Feature::Edge { axis: (code & 3) as usize },
                    _ => Feature::Vertex,
                };
                (projection.is_inside, from_solid::<D>(projection.point), feature)
            }
        };
        if inside {
            return Proximity::inside();
        }
        let local = match feature {
            Feature::Face { axis, sign } => {
                let normal = super::axis::<D>(axis, sign);
                Proximity::face(sign * local[axis] - self.half_extents[axis], normal)
            }
            Feature::Edge { axis } => Proximity::rounded(&local, &z, 0.0, Some(super::axis::<D>(axis, 1.0))),
            Feature::Vertex => Proximity::rounded(&local, &z, 0.0, None),
        };
        // Back to the world frame: grad = R grad_local, Hess = R Hess_local R^T.
        Proximity {
            distance: local.distance,
            gradient: self.rotation * local.gradient,
            hessian: self.rotation * local.hessian * self.rotation.transpose(),
        }
    }
}
