//! Base shapes of the region, in T-space. Each shape is one or more constraints f_l(T) <= 0; the
//! region is the intersection of all of them. A constraint gives f, grad f and Hess f at T. Every
//! shape's Hessian is diagonal in T-space (the quadrics are axis-aligned, a halfspace's is 0), so a
//! constraint gives its diagonal: Hess f v is then D products, not a matrix-vector product.
//!
//! Theory: docs/theory.md, section 3 (shapes).

use crate::error::{check_finite, check_positive, Error, Result};
use crate::lanes::{dot, zeros, Real};
use nalgebra::SVector;

/// One constraint evaluated at a point: f, its gradient and its (diagonal) Hessian with respect to T
/// (`R` = [`Lanes`](crate::lanes::Lanes): at W points, one per lane).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConstraintValue<const D: usize, R = f64> {
    /// f_l(T)
    pub f: R,
    /// grad f_l(T)
    pub gradient: SVector<R, D>,
    /// the diagonal of Hess f_l(T) = diag(h), the whole Hessian (see the module doc)
    pub hessian_diagonal: SVector<R, D>,
}

impl<const D: usize, R: Real> ConstraintValue<D, R> {
    /// Hess f_l(T) v = h ∘ v.
    #[inline(always)]
    pub fn hessian_times(&self, v: &SVector<R, D>) -> SVector<R, D> {
        self.hessian_diagonal.component_mul(v)
    }
}

/// A shape's constraints at a point: one, or a ring's or a crescent's two ([`Shape::constraints`]).
#[derive(Debug, Clone, Copy)]
pub struct Constraints<const D: usize, R = f64> {
    /// the first `len` are the constraints (a copy of the first fills the rest)
    values: [ConstraintValue<D, R>; 2],
    len: usize,
}

impl<const D: usize, R> Constraints<D, R> {
    /// The constraints, in the shape's order.
    #[inline(always)]
    pub fn iter(&self) -> std::slice::Iter<'_, ConstraintValue<D, R>> {
        self.values[..self.len].iter()
    }
}

/// A base shape, validated by its constructors ([`Shape::ball`], ...): its parameters are private.
#[derive(Debug, Clone, PartialEq)]
pub struct Shape<const D: usize>(Kind<D>);

#[derive(Debug, Clone, PartialEq)]
enum Kind<const D: usize> {
    /// f = |T - c|^2 - D^2
    Ball { radius: f64, center: SVector<f64, D> },
    /// f = sum_k ((T_k - c_k) / a_k)^2 - 1
    Ellipsoid { semi_axes: SVector<f64, D>, center: SVector<f64, D> },
    /// f1 = |T - c|^2 - outer^2,  f2 = inner^2 - |T - c|^2
    Ring { inner: f64, outer: f64, center: SVector<f64, D> },
    /// f = m . T - b
    Halfspace { normal: SVector<f64, D>, offset: f64 },
    /// f1 = |T - c|^2 - radius^2,  f2 = hole_radius^2 - |T - c_h|^2: a ball less an off-centre ball
    Crescent { radius: f64, center: SVector<f64, D>, hole_radius: f64, hole_center: SVector<f64, D> },
}

fn check_vector<const D: usize>(name: &str, v: &SVector<f64, D>) -> Result<()> {
    for (k, &x) in v.iter().enumerate() {
        check_finite(&format!("{name}[{k}]"), x)?;
    }
    Ok(())
}

impl<const D: usize> Shape<D> {
    /// Ball(radius, center): f = |T - c|^2 - radius^2; radius in (0, 1e50].
    pub fn ball(radius: f64, center: SVector<f64, D>) -> Result<Self> {
        check_positive("Ball.radius", radius)?;
        if radius > 1e50 {
            return Err(Error::invalid(
                "Ball.radius",
                "a radius at most 1e50 (f = |T - c|^2 - D^2 must stay finite)",
                radius,
            ));
        }
        check_vector("Ball.center", &center)?;
        Ok(Shape(Kind::Ball { radius, center }))
    }

