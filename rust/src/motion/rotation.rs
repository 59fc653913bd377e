//! R = `exp([r]x)` of a rotation vector r (axis times angle, radians) and its exact first and second
//! time derivatives along r(t), from r, r' and r''.
//!
//! With K = `[r]x` (so K v = r x v), u = r.r and theta = sqrt(u) (Rodrigues):
//!
//! ```text
//! R   = I + a K + b K^2,        a(u) = sin(theta)/theta,  b(u) = (1 - cos(theta))/u,
//! R'  = a' K + a K' + b' K^2 + b (K' K + K K'),
//! R'' = a'' K + 2 a' K' + a K'' + b'' K^2 + 2 b' (K' K + K K') + b (K'' K + 2 K' K' + K K''),
//! ```
//!
//! K' = [r']x, K'' = [r'']x, and the time derivatives of a and b go through u' = 2 r.r' and
//! u'' = 2 (r'.r' + r.r''): a' = a_u u', a'' = a_uu u'^2 + a_u u'' (the same for b). In u,
//!
//! ```text
//! a_u = (cos(theta) - a)/(2u),   a_uu = -(a + 6 a_u)/(4u),
//! b_u = (a/2 - b)/u,             b_uu = (a_u/2 - 2 b_u)/u,
//! ```
//!
//! which cancel at small u (the rounding error of a_uu and b_uu, relative, grows like 1/u^2); below u = 4
//! (angles below 2 rad) the Taylor series a = sum_j (-u)^j/(2j+1)!, b = sum_j (-u)^j/(2j+2)! and their
//! term-by-term u-derivatives are used instead (16 terms: for u < 4 the first left out is below 1e-25
//! of each sum). The six are then accurate to rounding (about 1e-15) at every angle, 0 included
//! (R = I, R' = K', R'' = K'' + K'^2 at r = 0).
//!
//! Theory: docs/motion.md, section 2 (rotation vectors).

use nalgebra::{Matrix3, Vector3};

/// Terms of the series below `SERIES_BELOW`.
const TERMS: usize = 16;
/// u below which the series are used.
const SERIES_BELOW: f64 = 4.0;

