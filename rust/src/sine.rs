//! sin(x) written once for one value (`f64`) and for W values side by side ([`Lanes<W>`]): the
//! disturbance a sin(w i t) needs one sine per agent per distinct stage time, and libm's, called lane
//! by lane, was a tenth of a fused pass. Being plain [`Real`] arithmetic, it gives the same bits on
//! every CPU path and as `f64` code, which a libm call per lane would too, but eight at a time.
//!
//! Method (fdlibm's, without its table-driven large-argument reduction):
//!
//! ```text
//! n = rint(x 2/pi),   r = x - n pi/2  with pi/2 = P1 + P2 + P3 + P4,
//! P1..P3 of 27 significant bits each, so n Pk is exact for |n| < 2^26 and x - n P1 is exact;
//! sin x = (+-) sin r  or  (+-) cos r  by n mod 4,  |r| <= pi/4,
//! sin r = r + r^3 (S1 + r^2 (S2 + ... + r^2 S6)),
//! cos r = w + ((1 - w) - r^2/2 + r^4 (C1 + ... + r^2 C6)),  w = 1 - r^2/2.
//! ```
//!
//! The kernels are fdlibm's minimax polynomials (error below one ulp of the result on |r| <= pi/4);
//! the reduction's rounding is at most a few 1e-16 in absolute terms for |x| up to 2^26 pi/2 (about
//! 1.05e8); the test checks 2e5 arguments from 1e-3 to 1e8 and near multiples of pi/2, each within
//! one ulp of libm's. Beyond that limit (and for infinities and NaN) a lane
//! falls back to libm's `sin`.
//!
//! [`Lanes<W>`]: crate::lanes::Lanes

use crate::lanes::Real;

/// |x| above which a lane falls back to libm: 2^26 pi/2 (below it |n| < 2^26).
const REDUCTION_LIMIT: f64 = 1.05e8;
/// |x| at and below which sin x rounds to x: 2^-27.
const TINY: f64 = 7.450_580_596_923_828e-9;
/// 1.5 2^52: adding and subtracting it rounds a |y| < 2^51 to the nearest integer (ties to even).
const ROUNDING: f64 = 6_755_399_441_055_744.0;
/// pi/2 in four parts, the first three of 27 significant bits.
const P1: f64 = 1.570_796_325_802_803;
const P2: f64 = 9.920_935_739_593_517e-10;
const P3: f64 = 5.721_188_709_663_575e-18;
const P4: f64 = 1.644_625_693_632_425_8e-26;
/// fdlibm's __kernel_sin coefficients (the same doubles, written in their shortest form).
const S: [f64; 6] = [
    -0.16666666666666632,
    0.00833333333332249,
    -0.0001984126982985795,
    2.7557313707070068e-06,
    -2.5050760253406863e-08,
    1.58969099521155e-10,
];
/// fdlibm's __kernel_cos coefficients.
const C: [f64; 6] = [
    0.0416666666666666,
    -0.001388888888887411,
    2.480158728947673e-05,
    -2.7557314351390663e-07,
    2.087572321298175e-09,
    -1.1359647557788195e-11,
];

/// The integer nearest y (ties to even), for |y| < 2^51.
#[inline(always)]
fn rint<R: Real>(y: R) -> R {
    (y + R::splat(ROUNDING)) - R::splat(ROUNDING)
}

/// c0 + z (c1 + z (c2 + ...)), Horner's scheme from the last coefficient.
#[inline(always)]
fn horner<R: Real>(z: R, c: &[f64]) -> R {
    let mut p = R::splat(c[c.len() - 1]);
    for k in (0..c.len() - 1).rev() {
        p = R::splat(c[k]) + z * p;
    }
    p
}

