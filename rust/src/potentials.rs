//! The two potentials of the closed loop, in T-space: the region potential P_G (bounded ln cosh or
//! conventional quadratic) and the pairwise collision-avoidance potential U_R.
//!
//! Theory: docs/theory.md, sections 4-5.

use crate::error::{check_positive, Error, Result};
use crate::lanes::{dot, zeros, Real};
use crate::shapes::ConstraintValue;
use nalgebra::SVector;

/// The region potential's form, per constraint f_l.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RegionPotential {
    /// P = k_g ln cosh(max(0, f)), the seed's (B1): its force saturates at k_g |grad f|.
    LogCosh,
    /// P = k_g max(0, f)^2, the conventional potential the seed compares against.
    Quadratic,
}

/// The region potential of one agent summed over its constraints: P_G, xi = dP_G/dT and its rate
/// xi' = H_G T' along the agent's motion in T-space (`R` = [`Lanes`](crate::lanes::Lanes): W agents').
///
/// The law uses the Hessian H_G = d xi/dT only in zeta' = alpha H_G T' + rho', so the Hessian is
/// applied to T' constraint by constraint and never formed: D^2 products and sums fewer per
/// constraint, and D values carried instead of D^2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegionTerms<const D: usize, R = f64> {
    /// P_G^i
    pub energy: R,
    /// xi_i = (dP_G/dT)^T
    pub force: SVector<R, D>,
    /// xi_i' = H_G,i T_i', with H_G,i = d xi_i / dT
    pub force_rate: SVector<R, D>,
}

impl<const D: usize, R: Real> RegionTerms<D, R> {
    /// No constraint violated: all zero.
    #[inline(always)]
    pub fn zero() -> Self {
        Self { energy: R::zero(), force: zeros(), force_rate: zeros() }
    }
}

/// ln cosh(f) without overflow: f + log1p(exp(-2f)) - ln 2 for f >= 0.
#[inline]
pub fn ln_cosh(f: f64) -> f64 {
    let f = f.abs();
    f + (-2.0 * f).exp().ln_1p() - std::f64::consts::LN_2
}

impl RegionPotential {
    /// The potential called `name` ("logcosh" or "quadratic").
    pub fn from_name(name: &str) -> Result<Self> {
        match name {
            "logcosh" => Ok(Self::LogCosh),
            "quadratic" => Ok(Self::Quadratic),
            other => Err(Error::invalid("potential", "'logcosh' or 'quadratic'", format!("{other:?}"))),
        }
    }

    /// The name Python uses.
    pub fn name(self) -> &'static str {
        match self {
            Self::LogCosh => "logcosh",
            Self::Quadratic => "quadratic",
        }
    }

    /// Adds one constraint's contribution at T with rate T' (`position_rate`); nothing where f <= 0
    /// (lane by lane for `R` = `Lanes<W>`). The Hessian enters only applied to T' (H T'):
    ///
    /// logcosh:   k_g ln cosh f,  k_g tanh(f) grad f,  k_g [sech^2(f) (grad f . T') grad f + tanh(f) Hess f T']
    /// quadratic: k_g f^2,        2 k_g f grad f,      2 k_g [(grad f . T') grad f + f Hess f T']
    #[inline(always)]
    pub fn accumulate<R: Real, const D: usize>(
        self,
        k_g: R,
        c: &ConstraintValue<D, R>,
        position_rate: &SVector<R, D>,
        terms: &mut RegionTerms<D, R>,
    ) {
        // Inside (f <= 0) contributes nothing; a NaN f goes on, so that it surfaces as a NaN force.
        if !c.f.any_not_at_most_zero() {
            return;
        }
        // (grad f grad f^T) T' = (grad f . T') grad f
        let along = c.gradient * dot(&c.gradient, position_rate);
        let curved = c.hessian_times(position_rate);
        let (energy, force, force_rate) = match self {
            Self::LogCosh => {
                let tanh = c.f.map_lanes(f64::tanh);
                let sech2 = R::one() - tanh * tanh;
                (
                    terms.energy + k_g * c.f.map_lanes(ln_cosh),
                    terms.force + c.gradient * (k_g * tanh),
                    terms.force_rate + (along * (k_g * sech2) + curved * (k_g * tanh)),
                )
            }
            Self::Quadratic => (
                terms.energy + k_g * c.f * c.f,
                terms.force + c.gradient * (R::splat(2.0) * k_g * c.f),
                terms.force_rate + (along + curved * c.f) * (R::splat(2.0) * k_g),
            ),
        };
        let f = c.f;
        terms.energy = f.select_not_positive_or(energy, terms.energy);
        terms.force = force.zip_map(&terms.force, |new, old| f.select_not_positive_or(new, old));
        terms.force_rate = force_rate.zip_map(&terms.force_rate, |new, old| f.select_not_positive_or(new, old));
    }
}

