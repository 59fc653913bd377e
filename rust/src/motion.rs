//! The region's motion: keyframes (piecewise-linear, or the natural cubic spline through them) of the
//! centre x_o(t), the per-axis scale s(t) and either the angle phi(t) about z or, in 3-D, the rotation
//! vector r(t) with R = `exp([r]x)`; and the transformation A(t) = S(t)^-1 R(t)^T with its exact first and
//! second time derivatives.
//!
//! Theory: docs/theory.md, section 2 (motion); docs/motion.md (cubic keyframes, rotation vectors).

pub mod rotation;
pub mod spline;

#[cfg(test)]
mod closed_loop_tests;

use crate::error::{check_finite, Error, Result};
use nalgebra::{SMatrix, SVector};

/// How keyframes are joined between their times.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Interpolation {
    /// Straight segments: the rate is each segment's slope and jumps at every keyframe time.
    #[default]
    Linear,
    /// The natural cubic spline through the keyframes ([`spline`]): C^2 on [t_0, t_K-1].
    Cubic,
}

impl Interpolation {
    /// The names [`Interpolation::from_name`] takes, in order.
    pub const NAMES: [&'static str; 2] = ["linear", "cubic"];

    /// "linear" or "cubic"; another name is an error naming `what`.
    pub fn from_name(what: &str, name: &str) -> Result<Self> {
        match name {
            "linear" => Ok(Self::Linear),
            "cubic" => Ok(Self::Cubic),
            _ => Err(Error::invalid(what, "\"linear\" or \"cubic\"", format!("{name:?}"))),
        }
    }

    /// The name of this interpolation.
    pub fn name(self) -> &'static str {
        match self {
            Self::Linear => "linear",
            Self::Cubic => "cubic",
        }
    }
}

/// Keyframes of an m-vector: `times` strictly increasing, one value row per time, joined linearly or
/// by the natural cubic spline ([`Interpolation`]).
///
/// Before the first time the first value holds, after the last the last, with every rate 0 there.
/// Linear: the rate is right-continuous, on [t_k, t_k+1) that segment's slope, and the second
/// derivative is 0 (the loop takes the rate's jump at a knot as a jump, not an impulse). Cubic: value,
/// rate and second derivative are the spline's on [t_0, t_K-1) (continuous inside), and the rates
/// jump to 0 at t_K-1 (right-continuous there as for linear keyframes).
#[derive(Debug, Clone, PartialEq)]
pub struct Keyframes {
    times: Vec<f64>,
    /// Row-major (K, width).
    values: Vec<f64>,
    width: usize,
    interpolation: Interpolation,
    /// Cubic: the spline's second derivatives M_k at the times, row-major (K, width); linear: empty.
    curvature: Vec<f64>,
}

impl Keyframes {
    /// Validates and builds piecewise-linear keyframes; `values` is row-major (times.len(), width).
    pub fn new(name: &str, times: Vec<f64>, values: Vec<f64>, width: usize) -> Result<Self> {
        Self::with_interpolation(name, times, values, width, Interpolation::Linear)
    }

    /// Validates and builds keyframes joined by `interpolation`. Cubic keyframes must also keep the
    /// spline's rates and second derivatives within the input bound (|.| <= 1e100) everywhere.
    pub fn with_interpolation(
        name: &str,
        times: Vec<f64>,
        values: Vec<f64>,
        width: usize,
        interpolation: Interpolation,
    ) -> Result<Self> {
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
        let curvature = match interpolation {
            Interpolation::Linear => vec![],
            Interpolation::Cubic => spline::second_derivatives(&times, &values, width),
        };
        let keyframes = Self { times, values, width, interpolation, curvature };
        keyframes.check_cubic_rates(name)?;
        Ok(keyframes)
    }

