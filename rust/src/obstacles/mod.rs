//! Static obstacles in the world frame, built on parry's shapes: a sphere (a disc in 2-D), a box
//! (rotated by an angle in 2-D, axis-aligned in 3-D), a capsule, a convex polygon (2-D) and the
//! convex hull of points (3-D). Each gives the distance d(x) from a point to it (0 inside) and,
//! outside, the gradient and Hessian of d from the feature of the obstacle that parry's projection
//! lands on ([`Proximity`]); [`ObstacleField`] sums the obstacle potential U_O over them.
//!
//! Every obstacle is a convex core K (a point, a segment or a polytope) grown by a radius r >= 0
//! (a sphere's, a capsule's; 0 for a polytope), so that d(x) = |x - z| - r with z the point of K
//! nearest x. With u = (x - z) / |x - z| and P = dz/dx, which is 0 when z is a vertex, e e^T when
//! z is inside an edge of direction e and I - n n^T when z is inside a face of normal n,
//!
//! ```text
//! grad d = u,    Hess d = (I - P - u u^T) / |x - z|,
//! ```
//!
//! so Hess d = 0 on a face (u = n), (I - e e^T - u u^T) / |x - z| on an edge and
//! (I - u u^T) / |x - z| at a vertex, and Hess d^2 = 2 u u^T + 2 d Hess d is 2 n n^T, 2 (I - e e^T)
//! and 2 I for a polytope. d is C^1 outside the obstacle; its Hessian jumps where z changes feature.
//!
//! parry finds z (its point projection); the feature is then read off exactly: a segment's feature
//! is parry's, a box's is parry's (its projection is exact clamping), and a polytope's is given by
//! the planes of its faces through parry's projected point, after which z and d are recomputed from
//! that feature's own geometry so that d, u and Hess d agree to rounding.
//!
//! Theory: docs/obstacles.md.

mod broadphase;
mod capsule;
mod cuboid;
mod parry_math;
mod polytope;
mod potential;
mod sphere;

pub use potential::{ObstacleField, ObstacleTerms, Violation};

use crate::error::{check_finite, check_positive, Error, Result};
use nalgebra::{SMatrix, SVector};

/// The distance from a point to an obstacle and, outside it, the derivatives of that distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proximity<const D: usize> {
    /// d(x): 0 inside or on the obstacle
    pub distance: f64,
    /// grad d = u, the unit vector from the nearest point of the core to x (0 inside)
    pub gradient: SVector<f64, D>,
    /// Hess d (0 inside)
    pub hessian: SMatrix<f64, D, D>,
}

impl<const D: usize> Proximity<D> {
    /// A point inside or on the obstacle.
    fn inside() -> Self {
        Self { distance: 0.0, gradient: SVector::zeros(), hessian: SMatrix::zeros() }
    }

    /// d = n . x - b on a face of unit normal n (or a 2-D polygon's edge): grad d = n, Hess d = 0.
    fn face(distance: f64, normal: SVector<f64, D>) -> Self {
        if !(distance > 0.0) {
            return Self::inside();
        }
        Self { distance, gradient: normal, hessian: SMatrix::zeros() }
    }

    /// d = |x - z| - radius with z the core's nearest point, `edge` the unit direction of the edge
    /// holding z (None: z is a vertex).
    fn rounded(x: &SVector<f64, D>, z: &SVector<f64, D>, radius: f64, edge: Option<SVector<f64, D>>) -> Self {
        let offset = x - z;
        let rho = offset.norm();
        let distance = rho - radius;
        if !(distance > 0.0) {
            return Self::inside();
        }
        let u = offset / rho;
        let mut projector = SMatrix::<f64, D, D>::identity() - u * u.transpose();
        if let Some(e) = edge {
            projector -= e * e.transpose();
        }
        Self { distance, gradient: u, hessian: projector / rho }
    }
}

