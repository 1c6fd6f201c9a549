//! The accurate integer 8×8 inverse DCT of the IJG's libjpeg (the
//! Loeffler–Ligtenberg–Moschytz factorisation, 13-bit constants, 2 extra
//! bits between the passes), which TurboJPEG uses by default: the same
//! samples for the same coefficients.
//!
//! Both passes run eight 1-D transforms side by side on `[i32; 8]` lanes
//! (one vector register with AVX2, chosen at run time): columns first,
//! then, after a transpose, rows, and a transpose back (each transpose a
//! dozen shuffles).
//!
//! For decoding at 1/2 and 1/4 of the size, [`idct_4x4`] and [`idct_2x2`]
//! reconstruct a block from its lowest 4×4 or 2×2 coefficients only, as
//! libjpeg's scaled IDCTs do: the block's continuous reconstruction
//! (without the higher frequencies) taken at the centre of each 2×2 or 4×4
//! group of full-size samples, so a cheap low-pass of the block rather
//! than the samples TurboJPEG gives at full size.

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

// FIX(cos(k·π/8)) at 13 bits, for the 4-point IDCT.
const FIX_COS_1_8: i32 = 7568;
const FIX_COS_2_8: i32 = 5793;
const FIX_COS_3_8: i32 = 3135;

type Lanes4 = [i32; 4];

/// Four 4-point IDCTs side by side (lane `l` transforms `f[0][l] …
/// f[3][l]`), without their ½, scaled by 2¹³: the 8-point IDCT's lowest
/// four terms at the centres of sample pairs.
#[inline(always)]
fn idct_4(f: &[Lanes4; 4]) -> [Lanes4; 4] {
    let mut y = [[0i32; 4]; 4];
    for l in 0..4 {
        let e0 = f[0][l].wrapping_add(f[2][l]).wrapping_mul(FIX_COS_2_8);
        let e1 = f[0][l].wrapping_sub(f[2][l]).wrapping_mul(FIX_COS_2_8);
        let o0 = f[1][l]
            .wrapping_mul(FIX_COS_1_8)
            .wrapping_add(f[3][l].wrapping_mul(FIX_COS_3_8));
        let o1 = f[1][l]
            .wrapping_mul(FIX_COS_3_8)
            .wrapping_sub(f[3][l].wrapping_mul(FIX_COS_1_8));
        y[0][l] = e0.wrapping_add(o0);
        y[1][l] = e1.wrapping_add(o1);
        y[2][l] = e1.wrapping_sub(o1);
        y[3][l] = e0.wrapping_sub(o0);
    }
    y
}

#[inline(always)]
fn transpose4(m: &[Lanes4; 4]) -> [Lanes4; 4] {
    std::array::from_fn(|c| std::array::from_fn(|r| m[r][c]))
}

/// The 4×4 samples (1/2 scale) of dequantised coefficients `coef`
/// (natural order; only the lowest 4×4 are read), written at `out`, rows
/// `stride` apart.
#[multiversion::multiversion(targets("x86_64+avx2", "x86_64+sse4.1"))]
pub(super) fn idct_4x4(coef: &[i32; 64], out: &mut [u8], stride: usize) {
    let rows: [Lanes4; 4] = std::array::from_fn(|r| std::array::from_fn(|c| coef[8 * r + c]));
    // Columns (lanes: columns), 2 extra bits kept; then rows (lanes:
    // rows), with the two ½s and the 2¹³·2¹³·2² taken off.
    let mut pass1 = idct_4(&rows);
    for row in &mut pass1 {
        for v in row.iter_mut() {
            *v = descale(*v, CONST_BITS - PASS1_BITS);
        }
    }
    let pass2 = idct_4(&transpose4(&pass1));
    // pass2[c][r] is the sample at row r, column c.
    for (r, row) in transpose4(&pass2).iter().enumerate() {
        let line = &mut out[r * stride..r * stride + 4];
        for (o, &v) in line.iter_mut().zip(row) {
            *o = descale(v, CONST_BITS + PASS1_BITS + 2)
                .wrapping_add(128)
                .clamp(0, 255) as u8;
        }
    }
}