    /// A cubic's |S'| peaks at a piece's end or where S'' = 0, and |S''| at a piece's end (S'' is
    /// linear on a piece): checks them all against the input bound.
    fn check_cubic_rates(&self, name: &str) -> Result<()> {
        if self.interpolation == Interpolation::Linear {
            return Ok(());
        }
        for k in 0..self.pieces() {
            for c in 0..self.width {
                let piece = self.piece(k, c);
                let at = [Some(piece.t0), piece.inflection_time(), Some(piece.t0 + piece.h)];
                for t in at.into_iter().flatten() {
                    let (_, rate, accel) = piece.eval(t);
                    if !(rate.abs() <= crate::error::MAGNITUDE && accel.abs() <= crate::error::MAGNITUDE) {
                        return Err(Error::invalid(
                            format!("{name}.times"),
                            "cubic keyframes whose rates and second derivatives stay finite (|.| <= 1e100)",
                            format!(
                                "a rate of {rate:e} and a second derivative of {accel:e} at t = {t} (between times[{k}] \
                                 = {} and times[{}] = {})",
                                self.times[k],
                                k + 1,
                                self.times[k + 1]
                            ),
                        ));
                    }
                }
            }
        }
        Ok(())
    }

    /// A constant: one keyframe at t = 0.
    pub fn constant(values: &[f64]) -> Self {
        Self {
            times: vec![0.0],
            values: values.to_vec(),
            width: values.len(),
            interpolation: Interpolation::Linear,
            curvature: vec![],
        }
    }

    /// How the keyframes are joined.
    pub fn interpolation(&self) -> Interpolation {
        self.interpolation
    }

    /// Number of pieces (segments between consecutive times).
    fn pieces(&self) -> usize {
        self.times.len() - 1
    }

    /// Component c of cubic piece k (on [t_k, t_k+1]).
    fn piece(&self, k: usize, c: usize) -> spline::Piece {
        let w = self.width;
        spline::Piece {
            t0: self.times[k],
            h: self.times[k + 1] - self.times[k],
            y0: self.values[k * w + c],
            y1: self.values[(k + 1) * w + c],
            m0: self.curvature[k * w + c],
            m1: self.curvature[(k + 1) * w + c],
        }
    }

    /// The times inside the pieces where some component of cubic keyframes has a zero rate (a
    /// value's extreme) or a zero second derivative (a rate's extreme); none for linear keyframes,
    /// whose extremes are at the keyframe times.
    pub fn extreme_times(&self) -> Vec<f64> {
        if self.interpolation == Interpolation::Linear {
            return vec![];
        }
        let mut out = vec![];
        for k in 0..self.pieces() {
            for c in 0..self.width {
                let piece = self.piece(k, c);
                out.extend(piece.stationary_times());
                out.extend(piece.inflection_time());
            }
        }
        out
    }

