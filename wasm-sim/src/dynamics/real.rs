//! The scalar the dynamics is generic over: `f64` for one run, [`Lanes`] for a batch of
//! runs that share their models and advance together, one run per lane.
//!
//! There is one implementation of the mathematics. A kernel written over `T: Real` runs
//! one scenario with `T = f64` and L scenarios with `T = Lanes<L>`, whose arithmetic is
//! the `f64` arithmetic of each lane: `+ - * /` and `sqrt` are correctly rounded per lane
//! (IEEE 754), so they give the same bits as the scalar run, and the compiler turns the
//! lane loops into SIMD instructions (SSE2/AVX on x86-64, simd128 in wasm32). Sine and
//! cosine are our own branch-free arithmetic ([`trig`]), the same in a lane as in a scalar
//! run. Branchy operations take their branches as masks (the rotation-to-quaternion
//! conversion and the quaternion signs, [`crate::dynamics::spatial::lane_quat`]); the few
//! with no exact vector form (`atan2`, and sine and cosine beyond their reduced range) are
//! evaluated lane by lane with the scalar code ([`Real::lane`], [`Real::from_lanes`]), so
//! every lane equals its scalar run bit for bit.
//!
//! Per-lane decisions are masks, not branches: [`Real::not_above`] returns one bit per
//! lane (a failed Cholesky pivot in [`crate::dynamics::cholesky`]).
//!
//! Model parameters (masses, inertias, link geometry, gravity) stay `f64`, shared by the
//! lanes; [`Real::splat`] and [`Real::lift`] broadcast them where they meet state.

use super::trig;
use nalgebra::{ArrayStorage, Matrix3, Quaternion, SMatrix, Scalar};
use num_traits::{One, Zero};
use std::cmp::Ordering;
use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

/// Most lanes of a batch ([`Lanes`]): the width of AVX-512 in `f64`.
pub const MAX_LANES: usize = 8;

/// A scalar of the dynamics: `f64` (one run) or [`Lanes`] (one run per lane).
pub trait Real:
    Scalar
    + Copy
    + Debug
    + Zero
    + One
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + DivAssign
    + Mul<f64, Output = Self>
{
    /// Runs carried: 1 for `f64`, L for `Lanes<L>` (at most [`MAX_LANES`]).
    const LANES: usize;

    /// `x` in every lane.
    fn splat(x: f64) -> Self;
    /// Lane `k` (`k < LANES`).
    fn lane(self, k: usize) -> f64;
    /// The value whose lane `k` is `f(k)`.
    fn from_lanes(f: impl FnMut(usize) -> f64) -> Self;
    fn sqrt(self) -> Self;
    fn abs(self) -> Self;
    /// `f64::max` per lane (a NaN operand yields the other).
    fn max(self, other: Self) -> Self;
    /// `(sin, cos)` per lane, by [`trig::sin_cos`] (so each lane has its scalar bits).
    fn sin_cos(self) -> (Self, Self);
    /// [`Real::sin_cos`] of every entry (for `f64`, in SIMD lanes across the entries).
    #[inline(always)]
    fn sin_cos_all<const N: usize>(x: &[Self; N]) -> ([Self; N], [Self; N]) {
        let (mut s, mut c) = ([Self::zero(); N], [Self::zero(); N]);
        for k in 0..N {
            (s[k], c[k]) = x[k].sin_cos();
        }
        (s, c)
    }
    /// Bit `k` set where lane `k` is not greater than `other`'s (NaN included).
    fn not_above(self, other: Self) -> u32;
    /// Bit `k` set where lane `k` is greater than `other`'s.
    fn above(self, other: Self) -> u32;
    /// Bit `k` set where lane `k` is finite.
    fn finite(self) -> u32;
    /// Lane `k` from `a` where bit `k` of `mask` is set, else from `b`.
    fn select(mask: u32, a: Self, b: Self) -> Self;
    /// `f64::clamp` per lane.
    fn clamp(self, lo: Self, hi: Self) -> Self;

    /// A model matrix (or vector) broadcast to every lane.
    fn lift<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> SMatrix<Self, R, C>;
    /// The matrix whose lane `k` is `f(k)`: a per-lane scalar computation gathered.
    fn gather<const R: usize, const C: usize>(
        f: impl FnMut(usize) -> SMatrix<f64, R, C>,
    ) -> SMatrix<Self, R, C>;
}

