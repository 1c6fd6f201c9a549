//! `atan2`, `exp2` and `ln` in f32 without a libm call or a branch, so
//! the kernels that use them vectorise.
//!
//! `atan2` and `ln` are the polynomials and range reductions of Cephes'
//! `atanf` and `logf` (Moshier), accurate to about 2 ulp; `exp2` a
//! cheaper degree-5 polynomial, to about 5 ulp, which stands for
//! libfreenect2's `expf` (its argument scaled by log₂e). The decoder's
//! results differ from libfreenect2's (glibc's functions) in the last bits
//! of a phase or a filter weight, far below the 1 mm the tests allow; a
//! pixel flips only when an unwrapping or threshold decision sits on a tie
//! to within that. NaN in gives NaN out, as libfreenect2's filter relies
//! on.

use std::f32::consts::{FRAC_PI_2, FRAC_PI_4, PI};

/// `a` if `c`, else `b`: a select the compiler turns into a blend.
///
/// `select_unpredictable`, not `if`: an `if` is a branch until LLVM folds
/// it, and before that it may sink the computation of `a` (loads
/// included) into the taken side. The loop vectoriser then needs masked
/// loads, which AVX has and SSE4.1 lacks: the SSE4.1 build stayed scalar.
/// Callers combine conditions with `&` and `|` for the same reason (`&&`
/// and `||` branch, and make the loads after them conditional).
#[inline(always)]
pub fn pick(c: bool, a: f32, b: f32) -> f32 {
    std::hint::select_unpredictable(c, a, b)
}

/// `std::min(a, b)` of C++: `b < a ? b : a` (which NaN survives, unlike
/// `f32::min`).
#[inline(always)]
pub fn cmin(a: f32, b: f32) -> f32 {
    pick(b < a, b, a)
}

/// `std::max(a, b)` of C++: `a < b ? b : a`.
#[inline(always)]
pub fn cmax(a: f32, b: f32) -> f32 {
    pick(a < b, b, a)
}

/// atan2(y, x) in (−π, π], signed zeros as glibc: atan2(±0, −0) = ±π.
#[inline(always)]
pub fn atan2(y: f32, x: f32) -> f32 {
    let (ax, ay) = (x.abs(), y.abs());
    let y_steeper = ay > ax;
    let big = pick(y_steeper, ay, ax);
    let small = pick(y_steeper, ax, ay);
    // Past tan(π/8), reduce by π/4: atan t = π/4 + atan((t − 1)/(t + 1)),
    // t = small/big; (t − 1)/(t + 1) = (small − big)/(small + big), one
    // division either way.
    let far = small > 0.414_213_57 * big;
    let numerator = pick(far, small - big, small);
    let denominator = pick(far, small + big, big);
    // 0/0 (both zero) is NaN: the angle of the origin is 0.
    let u = pick(big == 0.0, 0.0, numerator / denominator);
    let z = u * u;
    let p =
        (((8.053_744_5e-2 * z - 1.387_768_6e-1) * z + 1.997_771_1e-1) * z - 3.333_295e-1) * z * u
            + u;
    let mut a = pick(far, FRAC_PI_4 + p, p);
    a = pick(y_steeper, FRAC_PI_2 - a, a);
    a = pick(x.is_sign_negative(), PI - a, a);
    pick(y.is_sign_negative(), -a, a)
}

