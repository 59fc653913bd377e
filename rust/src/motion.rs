//! The region's motion: piecewise-linear keyframes of the centre x_o(t), the per-axis scale s(t) and
//! the angle phi(t) about z, and the transformation A(t) = S(t)^-1 R(phi(t))^T with its exact first
//! and second time derivatives.
//!
//! Theory: docs/theory.md, section 2 (motion).

use crate::error::{check_finite, Error, Result};
use nalgebra::{SMatrix, SVector};

/// Piecewise-linear keyframes of an m-vector: `times` strictly increasing, one value row per time.
///
/// Before the first time the first value holds, after the last the last. The rate is
/// right-continuous: on [t_k, t_k+1) it is that segment's slope; before the first time and from the
/// last time on it is 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Keyframes {
    times: Vec<f64>,
    /// Row-major (K, width).
    values: Vec<f64>,
    width: usize,
}

impl Keyframes {
    /// Validates and builds keyframes; `values` is row-major (times.len(), width).
    pub fn new(name: &str, times: Vec<f64>, values: Vec<f64>, width: usize) -> Result<Self> {
        if times.is_empty() {
            return Err(Error::invalid(format!("{name}.times"), "at least one keyframe time", "none"));
        }
        if width == 0 || values.len() != times.len() * width {
            return Err(Error::invalid(
                format!("{name}.values"),
                format!("{} rows of {} values (one per time)", times.len(), width.max(1)),
                format!("{} values", values.len()),
            ));
        }
        for (k, &t) in times.iter().enumerate() {
            check_finite(&format!("{name}.times[{k}]"), t)?;
        }
        for (k, w) in times.windows(2).enumerate() {
            if w[1] <= w[0] {
                return Err(Error::invalid(
                    format!("{name}.times"),
                    "strictly increasing times",
                    format!("times[{}] = {} after times[{}] = {}", k + 1, w[1], k, w[0]),
                ));
            }
        }
        for (k, &v) in values.iter().enumerate() {
            check_finite(&format!("{name}.values[{}]", k / width), v)?;
        }
        // Each segment's slope is a rate of the motion: it must stay within the input bound too
        // (two keyframes 5e-324 apart would make it overflow).
        for k in 0..times.len().saturating_sub(1) {
            for c in 0..width {
                let slope = (values[(k + 1) * width + c] - values[k * width + c]) / (times[k + 1] - times[k]);
                if !(slope.abs() <= crate::error::MAGNITUDE) {
                    return Err(Error::invalid(
                        format!("{name}.times"),
                        "keyframes far enough apart for finite rates (|rate| <= 1e100)",
                        format!(
                            "a rate of {slope:e} between times[{k}] = {} and times[{}] = {}",
                            times[k],
                            k + 1,
                            times[k + 1]
                        ),
                    ));
                }
            }
        }
        Ok(Self { times, values, width })
    }

    /// A constant: one keyframe at t = 0.
    pub fn constant(values: &[f64]) -> Self {
        Self { times: vec![0.0], values: values.to_vec(), width: values.len() }
    }

    /// Number of components of each value.
    pub fn width(&self) -> usize {
        self.width
    }

    /// The keyframe times.
    pub fn times(&self) -> &[f64] {
        &self.times
    }

    /// Row-major values, (times.len(), width).
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    fn row(&self, k: usize) -> &[f64] {
        &self.values[k * self.width..(k + 1) * self.width]
    }

    /// Writes the value and the right-continuous rate at `t` into `value` and `rate` (length `width`).
    pub fn sample(&self, t: f64, value: &mut [f64], rate: &mut [f64]) {
        let last = self.times.len() - 1;
        // `!(t >= first)` also sends a NaN t here instead of to an out-of-range segment index.
        if !(t >= self.times[0]) || t >= self.times[last] {
            let k = if t < self.times[0] { 0 } else { last };
            value.copy_from_slice(self.row(k));
            rate.iter_mut().for_each(|r| *r = 0.0);
            return;
        }
        // Segment k with times[k] <= t < times[k+1].
        let k = self.times.partition_point(|&tk| tk <= t) - 1;
        let (t0, t1) = (self.times[k], self.times[k + 1]);
        let (v0, v1) = (self.row(k), self.row(k + 1));
        for c in 0..self.width {
            let slope = (v1[c] - v0[c]) / (t1 - t0);
            rate[c] = slope;
            value[c] = v0[c] + slope * (t - t0);
        }
    }
}