/// Lane `k` of a quaternion of lanes.
#[inline(always)]
pub fn quat_lane<T: Real>(q: &Quaternion<T>, k: usize) -> Quaternion<f64> {
    Quaternion::from(lane_of(&q.coords, k))
}

/// The quaternion whose lane `k` is `f(k)` (lanes gathered from single runs' values; the
/// hot path's quaternion algebra runs in lanes, [`crate::dynamics::spatial::lane_quat`]).
#[inline(always)]
pub fn quat_gather<T: Real>(mut f: impl FnMut(usize) -> Quaternion<f64>) -> Quaternion<T> {
    Quaternion::from(T::gather(|k| f(k).coords))
}

/// Every lane's bit (`T::LANES` ones).
#[inline(always)]
pub fn all_lanes<T: Real>() -> u32 {
    if T::LANES >= 32 {
        u32::MAX
    } else {
        (1u32 << T::LANES) - 1
    }
}

/// Lane `k` of a matrix of lanes.
#[inline(always)]
pub fn lane_of<T: Real, const R: usize, const C: usize>(
    m: &SMatrix<T, R, C>,
    k: usize,
) -> SMatrix<f64, R, C> {
    m.map(|x| x.lane(k))
}

/// Lane `k` of a matrix of lanes, written into `out` (for large data, in place of a
/// copy of [`lane_of`]'s value).
#[inline(always)]
pub fn lane_into<T: Real, const R: usize, const C: usize>(
    m: &SMatrix<T, R, C>,
    k: usize,
    out: &mut SMatrix<f64, R, C>,
) {
    for (o, x) in out.iter_mut().zip(m.iter()) {
        *o = x.lane(k);
    }
}

/// [`lane_into`] for each matrix of an array.
#[inline(always)]
pub fn lanes_into<T: Real, const R: usize, const C: usize, const N: usize>(
    m: &[SMatrix<T, R, C>; N],
    k: usize,
    out: &mut [SMatrix<f64, R, C>; N],
) {
    for (o, x) in out.iter_mut().zip(m) {
        lane_into(x, k, o);
    }
}

/// Zero matrices from an array literal. nalgebra's `zeros()` fills the storage through an
/// iterator, which the compiler turns into a memset for `f64` but, measured, not for
/// [`Lanes`] (a store and reload per entry: a third of a batch evaluation); this is a
/// memset for both.
pub trait Zeroed {
    fn zeroed() -> Self;
}

impl<T: Real, const R: usize, const C: usize> Zeroed for SMatrix<T, R, C> {
    #[inline(always)]
    fn zeroed() -> Self {
        SMatrix::from_array_storage(ArrayStorage([[T::zero(); R]; C]))
    }
}

/// The 3 x 3 identity (written out, see [`Zeroed`]).
#[inline(always)]
pub fn identity3<T: Real>() -> Matrix3<T> {
    diagonal3(T::one())
}

/// `x I` (3 x 3), as nalgebra's `from_diagonal_element` (see [`Zeroed`]).
#[inline(always)]
pub fn diagonal3<T: Real>(x: T) -> Matrix3<T> {
    let o = T::zero();
    Matrix3::new(x, o, o, o, x, o, o, o, x)
}

impl Real for f64 {
    const LANES: usize = 1;

