//! The few operations where Gymnasium's Python/numpy arithmetic is not what the obvious Rust
//! expression computes, reproduced bit for bit.
//!
//! - [`pow2`] / [`pow2_f32`]: `x**2` on a numpy scalar is glibc's `pow(x, 2.0)` /
//!   `powf(x, 2.0f)`, not `x * x`. glibc's `pow` is not correctly rounded (its documented
//!   bound is about 0.52 ulp): on this machine `pow(x, 2.0) != x * x` for about 1 input in
//!   1,300 (float64, uniform in [-10, 10]) and `powf(x, 2.0f) != (f32)(x * x)` for about 1 in
//!   1,400. Rust's `x.powf(2.0)` would be folded by LLVM into `x * x`, so the exponent is
//!   hidden from the optimiser and the libm call is made.
//! - [`py_mod`]: Python's and numpy's float `%` is a floored modulo (the result takes the
//!   sign of the divisor); Rust's `%` is C's `fmod` (the sign of the dividend).
//! - [`numpy_cos_f32`] / [`numpy_sin_f32`]: numpy's float32 `cos`/`sin` ufuncs (used where
//!   Gymnasium applies `np.cos` to a float32 value, e.g. Acrobot's first observation) are
//!   numpy's own SIMD approximation (Cody-Waite reduction, minimax polynomials with fused
//!   multiply-adds, max error 1.49 ulp), not glibc's `cosf`/`sinf`; they differ from the
//!   correctly rounded result for about 1 float32 in 1,500 in [-0.1, 0.1].
//!
//! Float64 `sin`/`cos` need nothing special: numpy 2.x routes them to libm (it disabled its
//! SIMD float64 versions), which is what Rust's `f64::sin`/`f64::cos` call too.
//!
//! The libm functions are the platform's: the recorded episodes match on a glibc system
//! (tested with glibc 2.36 on x86-64 with FMA); another libm could differ in the last bit.

use std::hint::black_box;

/// numpy's `np.float64(x) ** 2`: glibc `pow(x, 2.0)` (not always equal to `x * x`).
///
/// `x * x` where that is provably what `pow` returns, `pow` itself elsewhere. `sq = x * x`
/// is `x²` rounded to nearest and `err = x² - sq` exactly (a fused multiply-add). Every
/// other float on the side of `sq` where `x²` lies is at least `ulp(x²) - |err|` from `x²`,
/// and glibc's `pow` is within 0.54 ulp of the exact power (its source's worst-case bound;
/// 0.52 observed), so with `|err| <= 0.4` of the spacing below `sq` (never more than
/// `ulp(x²)`) it can only have returned `sq`. That holds for about 4 inputs in 5, which
/// skip the libm call (Acrobot's dynamics call this 12 times a step); the others, and
/// zero, tiny, huge or non-finite `x`, call `pow`. A test checks it against `pow` bit for
/// bit on millions of inputs, the ones where `pow(x, 2) != x * x` included.
#[inline]
pub fn pow2(x: f64) -> f64 {
    pow2_shortcut(x).unwrap_or_else(|| pow2_libm(x))
}

/// `x * x` when [`pow2`]'s argument shows that `pow(x, 2.0)` returns it, else `None`.
#[inline(always)]
fn pow2_shortcut(x: f64) -> Option<f64> {
    let sq = x * x;
    // Below 2^-900 the fused error could underflow; above 2^1000 the next float is near
    // infinity. Both are far outside every environment's values.
    let range = f64::from_bits(0x07B0_0000_0000_0000)..f64::from_bits(0x7E70_0000_0000_0000);
    if !range.contains(&sq) {
        return None;
    }
    let err = x.mul_add(x, -sq);
    let below = sq - f64::from_bits(sq.to_bits() - 1);
    (err.abs() <= 0.4 * below).then_some(sq)
}