/// The motion of the region: centre, per-axis scale and angle keyframes.
#[derive(Debug, Clone, PartialEq)]
pub struct Motion<const D: usize> {
    center: Keyframes,
    scale: Keyframes,
    angle: Keyframes,
}

/// A(t) and everything the controller needs of it at one time (`R` = [`Lanes`](crate::lanes::Lanes):
/// the same frame in every lane).
///
/// The rotation is about z, so R and S are block-diagonal (a 2 x 2 block on axes 0, 1, a diagonal on
/// the rest) and so is every matrix here: the law multiplies by them with
/// [`plane_block_mat_vec`](crate::lanes::plane_block_mat_vec).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame<const D: usize, R = f64> {
    /// x_o(t)
    pub center: SVector<R, D>,
    /// x_o'(t)
    pub center_rate: SVector<R, D>,
    /// A = S^-1 R^T
    pub a: SMatrix<R, D, D>,
    /// A'
    pub a_rate: SMatrix<R, D, D>,
    /// A''
    pub a_accel: SMatrix<R, D, D>,
    /// A^-1 = R S
    pub a_inv: SMatrix<R, D, D>,
}

impl<const D: usize, R: crate::lanes::Real> Frame<D, R> {
    /// T = A (x - x_o) and T' = A' (x - x_o) + A (x' - x_o') of a point at x moving at x'.
    #[inline(always)]
    pub fn transform(&self, x: &SVector<R, D>, v: &SVector<R, D>) -> (SVector<R, D>, SVector<R, D>) {
        use crate::lanes::plane_block_mat_vec;
        let dx = x - self.center;
        (
            plane_block_mat_vec(&self.a, &dx),
            plane_block_mat_vec(&self.a_rate, &dx) + plane_block_mat_vec(&self.a, &(v - self.center_rate)),
        )
    }
}

impl<const D: usize> Frame<D> {
    /// This frame in every lane of `R`.
    #[inline(always)]
    pub fn splat<R: crate::lanes::Real>(&self) -> Frame<D, R> {
        Frame {
            center: self.center.map(R::splat),
            center_rate: self.center_rate.map(R::splat),
            a: self.a.map(R::splat),
            a_rate: self.a_rate.map(R::splat),
            a_accel: self.a_accel.map(R::splat),
            a_inv: self.a_inv.map(R::splat),
        }
    }
}

impl<const D: usize> Motion<D> {
    /// Validates the widths (centre and scale: D, angle: 1) and that every scale keyframe is > 0
    /// (so s(t) > 0 at every t, the keyframes being linear in between).
    pub fn new(center: Keyframes, scale: Keyframes, angle: Keyframes) -> Result<Self> {
        for (name, kf, width) in
            [("motion.center", &center, D), ("motion.scale", &scale, D), ("motion.angle", &angle, 1)]
        {
            if kf.width() != width {
                return Err(Error::invalid(
                    format!("{name}.values"),
                    format!("{width} components per keyframe (the agents' dimension is {D})"),
                    format!("{} components", kf.width()),
                ));
            }
        }
        if let Some((k, &s)) = scale.values().iter().enumerate().find(|(_, &s)| !(s > 0.0)) {
            return Err(Error::invalid("motion.scale.values", "every scale > 0", format!("{s} at row {}", k / D)));
        }
        // A (t) = S^-1 R^T has 1/s, A'' has s'^2/s^3: a scale far from 1 overflows them.
        if let Some((k, &s)) = scale.values().iter().enumerate().find(|(_, &s)| !(1e-30..=1e30).contains(&s)) {
            return Err(Error::invalid(
                "motion.scale.values",
                "every scale between 1e-30 and 1e30 (A = S^-1 R^T and its derivatives must stay finite)",
                format!("{s:e} at row {}", k / D),
            ));
        }
        let motion = Self { center, scale, angle };
        // A, A' and A'' are largest at a keyframe time (the keyframes are linear in between):
        // check them there, naming the time where the motion overflows.
        let times = [motion.center.times(), motion.scale.times(), motion.angle.times()];
        for &t in times.iter().flat_map(|t| t.iter()) {
            let f = motion.frame(t);
            let finite = f.a.iter().chain(f.a_rate.iter()).chain(f.a_accel.iter()).all(|x| x.abs() <= 1e150);
            if !finite {
                return Err(Error::invalid(
                    "motion",
                    "a motion whose A(t), A'(t), A''(t) stay finite (|entries| <= 1e150)",
                    format!("an overflow of A(t) or its derivatives at t = {t} (the angle or scale changes too fast)"),
                ));
            }
        }
        Ok(motion)
    }