/// An obstacle, validated by its constructors ([`Obstacle::sphere`], ...).
#[derive(Debug, Clone)]
pub struct Obstacle<const D: usize>(Kind<D>);

#[derive(Debug, Clone)]
enum Kind<const D: usize> {
    Sphere(sphere::Sphere<D>),
    Cuboid(cuboid::Cuboid<D>),
    Capsule(capsule::Capsule<D>),
    // Boxed: its vertex and face lists and parry's polytope are far larger than the other kinds.
    Polytope(Box<polytope::Polytope<D>>),
}

/// The largest radius or half-extent an obstacle may have (d^2 and U_O's powers of it stay finite).
const LARGEST: f64 = 1e50;

pub(crate) fn check_vector<const D: usize>(name: &str, v: &[f64]) -> Result<SVector<f64, D>> {
    if v.len() != D {
        return Err(Error::invalid(name, format!("{D} numbers (the dimension)"), format!("{} numbers", v.len())));
    }
    for (k, &x) in v.iter().enumerate() {
        check_finite(&format!("{name}[{k}]"), x)?;
    }
    Ok(SVector::from_column_slice(v))
}

/// `sign` e_axis.
pub(crate) fn axis<const D: usize>(axis: usize, sign: f64) -> SVector<f64, D> {
    SVector::from_fn(|k, _| if k == axis { sign } else { 0.0 })
}

pub(crate) fn check_length(name: &str, value: f64) -> Result<f64> {
    check_positive(name, value)?;
    if value > LARGEST {
        return Err(Error::invalid(name, "a length at most 1e50", value));
    }
    Ok(value)
}