    #[inline(always)]
    fn splat(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn lane(self, _k: usize) -> f64 {
        self
    }
    #[inline(always)]
    fn from_lanes(mut f: impl FnMut(usize) -> f64) -> Self {
        f(0)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        f64::max(self, other)
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        trig::sin_cos(self)
    }
    #[inline(always)]
    fn sin_cos_all<const N: usize>(x: &[Self; N]) -> ([Self; N], [Self; N]) {
        trig::sin_cos_all(x)
    }
    #[inline(always)]
    fn not_above(self, other: Self) -> u32 {
        u32::from(self.partial_cmp(&other) != Some(Ordering::Greater))
    }
    #[inline(always)]
    fn above(self, other: Self) -> u32 {
        u32::from(self > other)
    }
    #[inline(always)]
    fn finite(self) -> u32 {
        u32::from(self.is_finite())
    }
    #[inline(always)]
    fn select(mask: u32, a: Self, b: Self) -> Self {
        if mask & 1 != 0 { a } else { b }
    }
    #[inline(always)]
    fn clamp(self, lo: Self, hi: Self) -> Self {
        f64::clamp(self, lo, hi)
    }
    #[inline(always)]
    fn lift<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> SMatrix<Self, R, C> {
        *m
    }
    #[inline(always)]
    fn gather<const R: usize, const C: usize>(
        mut f: impl FnMut(usize) -> SMatrix<f64, R, C>,
    ) -> SMatrix<Self, R, C> {
        f(0)
    }
}

/// [`Real::sin_cos`] of lanes of which one is beyond [`trig::REDUCED_MAX`] (a diverged
/// run): each lane by the scalar rule. Out of line, so that the rare path does not weigh
/// on the inlining of the kernels.
#[cold]
#[inline(never)]
fn sin_cos_lanes_beyond<const L: usize>(x: Lanes<L>) -> (Lanes<L>, Lanes<L>) {
    let (mut s, mut c) = ([0.0; L], [0.0; L]);
    for k in 0..L {
        (s[k], c[k]) = trig::sin_cos(x.0[k]);
    }
    (Lanes(s), Lanes(c))
}

/// L runs' values of one `f64` quantity, one per lane. Every operation is the `f64`
/// operation on each lane (written as lane loops, which the compiler vectorises).
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(16))]
pub struct Lanes<const L: usize>(pub [f64; L]);

impl<const L: usize> Lanes<L> {
    #[inline(always)]
    fn map(self, f: impl Fn(f64) -> f64) -> Self {
        let mut out = self.0;
        for x in out.iter_mut() {
            *x = f(*x);
        }
        Lanes(out)
    }
    #[inline(always)]
    fn zip(self, o: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        let mut out = self.0;
        for k in 0..L {
            out[k] = f(out[k], o.0[k]);
        }
        Lanes(out)
    }
    /// [`Self::zip`] for an operation SIMD types have: per 4 lanes (`four`), then lane by
    /// lane (`one`); the two must be the same IEEE operation. Written as lane loops, the
    /// operations were left to the compiler's vectoriser, which in the larger kernels
    /// packed entries across lanes (blends and shuffles): measured, four-lane evaluations
    /// of the PUMA pair -4 % instructions. Pairs of lanes stay loops (measured: per 2
    /// lanes, two-lane evaluations took 1-3 % more instructions).
    #[inline(always)]
    fn zip_simd(
        self,
        o: Self,
        four: impl Fn(wide::f64x4, wide::f64x4) -> wide::f64x4,
        one: impl Fn(f64, f64) -> f64,
    ) -> Self {
        let (a, b) = (&self.0, &o.0);
        let mut out = self.0;
        let mut k = 0;
        while k + 4 <= L {
            let x = wide::f64x4::new([a[k], a[k + 1], a[k + 2], a[k + 3]]);
            let y = wide::f64x4::new([b[k], b[k + 1], b[k + 2], b[k + 3]]);
            out[k..k + 4].copy_from_slice(&four(x, y).to_array());
            k += 4;
        }
        while k < L {
            out[k] = one(a[k], b[k]);
            k += 1;
        }
        Lanes(out)
    }
}