    /// The smallest value of component c over all t, and a time where it is taken.
    pub fn lowest(&self, c: usize) -> (f64, f64) {
        let w = self.width;
        let mut best = (self.values[c], self.times[0]);
        for (k, &t) in self.times.iter().enumerate() {
            if self.values[k * w + c] < best.0 {
                best = (self.values[k * w + c], t);
            }
        }
        if self.interpolation == Interpolation::Cubic {
            for k in 0..self.pieces() {
                let piece = self.piece(k, c);
                for t in piece.stationary_times() {
                    let value = piece.eval(t).0;
                    if value < best.0 {
                        best = (value, t);
                    }
                }
            }
        }
        best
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
        if self.interpolation == Interpolation::Cubic {
            return self.sample_cubic(t, value, rate, None);
        }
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

    /// [`Keyframes::sample`] with the second derivative at `t` in `accel` (0 for linear keyframes).
    pub fn sample_with_accel(&self, t: f64, value: &mut [f64], rate: &mut [f64], accel: &mut [f64]) {
        match self.interpolation {
            Interpolation::Linear => {
                self.sample(t, value, rate);
                accel.iter_mut().for_each(|a| *a = 0.0);
            }
            Interpolation::Cubic => self.sample_cubic(t, value, rate, Some(accel)),
        }
    }

    fn sample_cubic(&self, t: f64, value: &mut [f64], rate: &mut [f64], mut accel: Option<&mut [f64]>) {
        let last = self.times.len() - 1;
        if !(t >= self.times[0]) || t >= self.times[last] {
            let k = if t < self.times[0] { 0 } else { last };
            value.copy_from_slice(self.row(k));
            rate.iter_mut().for_each(|r| *r = 0.0);
            if let Some(accel) = accel {
                accel.iter_mut().for_each(|a| *a = 0.0);
            }
            return;
        }
        let k = self.times.partition_point(|&tk| tk <= t) - 1;
        for c in 0..self.width {
            let (v, r, a) = self.piece(k, c).eval(t);
            (value[c], rate[c]) = (v, r);
            if let Some(accel) = accel.as_deref_mut() {
                accel[c] = a;
            }
        }
    }
}

/// The motion of the region: centre and per-axis scale keyframes, and the turn: angle keyframes
/// about z, or (3-D only) rotation-vector keyframes.
#[derive(Debug, Clone, PartialEq)]
pub struct Motion<const D: usize> {
    center: Keyframes,
    scale: Keyframes,
    /// phi(t) about z; the constant 0 when `rotation` is given
    angle: Keyframes,
    /// r(t), R = exp([r]x) (3-D only)
    rotation: Option<Keyframes>,
}

/// A(t) and everything the controller needs of it at one time (`R` = [`Lanes`](crate::lanes::Lanes):
/// the same frame in every lane).
///
/// When the rotation is about z (angle keyframes) R and S are block-diagonal (a 2 x 2 block on axes
/// 0, 1, a diagonal on the rest) and so is every matrix here: the law then multiplies by them with
/// [`plane_block_mat_vec`](crate::lanes::plane_block_mat_vec). A rotation vector turns about any axis:
/// the matrices are full, and `full` says so.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame<const D: usize, R = f64> {
    /// x_o(t)
    pub center: SVector<R, D>,
    /// x_o'(t)
    pub center_rate: SVector<R, D>,
    /// x_o''(t) (0 unless the centre's keyframes are cubic)
    pub center_accel: SVector<R, D>,
    /// A = S^-1 R^T
    pub a: SMatrix<R, D, D>,
    /// A'
    pub a_rate: SMatrix<R, D, D>,
    /// A''
    pub a_accel: SMatrix<R, D, D>,
    /// A^-1 = R S
    pub a_inv: SMatrix<R, D, D>,
    /// Whether the law must take the full matrix products and add x_o'' (a rotation vector, or cubic
    /// centre keyframes). When false every matrix is a plane block and x_o'' = 0, and the law is the
    /// piecewise-linear one, bit for bit.
    pub full: bool,
}

impl<const D: usize, R: crate::lanes::Real> Frame<D, R> {
    /// T = A (x - x_o) and T' = A' (x - x_o) + A (x' - x_o') of a point at x moving at x'.
    #[inline(always)]
    pub fn transform(&self, x: &SVector<R, D>, v: &SVector<R, D>) -> (SVector<R, D>, SVector<R, D>) {
        use crate::lanes::{full_mat_vec, plane_block_mat_vec};
        let dx = x - self.center;
        if D == 3 && self.full {
            let dx_rate = v - self.center_rate;
            return (full_mat_vec(&self.a, &dx), full_mat_vec(&self.a_rate, &dx) + full_mat_vec(&self.a, &dx_rate));
        }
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
            center_accel: self.center_accel.map(R::splat),
            a: self.a.map(R::splat),
            a_rate: self.a_rate.map(R::splat),
            a_accel: self.a_accel.map(R::splat),
            a_inv: self.a_inv.map(R::splat),
            full: self.full,
        }
    }
}