/// Eight 4-point IDCTs side by side (lane `l` transforms `f[0][l] …
/// f[3][l]`): [`idct_4`] on twice the lanes, which the compiler
/// vectorises (on four lanes it does not).
#[inline(always)]
fn idct_4_wide(f: &[Lanes; 4], y: &mut [Lanes; 4]) {
    for l in 0..8 {
        let e0 = f[0][l].wrapping_add(f[2][l]).wrapping_mul(FIX_COS_2_8);
        let e1 = f[0][l].wrapping_sub(f[2][l]).wrapping_mul(FIX_COS_2_8);
        let o0 = f[1][l]
            .wrapping_mul(FIX_COS_1_8)
            .wrapping_add(f[3][l].wrapping_mul(FIX_COS_3_8));
        let o1 = f[1][l]
            .wrapping_mul(FIX_COS_3_8)
            .wrapping_sub(f[3][l].wrapping_mul(FIX_COS_1_8));
        y[0][l] = e0.wrapping_add(o0);
        y[1][l] = e1.wrapping_add(o1);
        y[2][l] = e1.wrapping_sub(o1);
        y[3][l] = e0.wrapping_sub(o0);
    }
}

/// [`idct_4x4`] of two blocks at once (the two luma blocks of a 4:2:2
/// MCU, or its Cb and Cr): row `r` of the result is row `r` of `a`'s
/// samples, then of `b`'s. The columns' pass is [`idct_4_wide`]; the
/// rows' pass is each row (`a`'s four lanes, then `b`'s) times the 4-point
/// IDCT's matrix, each frequency spread across its block's lanes: the
/// butterflies' integers exactly (wrapping sums and products of the same
/// terms), with no transposes. With the transposes (shuffles the
/// compiler tangled up with the passes) it took 195 instructions a call
/// (callgrind); this takes 142, and about 0.1 ms less a frame at half
/// size.
#[multiversion::multiversion(targets("x86_64+avx2", "x86_64+sse4.1"))]
pub(super) fn idct_4x4_pair(a: &[i32; 64], b: &[i32; 64]) -> [[u8; 8]; 4] {
    let mut rows = [[0i32; 8]; 4];
    for (r, row) in rows.iter_mut().enumerate() {
        row[..4].copy_from_slice(&a[8 * r..8 * r + 4]);
        row[4..].copy_from_slice(&b[8 * r..8 * r + 4]);
    }
    let mut pass1 = [[0i32; 8]; 4];
    idct_4_wide(&rows, &mut pass1);
    // Row u of the matrix: what frequency u adds to samples 0–3 (per
    // block: lanes 0–3, 4–7).
    const C2: i32 = FIX_COS_2_8;
    const C1: i32 = FIX_COS_1_8;
    const C3: i32 = FIX_COS_3_8;
    const MATRIX: [Lanes; 4] = [
        [C2, C2, C2, C2, C2, C2, C2, C2],
        [C1, C3, -C3, -C1, C1, C3, -C3, -C1],
        [C2, -C2, -C2, C2, C2, -C2, -C2, C2],
        [C3, -C1, C1, -C3, C3, -C1, C1, -C3],
    ];
    let mut out = [[0u8; 8]; 4];
    for (line, row) in out.iter_mut().zip(&pass1) {
        let row = row.map(|v| descale(v, CONST_BITS - PASS1_BITS));
        let mut sum = [0i32; 8];
        for (u, weights) in MATRIX.iter().enumerate() {
            let spread: Lanes = std::array::from_fn(|l| row[l / 4 * 4 + u]);
            for l in 0..8 {
                sum[l] = sum[l].wrapping_add(spread[l].wrapping_mul(weights[l]));
            }
        }
        for (o, v) in line.iter_mut().zip(sum) {
            *o = descale(v, CONST_BITS + PASS1_BITS + 2)
                .wrapping_add(128)
                .clamp(0, 255) as u8;
        }
    }
    out
}

/// The 2×2 samples (1/4 scale) of dequantised coefficients `coef`
/// (natural order; only 0, 1, 8 and 9 are read), written at `out`, rows
/// `stride` apart. With cos(π/4)² = ½ the transform needs no multiplies:
/// each sample is (F₀₀ ± F₀₁ ± F₁₀ ± F₁₁) / 8.
pub(super) fn idct_2x2(coef: &[i32; 64], out: &mut [u8], stride: usize) {
    let (f00, f01, f10, f11) = (coef[0], coef[1], coef[8], coef[9]);
    let (top_sum, top_diff) = (f00.wrapping_add(f01), f00.wrapping_sub(f01));
    let (low_sum, low_diff) = (f10.wrapping_add(f11), f10.wrapping_sub(f11));
    let sample = |v: i32| descale(v, 3).wrapping_add(128).clamp(0, 255) as u8;
    out[0] = sample(top_sum.wrapping_add(low_sum));
    out[1] = sample(top_diff.wrapping_add(low_diff));
    out[stride] = sample(top_sum.wrapping_sub(low_sum));
    out[stride + 1] = sample(top_diff.wrapping_sub(low_diff));
}