/// glibc's `pow(x, 2.0)` (the exponent hidden from LLVM, which would fold it into `x * x`).
#[inline]
fn pow2_libm(x: f64) -> f64 {
    x.powf(black_box(2.0))
}

/// numpy's `np.float32(x) ** 2`: glibc `powf(x, 2.0f)` (not always equal to `x * x`).
#[inline]
pub fn pow2_f32(x: f32) -> f32 {
    x.powf(black_box(2.0))
}

/// Python's / numpy's float `a % b`: `fmod`, then moved into the divisor's sign (numpy's
/// `npy_divmod`: a non-zero remainder whose sign differs from `b` gets `b` added; a zero
/// remainder takes the sign of `b`). For `b == 0` the result is NaN, as `fmod` gives.
#[inline]
pub fn py_mod(a: f64, b: f64) -> f64 {
    let m = a % b; // fmod, exact
    if b == 0.0 {
        m
    } else if m != 0.0 {
        if (b < 0.0) != (m < 0.0) {
            m + b
        } else {
            m
        }
    } else {
        0.0f64.copysign(b)
    }
}

/// Which of the two functions [`numpy_sincos_f32`] computes.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Trig {
    Sin,
    Cos,
}

/// numpy 2.x `simd_sincos_f32` (loops_trigonometric.dispatch.cpp), one lane: the float32
/// `np.sin`/`np.cos` of a CPU with FMA3 (x86-64-v3 and later; without FMA numpy calls libm's
/// `sinf`/`cosf`). `f32::mul_add` is a fused multiply-add, as Highway's `MulAdd` is there.
fn numpy_sincos_f32(x_in: f32, op: Trig) -> f32 {
    if x_in.is_nan() {
        return f32::NAN;
    }
    // Cody-Waite's range (numpy's literals); beyond it numpy calls libm.
    #[allow(clippy::excessive_precision)]
    let max_cody = match op {
        Trig::Sin => 117435.992f32,
        Trig::Cos => 71476.0625f32,
    };
    if x_in.abs() > max_cody {
        return match op {
            Trig::Sin => x_in.sin(),
            Trig::Cos => x_in.cos(),
        };
    }
    const TWO_OVER_PI: f32 = f32::from_bits(0x3f22f983); // 0x1.45f306p-1
    const CODYW_PIO2_HIGHF: f32 = f32::from_bits(0xbfc90fd8); // -0x1.921fb0p+00
    const CODYW_PIO2_MEDF: f32 = f32::from_bits(0xb4a8885a); // -0x1.5110b4p-22
    const CODYW_PIO2_LOWF: f32 = f32::from_bits(0xa7c234c4); // -0x1.846988p-48
    const RINT_CVT_MAGIC: f32 = f32::from_bits(0x4b400000); // 0x1.800000p+23
    let x = x_in;
    // Round to nearest through the magic constant (-0.0 becomes +0.0).
    let quadrant = (x * TWO_OVER_PI + RINT_CVT_MAGIC) - RINT_CVT_MAGIC;
    let mut r = quadrant.mul_add(CODYW_PIO2_HIGHF, x);
    r = quadrant.mul_add(CODYW_PIO2_MEDF, r);
    r = quadrant.mul_add(CODYW_PIO2_LOWF, r);
    let r2 = r * r;
    // Cosine polynomial.
    let mut c = f32::from_bits(0x37cc730b).mul_add(r2, f32::from_bits(0xbab6036e)); // invf8, invf6
    c = c.mul_add(r2, f32::from_bits(0x3d2aaa9e)); // invf4
    c = c.mul_add(r2, -0.5); // invf2
    c = c.mul_add(r2, 1.0); // invf0
                            // Sine polynomial (max 0.647 ulp on [-pi/4, pi/4]).
    let mut s = f32::from_bits(0x363e9dde).mul_add(r2, f32::from_bits(0xb95035dd)); // invf9, invf7
    s = s.mul_add(r2, f32::from_bits(0x3c0888cd)); // invf5
    s = s.mul_add(r2, f32::from_bits(0xbe2aaaab)); // invf3
    s = s.mul_add(r2, 0.0);
    s = s.mul_add(r, r);
    let mut iq = quadrant as i32; // already integral
    if op == Trig::Cos {
        iq = iq.wrapping_add(1);
    }
    let v = if iq & 1 == 0 { s } else { c };
    if iq & 2 == 2 {
        0.0 - v
    } else {
        v
    }
}