/// Bit k set where `test(a_k, b_k)` holds: SIMD compares and a movemask per 4 lanes
/// (`four`), then per 2 (`two`), then lane by lane (`one`); the three must be the same
/// test. Written per lane, the masks compiled to a scalar compare, a `seta` and a shift
/// per lane inside the hot functions (measured: about 2 % of a four-lane batch's
/// instructions), though not in a function of their own.
#[inline(always)]
fn lane_mask<const L: usize>(
    a: &[f64; L],
    b: &[f64; L],
    four: impl Fn(wide::f64x4, wide::f64x4) -> u32,
    two: impl Fn(wide::f64x2, wide::f64x2) -> u32,
    one: impl Fn(f64, f64) -> bool,
) -> u32 {
    let mut mask = 0;
    let mut k = 0;
    while k + 4 <= L {
        let x = wide::f64x4::new([a[k], a[k + 1], a[k + 2], a[k + 3]]);
        let y = wide::f64x4::new([b[k], b[k + 1], b[k + 2], b[k + 3]]);
        mask |= four(x, y) << k;
        k += 4;
    }
    if k + 2 <= L {
        let x = wide::f64x2::new([a[k], a[k + 1]]);
        let y = wide::f64x2::new([b[k], b[k + 1]]);
        mask |= two(x, y) << k;
        k += 2;
    }
    while k < L {
        mask |= u32::from(one(a[k], b[k])) << k;
        k += 1;
    }
    mask
}

impl<const L: usize> Default for Lanes<L> {
    #[inline(always)]
    fn default() -> Self {
        Lanes([0.0; L])
    }
}

macro_rules! lane_op {
    ($tr:ident, $f:ident, $atr:ident, $af:ident, $op:tt) => {
        impl<const L: usize> $tr for Lanes<L> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                self.zip_simd(o, |a, b| a $op b, |a, b| a $op b)
            }
        }
        impl<const L: usize> $atr for Lanes<L> {
            #[inline(always)]
            fn $af(&mut self, o: Self) {
                *self = self.zip_simd(o, |a, b| a $op b, |a, b| a $op b);
            }
        }
    };
}
lane_op!(Add, add, AddAssign, add_assign, +);
lane_op!(Sub, sub, SubAssign, sub_assign, -);
lane_op!(Mul, mul, MulAssign, mul_assign, *);
lane_op!(Div, div, DivAssign, div_assign, /);

impl<const L: usize> Mul<f64> for Lanes<L> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: f64) -> Self {
        self.map(|a| a * o)
    }
}

impl<const L: usize> Neg for Lanes<L> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.map(|a| -a)
    }
}

impl<const L: usize> Zero for Lanes<L> {
    #[inline(always)]
    fn zero() -> Self {
        Lanes([0.0; L])
    }
    fn is_zero(&self) -> bool {
        self.0.iter().all(|x| *x == 0.0)
    }
}

impl<const L: usize> One for Lanes<L> {
    #[inline(always)]
    fn one() -> Self {
        Lanes([1.0; L])
    }
}

impl<const L: usize> Real for Lanes<L> {
    const LANES: usize = {
        assert!(L >= 1 && L <= MAX_LANES);
        L
    };

