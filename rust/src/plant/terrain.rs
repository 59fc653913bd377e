//! 2-D ground robots on the terrain z = h(x), h = sum_k a_k exp(-|x - c_k|^2 / (2 w_k^2)):
//! M(x) = m (I + grad h grad h^T), C(x, x') = m grad h (H_h x')^T, D = eta I, g(x) = m a0 grad h,
//! theta = [m, eta], with y_m = (I + grad h grad h^T) xr'' + grad h (x'^T H_h xr') + a0 grad h and
//! y_eta = xr'.
//!
//! The arithmetic is written once here: [`Plant::Terrain`](super::Plant::Terrain) and [`Terrain`]
//! (the kind for a kernel of its own) both call it.

use super::model::{slot, Model, Regressor};
use crate::lanes::{dot, Real};
use nalgebra::{SMatrix, SVector};

/// One Gaussian hill a exp(-|x - c|^2 / (2 w^2)) of a terrain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hill {
    /// a, the hill's height (negative: a hollow). Unit: m.
    pub height: f64,
    /// c, its centre in the plane. Unit: m.
    pub center: [f64; 2],
    /// w > 0, its width. Unit: m.
    pub width: f64,
}

/// (h(x), grad h(x), H_h(x)) of the hills at x (the plane's first two coordinates).
#[inline(always)]
pub fn terrain_at<R: Real, const D: usize>(hills: &[Hill], x: &SVector<R, D>) -> (R, SVector<R, D>, SMatrix<R, D, D>) {
    let mut h = R::zero();
    let mut grad: SVector<R, D> = crate::lanes::zeros();
    let mut hess: SMatrix<R, D, D> = crate::lanes::zeros();
    for hill in hills {
        let d: SVector<R, D> = SVector::from_fn(|k, _| x[k] - R::splat(hill.center.get(k).copied().unwrap_or(0.0)));
        let inv_w2 = 1.0 / (hill.width * hill.width);
        let q = dot(&d, &d);
        // a exp(-q / (2 w^2)), lane by lane (libm's exp: the same bits in every lane and as f64).
        let ae = (q * R::splat(-0.5 * inv_w2)).map_lanes(f64::exp) * R::splat(hill.height);
        h += ae;
        // grad = -a e d / w^2; H = a e (d d^T / w^4 - I / w^2)
        let s = ae * R::splat(-inv_w2);
        grad += d * s;
        let s2 = ae * R::splat(inv_w2 * inv_w2);
        for r in 0..D {
            for c in 0..D {
                hess[(r, c)] += d[r] * d[c] * s2;
            }
            hess[(r, r)] += s;
        }
    }
    (h, grad, hess)
}

/// Y's columns: (I + g g^T) xr'' + g (x'^T H xr') + a0 g = xr'' + g (g . xr'' + x'^T H xr' + a0), xr'.
#[inline(always)]
pub(super) fn regressor<R: Real, const D: usize>(
    hills: &[Hill],
    gravity: f64,
    x: &SVector<R, D>,
    v: &SVector<R, D>,
    xr_dot: &SVector<R, D>,
    xr_ddot: &SVector<R, D>,
) -> Regressor<R, D> {
    let (_, grad, hess) = terrain_at(hills, x);
    let curvature = dot(v, &(hess * xr_dot));
    let along = dot(&grad, xr_ddot) + curvature + R::splat(gravity);
    Regressor { mass: xr_ddot + grad * along, damping: *xr_dot, drag: crate::lanes::zeros() }
}

/// x'' = M(x)^-1 f with f = tau - eta x' - m grad h (x'^T H x' + a0) - d 1, by Sherman-Morrison:
/// (I + g g^T)^-1 = I - g g^T / (1 + |g|^2).
#[inline(always)]
pub(super) fn acceleration<R: Real, const D: usize, const P: usize>(
    hills: &[Hill],
    gravity: f64,
    theta: &SVector<R, P>,
    x: &SVector<R, D>,
    v: &SVector<R, D>,
    tau: &SVector<R, D>,
    disturbance: R,
) -> SVector<R, D> {
    let (mass, damping) = (slot(theta, 0), slot(theta, 1));
    let (_, grad, hess) = terrain_at(hills, x);
    let lift = mass * (dot(v, &(hess * v)) + R::splat(gravity));
    let force = (tau - v * damping - grad * lift).add_scalar(-disturbance);
    let along = dot(&grad, &force) / (R::one() + dot(&grad, &grad));
    (force - grad * along) / mass
}

/// The terrain plant as a kind of its own (theta = [m, eta] in two slots): a kernel of it has no
/// branch on the other plants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Terrain<'a> {
    /// the hills of h
    pub hills: &'a [Hill],
    /// a0. Unit: m/s^2.
    pub gravity: f64,
}

impl<const D: usize> Model<D> for Terrain<'_> {
    #[inline(always)]
    fn regressor<R: Real>(
        self,
        x: &SVector<R, D>,
        v: &SVector<R, D>,
        xr_dot: &SVector<R, D>,
        xr_ddot: &SVector<R, D>,
    ) -> Regressor<R, D> {
        regressor(self.hills, self.gravity, x, v, xr_dot, xr_ddot)
    }
    #[inline(always)]
    fn product<R: Real, const P: usize>(self, y: &Regressor<R, D>, theta: &SVector<R, P>) -> SVector<R, D> {
        super::model::product(false, false, y, theta)
    }
    #[inline(always)]
    fn transpose_product<R: Real, const P: usize>(self, y: &Regressor<R, D>, s: &SVector<R, D>) -> SVector<R, P> {
        super::model::transpose_product(false, false, y, s)
    }
    #[inline(always)]
    fn acceleration<R: Real, const P: usize>(
        self,
        theta: &SVector<R, P>,
        x: &SVector<R, D>,
        v: &SVector<R, D>,
        tau: &SVector<R, D>,
        disturbance: R,
    ) -> SVector<R, D> {
        acceleration(self.hills, self.gravity, theta, x, v, tau, disturbance)
    }
}