    /// A region that never moves: centre 0, scale 1, angle 0.
    pub fn fixed() -> Self {
        Self {
            center: Keyframes::constant(&[0.0; D]),
            scale: Keyframes::constant(&[1.0; D]),
            angle: Keyframes::constant(&[0.0]),
        }
    }

    /// x_o's keyframes.
    pub fn center(&self) -> &Keyframes {
        &self.center
    }
    /// s's keyframes.
    pub fn scale(&self) -> &Keyframes {
        &self.scale
    }
    /// phi's keyframes (radians about z).
    pub fn angle(&self) -> &Keyframes {
        &self.angle
    }

    /// The frame at `t`, with
    /// A' = (S^-1)' R^T + S^-1 (R^T)',  A'' = (S^-1)'' R^T + 2 (S^-1)' (R^T)' + S^-1 (R^T)'',
    /// (S^-1)' = diag(-s'/s^2), (S^-1)'' = diag(2 s'^2/s^3), (R^T)' = phi' dR^T/dphi,
    /// (R^T)'' = phi'^2 d2R^T/dphi2 (x_o'' = s'' = phi'' = 0 for piecewise-linear keyframes).
    pub fn frame(&self, t: f64) -> Frame<D> {
        let (mut center, mut center_rate) = (SVector::<f64, D>::zeros(), SVector::<f64, D>::zeros());
        self.center.sample(t, center.as_mut_slice(), center_rate.as_mut_slice());
        let (mut scale, mut scale_rate) = (SVector::<f64, D>::zeros(), SVector::<f64, D>::zeros());
        self.scale.sample(t, scale.as_mut_slice(), scale_rate.as_mut_slice());
        let (mut phi, mut phi_rate) = ([0.0], [0.0]);
        self.angle.sample(t, &mut phi, &mut phi_rate);
        let (phi, phi_rate) = (phi[0], phi_rate[0]);

        let (sin, cos) = phi.sin_cos();
        // R^T and its phi-derivatives: only the upper-left 2x2 block turns (rotation about z).
        let rt = plane_block::<D>([[cos, sin], [-sin, cos]], 1.0);
        let drt = plane_block::<D>([[-sin, cos], [-cos, -sin]], 0.0);
        let d2rt = plane_block::<D>([[-cos, -sin], [sin, -cos]], 0.0);
        let rt_rate = drt * phi_rate;
        let rt_accel = d2rt * (phi_rate * phi_rate);

        let s_inv = SMatrix::<f64, D, D>::from_diagonal(&scale.map(|s| 1.0 / s));
        let s_inv_rate = SMatrix::<f64, D, D>::from_diagonal(&scale.zip_map(&scale_rate, |s, ds| -ds / (s * s)));
        let s_inv_accel =
            SMatrix::<f64, D, D>::from_diagonal(&scale.zip_map(&scale_rate, |s, ds| 2.0 * ds * ds / (s * s * s)));

        Frame {
            center,
            center_rate,
            a: s_inv * rt,
            a_rate: s_inv_rate * rt + s_inv * rt_rate,
            a_accel: s_inv_accel * rt + 2.0 * s_inv_rate * rt_rate + s_inv * rt_accel,
            a_inv: rt.transpose() * SMatrix::<f64, D, D>::from_diagonal(&scale),
        }
    }
}