/// Value, rate and second derivative of D-vector keyframes at t.
fn sample_vector<const D: usize>(kf: &Keyframes, t: f64) -> [SVector<f64, D>; 3] {
    let mut out = [SVector::<f64, D>::zeros(); 3];
    let [value, rate, accel] = &mut out;
    kf.sample_with_accel(t, value.as_mut_slice(), rate.as_mut_slice(), accel.as_mut_slice());
    out
}

impl<const D: usize> Motion<D> {
    /// Validates the widths (centre and scale: D, angle: 1) and that s(t) > 0 at every t (every
    /// keyframe for linear scale keyframes, the spline's lowest point between keyframes for cubic ones).
    pub fn new(center: Keyframes, scale: Keyframes, angle: Keyframes) -> Result<Self> {
        Self { center, scale, angle, rotation: None }.checked()
    }

    /// A 3-D motion that turns by the rotation vectors r(t) (radians, axis times angle): R = `exp([r]x)`.
    /// An error in 2-D (a plane turns by an angle) or for rows of other than 3 components.
    pub fn with_rotation(center: Keyframes, scale: Keyframes, rotation: Keyframes) -> Result<Self> {
        if D != 3 {
            return Err(Error::invalid(
                "motion.rotation",
                "a 3-D motion (rotation vectors turn 3-D regions; in 2-D give the angle)",
                format!("a {D}-D one"),
            ));
        }
        if rotation.width() != 3 {
            return Err(Error::invalid(
                "motion.rotation.values",
                "3 components per keyframe (a rotation vector: axis times angle, rad)",
                format!("{} components", rotation.width()),
            ));
        }
        Self { center, scale, angle: Keyframes::constant(&[0.0]), rotation: Some(rotation) }.checked()
    }

    fn checked(self) -> Result<Self> {
        let Self { center, scale, angle, .. } = &self;
        for (name, kf, width) in [("motion.center", center, D), ("motion.scale", scale, D), ("motion.angle", angle, 1)]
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
        // A cubic through positive keyframes can still dip to 0 or below between them.
        for c in 0..D {
            let (lowest, t) = scale.lowest(c);
            if !(lowest >= 1e-30) {
                return Err(Error::invalid(
                    "motion.scale",
                    "a cubic scale that stays >= 1e-30 between its keyframes (A = S^-1 R^T)",
                    format!("component {c} dipping to {lowest:e} at t = {t}"),
                ));
            }
        }
        // A, A' and A'' are largest at a keyframe time or, for cubic keyframes, at a time where a
        // value or a rate has its extreme: check them there, naming the time where the motion
        // overflows.
        let parts = [Some(center), Some(scale), Some(angle), self.rotation.as_ref()];
        let times = parts.iter().flatten().flat_map(|kf| kf.times().iter().copied().chain(kf.extreme_times()));
        for t in times {
            let f = self.frame(t);
            let finite = f.a.iter().chain(f.a_rate.iter()).chain(f.a_accel.iter()).all(|x| x.abs() <= 1e150);
            if !finite {
                return Err(Error::invalid(
                    "motion",
                    "a motion whose A(t), A'(t), A''(t) stay finite (|entries| <= 1e150)",
                    format!("an overflow of A(t) or its derivatives at t = {t} (the angle or scale changes too fast)"),
                ));
            }
        }
        Ok(self)
    }