    /// Ellipsoid(semi_axes, center): f = sum_k ((T_k - c_k) / a_k)^2 - 1; each a_k in [1e-50, 1e50].
    pub fn ellipsoid(semi_axes: SVector<f64, D>, center: SVector<f64, D>) -> Result<Self> {
        for (k, &a) in semi_axes.iter().enumerate() {
            check_positive(&format!("Ellipsoid.semi_axes[{k}]"), a)?;
            // Hess f = 2 diag(1/a^2) and grad f grad f^T ~ 1/a^4 must stay finite.
            if !(1e-50..=1e50).contains(&a) {
                return Err(Error::invalid(
                    format!("Ellipsoid.semi_axes[{k}]"),
                    "a semi-axis between 1e-50 and 1e50",
                    a,
                ));
            }
        }
        check_vector("Ellipsoid.center", &center)?;
        Ok(Shape(Kind::Ellipsoid { semi_axes, center }))
    }

    /// Ring(inner, outer, center): inner <= |T - c| <= outer, two constraints; 0 < inner < outer.
    pub fn ring(inner: f64, outer: f64, center: SVector<f64, D>) -> Result<Self> {
        check_positive("Ring.inner", inner)?;
        check_positive("Ring.outer", outer)?;
        if inner >= outer {
            return Err(Error::invalid("Ring.inner", format!("inner < outer = {outer}"), inner));
        }
        check_vector("Ring.center", &center)?;
        Ok(Shape(Kind::Ring { inner, outer, center }))
    }

    /// Halfspace(normal, offset): f = m . T - b; m non-zero with |m_k| <= 1e50.
    pub fn halfspace(normal: SVector<f64, D>, offset: f64) -> Result<Self> {
        check_vector("Halfspace.normal", &normal)?;
        // grad f grad f^T = m m^T must stay finite.
        if let Some(k) = normal.iter().position(|c| c.abs() > 1e50) {
            return Err(Error::invalid(format!("Halfspace.normal[{k}]"), "components with |m_k| <= 1e50", normal[k]));
        }
        check_finite("Halfspace.offset", offset)?;
        // Not norm(): it underflows to 0 for a tiny but non-zero normal such as (1e-200, 0).
        if normal.iter().all(|&c| c == 0.0) {
            return Err(Error::invalid("Halfspace.normal", "a non-zero vector", "the zero vector"));
        }
        Ok(Shape(Kind::Halfspace { normal, offset }))
    }

    /// Crescent(radius, center, hole_radius, hole_center): the ball |T - c| <= radius less the open
    /// ball |T - c_h| < hole_radius (Cheah, Hou and Slotine 2009's crescent when c_h != c), two
    /// constraints; both radii in (0, 1e50], and the hole must leave part of the ball
    /// (|c_h - c| + radius > hole_radius).
    pub fn crescent(
        radius: f64,
        center: SVector<f64, D>,
        hole_radius: f64,
        hole_center: SVector<f64, D>,
    ) -> Result<Self> {
        for (name, r) in [("Crescent.radius", radius), ("Crescent.hole_radius", hole_radius)] {
            check_positive(name, r)?;
            if r > 1e50 {
                return Err(Error::invalid(name, "a radius at most 1e50 (f must stay finite)", r));
            }
        }
        check_vector("Crescent.center", &center)?;
        check_vector("Crescent.hole_center", &hole_center)?;
        let offset = (hole_center - center).norm();
        if !(offset + radius > hole_radius) {
            return Err(Error::invalid(
                "Crescent.hole_radius",
                format!(
                    "a hole that leaves part of the ball (hole_radius < radius + |hole_center - center| = {})",
                    crate::error::number(offset + radius)
                ),
                hole_radius,
            ));
        }
        Ok(Shape(Kind::Crescent { radius, center, hole_radius, hole_center }))
    }

