//! A convex polytope: a convex polygon in 2-D (parry's `ConvexPolygon`, from its vertices in order)
//! or the convex hull of points in 3-D (parry's `ConvexPolyhedron::from_convex_hull`), with the
//! planes n_f . x = b_f of its faces (a polygon's edges in 2-D).
//!
//! parry projects x onto it; the faces whose planes pass through the projected point y (to within
//! 1e-9 of the polytope's size) give the feature: one face (z inside it: d = n_f . x - b_f), two
//! faces in 3-D (z inside their common edge, recomputed on that edge's line), or more (z is the
//! vertex nearest y).

use super::parry_math::{flat, from_flat, from_solid, solid};
use super::Proximity;
use crate::error::{check_finite, Error, Result};
use nalgebra::SVector;
use parry2d_f64::query::PointQuery as _;
use parry3d_f64::query::PointQuery as _;

#[derive(Debug, Clone)]
pub(super) struct Polytope<const D: usize> {
    vertices: Vec<SVector<f64, D>>,
    /// (unit outward normal n_f, offset b_f): the face's plane n_f . x = b_f
    planes: Vec<(SVector<f64, D>, f64)>,
    /// each face's vertices, in order around it (3-D; a polygon's edge f joins vertices f, f + 1)
    faces: Vec<Vec<u32>>,
    /// how far from a plane a point of it may be found (1e-9 of the polytope's size)
    tolerance: f64,
    shape: Parry,
}

#[derive(Debug, Clone)]
enum Parry {
    Polygon(parry2d_f64::shape::ConvexPolygon),
    Polyhedron(parry3d_f64::shape::ConvexPolyhedron),
}

/// The points' values, each coordinate checked finite.
fn checked<const D: usize>(name: &str, points: &[SVector<f64, D>]) -> Result<()> {
    for (i, p) in points.iter().enumerate() {
        for (k, &x) in p.iter().enumerate() {
            check_finite(&format!("{name}[{i}][{k}]"), x)?;
        }
    }
    Ok(())
}

/// The polytope's size for the tolerance: its largest coordinate or its extent, whichever is larger.
fn size<const D: usize>(points: &[SVector<f64, D>]) -> f64 {
    let coordinate = points.iter().flat_map(|p| p.iter()).fold(0.0f64, |m, &c| m.max(c.abs()));
    let first = points[0];
    let extent = points.iter().fold(0.0f64, |m, p| m.max((p - first).norm()));
    coordinate.max(extent)
}

