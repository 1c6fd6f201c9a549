//! The accurate integer 8×8 inverse DCT of the IJG's libjpeg (the
//! Loeffler–Ligtenberg–Moschytz factorisation, 13-bit constants, 2 extra
//! bits between the passes), which TurboJPEG uses by default: the same
//! samples for the same coefficients.
//!
//! Both passes run eight 1-D transforms side by side on `[i32; 8]` lanes
//! (one vector register with AVX2, chosen at run time): columns first,
//! then, after a transpose, rows, and a transpose back (each transpose a
//! dozen shuffles).

type Lanes = [i32; 8];

const CONST_BITS: u32 = 13;
const PASS1_BITS: u32 = 2;

// FIX(x) = round(x · 2¹³), as libjpeg's jidctint.c.
const FIX_0_298631336: i32 = 2446;
const FIX_0_390180644: i32 = 3196;
const FIX_0_541196100: i32 = 4433;
const FIX_0_765366865: i32 = 6270;
const FIX_0_899976223: i32 = 7373;
const FIX_1_175875602: i32 = 9633;
const FIX_1_501321110: i32 = 12299;
const FIX_1_847759065: i32 = 15137;
const FIX_1_961570560: i32 = 16069;
const FIX_2_053119869: i32 = 16819;
const FIX_2_562915447: i32 = 20995;
const FIX_3_072711026: i32 = 25172;

/// Eight 1-D IDCTs side by side: lane `l` transforms `x[0][l] … x[7][l]`
/// into `y[0][l] … y[7][l]`, scaled by 2¹³. Wrapping arithmetic: corrupt
/// input must not panic; real coefficients stay far inside i32 (libjpeg's
/// SIMD code even assumes 16-bit inputs). The loop over lanes is what the
/// compiler vectorises.
#[inline(always)]
fn idct_1d(x: &[Lanes; 8], y: &mut [Lanes; 8]) {
    for l in 0..8 {
        // Even part.
        let z1 = x[2][l].wrapping_add(x[6][l]).wrapping_mul(FIX_0_541196100);
        let tmp2 = z1.wrapping_add(x[6][l].wrapping_mul(-FIX_1_847759065));
        let tmp3 = z1.wrapping_add(x[2][l].wrapping_mul(FIX_0_765366865));
        let tmp0 = x[0][l].wrapping_add(x[4][l]).wrapping_shl(CONST_BITS);
        let tmp1 = x[0][l].wrapping_sub(x[4][l]).wrapping_shl(CONST_BITS);
        let tmp10 = tmp0.wrapping_add(tmp3);
        let tmp13 = tmp0.wrapping_sub(tmp3);
        let tmp11 = tmp1.wrapping_add(tmp2);
        let tmp12 = tmp1.wrapping_sub(tmp2);
        // Odd part.
        let (t0, t1, t2, t3) = (x[7][l], x[5][l], x[3][l], x[1][l]);
        let z1 = t0.wrapping_add(t3);
        let z2 = t1.wrapping_add(t2);
        let z3 = t0.wrapping_add(t2);
        let z4 = t1.wrapping_add(t3);
        let z5 = z3.wrapping_add(z4).wrapping_mul(FIX_1_175875602);
        let t0 = t0.wrapping_mul(FIX_0_298631336);
        let t1 = t1.wrapping_mul(FIX_2_053119869);
        let t2 = t2.wrapping_mul(FIX_3_072711026);
        let t3 = t3.wrapping_mul(FIX_1_501321110);
        let z1 = z1.wrapping_mul(-FIX_0_899976223);
        let z2 = z2.wrapping_mul(-FIX_2_562915447);
        let z3 = z3.wrapping_mul(-FIX_1_961570560).wrapping_add(z5);
        let z4 = z4.wrapping_mul(-FIX_0_390180644).wrapping_add(z5);
        let t0 = t0.wrapping_add(z1.wrapping_add(z3));
        let t1 = t1.wrapping_add(z2.wrapping_add(z4));
        let t2 = t2.wrapping_add(z2.wrapping_add(z3));
        let t3 = t3.wrapping_add(z1.wrapping_add(z4));
        y[0][l] = tmp10.wrapping_add(t3);
        y[1][l] = tmp11.wrapping_add(t2);
        y[2][l] = tmp12.wrapping_add(t1);
        y[3][l] = tmp13.wrapping_add(t0);
        y[4][l] = tmp13.wrapping_sub(t0);
        y[5][l] = tmp12.wrapping_sub(t1);
        y[6][l] = tmp11.wrapping_sub(t2);
        y[7][l] = tmp10.wrapping_sub(t3);
    }
}

/// Rounding right shift (libjpeg's DESCALE).
#[inline(always)]
fn descale(v: i32, n: u32) -> i32 {
    v.wrapping_add(1 << (n - 1)) >> n
}

/// A sample from the second pass's output: descaled, centred, clamped to
/// 0..=255 (as TurboJPEG's saturating packs do).
#[inline(always)]
fn sample(v: i32) -> u8 {
    descale(v, CONST_BITS + PASS1_BITS + 3)
        .wrapping_add(128)
        .clamp(0, 255) as u8
}