/// A D x D matrix with `block` in its upper-left 2 x 2 corner and `rest` on the remaining diagonal.
fn plane_block<const D: usize>(block: [[f64; 2]; 2], rest: f64) -> SMatrix<f64, D, D> {
    let mut m = SMatrix::<f64, D, D>::identity() * rest;
    for r in 0..2 {
        for c in 0..2 {
            m[(r, c)] = block[r][c];
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seed_motion() -> Motion<2> {
        Motion::new(
            Keyframes::new("c", vec![0.0, 100.0], vec![-4.0, 0.0, 96.0, 0.0], 2).unwrap(),
            Keyframes::new("s", vec![0.0, 15.0], vec![1.0, 1.0, 2.0, 0.5], 2).unwrap(),
            Keyframes::new("a", vec![15.0, 30.0], vec![0.0, std::f64::consts::FRAC_PI_2], 1).unwrap(),
        )
        .unwrap()
    }

    #[test]
    fn keyframes_hold_and_rate_is_right_continuous() {
        let k = Keyframes::new("k", vec![1.0, 2.0], vec![0.0, 4.0], 1).unwrap();
        let (mut v, mut r) = ([0.0], [0.0]);
        k.sample(0.5, &mut v, &mut r);
        assert_eq!((v[0], r[0]), (0.0, 0.0));
        k.sample(1.0, &mut v, &mut r);
        assert_eq!((v[0], r[0]), (0.0, 4.0));
        k.sample(1.5, &mut v, &mut r);
        assert_eq!((v[0], r[0]), (2.0, 4.0));
        k.sample(2.0, &mut v, &mut r);
        assert_eq!((v[0], r[0]), (4.0, 0.0));
    }

    #[test]
    fn keyframes_reject_bad_times() {
        assert!(Keyframes::new("k", vec![1.0, 1.0], vec![0.0, 1.0], 1).is_err());
        assert!(Keyframes::new("k", vec![1.0, f64::NAN], vec![0.0, 1.0], 1).is_err());
        assert!(Keyframes::new("k", vec![1.0, 2.0], vec![0.0], 1).is_err());
    }

    #[test]
    fn a_rate_and_accel_are_time_derivatives() {
        let m = seed_motion();
        let h = 1e-5;
        for &t in &[3.0, 17.0, 22.5] {
            let (f, fp, fm) = (m.frame(t), m.frame(t + h), m.frame(t - h));
            let rate = (fp.a - fm.a) / (2.0 * h);
            let accel = (fp.a_rate - fm.a_rate) / (2.0 * h);
            assert!((rate - f.a_rate).abs().max() < 1e-8, "A' at {t}");
            assert!((accel - f.a_accel).abs().max() < 1e-7, "A'' at {t}");
            assert!((f.a * f.a_inv - SMatrix::<f64, 2, 2>::identity()).abs().max() < 1e-14);
        }
    }

    #[test]
    fn three_d_rotates_about_z() {
        let m = Motion::<3>::new(
            Keyframes::constant(&[0.0; 3]),
            Keyframes::constant(&[1.0; 3]),
            Keyframes::new("a", vec![0.0, 1.0], vec![0.0, 1.0], 1).unwrap(),
        )
        .unwrap();
        let f = m.frame(0.5);
        let z = SVector::<f64, 3>::new(0.0, 0.0, 1.0);
        assert!((f.a * z - z).norm() < 1e-15);
        assert!((f.a_rate * z).norm() < 1e-15);
    }

    /// Every frame matrix of a 3-D motion that moves, stretches unevenly and turns is exactly zero
    /// outside the plane block (what `plane_block_mat_vec` leaves out), and the block products are
    /// the full ones.
    #[test]
    fn frame_matrices_are_plane_blocks() {
        let m = Motion::<3>::new(
            Keyframes::new("c", vec![0.0, 2.0], vec![1.0, -2.0, 0.5, 3.0, 1.0, -1.5], 3).unwrap(),
            Keyframes::new("s", vec![0.0, 2.0], vec![1.0, 2.0, 0.5, 3.0, 0.7, 1.2], 3).unwrap(),
            Keyframes::new("a", vec![0.0, 2.0], vec![0.3, -1.1], 1).unwrap(),
        )
        .unwrap();
        let v = SVector::<f64, 3>::new(0.7, -1.9, 2.3);
        for &t in &[0.0, 0.4, 1.3, 2.5] {
            let f = m.frame(t);
            for (name, a) in
                [("A", f.a), ("A'", f.a_rate), ("A''", f.a_accel), ("A^-1", f.a_inv), ("A A^-1", f.a * f.a_inv)]
            {
                for (r, c) in [(0, 2), (1, 2), (2, 0), (2, 1)] {
                    assert_eq!(a[(r, c)], 0.0, "{name}[{r}, {c}] at t = {t}");
                }
                let (block, full) = (crate::lanes::plane_block_mat_vec(&a, &v), a * v);
                assert!((block - full).norm() <= 1e-15 * full.norm(), "{name} v at t = {t}");
                let (block, full) = (crate::lanes::plane_block_mat_t_vec(&a, &v), a.transpose() * v);
                assert!((block - full).norm() <= 1e-15 * full.norm(), "{name}^T v at t = {t}");
            }
        }
    }
}