    #[inline(always)]
    fn splat(x: f64) -> Self {
        Lanes([x; L])
    }
    #[inline(always)]
    fn lane(self, k: usize) -> f64 {
        self.0[k]
    }
    #[inline(always)]
    fn from_lanes(mut f: impl FnMut(usize) -> f64) -> Self {
        // Loops, not `std::array::from_fn`: measured, its closure calls are not always
        // inlined for lanes (a call per lane).
        let mut out = [0.0; L];
        for (k, x) in out.iter_mut().enumerate() {
            *x = f(k);
        }
        Lanes(out)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        self.map(f64::sqrt)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        self.map(f64::abs)
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        self.zip(other, f64::max)
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = trig::sin_cos_reduced_lanes(self);
        let mut reduced = true;
        for x in self.0 {
            reduced &= trig::reducible(x);
        }
        if reduced {
            (s, c)
        } else {
            sin_cos_lanes_beyond(self)
        }
    }
    #[inline(always)]
    fn not_above(self, other: Self) -> u32 {
        // Not (a > b): also the lanes where either is NaN.
        !self.above(other) & all_lanes::<Self>()
    }
    #[inline(always)]
    fn above(self, other: Self) -> u32 {
        lane_mask(
            &self.0,
            &other.0,
            |a, b| a.simd_gt(b).to_bitmask(),
            |a, b| a.simd_gt(b).to_bitmask(),
            |a, b| a > b,
        )
    }
    #[inline(always)]
    fn finite(self) -> u32 {
        lane_mask(
            &self.0,
            &self.0,
            |a, _| a.is_finite().to_bitmask(),
            |a, _| a.is_finite().to_bitmask(),
            |a, _| a.is_finite(),
        )
    }
    #[inline(always)]
    fn select(mask: u32, a: Self, b: Self) -> Self {
        // Per 4 lanes: the mask's bits spread to lanes and one blend (a branch per lane
        // before, or a scalar blend); the rest lane by lane.
        let mut out = b.0;
        let mut k = 0;
        while k + 4 <= L {
            let bits = wide::u64x4::new([1, 2, 4, 8]);
            let m = (wide::u64x4::splat(u64::from(mask >> k)) & bits).simd_eq(bits);
            let x = wide::f64x4::new([a.0[k], a.0[k + 1], a.0[k + 2], a.0[k + 3]]);
            let y = wide::f64x4::new([b.0[k], b.0[k + 1], b.0[k + 2], b.0[k + 3]]);
            let r = wide::f64x4::from_bits(m).select(x, y).to_array();
            out[k..k + 4].copy_from_slice(&r);
            k += 4;
        }
        while k < L {
            if mask & (1 << k) != 0 {
                out[k] = a.0[k];
            }
            k += 1;
        }
        Lanes(out)
    }
    #[inline(always)]
    fn clamp(self, lo: Self, hi: Self) -> Self {
        let mut out = self.0;
        for k in 0..L {
            out[k] = out[k].clamp(lo.0[k], hi.0[k]);
        }
        Lanes(out)
    }
    #[inline(always)]
    fn lift<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> SMatrix<Self, R, C> {
        m.map(Self::splat)
    }
    #[inline(always)]
    fn gather<const R: usize, const C: usize>(
        mut f: impl FnMut(usize) -> SMatrix<f64, R, C>,
    ) -> SMatrix<Self, R, C> {
        let mut out = SMatrix::<Self, R, C>::zeroed();
        for k in 0..L {
            let m = f(k);
            for (o, x) in out.iter_mut().zip(m.iter()) {
                o.0[k] = *x;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each lane's arithmetic is the `f64` arithmetic: same bits, including the
    /// non-associative cases and the special values.
    #[test]
    fn lanes_compute_what_f64_computes() {
        let a = [0.1, -3.5e-300, f64::INFINITY, f64::NAN];
        let b = [0.2, 7.0, -2.0, 1.0];
        let (la, lb) = (Lanes(a), Lanes(b));
        let same = |l: Lanes<4>, f: &dyn Fn(f64, f64) -> f64| {
            for k in 0..4 {
                assert_eq!(l.0[k].to_bits(), f(a[k], b[k]).to_bits(), "lane {k}");
            }
        };
        same(la + lb, &|x, y| x + y);
        same(la - lb, &|x, y| x - y);
        same(la * lb, &|x, y| x * y);
        same(la / lb, &|x, y| x / y);
        same(la.sqrt(), &|x, _| x.sqrt());
        same(la.max(lb), &|x, y| x.max(y));
        same(la.sin_cos().0, &|x, _| trig::sin_cos(x).0);
        same(la.sin_cos().1, &|x, _| trig::sin_cos(x).1);
        same(la * 3.0, &|x, _| x * 3.0);
        assert_eq!(la.not_above(lb), 0b1011);
        assert_eq!(f64::NAN.not_above(0.0), 1);
        assert_eq!(1.0.not_above(0.0), 0);
    }

    /// The masks, `select` and the four operations, whose SIMD paths go per 4 lanes (and
    /// the masks per 2) with the rest lane by lane, give each lane's `f64` result at every
    /// width, including the remainders (3, 5, 6, 7 lanes) and the special values: NaN
    /// (never above, not finite), infinities, signed zeros, subnormals.
    fn lanes_match_f64_at_width<const L: usize>() {
        let values = [
            0.1,
            f64::NAN,
            -0.0,
            f64::INFINITY,
            -3.5e-310,
            7.0,
            f64::NEG_INFINITY,
            0.0,
            -2.5,
            1e300,
        ];
        for shift in 0..values.len() {
            let a: [f64; L] = std::array::from_fn(|k| values[(k + shift) % values.len()]);
            let b: [f64; L] = std::array::from_fn(|k| values[(3 * k + shift + 1) % values.len()]);
            let (la, lb) = (Lanes(a), Lanes(b));
            let bits =
                |f: &dyn Fn(usize) -> bool| (0..L).fold(0u32, |m, k| m | (u32::from(f(k)) << k));
            assert_eq!(la.above(lb), bits(&|k| a[k] > b[k]), "above, {L} lanes");
            assert_eq!(
                la.not_above(lb),
                bits(&|k| a[k].partial_cmp(&b[k]) != Some(Ordering::Greater)),
                "not_above, {L} lanes"
            );
            assert_eq!(
                la.finite(),
                bits(&|k| a[k].is_finite()),
                "finite, {L} lanes"
            );
            for mask in [0u32, 0b1, 0b1010_0101, u32::MAX >> (32 - L), 0b0110_1001] {
                let s = Lanes::select(mask, la, lb);
                for k in 0..L {
                    let want = if mask & (1 << k) != 0 { a[k] } else { b[k] };
                    assert_eq!(
                        s.0[k].to_bits(),
                        want.to_bits(),
                        "select {mask:b}, lane {k} of {L}"
                    );
                }
            }
            type Op = fn(f64, f64) -> f64;
            let ops: [(Lanes<L>, Op); 4] = [
                (la + lb, |x, y| x + y),
                (la - lb, |x, y| x - y),
                (la * lb, |x, y| x * y),
                (la / lb, |x, y| x / y),
            ];
            for (i, (got, f)) in ops.iter().enumerate() {
                for k in 0..L {
                    let want = f(a[k], b[k]);
                    // Any NaN is a NaN (the payload of a NaN result is not specified).
                    let same = got.0[k].to_bits() == want.to_bits()
                        || (got.0[k].is_nan() && want.is_nan());
                    assert!(
                        same,
                        "operation {i}, lane {k} of {L}: {} against {want}",
                        got.0[k]
                    );
                }
            }
            let mut acc = la;
            acc += lb;
            acc -= lb;
            acc *= lb;
            acc /= lb;
            for k in 0..L {
                let want = (((a[k] + b[k]) - b[k]) * b[k]) / b[k];
                assert!(
                    acc.0[k].to_bits() == want.to_bits() || (acc.0[k].is_nan() && want.is_nan())
                );
            }
        }
    }

    #[test]
    fn masks_select_and_operations_match_f64_at_every_width() {
        lanes_match_f64_at_width::<1>();
        lanes_match_f64_at_width::<2>();
        lanes_match_f64_at_width::<3>();
        lanes_match_f64_at_width::<4>();
        lanes_match_f64_at_width::<5>();
        lanes_match_f64_at_width::<6>();
        lanes_match_f64_at_width::<7>();
        lanes_match_f64_at_width::<8>();
    }

    #[test]
    fn gather_puts_lane_k_in_lane_k() {
        let m: SMatrix<Lanes<3>, 2, 2> = Real::gather(|k| SMatrix::<f64, 2, 2>::repeat(k as f64));
        for k in 0..3 {
            assert_eq!(lane_of(&m, k), SMatrix::<f64, 2, 2>::repeat(k as f64));
        }
    }
}