    /// A region that never moves: centre 0, scale 1, angle 0.
    pub fn fixed() -> Self {
        Self {
            center: Keyframes::constant(&[0.0; D]),
            scale: Keyframes::constant(&[1.0; D]),
            angle: Keyframes::constant(&[0.0]),
            rotation: None,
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
    /// phi's keyframes (radians about z; the constant 0 when the motion has rotation vectors).
    pub fn angle(&self) -> &Keyframes {
        &self.angle
    }
    /// r's keyframes (rotation vectors, radians), if the motion turns by them.
    pub fn rotation(&self) -> Option<&Keyframes> {
        self.rotation.as_ref()
    }

    /// The frame at `t`, with
    /// A' = (S^-1)' R^T + S^-1 (R^T)',  A'' = (S^-1)'' R^T + 2 (S^-1)' (R^T)' + S^-1 (R^T)'',
    /// (S^-1)' = diag(-s'/s^2), (S^-1)'' = diag(2 s'^2/s^3 - s''/s^2). About z,
    /// (R^T)' = phi' dR^T/dphi and (R^T)'' = phi'^2 d2R^T/dphi2 + phi'' dR^T/dphi; for rotation vectors
    /// R, R', R'' come from [`rotation::exp_with_derivatives`]. x_o'' = s'' = phi'' = r'' = 0 for
    /// piecewise-linear keyframes (the terms with them are then left out).
    pub fn frame(&self, t: f64) -> Frame<D> {
        let [center, center_rate, center_accel] = sample_vector::<D>(&self.center, t);
        let [scale, scale_rate, scale_accel] = sample_vector::<D>(&self.scale, t);

        let (rt, rt_rate, rt_accel) = match &self.rotation {
            None => {
                let [phi, phi_rate, phi_accel] = sample_vector::<1>(&self.angle, t).map(|v| v[0]);
                let (sin, cos) = phi.sin_cos();
                // R^T and its phi-derivatives: only the upper-left 2x2 block turns (rotation about z).
                let rt = plane_block::<D>([[cos, sin], [-sin, cos]], 1.0);
                let drt = plane_block::<D>([[-sin, cos], [-cos, -sin]], 0.0);
                let d2rt = plane_block::<D>([[-cos, -sin], [sin, -cos]], 0.0);
                let rt_rate = drt * phi_rate;
                let mut rt_accel = d2rt * (phi_rate * phi_rate);
                if self.angle.interpolation() == Interpolation::Cubic {
                    rt_accel += drt * phi_accel;
                }
                (rt, rt_rate, rt_accel)
            }
            Some(rotation) => {
                let [r, r_rate, r_accel] = sample_vector::<3>(rotation, t);
                let [rot, rot_rate, rot_accel] = rotation::exp_with_derivatives(&r, &r_rate, &r_accel);
                let square = |m: nalgebra::Matrix3<f64>| SMatrix::<f64, D, D>::from_fn(|i, j| m[(j, i)]);
                (square(rot), square(rot_rate), square(rot_accel))
            }
        };

        let s_inv = SMatrix::<f64, D, D>::from_diagonal(&scale.map(|s| 1.0 / s));
        let s_inv_rate = SMatrix::<f64, D, D>::from_diagonal(&scale.zip_map(&scale_rate, |s, ds| -ds / (s * s)));
        let mut s_inv_accel =
            SMatrix::<f64, D, D>::from_diagonal(&scale.zip_map(&scale_rate, |s, ds| 2.0 * ds * ds / (s * s * s)));
        if self.scale.interpolation() == Interpolation::Cubic {
            s_inv_accel -= SMatrix::<f64, D, D>::from_diagonal(&scale.zip_map(&scale_accel, |s, dds| dds / (s * s)));
        }

        Frame {
            center,
            center_rate,
            center_accel,
            a: s_inv * rt,
            a_rate: s_inv_rate * rt + s_inv * rt_rate,
            a_accel: s_inv_accel * rt + 2.0 * s_inv_rate * rt_rate + s_inv * rt_accel,
            a_inv: rt.transpose() * SMatrix::<f64, D, D>::from_diagonal(&scale),
            full: self.rotation.is_some() || self.center.interpolation() == Interpolation::Cubic,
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

    fn cubic(times: &[f64], values: &[f64], width: usize) -> Keyframes {
        Keyframes::with_interpolation("k", times.to_vec(), values.to_vec(), width, Interpolation::Cubic).unwrap()
    }

    /// A 3-D motion with every part cubic and a rotation vector that tilts the region about a
    /// changing axis, through 0 (where the series take over).
    fn tilting_motion() -> Motion<3> {
        let times = [0.0, 1.0, 2.5, 4.0];
        Motion::with_rotation(
            cubic(&times, &[0.0, 0.0, 0.0, 1.0, -0.5, 0.3, 2.0, 0.5, -0.2, 2.5, 1.0, 0.4], 3),
            cubic(&times, &[1.0, 1.0, 1.0, 1.4, 0.8, 1.1, 1.2, 0.9, 1.3, 1.0, 1.0, 1.0], 3),
            cubic(&times, &[0.0, 0.0, 0.0, 0.4, -0.3, 0.2, 1.5, 0.6, -0.9, 0.2, 2.0, 0.5], 3),
        )
        .unwrap()
    }

    #[test]
    fn cubic_keyframes_hold_outside_and_are_c2_inside() {
        let k = cubic(&[0.0, 1.0, 3.0], &[0.0, 2.0, 1.0], 1);
        let at = |t: f64| {
            let (mut v, mut r, mut a) = ([0.0], [0.0], [0.0]);
            k.sample_with_accel(t, &mut v, &mut r, &mut a);
            (v[0], r[0], a[0])
        };
        assert_eq!(at(-1.0), (0.0, 0.0, 0.0));
        assert_eq!(at(3.0), (1.0, 0.0, 0.0));
        assert_eq!(at(7.0), (1.0, 0.0, 0.0));
        // Natural ends: S''(t_0) = 0 and S'' -> 0 at t_2; the interior knot is C^2.
        assert_eq!(at(0.0).2, 0.0);
        assert!(at(3.0 - 1e-12).2.abs() < 1e-11);
        let (below, above) = (at(1.0 - 1e-9), at(1.0 + 1e-9));
        assert!((below.1 - above.1).abs() < 1e-8 && (below.2 - above.2).abs() < 1e-8);
        assert_eq!(at(1.0).0, 2.0);
        // sample() is sample_with_accel's value and rate.
        let (mut v, mut r) = ([0.0], [0.0]);
        k.sample(2.2, &mut v, &mut r);
        assert_eq!((v[0], r[0]), (at(2.2).0, at(2.2).1));
    }

    #[test]
    fn cubic_frame_rates_are_time_derivatives() {
        let m = tilting_motion();
        let h = 1e-5;
        for &t in &[0.3, 1.7, 3.2] {
            let (f, fp, fm) = (m.frame(t), m.frame(t + h), m.frame(t - h));
            assert!(f.full);
            assert!(((fp.a - fm.a) / (2.0 * h) - f.a_rate).abs().max() < 1e-8, "A' at {t}");
            assert!(((fp.a_rate - fm.a_rate) / (2.0 * h) - f.a_accel).abs().max() < 1e-7, "A'' at {t}");
            assert!(((fp.center - fm.center) / (2.0 * h) - f.center_rate).abs().max() < 1e-8, "x_o' at {t}");
            assert!(((fp.center_rate - fm.center_rate) / (2.0 * h) - f.center_accel).abs().max() < 1e-7, "x_o''");
            assert!((f.a * f.a_inv - SMatrix::<f64, 3, 3>::identity()).abs().max() < 1e-14);
        }
        // C^2 at the interior knots: A, A', A'' and x_o'' are continuous there.
        for &t in &[1.0, 2.5] {
            let (below, above) = (m.frame(t - 1e-10), m.frame(t + 1e-10));
            for (x, y) in [(below.a_rate, above.a_rate), (below.a_accel, above.a_accel)] {
                assert!((x - y).abs().max() < 1e-8, "A' or A'' jumps at {t}");
            }
            assert!((below.center_accel - above.center_accel).abs().max() < 1e-8, "x_o'' jumps at {t}");
        }
        // The same for a 2-D motion with cubic scale and angle: A'' has the s'' and phi'' terms.
        let m2 = Motion::<2>::new(
            Keyframes::constant(&[0.0, 0.0]),
            cubic(&[0.0, 1.0, 2.0], &[1.0, 1.0, 1.5, 0.7, 1.2, 1.1], 2),
            cubic(&[0.0, 1.0, 2.0], &[0.0, 1.0, 0.5], 1),
        )
        .unwrap();
        for &t in &[0.4, 1.6] {
            let (f, fp, fm) = (m2.frame(t), m2.frame(t + h), m2.frame(t - h));
            assert!(!f.full, "no rotation vector, centre linear");
            assert!(((fp.a_rate - fm.a_rate) / (2.0 * h) - f.a_accel).abs().max() < 1e-7, "A'' at {t}");
        }
    }

    /// A = S^-1 R^T with R Rodrigues' rotation about r/|r| by |r|.
    #[test]
    fn rotation_vector_frame_is_s_inverse_r_transpose() {
        let m = tilting_motion();
        for &t in &[0.0, 0.8, 2.0, 3.9, 6.0] {
            let f = m.frame(t);
            let (mut r, mut s) = ([0.0; 3], [0.0; 3]);
            let mut rate = [0.0; 3];
            m.rotation().unwrap().sample(t, &mut r, &mut rate);
            m.scale().sample(t, &mut s, &mut rate);
            let r = nalgebra::Vector3::from(r);
            let theta = r.norm();
            let rodrigues = if theta == 0.0 {
                nalgebra::Matrix3::identity()
            } else {
                let k = rotation::cross_matrix(&(r / theta));
                nalgebra::Matrix3::identity() + k * theta.sin() + k * k * (1.0 - theta.cos())
            };
            let expected =
                nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::from(s).map(|s| 1.0 / s)) * rodrigues.transpose();
            assert!((f.a - expected).abs().max() < 1e-14, "A at {t}");
        }
        // Outside the keyframes everything holds: the rates are 0.
        let f = m.frame(6.0);
        assert_eq!((f.a_rate, f.a_accel, f.center_rate), (SMatrix::zeros(), SMatrix::zeros(), SVector::zeros()));
    }

    #[test]
    fn bad_motions_are_refused_with_the_part_named() {
        let rotation = cubic(&[0.0, 1.0], &[0.0, 0.0, 0.0, 0.0, 0.0, 1.0], 3);
        let err = Motion::<2>::with_rotation(Keyframes::constant(&[0.0; 2]), Keyframes::constant(&[1.0; 2]), rotation)
            .unwrap_err();
        assert!(err.to_string().contains("motion.rotation"), "{err}");
        let flat = Keyframes::new("r", vec![0.0, 1.0], vec![0.0, 0.0, 0.0, 1.0], 2).unwrap();
        let err = Motion::<3>::with_rotation(Keyframes::constant(&[0.0; 3]), Keyframes::constant(&[1.0; 3]), flat)
            .unwrap_err();
        assert!(err.to_string().contains("motion.rotation.values"), "{err}");
        // A cubic scale through positive keyframes that dips below 0 between them (to -0.159 at
        // t = 2.42, scipy's natural CubicSpline through the same points).
        let dipping = cubic(&[0.0, 1.0, 2.0, 3.0], &[3.0, 1.0, 3.0, 1.0, 0.2, 1.0, 0.2, 1.0], 2);
        let err = Motion::<2>::new(Keyframes::constant(&[0.0; 2]), dipping, Keyframes::constant(&[0.0])).unwrap_err();
        assert!(err.to_string().contains("motion.scale") && err.to_string().contains("component 0"), "{err}");
        // Cubic keyframes whose spline rates overflow.
        let err =
            Keyframes::with_interpolation("k", vec![0.0, 1e-95, 1.0], vec![0.0, 1e6, 0.0], 1, Interpolation::Cubic)
                .unwrap_err();
        assert!(err.to_string().contains("k.times"), "{err}");
        assert!(Interpolation::from_name("interpolation", "spline").is_err());
    }
}