/// The `n`×`n` samples of a block with only a DC coefficient, at any
/// scale (all equal, round(DC / 8) + 128 as [`idct_dc`]).
pub(super) fn idct_dc_n(dc: i32, out: &mut [u8], stride: usize, n: usize) {
    let v = (descale(dc.wrapping_shl(PASS1_BITS), PASS1_BITS + 3))
        .wrapping_add(128)
        .clamp(0, 255) as u8;
    for r in 0..n {
        out[r * stride..r * stride + n].fill(v);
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

    /// The 8-point reconstruction at fractional position (`x`, `y`) of the
    /// block, from the coefficients of rows and columns below `n` only.
    fn reconstruct_at(coef: &[i32; 64], n: usize, x: f64, y: f64) -> f64 {
        let c = |u: usize| {
            if u == 0 {
                std::f64::consts::FRAC_1_SQRT_2
            } else {
                1.0
            }
        };
        let mut s = 0.0;
        for v in 0..n {
            for u in 0..n {
                s += c(u)
                    * c(v)
                    * f64::from(coef[8 * v + u])
                    * ((2.0 * x + 1.0) * u as f64 * std::f64::consts::PI / 16.0).cos()
                    * ((2.0 * y + 1.0) * v as f64 * std::f64::consts::PI / 16.0).cos();
            }
        }
        s / 4.0 + 128.0
    }

    #[test]
    fn scaled_idcts_are_the_low_frequencies_at_the_group_centres_within_one() {
        let mut state = 99u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as i32
        };
        for _ in 0..300 {
            let mut coef = [0i32; 64];
            for (k, c) in coef.iter_mut().enumerate() {
                let range = 400 / (1 + (k % 8 + k / 8) as i32);
                *c = next() % (2 * range + 1) - range;
            }
            coef[0] = next() % 1000 - 500;
            let mut half = [0u8; 16];
            idct_4x4(&coef, &mut half, 4);
            let mut quarter = [0u8; 4];
            idct_2x2(&coef, &mut quarter, 2);
            for (n, out) in [(4usize, &half[..]), (2, &quarter[..])] {
                let group = 8 / n;
                for (i, &o) in out.iter().enumerate() {
                    let centre = |j: usize| (group * j) as f64 + (group as f64 - 1.0) / 2.0;
                    let (x, y) = (centre(i % n), centre(i / n));
                    let exact = reconstruct_at(&coef, n, x, y).clamp(0.0, 255.0);
                    assert!(
                        (f64::from(o) - exact).abs() <= 1.0,
                        "{n}x{n} sample {i}: {o} vs {exact}"
                    );
                }
            }
            // DC-only blocks: the shortcut rounds exactly, the 4×4
            // transform's 13-bit constants within one of it.
            let mut dc_only = [0i32; 64];
            dc_only[0] = coef[0];
            let (mut a, mut b) = ([0u8; 16], [0u8; 16]);
            idct_4x4(&dc_only, &mut a, 4);
            idct_dc_n(coef[0], &mut b, 4, 4);
            let exact = (f64::from(coef[0]) / 8.0 + 128.0).clamp(0.0, 255.0);
            assert!((f64::from(b[0]) - exact).abs() <= 0.5, "dc {}", coef[0]);
            assert!(b.iter().all(|&v| v == b[0]));
            assert!(a.iter().all(|&v| v.abs_diff(b[0]) <= 1), "dc {}", coef[0]);
        }
    }

    #[test]
    fn the_paired_4x4_idct_gives_each_block_s_samples() {
        let mut state = 7u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as i32
        };
        for _ in 0..100 {
            let (mut a, mut b) = ([0i32; 64], [0i32; 64]);
            for k in 0..64 {
                a[k] = next() % 601 - 300;
                b[k] = next() % 601 - 300;
            }
            let pair = idct_4x4_pair(&a, &b);
            let (mut one, mut two) = ([0u8; 16], [0u8; 16]);
            idct_4x4(&a, &mut one, 4);
            idct_4x4(&b, &mut two, 4);
            for r in 0..4 {
                assert_eq!(pair[r][..4], one[4 * r..4 * r + 4]);
                assert_eq!(pair[r][4..], two[4 * r..4 * r + 4]);
            }
        }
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
