//! The natural cubic spline through keyframes: on each [t_k, t_k+1] a cubic, C^2 at every interior
//! knot, with S'' = 0 at the first and last knot (the curve of scipy's
//! `CubicSpline(bc_type="natural")`).
//!
//! With h = t_k+1 - t_k, a = (t_k+1 - t)/h, b = (t - t_k)/h and M_k = S''(t_k), on [t_k, t_k+1]:
//!
//! ```text
//! S   = a y_k + b y_k+1 + ((a^3 - a) M_k + (b^3 - b) M_k+1) h^2/6
//! S'  = (y_k+1 - y_k)/h + ((1 - 3a^2) M_k + (3b^2 - 1) M_k+1) h/6
//! S'' = a M_k + b M_k+1
//! ```
//!
//! and the M_k solve h_k-1 M_k-1 + 2 (h_k-1 + h_k) M_k + h_k M_k+1 = 6 (d_k - d_k-1), d_k = (y_k+1 - y_k)/h_k,
//! for 0 < k < K - 1, with M_0 = M_K-1 = 0 (a diagonally dominant tridiagonal system, solved by
//! elimination without pivoting). Two keyframes give the straight line, one a constant.
//!
//! Theory: docs/motion.md, section 1 (cubic keyframes).

/// S''(t_k) of the natural cubic spline through (`times[k]`, `values[k * width + c]`) for every component
/// c, row-major (K, width) like `values`.
pub fn second_derivatives(times: &[f64], values: &[f64], width: usize) -> Vec<f64> {
    let k_count = times.len();
    let mut m = vec![0.0; values.len()];
    if k_count < 3 {
        return m;
    }
    let interior = k_count - 2;
    // Forward elimination of the tridiagonal rows 1..K-2 (the same for every component but the
    // right-hand side), then back substitution.
    let mut diag = vec![0.0; interior];
    let mut rhs = vec![0.0; interior];
    for c in 0..width {
        let y = |k: usize| values[k * width + c];
        for i in 0..interior {
            let k = i + 1;
            let (h0, h1) = (times[k] - times[k - 1], times[k + 1] - times[k]);
            let chord = 6.0 * ((y(k + 1) - y(k)) / h1 - (y(k) - y(k - 1)) / h0);
            let mut d = 2.0 * (h0 + h1);
            let mut r = chord;
            if i > 0 {
                // Row i - 1 has the super-diagonal h0 (its h1), this row the sub-diagonal h0.
                let factor = h0 / diag[i - 1];
                d -= factor * h0;
                r -= factor * rhs[i - 1];
            }
            diag[i] = d;
            rhs[i] = r;
        }
        for i in (0..interior).rev() {
            let k = i + 1;
            let h1 = times[k + 1] - times[k];
            let above = if i + 1 < interior { m[(k + 1) * width + c] } else { 0.0 };
            m[k * width + c] = (rhs[i] - h1 * above) / diag[i];
        }
    }
    m
}

/// One cubic piece on [t0, t0 + h]: the values y0, y1 and second derivatives m0, m1 at its ends.
#[derive(Debug, Clone, Copy)]
pub struct Piece {
    /// t_k
    pub t0: f64,
    /// h = t_k+1 - t_k > 0
    pub h: f64,
    /// y_k
    pub y0: f64,
    /// y_k+1
    pub y1: f64,
    /// M_k = S''(t_k)
    pub m0: f64,
    /// M_k+1
    pub m1: f64,
}

impl Piece {
    /// (S, S', S'') at t (formulas of the module doc).
    #[inline]
    pub fn eval(&self, t: f64) -> (f64, f64, f64) {
        let Piece { t0, h, y0, y1, m0, m1 } = *self;
        let b = (t - t0) / h;
        let a = 1.0 - b;
        let value = a * y0 + b * y1 + ((a * a * a - a) * m0 + (b * b * b - b) * m1) * (h * h / 6.0);
        let rate = (y1 - y0) / h + ((1.0 - 3.0 * a * a) * m0 + (3.0 * b * b - 1.0) * m1) * (h / 6.0);
        (value, rate, a * m0 + b * m1)
    }

