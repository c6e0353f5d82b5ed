//! One number or four SIMD lanes, and the elementary functions of the closed loop, written
//! once for both.
//!
//! The closed loop (1) in the Rankine vortex evaluates, at every RK4 stage of every vehicle,
//! the outer profile over the radius,
//! `(‖r‖/r_max)^(−μ) / ‖r‖ = exp(−μ ln(‖r‖/r_max) − ln ‖r‖)` (eqs. 7-8), and the heading
//! `(cos θ, sin θ)`. [`Real`] is either one `f64` or four lanes [`F4`]; [`exp`], [`ln`],
//! [`sin_cos`] and the closed-loop formulas built on them are generic over it. They use
//! only operations that IEEE 754 rounds correctly lane by lane (`+ − × ÷ √`, comparisons,
//! exact bit moves) and never a fused multiply-add (Rust does not contract `a * b + c`), so
//! lane `i` of an [`F4`] computation carries the bits of the `f64` computation on the
//! inputs of lane `i`, whatever instruction set the lanes compile to (SSE2, or AVX2 behind
//! [`with_simd`]). That is what lets the gramian step four runs at a time and stay
//! bit-identical to a run stepped on its own.
//!
//! The functions are the classic fdlibm (FreeBSD msun) algorithms in branch-free form
//! (argument reduction, minimax polynomial, reconstruction by exponent bits); measured
//! against the platform's libm by this module's tests: at most 1 ulp apart for `exp`,
//! `ln`, `sin` and `cos` on the ranges the closed loop uses.

// fdlibm's constants are written digit for digit as in its sources (so they can be checked
// against them); they parse to the same doubles as the shortest forms.
#![allow(clippy::excessive_precision)]

use std::ops::{Add, Div, Mul, Neg, Sub};