/// The collision-avoidance pair potential, with q = |dT|^2, dT = T_i - T_j:
/// U = k_p min(0, q - R^2)^2 / (q - r^2)^2, active for r^2 < q < R^2, singular at q = r^2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CollisionPotential {
    /// k_p
    gain: f64,
    /// R
    sensing_range: f64,
    /// r
    min_distance: f64,
}

impl CollisionPotential {
    /// The seed's pair potential: k_p = 0.5, R = 1 m, r = 0.4 m.
    pub const SEED: CollisionPotential = CollisionPotential { gain: 0.5, sensing_range: 1.0, min_distance: 0.4 };

    /// Requires k_p >= 0 and 0 < r < R.
    pub fn new(gain: f64, sensing_range: f64, min_distance: f64) -> Result<Self> {
        crate::error::check_non_negative("k_p", gain)?;
        check_positive("sensing_range", sensing_range)?;
        check_positive("min_distance", min_distance)?;
        if min_distance >= sensing_range {
            return Err(Error::invalid(
                "min_distance",
                format!("0 < min_distance < sensing_range = {sensing_range}"),
                min_distance,
            ));
        }
        Ok(Self { gain, sensing_range, min_distance })
    }

    /// k_p
    pub fn gain(&self) -> f64 {
        self.gain
    }

    /// R, the sensing range
    pub fn sensing_range(&self) -> f64 {
        self.sensing_range
    }

    /// r, the minimum distance
    pub fn min_distance(&self) -> f64 {
        self.min_distance
    }

    /// R^2: pairs at q < R^2 interact.
    #[inline]
    pub fn range_squared(&self) -> f64 {
        self.sensing_range * self.sensing_range
    }

    /// r^2: pairs at q <= r^2 have collided.
    #[inline]
    pub fn min_distance_squared(&self) -> f64 {
        self.min_distance * self.min_distance
    }

    /// U_Rij(q) for q < R^2 (lane by lane for `R` = `Lanes<W>`).
    #[inline(always)]
    pub fn energy<R: Real>(&self, q: R) -> R {
        let active = q - R::splat(self.range_squared());
        let gap = q - R::splat(self.min_distance_squared());
        R::splat(self.gain) * active * active / (gap * gap)
    }