impl<const D: usize> Obstacle<D> {
    /// The kinds, as the bindings, Python and saved files name them, with their fixed parameters
    /// ((name, width), width 0 meaning "the dimension n"); a polygon's vertices and a hull's points
    /// are a list of points of their own.
    pub const KINDS: [(&'static str, &'static [(&'static str, usize)]); 5] = [
        ("sphere", &[("radius", 1), ("center", 0)]),
        ("box", &[("half_extents", 0), ("center", 0), ("angle", 1)]),
        ("capsule", &[("a", 0), ("b", 0), ("radius", 1)]),
        ("convex_polygon", &[]),
        ("convex_hull", &[]),
    ];

    /// Sphere(radius, center): the points within `radius` of `center` (a disc in 2-D).
    pub fn sphere(radius: f64, center: &[f64]) -> Result<Self> {
        Ok(Self(Kind::Sphere(sphere::Sphere::new(radius, center)?)))
    }

    /// Box(half_extents, center, angle): |R(angle)^T (x - center)|_k <= half_extents_k; in 2-D
    /// rotated by `angle` (radians, counter-clockwise), in 3-D axis-aligned (`angle` must be 0).
    pub fn cuboid(half_extents: &[f64], center: &[f64], angle: f64) -> Result<Self> {
        Ok(Self(Kind::Cuboid(cuboid::Cuboid::new(half_extents, center, angle)?)))
    }

    /// Capsule(a, b, radius): the points within `radius` of the segment [a, b].
    pub fn capsule(a: &[f64], b: &[f64], radius: f64) -> Result<Self> {
        Ok(Self(Kind::Capsule(capsule::Capsule::new(a, b, radius)?)))
    }

    /// ConvexPolygon(vertices) (2-D): a strictly convex polygon, its vertices in order (either
    /// orientation).
    pub fn convex_polygon(vertices: &[SVector<f64, D>]) -> Result<Self> {
        Ok(Self(Kind::Polytope(Box::new(polytope::Polytope::polygon(vertices)?))))
    }

    /// ConvexHull(points) (3-D): the convex hull of points not all in one plane.
    pub fn convex_hull(points: &[SVector<f64, D>]) -> Result<Self> {
        Ok(Self(Kind::Polytope(Box::new(polytope::Polytope::hull(points)?))))
    }

    /// An obstacle of `kind` ([`Obstacle::KINDS`]) from its fixed parameters, flat in the order
    /// of its layout, and its list of points (a polygon's vertices, a hull's points; empty for
    /// the others).
    pub fn from_parameters(kind: &str, parameters: &[f64], points: &[SVector<f64, D>]) -> Result<Self> {
        let Some((_, layout)) = Self::KINDS.iter().find(|(k, _)| *k == kind) else {
            let kinds: Vec<String> = Self::KINDS.iter().map(|(k, _)| format!("{k:?}")).collect();
            return Err(Error::invalid("obstacle kind", format!("one of {}", kinds.join(", ")), format!("{kind:?}")));
        };
        let widths: Vec<usize> = layout.iter().map(|&(_, w)| if w == 0 { D } else { w }).collect();
        let len: usize = widths.iter().sum();
        if parameters.len() != len {
            return Err(Error::invalid(format!("{kind} parameters"), format!("{len} numbers"), parameters.len()));
        }
        let takes_points = layout.is_empty();
        if !takes_points && !points.is_empty() {
            return Err(Error::invalid(
                format!("{kind} points"),
                "none (only polygons and hulls have points)",
                points.len(),
            ));
        }
        let mut parts = vec![];
        let mut at = 0;
        for w in widths {
            parts.push(&parameters[at..at + w]);
            at += w;
        }
        match kind {
            "sphere" => Self::sphere(parts[0][0], parts[1]),
            "box" => Self::cuboid(parts[0], parts[1], parts[2][0]),
            "capsule" => Self::capsule(parts[0], parts[1], parts[2][0]),
            "convex_polygon" => Self::convex_polygon(points),
            _ => Self::convex_hull(points),
        }
    }

    /// The name of this obstacle's kind, as in [`Obstacle::KINDS`].
    pub fn kind(&self) -> &'static str {
        match &self.0 {
            Kind::Sphere(_) => "sphere",
            Kind::Cuboid(_) => "box",
            Kind::Capsule(_) => "capsule",
            Kind::Polytope(p) => p.kind(),
        }
    }

    /// d(x): the distance from x to the obstacle, 0 inside or on it.
    pub fn distance(&self, x: &SVector<f64, D>) -> f64 {
        self.proximity(x).distance
    }

    /// d(x) with its gradient and Hessian (module doc); all zero inside or on the obstacle.
    pub fn proximity(&self, x: &SVector<f64, D>) -> Proximity<D> {
        match &self.0 {
            Kind::Sphere(s) => s.proximity(x),
            Kind::Cuboid(b) => b.proximity(x),
            Kind::Capsule(c) => c.proximity(x),
            Kind::Polytope(p) => p.proximity(x),
        }
    }

    /// A box (lo, hi) holding the obstacle, per coordinate (the broadphase's; see
    /// `broadphase.rs` for the margin its queries add).
    pub fn bounds(&self) -> (SVector<f64, D>, SVector<f64, D>) {
        match &self.0 {
            Kind::Sphere(s) => s.bounds(),
            Kind::Cuboid(b) => b.bounds(),
            Kind::Capsule(c) => c.bounds(),
            Kind::Polytope(p) => p.bounds(),
        }
    }

    /// The vertices of a polygon or a hull (empty for the other kinds).
    pub fn vertices(&self) -> Vec<SVector<f64, D>> {
        match &self.0 {
            Kind::Polytope(p) => p.vertices().to_vec(),
            _ => vec![],
        }
    }

    /// The faces of a hull as lists of indices into [`Obstacle::vertices`], each in order around
    /// the face (empty for the other kinds).
    pub fn faces(&self) -> Vec<Vec<u32>> {
        match &self.0 {
            Kind::Polytope(p) => p.faces(),
            _ => vec![],
        }
    }
}

#[cfg(test)]
mod broadphase_tests;
#[cfg(test)]
mod tests;
