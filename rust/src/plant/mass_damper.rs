//! The mass-damper plants: M = diag(m), D(x') = diag(eta + c |x'|), g = -M a (gravity a), C = 0, with
//! Y's columns y_m = xr'' - a, y_eta = xr', y_c = |x'| xr' (isotropic, or one parameter per axis).
//!
//! The arithmetic is written once here, its structure (per axis, drag, gravity) as arguments:
//! [`Plant`](super::Plant) passes its fields at run time, [`MassDamper`] passes constants, so that a
//! kernel compiled for one kind of plant has no branch on the others (the same operations, bitwise
//! the same results).

use super::model::{slot, Model, Regressor};
use crate::lanes::{dot, Real};
use nalgebra::SVector;

/// y_m = xr'' - a, y_eta = xr', y_c = |x'| xr' (zero without drag).
#[inline(always)]
pub(super) fn regressor<R: Real, const D: usize>(
    drag: bool,
    gravity: Option<&SVector<f64, D>>,
    v: &SVector<R, D>,
    xr_dot: &SVector<R, D>,
    xr_ddot: &SVector<R, D>,
) -> Regressor<R, D> {
    let mass = match gravity {
        None => *xr_ddot,
        Some(a) => SVector::from_fn(|k, _| xr_ddot[k] - R::splat(a[k])),
    };
    let drag = if drag { xr_dot * dot(v, v).sqrt() } else { crate::lanes::zeros() };
    Regressor { mass, damping: *xr_dot, drag }
}

/// x'' = (tau - eta x' - c |x'| x' + m a - d 1) / m, per axis with m_k, eta_k, c_k.
#[inline(always)]
pub(super) fn acceleration<R: Real, const D: usize, const P: usize>(
    per_axis: bool,
    drag: bool,
    gravity: Option<&SVector<f64, D>>,
    theta: &SVector<R, P>,
    v: &SVector<R, D>,
    tau: &SVector<R, D>,
    disturbance: R,
) -> SVector<R, D> {
    if per_axis {
        let speed = if drag { dot(v, v).sqrt() } else { R::zero() };
        SVector::from_fn(|k, _| {
            let mass = slot(theta, k);
            let mut force = tau[k] - v[k] * slot(theta, D + k);
            if drag {
                force -= v[k] * (slot(theta, 2 * D + k) * speed);
            }
            if let Some(a) = gravity {
                force += R::splat(a[k]) * mass;
            }
            (force - disturbance) / mass
        })
    } else {
        let (mass, damping) = (slot(theta, 0), slot(theta, 1));
        let mut force = tau - v * damping;
        if drag {
            force -= v * (slot(theta, 2) * dot(v, v).sqrt());
        }
        if let Some(a) = gravity {
            force += SVector::from_fn(|k, _| R::splat(a[k])) * mass;
        }
        force.add_scalar(-disturbance) / mass
    }
}

/// A mass-damper plant known when compiled, for a kernel of its own: theta fills exactly its P slots,
/// so P says whether it is per axis (P = 2n or 3n) and has drag (P = 3 or 3n); `GRAVITY` whether
/// `gravity` (a) acts. `MassDamper<D, 2, false>` is Appendix C's plant M x'' + eta x'.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassDamper<const D: usize, const P: usize, const GRAVITY: bool> {
    /// a (read only with `GRAVITY`)
    pub gravity: SVector<f64, D>,
}

impl<const D: usize, const P: usize, const GRAVITY: bool> MassDamper<D, P, GRAVITY> {
    /// One mass, damping (and drag) per axis: theta = [m_1..m_n, eta_1..eta_n (, c_1..c_n)].
    pub const PER_AXIS: bool = P == 2 * D || P == 3 * D;
    /// The quadratic drag c |x'| x'.
    pub const DRAG: bool = P == 3 || P == 3 * D;

    #[inline(always)]
    fn gravity(&self) -> Option<&SVector<f64, D>> {
        if GRAVITY {
            Some(&self.gravity)
        } else {
            None
        }
    }
}

impl<const D: usize, const Q: usize, const GRAVITY: bool> Model<D> for MassDamper<D, Q, GRAVITY> {
    #[inline(always)]
    fn regressor<R: Real>(
        self,
        _x: &SVector<R, D>,
        v: &SVector<R, D>,
        xr_dot: &SVector<R, D>,
        xr_ddot: &SVector<R, D>,
    ) -> Regressor<R, D> {
        regressor(Self::DRAG, self.gravity(), v, xr_dot, xr_ddot)
    }
    #[inline(always)]
    fn product<R: Real, const P: usize>(self, y: &Regressor<R, D>, theta: &SVector<R, P>) -> SVector<R, D> {
        super::model::product(Self::PER_AXIS, Self::DRAG, y, theta)
    }
    #[inline(always)]
    fn transpose_product<R: Real, const P: usize>(self, y: &Regressor<R, D>, s: &SVector<R, D>) -> SVector<R, P> {
        super::model::transpose_product(Self::PER_AXIS, Self::DRAG, y, s)
    }
    #[inline(always)]
    fn acceleration<R: Real, const P: usize>(
        self,
        theta: &SVector<R, P>,
        _x: &SVector<R, D>,
        v: &SVector<R, D>,
        tau: &SVector<R, D>,
        disturbance: R,
    ) -> SVector<R, D> {
        acceleration(Self::PER_AXIS, Self::DRAG, self.gravity(), theta, v, tau, disturbance)
    }
}