/// A real number, or several lanes of them, with the operations the closed loop uses.
///
/// Every operation is exactly rounded per lane (or exact), so a generic computation gives
/// the same bits in every lane as the scalar one (module docs).
pub trait Real:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self> + Neg<Output = Self>
{
    /// A lane-wise boolean.
    type Mask: Copy;
    /// Every lane `x`.
    fn splat(x: f64) -> Self;
    /// Correctly rounded square root.
    fn sqrt(self) -> Self;
    /// `|x|` (clears the sign bit).
    fn abs(self) -> Self;
    /// Largest integer-valued number `≤ x` (exact).
    fn floor(self) -> Self;
    /// `self < o`, lane-wise.
    fn less(self, o: Self) -> Self::Mask;
    /// `self ≤ o`, lane-wise.
    fn less_eq(self, o: Self) -> Self::Mask;
    /// `self == o`, lane-wise.
    fn equal(self, o: Self) -> Self::Mask;
    /// Lane-wise `a ∧ b`.
    fn and(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    /// Lane-wise `a ∨ b`.
    fn or(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    /// Lane-wise `¬a`.
    fn not(a: Self::Mask) -> Self::Mask;
    /// Whether any lane of `m` is set.
    fn any(m: Self::Mask) -> bool;
    /// `m ? a : b`, lane-wise.
    fn select(m: Self::Mask, a: Self, b: Self) -> Self;
    /// `2^k` for integer-valued `k ∈ [−1022, 1023]`, from the exponent bits (exact).
    fn pow2i(k: Self) -> Self;
    /// `x = m · 2^e` with `m ∈ [1, 2)` and integer-valued `e`, for positive normal `x`
    /// (exact; other inputs give unspecified finite values).
    fn split_exponent(self) -> (Self, Self);
    /// `min(max(self, lo), hi)` for `lo ≤ hi` (NaN lanes give `hi`).
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn clamp_to(self, lo: f64, hi: f64) -> Self {
        let x = Self::select(Self::less(self, Self::splat(lo)), Self::splat(lo), self);
        Self::select(Self::less_eq(x, Self::splat(hi)), x, Self::splat(hi))
    }
}

/// Adds `1.5 · 2⁵²` and subtracts it: round to nearest (ties to even) for `|x| < 2⁵¹`.
const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0;

/// Nearest integer-valued number (ties to even), for `|x| < 2⁵¹` (exact, any lane width).
#[cfg_attr(not(debug_assertions), inline(always))]
fn round<T: Real>(x: T) -> T {
    (x + T::splat(ROUND_MAGIC)) - T::splat(ROUND_MAGIC)
}

impl Real for f64 {
    type Mask = bool;
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn splat(x: f64) -> Self {
        x
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn floor(self) -> Self {
        f64::floor(self)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn less(self, o: Self) -> bool {
        self < o
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn less_eq(self, o: Self) -> bool {
        self <= o
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn equal(self, o: Self) -> bool {
        self == o
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn and(a: bool, b: bool) -> bool {
        a & b
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn or(a: bool, b: bool) -> bool {
        a | b
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn not(a: bool) -> bool {
        !a
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn any(m: bool) -> bool {
        m
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn select(m: bool, a: Self, b: Self) -> Self {
        if m { a } else { b }
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn pow2i(k: Self) -> Self {
        f64::from_bits(pow2i_bits(k))
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn split_exponent(self) -> (Self, Self) {
        split_exponent_bits(self)
    }
}

/// Bits of `2^k`: `k + 1023` read from the low bits of `k + 1023 + 1.5 · 2⁵²`, shifted
/// into the exponent field.
#[cfg_attr(not(debug_assertions), inline(always))]
fn pow2i_bits(k: f64) -> u64 {
    (k + (1023.0 + ROUND_MAGIC)).to_bits() << 52
}

/// `(m, e)` of [`Real::split_exponent`] from the bits: mantissa with a zero exponent, and
/// the biased exponent turned into a float by `2⁵²`-offset bits.
#[cfg_attr(not(debug_assertions), inline(always))]
fn split_exponent_bits(x: f64) -> (f64, f64) {
    const TWO52: u64 = 0x4330_0000_0000_0000;
    let bits = x.to_bits();
    let m = f64::from_bits((bits & 0x000F_FFFF_FFFF_FFFF) | 0x3FF0_0000_0000_0000);
    let e = f64::from_bits(TWO52 | (bits >> 52)) - (f64::from_bits(TWO52) + 1023.0);
    (m, e)
}

/// `W` `f64` lanes (32-byte aligned), every operation lane by lane: [`F4`] is one AVX2
/// register, [`F8`] two (more independent work per instruction stream: the closed loop is
/// bound by dependency chains).
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(32))]
pub struct Lanes<const W: usize>(pub [f64; W]);

/// `W` lane-wise booleans: all bits set or clear.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(C, align(32))]
pub struct Mask<const W: usize>(pub [u64; W]);

/// Four lanes.
pub type F4 = Lanes<4>;
/// Eight lanes.
pub type F8 = Lanes<8>;

impl<const W: usize> Lanes<W> {
    /// Lane `i` is `f(i)`.
    #[cfg_attr(not(debug_assertions), inline(always))]
    pub fn from_fn(f: impl Fn(usize) -> f64) -> Self {
        Lanes(std::array::from_fn(f))
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn map(self, f: impl Fn(f64) -> f64) -> Self {
        Lanes(std::array::from_fn(|i| f(self.0[i])))
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn zip(self, o: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        Lanes(std::array::from_fn(|i| f(self.0[i], o.0[i])))
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn cmp(self, o: Self, f: impl Fn(f64, f64) -> bool) -> Mask<W> {
        Mask(std::array::from_fn(|i| if f(self.0[i], o.0[i]) { u64::MAX } else { 0 }))
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn from_bits_fn(f: impl Fn(usize) -> u64) -> Self {
        Lanes(std::array::from_fn(|i| f64::from_bits(f(i))))
    }
}

macro_rules! lanes_binop {
    ($tr:ident, $f:ident, $op:tt) => {
        impl<const W: usize> $tr for Lanes<W> {
            type Output = Self;
            #[cfg_attr(not(debug_assertions), inline(always))]
            fn $f(self, o: Self) -> Self {
                self.zip(o, |a, b| a $op b)
            }
        }
    };
}
lanes_binop!(Add, add, +);
lanes_binop!(Sub, sub, -);
lanes_binop!(Mul, mul, *);
lanes_binop!(Div, div, /);

impl<const W: usize> Neg for Lanes<W> {
    type Output = Self;
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn neg(self) -> Self {
        self.map(|a| -a)
    }
}

#[cfg_attr(not(debug_assertions), inline(always))]
fn mask_zip<const W: usize>(a: Mask<W>, b: Mask<W>, f: impl Fn(u64, u64) -> u64) -> Mask<W> {
    Mask(std::array::from_fn(|i| f(a.0[i], b.0[i])))
}

impl<const W: usize> Real for Lanes<W> {
    type Mask = Mask<W>;
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn splat(x: f64) -> Self {
        Lanes([x; W])
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn sqrt(self) -> Self {
        self.map(f64::sqrt)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn abs(self) -> Self {
        self.map(f64::abs)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn floor(self) -> Self {
        self.map(f64::floor)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn less(self, o: Self) -> Mask<W> {
        self.cmp(o, |a, b| a < b)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn less_eq(self, o: Self) -> Mask<W> {
        self.cmp(o, |a, b| a <= b)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn equal(self, o: Self) -> Mask<W> {
        self.cmp(o, |a, b| a == b)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn and(a: Mask<W>, b: Mask<W>) -> Mask<W> {
        mask_zip(a, b, |x, y| x & y)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn or(a: Mask<W>, b: Mask<W>) -> Mask<W> {
        mask_zip(a, b, |x, y| x | y)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn not(a: Mask<W>) -> Mask<W> {
        mask_zip(a, a, |x, _| !x)
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn any(m: Mask<W>) -> bool {
        m.0.iter().fold(0, |acc, &x| acc | x) != 0
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn select(m: Mask<W>, a: Self, b: Self) -> Self {
        Self::from_bits_fn(|i| (a.0[i].to_bits() & m.0[i]) | (b.0[i].to_bits() & !m.0[i]))
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn pow2i(k: Self) -> Self {
        Self::from_bits_fn(|i| pow2i_bits(k.0[i]))
    }
    #[cfg_attr(not(debug_assertions), inline(always))]
    fn split_exponent(self) -> (Self, Self) {
        let parts: [(f64, f64); W] = std::array::from_fn(|i| split_exponent_bits(self.0[i]));
        (Lanes(std::array::from_fn(|i| parts[i].0)), Lanes(std::array::from_fn(|i| parts[i].1)))
    }
}

/// `ln 2` split as fdlibm does: `LN2_HI` has 32 trailing zero bits (so `k · LN2_HI` is exact
/// for `|k| < 2²⁰`), `LN2_LO = ln 2 − LN2_HI`.
const LN2_HI: f64 = 6.931_471_803_691_238_164_90e-01;
const LN2_LO: f64 = 1.908_214_929_270_587_700_02e-10;

/// `e^x`: fdlibm's reduction `x = k ln 2 + r`, `|r| ≤ ln 2 / 2` (`ln 2` in two parts), then
/// `e^r = 1 + r + r² P(r)` with `P` the degree-11 Taylor polynomial of `(e^r − 1 − r)/r²`,
/// evaluated by Estrin's scheme (no division, short dependency chains: the closed loop is
/// bound by them), times `2^k` from the exponent bits. Arguments are clamped to
/// `[−708, 709]` (results stay normal; the closed loop's are at most `−ln ‖r‖` outside
/// the core and far above −708). At most 1 ulp from libm's `exp` (tests).
#[cfg_attr(not(debug_assertions), inline(always))]
pub fn exp<T: Real>(x: T) -> T {
    /// `1/n!` for `n = 2, 3, …, 13`.
    const C: [f64; 12] = [
        0.5,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5_040.0,
        1.0 / 40_320.0,
        1.0 / 362_880.0,
        1.0 / 3_628_800.0,
        1.0 / 39_916_800.0,
        1.0 / 479_001_600.0,
        1.0 / 6_227_020_800.0,
    ];
    let s = T::splat;
    let x = x.clamp_to(-708.0, 709.0);
    let k = round(x * s(std::f64::consts::LOG2_E));
    let r = (x - k * s(LN2_HI)) - k * s(LN2_LO);
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let pair = |i: usize| s(C[i]) + s(C[i + 1]) * r;
    let (a0, a1, a2, a3, a4, a5) = (pair(0), pair(2), pair(4), pair(6), pair(8), pair(10));
    let (b0, b1, b2) = (a0 + a1 * r2, a2 + a3 * r2, a4 + a5 * r2);
    let p = (b0 + b1 * r4) + b2 * r8;
    let y = s(1.0) + (r + r2 * p);
    y * T::pow2i(k)
}

/// `ln x` for positive normal `x` (fdlibm `e_log.c` without branches): `x = 2^e m`,
/// `m ∈ [√½, √2)`, `f = m − 1`, `s = f / (2 + f)`, `ln m = f − ½f² + s(½f² + R(s²))` with
/// fdlibm's degree-14 minimax `R`. Zero, negative, subnormal and non-finite inputs give
/// unspecified values (the closed loop calls it with `‖r‖²` outside the core and with
/// `r_max`). At most 1 ulp from libm's `ln` (tests).
#[cfg_attr(not(debug_assertions), inline(always))]
pub fn ln<T: Real>(x: T) -> T {
    const LG1: f64 = 6.666_666_666_666_735_130e-01;
    const LG2: f64 = 3.999_999_999_940_941_908e-01;
    const LG3: f64 = 2.857_142_874_366_239_149e-01;
    const LG4: f64 = 2.222_219_843_214_978_396e-01;
    const LG5: f64 = 1.818_357_216_161_805_012e-01;
    const LG6: f64 = 1.531_383_769_920_937_332e-01;
    const LG7: f64 = 1.479_819_860_511_658_591e-01;
    let s = T::splat;
    let (m, e) = x.split_exponent();
    let big = T::less(s(std::f64::consts::SQRT_2), m);
    let m = T::select(big, m * s(0.5), m);
    let e = T::select(big, e + s(1.0), e);
    let f = m - s(1.0);
    let q = f / (s(2.0) + f);
    let z = q * q;
    let w = z * z;
    let t1 = w * (s(LG2) + w * (s(LG4) + w * s(LG6)));
    let t2 = z * (s(LG1) + w * (s(LG3) + w * (s(LG5) + w * s(LG7))));
    let r = t2 + t1;
    let hfsq = s(0.5) * f * f;
    e * s(LN2_HI) - ((hfsq - (q * (hfsq + r) + e * s(LN2_LO))) - f)
}

/// `(sin x, cos x)` (fdlibm `k_sin.c` / `k_cos.c` after a two-constant Cody–Waite
/// reduction by `π/2`, quadrant chosen by selects). Accurate to 1 ulp for `|x| ≤ 10⁵`
/// (tests); the closed loop calls it with headings in `[−π, π)` plus one RK4 stage.
#[cfg_attr(not(debug_assertions), inline(always))]
pub fn sin_cos<T: Real>(x: T) -> (T, T) {
    const PIO2_1: f64 = 1.570_796_326_734_125_614_17e+00;
    const PIO2_1T: f64 = 6.077_100_506_506_192_249_32e-11;
    const S1: f64 = -1.666_666_666_666_663_243_48e-01;
    const S2: f64 = 8.333_333_333_322_489_461_24e-03;
    const S3: f64 = -1.984_126_982_985_794_931_34e-04;
    const S4: f64 = 2.755_731_370_707_006_767_89e-06;
    const S5: f64 = -2.505_076_025_340_686_341_95e-08;
    const S6: f64 = 1.589_690_995_211_550_102_21e-10;
    const C1: f64 = 4.166_666_666_666_660_190_37e-02;
    const C2: f64 = -1.388_888_888_887_410_957_49e-03;
    const C3: f64 = 2.480_158_728_947_672_941_78e-05;
    const C4: f64 = -2.755_731_435_139_066_330_35e-07;
    const C5: f64 = 2.087_572_321_298_174_827_90e-09;
    const C6: f64 = -1.135_964_755_778_819_482_65e-11;
    let s = T::splat;
    let k = round(x * s(std::f64::consts::FRAC_2_PI));
    let r = (x - k * s(PIO2_1)) - k * s(PIO2_1T);
    let z = r * r;
    let w = z * z;
    // k_sin.c
    let rs = s(S2) + z * (s(S3) + z * s(S4)) + z * w * (s(S5) + z * s(S6));
    let sin_r = r + z * r * (s(S1) + z * rs);
    // k_cos.c
    let rc = z * (s(C1) + z * (s(C2) + z * s(C3))) + w * w * (s(C4) + z * (s(C5) + z * s(C6)));
    let hz = s(0.5) * z;
    let one_hz = s(1.0) - hz;
    let cos_r = one_hz + (((s(1.0) - one_hz) - hz) + z * rc);
    // Quadrant q = k mod 4: (sin, cos) = (s, c), (c, −s), (−s, −c), (−c, s).
    let q = k - s(4.0) * (k * s(0.25)).floor();
    let odd = T::or(T::equal(q, s(1.0)), T::equal(q, s(3.0)));
    let (a, b) = (T::select(odd, cos_r, sin_r), T::select(odd, sin_r, cos_r));
    let sin = T::select(T::less(q, s(2.0)), a, -a);
    let cos = T::select(T::or(T::equal(q, s(1.0)), T::equal(q, s(2.0))), -b, b);
    (sin, cos)
}

/// A computation to run compiled for the best lane instruction set ([`with_simd`]).
///
/// Implement [`SimdKernel::run`] with `#[inline(always)]` (and everything it calls): it is
/// then compiled inside [`with_simd`]'s AVX2 function. (A closure cannot be forced inline,
/// so it would stay compiled for the baseline target.)
///
/// The crate writes it `#[cfg_attr(not(debug_assertions), inline(always))]`: forced only in
/// optimised builds. Unoptimised, every always-inlined lane operation kept stack slots of
/// its own, and the kernels' frames grew past 1 MB — stepping an env overflowed the 2 MB
/// stack of a spawned thread (a test thread, a pool worker). The operations are the same
/// either way, so are the bits.
pub trait SimdKernel {
    /// What the computation returns.
    type Output;
    /// The computation.
    fn run(self) -> Self::Output;
}

/// Runs `kernel` compiled for AVX2 when the CPU has it (checked at every call, cheap), else
/// as compiled for the baseline target. Both give the same bits (module docs); only the
/// speed differs.
#[cfg_attr(not(debug_assertions), inline(always))]
#[allow(unsafe_code)]
pub fn with_simd<K: SimdKernel>(kernel: K) -> K::Output {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2")]
        fn avx2<K: SimdKernel>(kernel: K) -> K::Output {
            kernel.run()
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { avx2(kernel) };
        }
    }
    kernel.run()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// Distance in units in the last place between two finite doubles of the same sign.
    fn ulps(a: f64, b: f64) -> u64 {
        if a == b {
            return 0;
        }
        assert_eq!(a.is_sign_negative(), b.is_sign_negative(), "{a} vs {b}");
        a.to_bits().abs_diff(b.to_bits())
    }

    fn samples(lo: f64, hi: f64, n: usize, seed: u64) -> Vec<f64> {
        let mut rng = crate::Rng::seed_from_u64(seed);
        (0..n).map(|_| lo + (hi - lo) * rng.random::<f64>()).collect()
    }

    /// Largest ulp distance of `ours` (scalar and in lanes, which must agree bit for bit)
    /// from `libm` over `xs`.
    fn worst(
        xs: &[f64],
        ours_1: impl Fn(f64) -> f64,
        ours_4: impl Fn(F4) -> F4,
        libm: impl Fn(f64) -> f64,
    ) -> u64 {
        let mut worst = 0;
        for c in xs.chunks_exact(4) {
            let lanes = ours_4(Lanes([c[0], c[1], c[2], c[3]]));
            for (i, &x) in c.iter().enumerate() {
                let one = ours_1(x);
                assert_eq!(one.to_bits(), lanes.0[i].to_bits(), "lane {i} differs from scalar at {x}");
                worst = worst.max(ulps(one, libm(x)));
            }
        }
        worst
    }

    #[test]
    fn exp_is_within_one_ulp_of_libm_and_lanes_match_scalar() {
        for (lo, hi) in [(-1.0, 1.0), (-40.0, 0.0), (-700.0, 700.0), (-1e-8, 1e-8)] {
            let xs = samples(lo, hi, 40_000, 1);
            let w = worst(&xs, exp::<f64>, exp::<F4>, f64::exp);
            assert!(w <= 1, "exp on [{lo}, {hi}]: {w} ulp");
        }
        assert_eq!(exp(0.0_f64), 1.0);
        assert_eq!(exp(-0.0_f64), 1.0);
    }

    #[test]
    fn ln_is_within_one_ulp_of_libm_and_lanes_match_scalar() {
        for (lo, hi) in [(1.0, 2.0), (0.5, 1.5), (1.0, 100.0), (1e-300, 1e-290), (1e290, 1e300)] {
            let xs = samples(lo, hi, 40_000, 2);
            let w = worst(&xs, ln::<f64>, ln::<F4>, f64::ln);
            assert!(w <= 1, "ln on [{lo}, {hi}]: {w} ulp");
        }
        assert_eq!(ln(1.0_f64), 0.0);
        assert_eq!(ln(std::f64::consts::E), 1.0);
    }

    #[test]
    fn sin_cos_are_within_one_ulp_of_libm_and_lanes_match_scalar() {
        for (lo, hi) in [(-3.2, 3.2), (-1e-6, 1e-6), (-1e5, 1e5)] {
            let xs = samples(lo, hi, 40_000, 3);
            let w = worst(&xs, |x| sin_cos(x).0, |x| sin_cos(x).0, f64::sin);
            assert!(w <= 1, "sin on [{lo}, {hi}]: {w} ulp");
            let w = worst(&xs, |x| sin_cos(x).1, |x| sin_cos(x).1, f64::cos);
            assert!(w <= 1, "cos on [{lo}, {hi}]: {w} ulp");
        }
        assert_eq!(sin_cos(0.0_f64), (0.0, 1.0));
    }

    #[test]
    fn the_avx2_path_gives_the_baseline_bits() {
        let xs = samples(-30.0, 30.0, 4096, 4);
        struct Mix<'a>(&'a [f64]);
        impl SimdKernel for Mix<'_> {
            type Output = Vec<u64>;
            #[cfg_attr(not(debug_assertions), inline(always))]
            fn run(self) -> Vec<u64> {
                let mut out = Vec::with_capacity(self.0.len());
                for c in self.0.chunks_exact(4) {
                    let x = Lanes::<4>([c[0], c[1], c[2], c[3]]);
                    let (s, c) = sin_cos(x);
                    let p = exp(-(F4::splat(0.8) * ln(x.abs() + F4::splat(1.0))));
                    out.extend((s + c * p + ln(x.abs() + F4::splat(0.5))).0.map(f64::to_bits));
                }
                out
            }
        }
        assert_eq!(with_simd(Mix(&xs)), Mix(&xs).run());
    }
}