    /// g(q) and g'(q) with F_ij = g dT and J_ij = g I + 2 g' dT dT^T, for r^2 < q < R^2:
    /// g = 4 k_p (R^2 - r^2)(q - R^2) / (q - r^2)^3,
    /// g' = 4 k_p (R^2 - r^2) [1/(q - r^2)^3 - 3 (q - R^2)/(q - r^2)^4].
    #[inline(always)]
    pub fn force_factors<R: Real>(&self, q: R) -> (R, R) {
        let (range2, min2) = (self.range_squared(), self.min_distance_squared());
        let scale = R::splat(4.0 * self.gain * (range2 - min2));
        let active = q - R::splat(range2);
        let inv_gap = R::one() / (q - R::splat(min2));
        let inv_gap3 = inv_gap * inv_gap * inv_gap;
        (scale * active * inv_gap3, scale * inv_gap3 * (R::one() - R::splat(3.0) * active * inv_gap))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shapes::Shape;
    use nalgebra::Vector2;

    fn region_terms(p: RegionPotential, shape: &Shape<2>, t: &Vector2<f64>, rate: &Vector2<f64>) -> RegionTerms<2> {
        let mut terms = RegionTerms::zero();
        for c in shape.constraints(t).iter() {
            p.accumulate(0.3, c, rate, &mut terms);
        }
        terms
    }

    /// xi = dP_G/dT by central differences along each axis, and xi' = H_G T' as the derivative of xi
    /// along T' (d/dh xi(T + h T') at h = 0), for both potentials, on a ring (two constraints) and an
    /// ellipsoid (a Hessian whose diagonal is not uniform).
    #[test]
    fn xi_is_the_gradient_and_its_rate_the_derivative_along_t_rate() {
        let h = 1e-6;
        let shapes = [
            Shape::ring(1.0, 2.0, Vector2::new(0.1, 0.2)).unwrap(),
            Shape::ellipsoid(Vector2::new(0.15, 0.2), Vector2::new(0.1, 0.2)).unwrap(),
        ];
        let rates = [Vector2::new(0.7, -1.3), Vector2::new(1.0, 0.0), Vector2::new(0.0, 2.0)];
        for shape in &shapes {
            for p in [RegionPotential::LogCosh, RegionPotential::Quadratic] {
                for t in [Vector2::new(2.3, 0.4), Vector2::new(0.3, 0.5), Vector2::new(-1.9, -1.7)] {
                    for rate in &rates {
                        let at = region_terms(p, shape, &t, rate);
                        assert!(at.energy > 0.0);
                        for k in 0..2 {
                            let e = Vector2::ith(k, h);
                            let (plus, minus) =
                                (region_terms(p, shape, &(t + e), rate), region_terms(p, shape, &(t - e), rate));
                            let grad = (plus.energy - minus.energy) / (2.0 * h);
                            assert!((grad - at.force[k]).abs() < 1e-6 * (1.0 + grad.abs()), "{p:?} xi");
                        }
                        let along = |sign: f64| region_terms(p, shape, &(t + rate * (sign * h)), rate).force;
                        let derivative = (along(1.0) - along(-1.0)) / (2.0 * h);
                        let error = (derivative - at.force_rate).norm();
                        assert!(error < 1e-6 * (1.0 + derivative.norm()), "{shape:?} {p:?} xi' = H_G T'");
                    }
                }
            }
        }
    }

    #[test]
    fn ln_cosh_is_stable() {
        assert!((ln_cosh(0.5) - 0.5f64.cosh().ln()).abs() < 1e-15);
        assert!((ln_cosh(1000.0) - (1000.0 - std::f64::consts::LN_2)).abs() < 1e-12);
    }

    #[test]
    fn pair_force_is_the_gradient_and_jacobian_consistent() {
        let u = CollisionPotential::new(0.5, 1.0, 0.4).unwrap();
        let h = 1e-7;
        let dt = Vector2::new(0.45, 0.3);
        let energy = |d: Vector2<f64>| u.energy(d.norm_squared());
        let force = |d: Vector2<f64>| {
            let (g, _) = u.force_factors(d.norm_squared());
            g * d
        };
        let (g, dg) = u.force_factors(dt.norm_squared());
        let jac = nalgebra::Matrix2::<f64>::identity() * g + 2.0 * dg * dt * dt.transpose();
        for k in 0..2 {
            let e = Vector2::ith(k, h);
            let grad = (energy(dt + e) - energy(dt - e)) / (2.0 * h);
            assert!((grad - force(dt)[k]).abs() < 1e-6 * (1.0 + grad.abs()));
            let col = (force(dt + e) - force(dt - e)) / (2.0 * h);
            assert!((col - jac.column(k)).norm() < 1e-5 * (1.0 + col.norm()));
        }
        // Repulsive and vanishing at the sensing range.
        assert!(g < 0.0);
        assert_eq!(u.force_factors(1.0).0, 0.0);
        assert!(CollisionPotential::new(0.5, 0.4, 0.4).is_err());
    }
}
