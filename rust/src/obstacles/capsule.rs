//! A capsule: parry's `Capsule`, the points within a radius of a segment [a, b] (walls, posts). Its
//! core is the segment: z is an end (a vertex) or inside it (an edge of direction (b - a) / |b - a|),
//! as parry's projection onto the segment says.

use super::parry_math::{flat, solid};
use super::{check_length, check_vector, Proximity};
use crate::error::Result;
use nalgebra::SVector;
use parry2d_f64::query::PointQuery as _;
use parry3d_f64::query::PointQuery as _;

#[derive(Debug, Clone)]
pub(super) struct Capsule<const D: usize> {
    a: SVector<f64, D>,
    b: SVector<f64, D>,
    radius: f64,
}

impl<const D: usize> Capsule<D> {
    pub(super) fn new(a: &[f64], b: &[f64], radius: f64) -> Result<Self> {
        let radius = check_length("Capsule.radius", radius)?;
        let a = check_vector::<D>("Capsule.a", a)?;
        let b = check_vector::<D>("Capsule.b", b)?;
        Ok(Self { a, b, radius })
    }

    /// min(a, b) - radius, max(a, b) + radius, per coordinate
    pub(super) fn bounds(&self) -> (SVector<f64, D>, SVector<f64, D>) {
        let lo = self.a.zip_map(&self.b, f64::min).add_scalar(-self.radius);
        (lo, self.a.zip_map(&self.b, f64::max).add_scalar(self.radius))
    }

    pub(super) fn proximity(&self, x: &SVector<f64, D>) -> Proximity<D> {
        // (inside, the end nearest x when that is the core's nearest point, else None)
        let (inside, end) = match D {
            2 => {
                use parry2d_f64::shape::{Capsule, FeatureId};
                let capsule = Capsule::new(flat(&self.a), flat(&self.b), self.radius);
                let inside = capsule.project_local_point(flat(x), true).is_inside;
                let (_, feature) = capsule.segment.project_local_point_and_get_feature(flat(x));
                (inside, if let FeatureId::Vertex(i) = feature { Some(i) } else { None })
            }
            _ => {
                use parry3d_f64::shape::{Capsule, FeatureId};
                let capsule = Capsule::new(solid(&self.a), solid(&self.b), self.radius);
                let inside = capsule.project_local_point(solid(x), true).is_inside;
                let (_, feature) = capsule.segment.project_local_point_and_get_feature(solid(x));
                (inside, if let FeatureId::Vertex(i) = feature { Some(i) } else { None })
            }
        };
        if inside {
            return Proximity::inside();
        }
        if let Some(end) = end {
            // Vertex 0 is a, vertex 1 is b.
            let z = if end == 0 { self.a } else { self.b };
            return Proximity::rounded(x, &z, self.radius, None);
        }
        // Inside the segment: z recomputed on the line through a along e.
        let e = (self.b - self.a).normalize();
        let z = self.a + e * (x - self.a).dot(&e);
        Proximity::rounded(x, &z, self.radius, Some(e))
    }
}