    /// Each kind's flat parameter layout, (name, width) with width 0 meaning "the dimension n": the one
    /// definition the bindings, Python and saved files follow.
    pub const LAYOUTS: [(&'static str, &'static [(&'static str, usize)]); 5] = [
        ("ball", &[("radius", 1), ("center", 0)]),
        ("ellipsoid", &[("semi_axes", 0), ("center", 0)]),
        ("ring", &[("inner", 1), ("outer", 1), ("center", 0)]),
        ("halfspace", &[("normal", 0), ("offset", 1)]),
        ("crescent", &[("radius", 1), ("center", 0), ("hole_radius", 1), ("hole_center", 0)]),
    ];

    /// A shape of `kind` from its flat parameters laid out as [`Shape::LAYOUTS`] says.
    pub fn from_parameters(kind: &str, p: &[f64]) -> Result<Self> {
        let Some((_, layout)) = Self::LAYOUTS.iter().find(|(k, _)| *k == kind) else {
            let kinds: Vec<String> = Self::LAYOUTS.iter().map(|(k, _)| format!("{k:?}")).collect();
            return Err(Error::invalid("shape kind", format!("one of {}", kinds.join(", ")), format!("{kind:?}")));
        };
        let widths: Vec<usize> = layout.iter().map(|&(_, w)| if w == 0 { D } else { w }).collect();
        let len: usize = widths.iter().sum();
        if p.len() != len {
            return Err(Error::invalid(format!("{kind} parameters"), format!("{len} numbers"), p.len()));
        }
        let mut parts = vec![];
        let mut at = 0;
        for w in widths {
            parts.push(&p[at..at + w]);
            at += w;
        }
        let vec = SVector::<f64, D>::from_column_slice;
        match kind {
            "ball" => Shape::ball(parts[0][0], vec(parts[1])),
            "ellipsoid" => Shape::ellipsoid(vec(parts[0]), vec(parts[1])),
            "ring" => Shape::ring(parts[0][0], parts[1][0], vec(parts[2])),
            "crescent" => Shape::crescent(parts[0][0], vec(parts[1]), parts[2][0], vec(parts[3])),
            _ => Shape::halfspace(vec(parts[0]), parts[1][0]),
        }
    }

    /// This shape's constraints evaluated at T (at W points in lanes for `R` = `Lanes<W>`, the same
    /// operations per lane): one, or a ring's or a crescent's two. Returned, not handed to a callback: a callback that
    /// sums the region potential was compiled out of line (without the caller's AVX2, and with every
    /// vector register spilled around the call).
    #[inline(always)]
    pub fn constraints<R: Real>(&self, t: &SVector<R, D>) -> Constraints<D, R> {
        let two = R::splat(2.0);
        let splat = |v: &SVector<f64, D>| v.map(R::splat);
        // Built as an array (`lanes::from_fn`), not by nalgebra's `repeat`: see `lanes::zeros`.
        let twos: SVector<R, D> = crate::lanes::from_fn(|_, _| two);
        let one = |c: ConstraintValue<D, R>| Constraints { values: [c, c], len: 1 };
        match &self.0 {
            Kind::Ball { radius, center } => {
                let d = t - splat(center);
                one(ConstraintValue {
                    f: dot(&d, &d) - R::splat(radius * radius),
                    gradient: d * two,
                    hessian_diagonal: twos,
                })
            }
            Kind::Ellipsoid { semi_axes, center } => {
                let inv_sq = splat(&semi_axes.map(|a| 1.0 / (a * a)));
                let d = t - splat(center);
                one(ConstraintValue {
                    f: dot(&d.component_mul(&d), &inv_sq) - R::one(),
                    gradient: d.component_mul(&inv_sq) * two,
                    hessian_diagonal: inv_sq * two,
                })
            }
            Kind::Ring { inner, outer, center } => {
                let d = t - splat(center);
                let q = dot(&d, &d);
                Constraints {
                    values: [
                        ConstraintValue { f: q - R::splat(outer * outer), gradient: d * two, hessian_diagonal: twos },
                        ConstraintValue { f: R::splat(inner * inner) - q, gradient: d * -two, hessian_diagonal: -twos },
                    ],
                    len: 2,
                }
            }
            Kind::Crescent { radius, center, hole_radius, hole_center } => {
                let d = t - splat(center);
                let e = t - splat(hole_center);
                Constraints {
                    values: [
                        ConstraintValue {
                            f: dot(&d, &d) - R::splat(radius * radius),
                            gradient: d * two,
                            hessian_diagonal: twos,
                        },
                        ConstraintValue {
                            f: R::splat(hole_radius * hole_radius) - dot(&e, &e),
                            gradient: e * -two,
                            hessian_diagonal: -twos,
                        },
                    ],
                    len: 2,
                }
            }
            Kind::Halfspace { normal, offset } => {
                let normal = splat(normal);
                one(ConstraintValue {
                    f: dot(&normal, t) - R::splat(*offset),
                    gradient: normal,
                    hessian_diagonal: zeros(),
                })
            }
        }
    }

    /// Whether every constraint of the shape holds (f_l <= 0) at T.
    pub fn contains(&self, t: &SVector<f64, D>) -> bool {
        self.constraints(t).iter().all(|c| c.f <= 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    fn shapes() -> Vec<Shape<2>> {
        vec![
            Shape::ball(2.0, Vector2::new(0.5, -1.0)).unwrap(),
            Shape::ellipsoid(Vector2::new(3.0, 1.5), Vector2::new(0.2, 0.1)).unwrap(),
            Shape::ring(1.0, 3.0, Vector2::new(-0.3, 0.4)).unwrap(),
            Shape::halfspace(Vector2::new(1.0, -2.0), 0.7).unwrap(),
            Shape::crescent(2.0, Vector2::new(0.1, 0.0), 1.2, Vector2::new(1.0, 0.5)).unwrap(),
        ]
    }

    #[test]
    fn gradient_and_hessian_match_finite_differences() {
        let h = 1e-6;
        let p = Vector2::new(0.9, -0.4);
        for shape in shapes() {
            let at = shape.constraints(&p);
            let at = at.iter().as_slice();
            for k in 0..2 {
                let e = Vector2::ith(k, h);
                let (plus, minus) = (shape.constraints(&(p + e)), shape.constraints(&(p - e)));
                let (plus, minus) = (plus.iter().as_slice(), minus.iter().as_slice());
                for l in 0..at.len() {
                    let df = (plus[l].f - minus[l].f) / (2.0 * h);
                    assert!((df - at[l].gradient[k]).abs() < 1e-7, "{shape:?} grad");
                    let dg = (plus[l].gradient - minus[l].gradient) / (2.0 * h);
                    let column = at[l].hessian_times(&Vector2::ith(k, 1.0));
                    assert!((dg - column).norm() < 1e-7, "{shape:?} hess");
                }
            }
        }
    }

    #[test]
    fn ring_contains_only_the_annulus() {
        let ring = Shape::ring(1.0, 2.0, Vector2::zeros()).unwrap();
        assert!(!ring.contains(&Vector2::new(0.5, 0.0)));
        assert!(ring.contains(&Vector2::new(1.5, 0.0)));
        assert!(!ring.contains(&Vector2::new(2.5, 0.0)));
        assert!(Shape::ring(2.0, 1.0, Vector2::zeros()).is_err());
    }

    #[test]
    fn crescent_is_the_ball_less_the_off_centre_hole() {
        let crescent = Shape::crescent(2.0, Vector2::zeros(), 1.5, Vector2::new(1.0, 0.0)).unwrap();
        // Inside the ball and outside the hole; in the hole; outside the ball.
        assert!(crescent.contains(&Vector2::new(-1.5, 0.0)));
        assert!(crescent.contains(&Vector2::new(0.5, 1.8)));
        assert!(!crescent.contains(&Vector2::new(1.0, 0.3)));
        assert!(!crescent.contains(&Vector2::new(0.0, 2.1)));
        // On a grid: exactly the points of the ball not in the hole.
        for i in -25..=25 {
            for j in -25..=25 {
                let p = Vector2::new(i as f64 * 0.1, j as f64 * 0.1);
                let expected = p.norm_squared() <= 4.0 && (p - Vector2::new(1.0, 0.0)).norm_squared() >= 2.25;
                assert_eq!(crescent.contains(&p), expected, "{p:?}");
            }
        }
        let from = Shape::<2>::from_parameters("crescent", &[2.0, 0.0, 0.0, 1.5, 1.0, 0.0]).unwrap();
        assert_eq!(from, crescent);
        // A hole covering the whole ball, a bad radius or centre: refused, naming the argument.
        let named = |r: Result<Shape<2>>| match r {
            Err(Error::InvalidArgument { name, .. }) => name,
            other => panic!("{other:?}"),
        };
        assert_eq!(named(Shape::crescent(1.0, Vector2::zeros(), 2.5, Vector2::new(1.0, 0.0))), "Crescent.hole_radius");
        assert_eq!(named(Shape::crescent(0.0, Vector2::zeros(), 1.0, Vector2::new(1.0, 0.0))), "Crescent.radius");
        assert_eq!(named(Shape::crescent(1.0, Vector2::zeros(), -1.0, Vector2::new(1.0, 0.0))), "Crescent.hole_radius");
        assert_eq!(
            named(Shape::crescent(1.0, Vector2::new(f64::NAN, 0.0), 1.0, Vector2::new(1.0, 0.0))),
            "Crescent.center[0]"
        );
        assert_eq!(
            named(Shape::crescent(1.0, Vector2::zeros(), 1.0, Vector2::new(1.0, f64::INFINITY))),
            "Crescent.hole_center[1]"
        );
    }
}