/// numpy's float32 `np.cos(np.float32(x))` (see the module doc).
#[inline]
pub fn numpy_cos_f32(x: f32) -> f32 {
    numpy_sincos_f32(x, Trig::Cos)
}

/// numpy's float32 `np.sin(np.float32(x))` (see the module doc).
#[inline]
pub fn numpy_sin_f32(x: f32) -> f32 {
    numpy_sincos_f32(x, Trig::Sin)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fast path gives glibc's `pow(x, 2.0)` bit for bit: on 4 million inputs over the
    /// ranges the environments square (velocities up to 9 pi, Acrobot's inertia terms, tiny
    /// and huge magnitudes), on the inputs where `pow` is not `x * x`, and on edge values.
    #[test]
    fn pow2_is_glibc_pow_bit_for_bit() {
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let (mut not_square, mut fast) = (0usize, 0usize);
        for k in 0..4_000_000u32 {
            let u = (next() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0;
            let x = match k % 4 {
                0 => u * 10.0,
                1 => u * 9.0 * std::f64::consts::PI,
                2 => u * 4.0,
                // Any magnitude from 2^-600 to 2^600.
                _ => u * 2f64.powi((next() % 1200) as i32 - 600),
            };
            let (got, want) = (pow2(x), pow2_libm(x));
            assert_eq!(got.to_bits(), want.to_bits(), "x = {x:e}");
            not_square += (want != x * x) as usize;
            fast += pow2_shortcut(x).is_some() as usize;
        }
        // The inputs where the shortcut would be wrong were there, and were handled.
        assert!(not_square > 1000, "{not_square}");
        // The shortcut serves most of them (about 4 in 5 expected).
        assert!(fast > 3_000_000, "{fast}");
        for x in [
            0.0,
            -0.0,
            1.0,
            -3.0,
            f64::MIN_POSITIVE,
            1e-160,
            1e160,
            1e200,
            f64::MAX,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            std::f64::consts::SQRT_2,
            2f64.powi(-450),
            2f64.powi(500),
        ] {
            assert_eq!(pow2(x).to_bits(), pow2_libm(x).to_bits(), "x = {x:e}");
        }
    }

    #[test]
    fn constants_are_numpys_hex_floats() {
        // The hex-float literals of loops_trigonometric.dispatch.cpp.
        let hex = |m: f64, e: i32| (m * 2f64.powi(e)) as f32;
        assert_eq!(
            f32::from_bits(0x3f22f983),
            hex(0x145f306 as f64 / 2f64.powi(24), -1)
        );
        assert_eq!(
            f32::from_bits(0xbfc90fd8),
            -hex(0x1921fb0 as f64 / 2f64.powi(24), 0)
        );
        assert_eq!(
            f32::from_bits(0xb4a8885a),
            -hex(0x15110b4 as f64 / 2f64.powi(24), -22)
        );
        assert_eq!(
            f32::from_bits(0xa7c234c4),
            -hex(0x1846988 as f64 / 2f64.powi(24), -48)
        );
        assert_eq!(f32::from_bits(0x4b400000), 1.5 * 2f32.powi(23));
        assert_eq!(
            f32::from_bits(0x37cc730b),
            hex(0x198e616 as f64 / 2f64.powi(24), -16)
        );
        assert_eq!(
            f32::from_bits(0xbab6036e),
            -hex(0x16c06dc as f64 / 2f64.powi(24), -10)
        );
        assert_eq!(
            f32::from_bits(0x3d2aaa9e),
            hex(0x155553c as f64 / 2f64.powi(24), -5)
        );
        assert_eq!(
            f32::from_bits(0x363e9dde),
            hex(0x17d3bbc as f64 / 2f64.powi(24), -19)
        );
        assert_eq!(
            f32::from_bits(0xb95035dd),
            -hex(0x1a06bba as f64 / 2f64.powi(24), -13)
        );
        assert_eq!(
            f32::from_bits(0x3c0888cd),
            hex(0x111119a as f64 / 2f64.powi(24), -7)
        );
        assert_eq!(
            f32::from_bits(0xbe2aaaab),
            -hex(0x1555556 as f64 / 2f64.powi(24), -3)
        );
    }

    /// Inputs where numpy 2.4.6 (x86-64 with AVX-512) gives a float32 `cos`/`sin` other than
    /// the correctly rounded one, with numpy's result (`scripts/record_golden.py` was not
    /// involved: these come from `np.cos(np.float32(x))` directly).
    const NUMPY_F32_TRIG: &[(&str, u32, u32)] = &[
        ("cos", 0xbdc1d7ee, 0x3f7edaa9),
        ("cos", 0x3da028a3, 0x3f7f37b5),
        ("cos", 0x3dc0658a, 0x3f7edf06),
        ("cos", 0x3d1c2268, 0x3f7fd064),
        ("cos", 0x3c8ec2a6, 0x3f7ff60d),
        ("cos", 0x3db9bc17, 0x3f7ef2ad),
        ("cos", 0x3dc850b9, 0x3f7ec6c3),
        ("cos", 0xbdc5d8fe, 0x3f7ece6d),
        ("cos", 0x3d868986, 0x3f7f72a5),
        ("sin", 0xbdc67afc, 0xbdc62b7b),
        ("sin", 0xbdaaddf3, 0xbdaaab39),
        ("sin", 0x3dbdad63, 0x3dbd67ff),
        ("sin", 0x3d7e05df, 0x3d7ddc31),
        ("sin", 0xbd68dac1, 0xbd68baa6),
        ("sin", 0xbd27de58, 0xbd27d250),
        ("cos", 0x41001204, 0xbe197252),
        ("cos", 0x3feea7f4, 0xbe943950),
        ("cos", 0x416c2b60, 0xbf15750f),
        ("cos", 0xc075b713, 0xbf442d68),
        ("cos", 0x412aead7, 0xbe9dc4e9),
        ("cos", 0x41593da9, 0x3f07e656),
        ("cos", 0x40f9af6b, 0x3d521b87),
        ("cos", 0xc10c5733, 0xbf4b4172),
        ("cos", 0xc191fd5c, 0x3f5329e6),
        ("sin", 0xc1900fb2, 0x3f3ef39e),
        ("sin", 0x4113ff83, 0x3e322edb),
        ("sin", 0xc0712c03, 0x3f162437),
        ("sin", 0xc0694be8, 0x3ef71c72),
        ("sin", 0x410dcbad, 0x3f08896f),
        ("sin", 0x40711a72, 0xbf15eb48),
        ("sin", 0x414573c9, 0xbe651003),
        ("sin", 0xc16c98bc, 0xbf4bc751),
        ("sin", 0x41928e7e, 0xbf01697b),
    ];

    #[test]
    fn numpy_float32_trig_where_it_is_not_correctly_rounded() {
        for &(f, x, want) in NUMPY_F32_TRIG {
            let x = f32::from_bits(x);
            let (got, libm) = match f {
                "cos" => (numpy_cos_f32(x), (x as f64).cos() as f32),
                _ => (numpy_sin_f32(x), (x as f64).sin() as f32),
            };
            assert_eq!(got.to_bits(), want, "{f}({x:e})");
            assert_ne!(
                libm.to_bits(),
                want,
                "{f}({x:e}) is a case where numpy differs"
            );
        }
    }

    #[test]
    fn numpy_float32_trig_special_values() {
        assert_eq!(numpy_cos_f32(0.0), 1.0);
        assert_eq!(numpy_sin_f32(0.0).to_bits(), 0.0f32.to_bits());
        assert!(numpy_cos_f32(f32::NAN).is_nan() && numpy_sin_f32(f32::INFINITY).is_nan());
        // Beyond Cody-Waite's range numpy calls libm.
        assert_eq!(numpy_cos_f32(1e6), 1e6f32.cos());
        // Close to the correctly rounded value everywhere in range (max 1.49 ulp).
        let mut x = -10.0f32;
        while x < 10.0 {
            for (a, b) in [
                (numpy_cos_f32(x), (x as f64).cos() as f32),
                (numpy_sin_f32(x), (x as f64).sin() as f32),
            ] {
                assert!((a - b).abs() <= 2.0 * f32::EPSILON * b.abs().max(2f32.powi(-20)));
            }
            x += 0.001;
        }
    }

    /// `(x, numpy's x**2)` where glibc's `pow` is not `x * x`.
    const NUMPY_POW2: &[(u64, u64)] = &[
        (0xc01786d0c715cc42, 0x40414c041804cd20),
        (0x401a32dd8d008e90, 0x404572f8df776f6c),
        (0x40162974a11c4f5c, 0x403eb26c2419b1c4),
        (0xc015b142e4bafa04, 0x403d68fb718724f2),
        (0xc01cec18fbf494d6, 0x404a23f9a983ddb9),
        (0x3fe07168c319eec0, 0x3fd0e5f560a59d68),
        (0xc00d24a00e7cc394, 0x402a8a8c05834c1b),
        (0x4010d56405e479be, 0x4031b5e60557204f),
    ];
    const NUMPY_POW2_F32: &[(u32, u32)] = &[
        (0x401dfe01, 0x40c30313),
        (0x3e31ef08, 0x3cf758d1),
        (0xbfd6ec9c, 0x40347070),
        (0xbf21d800, 0x3ecca2cd),
        (0xc026dd12, 0x40d986e4),
        (0x3faaeeea, 0x3fe4445c),
        (0x4029c4a3, 0x40e12a6d),
        (0xc0128ea2, 0x40a7ce00),
    ];

    #[test]
    fn pow2_is_glibc_pow_not_a_product() {
        for &(x, want) in NUMPY_POW2 {
            let x = f64::from_bits(x);
            assert_eq!(pow2(x).to_bits(), want, "{x:e}**2");
            assert_ne!((x * x).to_bits(), want);
        }
        for &(x, want) in NUMPY_POW2_F32 {
            let x = f32::from_bits(x);
            assert_eq!(pow2_f32(x).to_bits(), want, "{x:e}**2");
            assert_ne!((x * x).to_bits(), want);
        }
        assert_eq!(pow2(3.0), 9.0);
        assert_eq!(pow2_f32(-2.0), 4.0);
    }

    #[test]
    fn floored_modulo() {
        assert_eq!(py_mod(5.0, 3.0), 2.0);
        assert_eq!(py_mod(-1.0, 3.0), 2.0);
        assert_eq!(py_mod(1.0, -3.0), -2.0);
        assert_eq!(py_mod(-6.0, 3.0).to_bits(), 0.0f64.to_bits());
        assert_eq!(py_mod(6.0, -3.0).to_bits(), (-0.0f64).to_bits());
        let two_pi = 2.0 * std::f64::consts::PI;
        // Python: (-0.5 + math.pi) % (2 * math.pi) - math.pi == -0.5
        assert_eq!(
            py_mod(-0.5 + std::f64::consts::PI, two_pi) - std::f64::consts::PI,
            -0.5
        );
        assert_eq!(
            py_mod(-4.0 + std::f64::consts::PI, two_pi),
            -4.0 + std::f64::consts::PI + two_pi
        );
        assert!(py_mod(1.0, 0.0).is_nan());
    }
}