impl<const D: usize> Polytope<D> {
    pub(super) fn kind(&self) -> &'static str {
        match self.shape {
            Parry::Polygon(_) => "convex_polygon",
            Parry::Polyhedron(_) => "convex_hull",
        }
    }

    pub(super) fn vertices(&self) -> &[SVector<f64, D>] {
        &self.vertices
    }

    /// The vertices' smallest and largest coordinates.
    pub(super) fn bounds(&self) -> (SVector<f64, D>, SVector<f64, D>) {
        let lo = self.vertices.iter().fold(self.vertices[0], |m, v| m.zip_map(v, f64::min));
        (lo, self.vertices.iter().fold(self.vertices[0], |m, v| m.zip_map(v, f64::max)))
    }

    pub(super) fn faces(&self) -> Vec<Vec<u32>> {
        self.faces.clone()
    }

    /// A strictly convex polygon from its vertices in order, either orientation (2-D).
    pub(super) fn polygon(vertices: &[SVector<f64, D>]) -> Result<Self> {
        let name = "ConvexPolygon.vertices";
        if D != 2 {
            return Err(Error::invalid(
                name,
                "2-D vertices (a polygon is a 2-D obstacle; in 3-D use ConvexHull)",
                format!("{D}-D points"),
            ));
        }
        let n = vertices.len();
        if n < 3 {
            return Err(Error::invalid(name, "at least 3 vertices", n));
        }
        checked(name, vertices)?;
        let edge = |i: usize| vertices[(i + 1) % n] - vertices[i % n];
        let mut turning = 0.0;
        let mut orientation = 0.0;
        for i in 0..n {
            // The turn at vertex i + 1, from edge i to edge i + 1.
            let (a, b) = (edge(i), edge(i + 1));
            let at = (i + 1) % n;
            if a.norm() == 0.0 {
                return Err(Error::invalid(
                    name,
                    "distinct consecutive vertices",
                    format!("vertex {at} repeats vertex {i}"),
                ));
            }
            let cross = a[0] * b[1] - a[1] * b[0];
            if !(cross.abs() > 1e-9 * a.norm() * b.norm()) {
                return Err(Error::invalid(
                    name,
                    "a strictly convex polygon",
                    format!("vertices {i}, {at} and {} in one line", (i + 2) % n),
                ));
            }
            if orientation == 0.0 {
                orientation = cross.signum();
            } else if cross.signum() != orientation {
                return Err(Error::invalid(
                    name,
                    "a convex polygon (every turn the same way)",
                    format!("a non-convex polygon: it turns the other way at vertex {at}"),
                ));
            }
            turning += cross.atan2(a.dot(&b));
        }
        let turns = (turning.abs() / std::f64::consts::TAU).round();
        if turns != 1.0 {
            return Err(Error::invalid(
                name,
                "a convex polygon (going around once)",
                format!("a self-intersecting polygon going around {turns} times"),
            ));
        }
        // Counter-clockwise, as parry's polygons are.
        let mut ccw: Vec<SVector<f64, D>> = vertices.to_vec();
        if orientation < 0.0 {
            ccw.reverse();
        }
        let planes = (0..n)
            .map(|i| {
                let e = ccw[(i + 1) % n] - ccw[i];
                let normal = SVector::<f64, D>::from_fn(|k, _| [e[1], -e[0]][k]).normalize();
                (normal, normal.dot(&ccw[i]))
            })
            .collect();
        let shape = parry2d_f64::shape::ConvexPolygon::from_convex_polyline_unmodified(ccw.iter().map(flat).collect())
            .ok_or_else(|| Error::invalid(name, "a convex polygon parry accepts", "one it refused"))?;
        let faces = (0..n as u32).map(|i| vec![i, (i + 1) % n as u32]).collect();
        let tolerance = 1e-9 * size(&ccw);
        Ok(Self { vertices: ccw, planes, faces, tolerance, shape: Parry::Polygon(shape) })
    }

    /// The convex hull of `points`, not all in one plane (3-D).
    pub(super) fn hull(points: &[SVector<f64, D>]) -> Result<Self> {
        let name = "ConvexHull.points";
        if D != 3 {
            return Err(Error::invalid(
                name,
                "3-D points (a hull is a 3-D obstacle; in 2-D use ConvexPolygon)",
                format!("{D}-D points"),
            ));
        }
        if points.len() < 4 {
            return Err(Error::invalid(name, "at least 4 points not in one plane", points.len()));
        }
        checked(name, points)?;
        let p0 = points[0];
        let far = |f: &dyn Fn(&SVector<f64, D>) -> f64| {
            points.iter().map(|p| (f(p), *p)).fold((f64::NEG_INFINITY, p0), |m, x| if x.0 > m.0 { x } else { m })
        };
        let (extent, p1) = far(&|p| (p - p0).norm());
        if extent == 0.0 {
            return Err(Error::invalid(name, "points not in one plane", "a degenerate hull: all points coincide"));
        }
        let e = (p1 - p0) / extent;
        let off_line = |p: &SVector<f64, D>| {
            let r = p - p0;
            (r - e * r.dot(&e)).norm()
        };
        let (width, p2) = far(&off_line);
        if !(width > 1e-9 * extent) {
            return Err(Error::invalid(name, "points not in one plane", "a degenerate hull: all points on one line"));
        }
        let r2 = p2 - p0;
        let normal = SVector::<f64, D>::from_fn(|k, _| {
            let (a, b) = ([e[0], e[1], e[2]], [r2[0], r2[1], r2[2]]);
            [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]][k]
        })
        .normalize();
        let (height, _) = far(&|p| normal.dot(&(p - p0)).abs());
        if !(height > 1e-9 * extent) {
            return Err(Error::invalid(name, "points not in one plane", "a degenerate hull: all points in one plane"));
        }
        let parry_points: Vec<_> = points.iter().map(solid).collect();
        let shape = parry3d_f64::shape::ConvexPolyhedron::from_convex_hull(&parry_points)
            .ok_or_else(|| Error::invalid(name, "points whose convex hull parry can build", "a degenerate hull"))?;
        let vertices: Vec<SVector<f64, D>> = shape.points().iter().map(|&v| from_solid(v)).collect();
        let adjacent = shape.vertices_adj_to_face();
        let mut planes = vec![];
        let mut faces = vec![];
        for face in shape.faces() {
            let first = face.first_vertex_or_edge as usize;
            let ids = adjacent[first..first + face.num_vertices_or_edges as usize].to_vec();
            let normal: SVector<f64, D> = from_solid(face.normal);
            planes.push((normal, normal.dot(&vertices[ids[0] as usize])));
            faces.push(ids);
        }
        let tolerance = 1e-9 * size(&vertices);
        Ok(Self { vertices, planes, faces, tolerance, shape: Parry::Polyhedron(shape) })
    }

    pub(super) fn proximity(&self, x: &SVector<f64, D>) -> Proximity<D> {
        let (inside, y) = match &self.shape {
            Parry::Polygon(p) => {
                let projection = p.project_local_point(flat(x), true);
                (projection.is_inside, from_flat::<D>(projection.point))
            }
            Parry::Polyhedron(p) => {
                let projection = p.project_local_point(solid(x), true);
                (projection.is_inside, from_solid::<D>(projection.point))
            }
        };
        if inside {
            return Proximity::inside();
        }
        // The faces through y: how many, and the first two (no allocation: this runs per robot).
        let (mut count, mut first) = (0usize, [usize::MAX; 2]);
        for (f, (normal, offset)) in self.planes.iter().enumerate() {
            if normal.dot(&y) - offset >= -self.tolerance {
                if count < 2 {
                    first[count] = f;
                }
                count += 1;
            }
        }
        if count == 1 {
            let (normal, offset) = self.planes[first[0]];
            return Proximity::face(normal.dot(x) - offset, normal);
        }
        if D == 3 && count == 2 {
            let (f, g) = (first[0], first[1]);
            // Their common vertices: exactly two when the faces meet in an edge.
            let (mut shared, mut ends) = (0usize, [0u32; 2]);
            for &v in self.faces[f].iter().filter(|v| self.faces[g].contains(v)) {
                if shared < 2 {
                    ends[shared] = v;
                }
                shared += 1;
            }
            if shared == 2 {
                let (a, b) = (self.vertices[ends[0] as usize], self.vertices[ends[1] as usize]);
                let e = (b - a).normalize();
                let z = a + e * (x - a).dot(&e);
                return Proximity::rounded(x, &z, 0.0, Some(e));
            }
        }
        let vertex = self
            .vertices
            .iter()
            .fold((f64::INFINITY, self.vertices[0]), |m, v| {
                let q = (v - y).norm_squared();
                if q < m.0 {
                    (q, *v)
                } else {
                    m
                }
            })
            .1;
        Proximity::rounded(x, &vertex, 0.0, None)
    }
}