    /// The times inside the piece where S' = 0 (at most two), in increasing order.
    ///
    /// In b = (t - t0)/h, S' = c2 b^2 + c1 b + c0 with c2 = h (m1 - m0)/2, c1 = h m0 and
    /// c0 = (y1 - y0)/h - h (2 m0 + m1)/6.
    pub fn stationary_times(&self) -> Vec<f64> {
        let Piece { t0, h, y0, y1, m0, m1 } = *self;
        let (c2, c1, c0) = (h * (m1 - m0) / 2.0, h * m0, (y1 - y0) / h - h * (2.0 * m0 + m1) / 6.0);
        let mut roots = Vec::new();
        if c2 == 0.0 {
            if c1 != 0.0 {
                roots.push(-c0 / c1);
            }
        } else {
            let disc = c1 * c1 - 4.0 * c2 * c0;
            if disc >= 0.0 {
                // The root without cancellation, then the other from the product c0 / c2.
                let q = -0.5 * (c1 + c1.signum() * disc.sqrt());
                if q != 0.0 {
                    roots.push(q / c2);
                    roots.push(c0 / q);
                } else {
                    roots.push(0.0);
                }
            }
        }
        let mut times: Vec<f64> =
            roots.into_iter().filter(|b| b.is_finite() && *b > 0.0 && *b < 1.0).map(|b| t0 + b * h).collect();
        times.sort_by(f64::total_cmp);
        times
    }

    /// The time inside the piece where S'' = 0 (where |S'| may peak), if there is one.
    pub fn inflection_time(&self) -> Option<f64> {
        let b = self.m0 / (self.m0 - self.m1);
        (b > 0.0 && b < 1.0).then_some(self.t0 + b * self.h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pieces(times: &[f64], values: &[f64]) -> Vec<Piece> {
        let m = second_derivatives(times, values, 1);
        (0..times.len() - 1)
            .map(|k| Piece {
                t0: times[k],
                h: times[k + 1] - times[k],
                y0: values[k],
                y1: values[k + 1],
                m0: m[k],
                m1: m[k + 1],
            })
            .collect()
    }

    /// Interpolates, is C^2 at the interior knots and has S'' = 0 at the ends.
    #[test]
    fn natural_spline_interpolates_and_is_c2() {
        let times = [0.0, 1.0, 2.5, 3.0, 5.0];
        let values = [1.0, -2.0, 0.5, 4.0, 3.0];
        let p = pieces(&times, &values);
        for k in 0..p.len() {
            let (y0, _, _) = p[k].eval(times[k]);
            let (y1, _, _) = p[k].eval(times[k + 1]);
            assert!((y0 - values[k]).abs() < 1e-14 && (y1 - values[k + 1]).abs() < 1e-13);
        }
        for k in 1..p.len() {
            let (_, r0, a0) = p[k - 1].eval(times[k]);
            let (_, r1, a1) = p[k].eval(times[k]);
            assert!((r0 - r1).abs() < 1e-13, "S' at knot {k}");
            assert!((a0 - a1).abs() < 1e-13, "S'' at knot {k}");
        }
        assert_eq!(p[0].eval(0.0).2, 0.0);
        assert!(p[3].eval(5.0).2.abs() < 1e-15);
    }

    /// A cubic S(t) = t^3 is not natural, but a line is reproduced exactly in its rate: the spline
    /// through points of a straight line is that line.
    #[test]
    fn a_line_stays_a_line() {
        let times = [0.0, 0.5, 2.0, 4.0];
        let values: Vec<f64> = times.iter().map(|t| 3.0 * t - 1.0).collect();
        for p in pieces(&times, &values) {
            for b in [0.1, 0.5, 0.9] {
                let (v, r, a) = p.eval(p.t0 + b * p.h);
                assert!((v - (3.0 * (p.t0 + b * p.h) - 1.0)).abs() < 1e-14);
                assert!((r - 3.0).abs() < 1e-13 && a.abs() < 1e-13);
            }
        }
    }

    #[test]
    fn stationary_and_inflection_times_are_roots() {
        let times = [0.0, 15.0, 30.0, 40.0];
        let values = [0.0, 0.0, std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2];
        for p in pieces(&times, &values) {
            for t in p.stationary_times() {
                assert!(p.eval(t).1.abs() < 1e-12, "S'({t})");
            }
            if let Some(t) = p.inflection_time() {
                assert!(p.eval(t).2.abs() < 1e-14, "S''({t})");
            }
        }
        // The first piece dips below 0 before it rises: one stationary point inside.
        assert_eq!(pieces(&times, &values)[0].stationary_times().len(), 1);
    }
}