/// `[v]x`: the matrix of v x (.).
#[inline]
pub fn cross_matrix(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// (f, f_u, f_uu) at u of f(u) = sum_j (-u)^j / (2j + offset)!, offset 1 for a and 2 for b.
fn series(u: f64, offset: usize) -> (f64, f64, f64) {
    // c_j = (-1)^j / (2j + offset)!
    let mut c = [0.0; TERMS];
    let mut factorial = 1.0;
    for n in 1..=offset {
        factorial *= n as f64;
    }
    for (j, c_j) in c.iter_mut().enumerate() {
        if j > 0 {
            factorial *= ((2 * j + offset - 1) * (2 * j + offset)) as f64;
        }
        *c_j = if j % 2 == 0 { 1.0 } else { -1.0 } / factorial;
    }
    // Horner for f, f_u = sum j c_j u^(j-1), f_uu = sum j (j-1) c_j u^(j-2).
    let (mut f, mut f_u, mut f_uu) = (0.0, 0.0, 0.0);
    for j in (0..TERMS).rev() {
        f = f * u + c[j];
        if j >= 1 {
            f_u = f_u * u + j as f64 * c[j];
        }
        if j >= 2 {
            f_uu = f_uu * u + (j * (j - 1)) as f64 * c[j];
        }
    }
    (f, f_u, f_uu)
}

/// (a, a_u, a_uu, b, b_u, b_uu) at u = r.r >= 0 (module doc).
pub fn coefficients(u: f64) -> [f64; 6] {
    if u < SERIES_BELOW {
        series_coefficients(u)
    } else {
        closed_coefficients(u)
    }
}

fn series_coefficients(u: f64) -> [f64; 6] {
    let (a, a_u, a_uu) = series(u, 1);
    let (b, b_u, b_uu) = series(u, 2);
    [a, a_u, a_uu, b, b_u, b_uu]
}

fn closed_coefficients(u: f64) -> [f64; 6] {
    let theta = u.sqrt();
    let (sin, cos) = theta.sin_cos();
    let a = sin / theta;
    let b = (1.0 - cos) / u;
    let a_u = (cos - a) / (2.0 * u);
    let a_uu = -(a + 6.0 * a_u) / (4.0 * u);
    let b_u = (0.5 * a - b) / u;
    let b_uu = (0.5 * a_u - 2.0 * b_u) / u;
    [a, a_u, a_uu, b, b_u, b_uu]
}

/// [R, R', R''] for the rotation vector r with time derivatives r', r'' (module doc).
pub fn exp_with_derivatives(r: &Vector3<f64>, dr: &Vector3<f64>, ddr: &Vector3<f64>) -> [Matrix3<f64>; 3] {
    let u = r.dot(r);
    let du = 2.0 * r.dot(dr);
    let ddu = 2.0 * (dr.dot(dr) + r.dot(ddr));
    let [a, a_u, a_uu, b, b_u, b_uu] = coefficients(u);
    let (da, dda) = (a_u * du, a_uu * du * du + a_u * ddu);
    let (db, ddb) = (b_u * du, b_uu * du * du + b_u * ddu);
    let (k, dk, ddk) = (cross_matrix(r), cross_matrix(dr), cross_matrix(ddr));
    let k2 = k * k;
    let k2_rate = dk * k + k * dk;
    let k2_accel = ddk * k + 2.0 * dk * dk + k * ddk;
    let rotation = Matrix3::identity() + k * a + k2 * b;
    let rate = k * da + dk * a + k2 * db + k2_rate * b;
    let accel = k * dda + dk * (2.0 * da) + ddk * a + k2 * ddb + k2_rate * (2.0 * db) + k2_accel * b;
    [rotation, rate, accel]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rodrigues' closed form, for comparison away from 0.
    fn rodrigues(r: &Vector3<f64>) -> Matrix3<f64> {
        let theta = r.norm();
        let k = cross_matrix(&(r / theta));
        Matrix3::identity() + k * theta.sin() + k * k * (1.0 - theta.cos())
    }

    #[test]
    fn series_and_closed_forms_agree_where_they_meet() {
        // From u = 4 on, up to 9, both are accurate (the series still converges fast, the closed
        // forms cancel little): they agree to rounding.
        for u in [4.0, 6.0, 9.0] {
            for (x, y) in series_coefficients(u).iter().zip(closed_coefficients(u)) {
                assert!((x - y).abs() <= 1e-14 * y.abs(), "{x} vs {y} at u = {u}");
            }
        }
        // The values at 0: a = 1, a_u = -1/6, a_uu = 1/60, b = 1/2, b_u = -1/24, b_uu = 1/360.
        let zero = coefficients(0.0);
        for (x, y) in zero.iter().zip([1.0, -1.0 / 6.0, 1.0 / 60.0, 0.5, -1.0 / 24.0, 1.0 / 360.0]) {
            assert!((x - y).abs() <= 1e-16, "{x} vs {y}");
        }
    }

    #[test]
    fn rotation_is_rodrigues_and_orthogonal() {
        for r in [Vector3::new(0.3, -0.2, 0.9), Vector3::new(2.0, 1.0, -1.5), Vector3::new(1e-9, 0.0, 2e-9)] {
            let [rot, _, _] = exp_with_derivatives(&r, &Vector3::zeros(), &Vector3::zeros());
            assert!((rot * rot.transpose() - Matrix3::identity()).abs().max() < 1e-15);
            assert!((rot.determinant() - 1.0).abs() < 1e-15);
            assert!((rot - rodrigues(&r)).abs().max() < 1e-15);
            assert!((rot * r - r).norm() < 1e-15 * r.norm().max(1.0), "the axis is fixed");
        }
    }

    /// R' and R'' are the time derivatives along r(t) = r0 + r1 t + r2 t^2 (central differences), at
    /// angles on both sides of the series' switch and at 0.
    #[test]
    fn rates_are_time_derivatives() {
        let path = |t: f64, r0: Vector3<f64>| {
            let (r1, r2) = (Vector3::new(0.4, -0.7, 0.2), Vector3::new(-0.3, 0.1, 0.5));
            exp_with_derivatives(&(r0 + r1 * t + r2 * t * t), &(r1 + r2 * (2.0 * t)), &(r2 * 2.0))
        };
        let h = 1e-5;
        for r0 in [Vector3::zeros(), Vector3::new(0.5, 0.4, -0.6), Vector3::new(1.0, 2.0, -2.0)] {
            let ([_, rate, accel], [plus, plus_rate, _], [minus, minus_rate, _]) =
                (path(0.0, r0), path(h, r0), path(-h, r0));
            assert!(((plus - minus) / (2.0 * h) - rate).abs().max() < 1e-9, "R' at {r0:?}");
            assert!(((plus_rate - minus_rate) / (2.0 * h) - accel).abs().max() < 1e-9, "R'' at {r0:?}");
        }
        // At r = 0: R' = K', R'' = K'' + K'^2.
        let (dr, ddr) = (Vector3::new(0.4, -0.7, 0.2), Vector3::new(-0.6, 0.2, 1.0));
        let [_, rate, accel] = exp_with_derivatives(&Vector3::zeros(), &dr, &ddr);
        assert_eq!(rate, cross_matrix(&dr));
        assert!((accel - (cross_matrix(&ddr) + cross_matrix(&dr) * cross_matrix(&dr))).abs().max() < 1e-16);
    }
}