/// sin x, lane by lane (see the module documentation for the method and its accuracy).
#[inline(always)]
pub fn sin<R: Real>(x: R) -> R {
    let n = rint(x * R::splat(std::f64::consts::FRAC_2_PI));
    let r = (((x - n * R::splat(P1)) - n * R::splat(P2)) - n * R::splat(P3)) - n * R::splat(P4);
    let z = r * r;
    let sin_r = r + z * r * horner(z, &S);
    let half_z = z * R::splat(0.5);
    let w = R::one() - half_z;
    let cos_r = w + (((R::one() - w) - half_z) + z * z * horner(z, &C));
    // n mod 4 as n4 in {-2, -1, 0, 1, 2}: odd n (n4^2 = 1) takes the cosine, n4 in {-2, -1, 2} the minus.
    let n4 = n - R::splat(4.0) * rint(n * R::splat(0.25));
    let v = (n4 * n4 - R::one()).select_nonzero(sin_r, cos_r);
    let reduced = (n4 * (n4 - R::one())).select_nonzero(-v, v);
    // sin x = x to the last bit for |x| <= 2^-27 (and the sign of a zero kept, which r + z r p loses).
    let reduced = (x * x - R::splat(TINY * TINY)).select_not_positive_or(reduced, x);
    // !(x^2 <= limit^2): too large for the reduction, infinite or NaN.
    let beyond = x * x - R::splat(REDUCTION_LIMIT * REDUCTION_LIMIT);
    if beyond.any_not_at_most_zero() {
        beyond.select_not_positive_or(x.map_lanes(f64::sin), reduced)
    } else {
        reduced
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lanes::Lanes;

    /// Arguments spread over every range the reduction sees: near 0, near multiples of pi/2 (where the
    /// result is small and cancellation is worst), and up to the limit.
    fn arguments() -> Vec<f64> {
        let mut xs = vec![0.0, -0.0, 1e-300, 1e-8, -1e-8, 0.5, 1.0, 3.0, 1e3, 1e6, 1e8, REDUCTION_LIMIT];
        let mut seed = 0x2545_f491_4f6c_dd1d_u64;
        for _ in 0..200_000 {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            let u = (seed >> 11) as f64 / (1u64 << 53) as f64;
            let magnitude = 10f64.powf(-3.0 + 11.0 * u); // 1e-3 .. 1e8
            xs.push(if seed & 1 == 0 { magnitude } else { -magnitude });
        }
        for k in 1..2000 {
            let near = k as f64 * std::f64::consts::FRAC_PI_2;
            xs.extend([near, near * (1.0 + f64::EPSILON), -near, near * 1e4]);
        }
        xs.retain(|x| x.abs() <= REDUCTION_LIMIT);
        xs
    }

    #[test]
    fn agrees_with_libm_to_an_ulp() {
        let mut worst = 0.0f64;
        let mut off_by_more_than_an_ulp = 0usize;
        let xs = arguments();
        for &x in &xs {
            let (ours, libm) = (sin(x), x.sin());
            worst = worst.max((ours - libm).abs());
            if (ours - libm).abs() > f64::EPSILON * libm.abs().max(f64::MIN_POSITIVE) {
                off_by_more_than_an_ulp += 1;
            }
        }
        assert!(worst <= 2.0e-16, "largest |sin - libm sin| = {worst:e}");
        assert_eq!(off_by_more_than_an_ulp, 0, "values more than an ulp from libm's, of {}", xs.len());
    }

    #[test]
    fn is_odd_and_exact_where_sine_is_simple() {
        for x in arguments().into_iter().take(20_000) {
            assert_eq!(sin(-x).to_bits(), (-sin(x)).to_bits(), "sin(-x) = -sin(x) at {x:e}");
        }
        assert_eq!(sin(0.0).to_bits(), 0.0f64.to_bits());
        assert_eq!(sin(-0.0).to_bits(), (-0.0f64).to_bits());
        assert_eq!(sin(1e-300), 1e-300);
        assert_eq!(sin(std::f64::consts::FRAC_PI_2), 1.0);
    }

    #[test]
    fn falls_back_to_libm_beyond_the_reduction() {
        for x in [2e8, -3.5e12, 1e300] {
            assert_eq!(sin(x).to_bits(), x.sin().to_bits());
        }
        assert!(sin(f64::INFINITY).is_nan() && sin(f64::NAN).is_nan() && sin(f64::NEG_INFINITY).is_nan());
    }

    #[test]
    fn lanes_give_the_bits_of_one_value_at_a_time() {
        let xs = arguments();
        let mut mixed = xs.clone();
        mixed.extend([f64::NAN, f64::INFINITY, 3e9, -1e200]);
        for chunk in mixed.chunks_exact(8) {
            let lanes = sin(Lanes::<8>::from_fn(|l| chunk[l]));
            for (l, &x) in chunk.iter().enumerate() {
                assert_eq!(lanes.lane(l).to_bits(), sin(x).to_bits(), "lane {l} at {x:e}");
            }
        }
    }
}