/// `m` transposed, in three rounds of two-vector shuffles (32-bit
/// interleaves, 64-bit interleaves, 128-bit halves) that the compiler
/// turns into AVX2 unpack and permute instructions.
#[inline(always)]
fn transpose(m: &[Lanes; 8]) -> [Lanes; 8] {
    let lo32 = |a: Lanes, b: Lanes| [a[0], b[0], a[1], b[1], a[4], b[4], a[5], b[5]];
    let hi32 = |a: Lanes, b: Lanes| [a[2], b[2], a[3], b[3], a[6], b[6], a[7], b[7]];
    let lo64 = |a: Lanes, b: Lanes| [a[0], a[1], b[0], b[1], a[4], a[5], b[4], b[5]];
    let hi64 = |a: Lanes, b: Lanes| [a[2], a[3], b[2], b[3], a[6], a[7], b[6], b[7]];
    let lo128 = |a: Lanes, b: Lanes| [a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]];
    let hi128 = |a: Lanes, b: Lanes| [a[4], a[5], a[6], a[7], b[4], b[5], b[6], b[7]];
    let t = [
        lo32(m[0], m[1]),
        hi32(m[0], m[1]),
        lo32(m[2], m[3]),
        hi32(m[2], m[3]),
        lo32(m[4], m[5]),
        hi32(m[4], m[5]),
        lo32(m[6], m[7]),
        hi32(m[6], m[7]),
    ];
    // u[k]: columns k and k + 4 of rows 0–3 (u[0..4]) or 4–7 (u[4..8]).
    let u = [
        lo64(t[0], t[2]),
        hi64(t[0], t[2]),
        lo64(t[1], t[3]),
        hi64(t[1], t[3]),
        lo64(t[4], t[6]),
        hi64(t[4], t[6]),
        lo64(t[5], t[7]),
        hi64(t[5], t[7]),
    ];
    [
        lo128(u[0], u[4]),
        lo128(u[1], u[5]),
        lo128(u[2], u[6]),
        lo128(u[3], u[7]),
        hi128(u[0], u[4]),
        hi128(u[1], u[5]),
        hi128(u[2], u[6]),
        hi128(u[3], u[7]),
    ]
}

/// The 8×8 samples of dequantised coefficients `coef` (natural order),
/// written at `out`, rows `stride` apart.
#[multiversion::multiversion(targets("x86_64+avx2", "x86_64+sse4.1"))]
pub(super) fn idct_block(coef: &[i32; 64], out: &mut [u8], stride: usize) {
    let mut rows = [[0i32; 8]; 8];
    for (r, row) in rows.iter_mut().enumerate() {
        row.copy_from_slice(&coef[8 * r..8 * r + 8]);
    }
    // Columns (lanes: columns), then rows (lanes: rows).
    let mut pass1 = [[0i32; 8]; 8];
    idct_1d(&rows, &mut pass1);
    for row in &mut pass1 {
        for v in row.iter_mut() {
            *v = descale(*v, CONST_BITS - PASS1_BITS);
        }
    }
    let work = transpose(&pass1);
    let mut pass2 = [[0i32; 8]; 8];
    idct_1d(&work, &mut pass2);
    // pass2[c][r] is the sample at row r, column c.
    for (r, row) in transpose(&pass2).iter().enumerate() {
        let line = &mut out[r * stride..r * stride + 8];
        for (o, &v) in line.iter_mut().zip(row) {
            *o = sample(v);
        }
    }
}

/// The samples of a block with only a DC coefficient (all equal): what
/// [`idct_block`] gives for it, cheaply.
pub(super) fn idct_dc(dc: i32, out: &mut [u8], stride: usize) {
    let v = (descale(dc.wrapping_shl(PASS1_BITS), PASS1_BITS + 3))
        .wrapping_add(128)
        .clamp(0, 255) as u8;
    for r in 0..8 {
        out[r * stride..r * stride + 8].fill(v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The 1-D IDCT in floating point, the definition the integer one
    /// approximates.
    fn reference(coef: &[i32; 64]) -> [f64; 64] {
        let c = |u: usize| {
            if u == 0 {
                std::f64::consts::FRAC_1_SQRT_2
            } else {
                1.0
            }
        };
        std::array::from_fn(|i| {
            let (y, x) = (i / 8, i % 8);
            let mut s = 0.0;
            for v in 0..8 {
                for u in 0..8 {
                    s += c(u)
                        * c(v)
                        * f64::from(coef[8 * v + u])
                        * (((2 * x + 1) * u) as f64 * std::f64::consts::PI / 16.0).cos()
                        * (((2 * y + 1) * v) as f64 * std::f64::consts::PI / 16.0).cos();
                }
            }
            s / 4.0 + 128.0
        })
    }

    #[test]
    fn the_integer_idct_is_within_one_of_the_exact_transform_and_dc_blocks_agree() {
        let mut state = 12345u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as i32
        };
        for _ in 0..200 {
            let mut coef = [0i32; 64];
            for (k, c) in coef.iter_mut().enumerate() {
                // Larger low frequencies, as in photographs.
                let range = 400 / (1 + (k % 8 + k / 8) as i32);
                *c = next() % (2 * range + 1) - range;
            }
            coef[0] = next() % 1000 - 500;
            let mut out = [0u8; 64];
            idct_block(&coef, &mut out, 8);
            let exact = reference(&coef);
            for (i, (&o, &e)) in out.iter().zip(&exact).enumerate() {
                let e = e.clamp(0.0, 255.0);
                assert!((f64::from(o) - e).abs() <= 1.0, "sample {i}: {o} vs {e}");
            }
            let mut dc_only = [0i32; 64];
            dc_only[0] = coef[0];
            let (mut a, mut b) = ([0u8; 64], [0u8; 64]);
            idct_block(&dc_only, &mut a, 8);
            idct_dc(coef[0], &mut b, 8);
            assert_eq!(a, b, "dc {}", coef[0]);
        }
    }
}