/// 2^x for x in [−126, 127], to about 5 ulp (a degree-5 polynomial after
/// the reduction to [−½, ½]): for the bilateral filter's weights, where a
/// relative error of 1e-6 moves a filtered phase by far less than the
/// depth tolerance, and the unwrapping's confidence bound. NaN in gives
/// NaN out.
#[inline(always)]
pub fn exp2(x: f32) -> f32 {
    // n = round(x) by the 1.5·2²³ trick; f = x − n in [−½, ½], exact.
    const SHIFT: f32 = 12_582_912.0;
    let shifted = x + SHIFT;
    let n = shifted - SHIFT;
    let f = x - n;
    // 2^f interpolated at the Chebyshev nodes of [−½, ½] (relative error
    // 1.0e-7 before rounding), the constant term rounded to 1 so that
    // 2^0 = 1.
    let p = ((((1.339_086_3e-3 * f + 9.676_032e-3) * f + 5.550_357e-2) * f + 2.402_210_7e-1) * f
        + 6.931_472e-1)
        * f
        + 1.0;
    let n_bits = shifted.to_bits().wrapping_sub(SHIFT.to_bits());
    p * f32::from_bits(n_bits.wrapping_add(127) << 23)
}

/// Natural log for finite x > 0 (other inputs give garbage the caller
/// discards).
#[inline(always)]
pub fn ln(x: f32) -> f32 {
    let bits = x.to_bits();
    let e = ((bits >> 23) & 0xff) as i32 - 126;
    // Mantissa in [0.5, 1), moved to [√½, √2) with the exponent adjusted.
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f00_0000);
    let low = m < std::f32::consts::FRAC_1_SQRT_2;
    let e = (e - i32::from(low)) as f32;
    let m = pick(low, m + m - 1.0, m - 1.0);
    let z = m * m;
    let mut y = ((((((((7.037_683_6e-2 * m - 1.151_461e-1) * m + 1.167_699_9e-1) * m
        - 1.242_014_1e-1)
        * m
        + 1.424_932_3e-1)
        * m
        - 1.666_805_8e-1)
        * m
        + 2.000_071_4e-1)
        * m
        - 2.499_999_4e-1)
        * m
        + 3.333_333e-1)
        * m
        * z;
    y += -2.121_944_4e-4 * e;
    y += -0.5 * z;
    m + y + 0.693_359_4 * e
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ulps(a: f32, b: f32) -> u32 {
        (a.to_bits() as i32)
            .wrapping_sub(b.to_bits() as i32)
            .unsigned_abs()
    }

    #[test]
    fn atan2_is_within_3_ulp_of_libm_around_the_circle() {
        let mut worst = 0;
        for i in 0..20_000 {
            let angle = i as f32 * 0.000_314_159_27 - PI;
            for r in [1e-3f32, 1.0, 7.5, 3000.0] {
                let (y, x) = (r * angle.sin(), r * angle.cos());
                worst = worst.max(ulps(atan2(y, x), y.atan2(x)));
            }
        }
        assert!(worst <= 3, "worst {worst} ulp");
        for (y, x) in [
            (0.0f32, 0.0f32),
            (-0.0, 0.0),
            (0.0, -0.0),
            (-0.0, -0.0),
            (0.0, -1.0),
        ] {
            assert_eq!(
                atan2(y, x).to_bits(),
                y.atan2(x).to_bits(),
                "atan2({y}, {x})"
            );
        }
    }

    #[test]
    fn exp2_is_within_5_ulp_of_libm_where_the_decoder_uses_it_and_nan_stays_nan() {
        let mut worst = 0;
        for i in 0..200_000 {
            let x = -11.0 + i as f32 * 0.000_055;
            worst = worst.max(ulps(exp2(x), x.exp2()));
        }
        // The unwrapping's range: 2^(−1.6) to 2^(−0.7).
        for i in 0..10_000 {
            let x = -2.0 + i as f32 * 0.000_2;
            worst = worst.max(ulps(exp2(x), x.exp2()));
        }
        assert!(worst <= 5, "worst {worst} ulp");
        assert_eq!(exp2(0.0), 1.0);
        assert!(exp2(f32::NAN).is_nan());
    }

    #[test]
    fn ln_is_within_2_ulp_of_libm() {
        let mut worst = 0;
        for i in 0..100_000 {
            let v = 0.5 + i as f32 * 0.37;
            worst = worst.max(ulps(ln(v), v.ln()));
        }
        assert!(worst <= 2, "worst {worst} ulp");
    }
}
