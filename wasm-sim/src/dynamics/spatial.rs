//! Fixed-size types and the small amount of rotation algebra the scheme needs.
//!
//! Quaternions are `nalgebra::Quaternion` (Hamilton product, `R(Q1*Q2) = R(Q1) R(Q2)`),
//! used as *signed* quantities: the sign is part of the controller state (SPEC §6), so
//! they are deliberately not wrapped in `UnitQuaternion`, whose constructors pick a sign.
//!
//! # Joint space: fixed capacity, run-time size
//! An arm has n joints, known only when its model is built (a URDF chain). Every
//! joint-space buffer has the fixed capacity [`MAX_JOINTS`] per arm and uses its first n
//! entries; the rest stay zero. So the hot path never allocates, and one compiled path
//! serves every arm. Stacked chain vectors ([`ChainVec`]) hold arm 1's n_1 entries, then
//! arm 2's n_2, like the paper's `q = [q_1; q_2]`.
//!
//! The small dense products below are written out with the summation order of nalgebra's
//! fixed-size kernels (`y_i = ((a_i0 x_0 + a_i1 x_1) + ...)`, products in the order
//! nalgebra forms them), so that a 6-joint arm gives the same bits as the 6x6 code it
//! replaced (see `tests/tests/dh_regression.rs`).

pub use crate::dynamics::real::{
    Lanes, MAX_LANES, Real, Zeroed, all_lanes, diagonal3, identity3, lane_into, lane_of,
    lanes_into, quat_gather, quat_lane,
};
use nalgebra::{Matrix3, Quaternion, Rotation3, SMatrix, SVector, UnitQuaternion, Vector3};

pub type Vec3<T = f64> = Vector3<T>;
pub type Mat3<T = f64> = Matrix3<T>;
pub type Vec6<T = f64> = SVector<T, 6>;
pub type Mat6<T = f64> = SMatrix<T, 6, 6>;
pub type Vec12<T = f64> = SVector<T, 12>;
pub type Mat12<T = f64> = SMatrix<T, 12, 12>;
pub type Mat6x12 = SMatrix<f64, 6, 12>;
pub type Mat12x6 = SMatrix<f64, 12, 6>;
pub type Quat = Quaternion<f64>;

/// Most joints of one arm: the capacity of every joint-space buffer. 10 covers 6- and
/// 7-joint arms on a linear axis, a torso lift or a 3-joint torso (a humanoid's torso and
/// arm); larger would only cost memory and cache. An arm with more joints is refused with
/// a clear error when its model is built.
pub const MAX_JOINTS: usize = 10;
/// Capacity of a stacked joint-space vector of both arms.
pub const MAX_CHAIN_DOFS: usize = 2 * MAX_JOINTS;

/// How many entries of a chain vector an entry-by-entry loop over the scalar `T` takes, for
/// a chain of `dofs` joints: the chain's own for lanes (one vector per entry; the padding
/// past them is zero), all [`MAX_CHAIN_DOFS`] for one run (a loop of fixed length, which
/// its build vectorises; a loop over the chain's entries took it 0.5 % more instructions).
#[inline(always)]
pub fn chain_entries<T: Real>(dofs: usize) -> usize {
    if T::LANES > 1 {
        dofs.min(MAX_CHAIN_DOFS)
    } else {
        MAX_CHAIN_DOFS
    }
}

/// A joint-space vector of one arm (first n entries used).
pub type JVec<T = f64> = SVector<T, MAX_JOINTS>;
/// A joint-space matrix of one arm (top-left n x n block used).
pub type JMat<T = f64> = SMatrix<T, MAX_JOINTS, MAX_JOINTS>;
/// A geometric Jacobian of one arm, 6 x n used: rows [linear; angular], world axes.
pub type Jac<T = f64> = SMatrix<T, 6, MAX_JOINTS>;
/// n x 6 used, e.g. `M^-1 J^T`.
pub type JacT<T = f64> = SMatrix<T, MAX_JOINTS, 6>;
/// Stacked joint-space vector of both arms: `[q_1 (n_1); q_2 (n_2)]`, then zeros.
pub type ChainVec<T = f64> = SVector<T, MAX_CHAIN_DOFS>;

/// One arm's joint values as the kernels read them: [`MAX_JOINTS`] entries, the first n
/// used. A [`JVec`], or an arm's window of a stacked [`ChainVec`] ([`arm_view`]), which the
/// closed chain passes without copying the arm's part out (measured: those copies were
/// about 1.5 % of a batch's instructions).
pub trait JointValues<T> {
    fn values(&self) -> &[T; MAX_JOINTS];
}

impl<T: nalgebra::Scalar> JointValues<T> for JVec<T> {
    #[inline(always)]
    fn values(&self) -> &[T; MAX_JOINTS] {
        &self.data.0[0]
    }
}

impl<T> JointValues<T> for [T; MAX_JOINTS] {
    #[inline(always)]
    fn values(&self) -> &[T; MAX_JOINTS] {
        self
    }
}

/// The [`MAX_JOINTS`] entries of a stacked chain vector from `offset` (arm 2's from n_1;
/// `offset` is clamped to [`MAX_JOINTS`], the most n_1 can be): an arm's part as a view.
/// Unlike [`arm_part`], the entries past the arm's n are the next arm's or zeros, not
/// zeros: for kernels that read the first n only.
#[inline(always)]
pub fn arm_view<T: nalgebra::Scalar>(v: &ChainVec<T>, offset: usize) -> &[T; MAX_JOINTS] {
    let all: &[T; MAX_CHAIN_DOFS] = &v.data.0[0];
    let (_, rest) = all.split_at(offset.min(MAX_JOINTS));
    match rest.first_chunk::<MAX_JOINTS>() {
        Some(window) => window,
        // MAX_CHAIN_DOFS - MAX_JOINTS >= MAX_JOINTS entries are always left.
        None => unreachable!("a chain vector holds MAX_JOINTS entries past any offset"),
    }
}

/// Evaluates `$body` with the const `$N` set to `$n` for the common arm sizes (6 and 7
/// joints) and to 0 otherwise. A kernel generic over `const N` that reads its size as
/// `let n = if N == 0 { n } else { N };` is then compiled once per common size with its
/// loops unrolled like fixed-size code, and once for every other size: one implementation
/// of each kernel, specialised by the compiler.
macro_rules! with_n {
    ($n:expr, $N:ident => $body:expr) => {
        match $n {
            6 => {
                const $N: usize = 6;
                $body
            }
            7 => {
                const $N: usize = 7;
                $body
            }
            _ => {
                const $N: usize = 0;
                $body
            }
        }
    };
}
pub(crate) use with_n;

/// The size a kernel specialised by [`with_n`] runs with.
#[inline(always)]
pub(crate) const fn size<const N: usize>(n: usize) -> usize {
    if N == 0 { n } else { N }
}

/// The largest size whose steps [`steps`] writes out (arms have at most [`MAX_JOINTS`];
/// the Cholesky kernels' own tests go to 12).
pub(crate) const MAX_UNROLLED: usize = 12;

/// Whether [`steps`] writes its steps out: natively yes (speed), in wasm32 no (size).
pub(crate) const UNROLL: bool = !cfg!(target_arch = "wasm32");

/// Runs `$body` for `$j = 0, 1, ..., n - 1` in this order (`rev`: `n - 1, ..., 0`). With the
/// size fixed at compile time (`$N > 0`, see [`with_n`]) each step is written out with a
/// constant `$j`, so the loops inside `$body` that run to `$j` have constant trip counts
/// and LLVM unrolls them (it does not unroll a triangular loop nest on its own); with
/// `$N == 0` (a size known only at run time) it is the plain loop.
///
/// On wasm32 it is always the plain loop ([`UNROLL`]): written out, the steps made the
/// browser module 42 KB larger (16 KB gzipped), and its download size is a target of
/// its own. Both forms do the same operations in the same order, so the results are
/// bit-identical (the browser still equals the native run to the last digit).
macro_rules! steps {
    ($N:ident, $n:expr, $j:ident => $body:expr) => {{
        const { assert!($N <= $crate::dynamics::spatial::MAX_UNROLLED) };
        if $N == 0 || !$crate::dynamics::spatial::UNROLL {
            for $j in 0..$n {
                $body
            }
        } else {
            $crate::dynamics::spatial::steps!(@written $N, $j => $body; 0 1 2 3 4 5 6 7 8 9 10 11)
        }
    }};
    (rev $N:ident, $n:expr, $j:ident => $body:expr) => {{
        const { assert!($N <= $crate::dynamics::spatial::MAX_UNROLLED) };
        if $N == 0 || !$crate::dynamics::spatial::UNROLL {
            for $j in (0..$n).rev() {
                $body
            }
        } else {
            $crate::dynamics::spatial::steps!(@written $N, $j => $body; 11 10 9 8 7 6 5 4 3 2 1 0)
        }
    }};
    (@written $N:ident, $j:ident => $body:expr; $($k:literal)*) => {{
        $(
            if $k < $N {
                let $j: usize = $crate::dynamics::spatial::step::<$N>($k);
                $body
            }
        )*
    }};
}
pub(crate) use steps;

/// Step `k` of [`steps`] at size `N`: `k` itself, where it is used (`k < N`). The clamp
/// only keeps rustc's constant-index lint quiet, which checks the steps `k >= N` (dead)
/// against the arrays before `N` is known; at compile-time `N` it folds to the constant.
#[inline(always)]
pub(crate) const fn step<const N: usize>(k: usize) -> usize {
    if k < N { k } else { 0 }
}

/// `J x` for the first `n` joints (6 task-space rows).
#[inline]
pub fn jac_mul<T: Real>(j: &Jac<T>, x: &(impl JointValues<T> + ?Sized), n: usize) -> Vec6<T> {
    let x = x.values();
    with_n!(n, N => jac_mul_k::<T, N>(j, x, n))
}

#[inline(always)]
pub(crate) fn jac_mul_k<T: Real, const N: usize>(
    j: &Jac<T>,
    x: &[T; MAX_JOINTS],
    n: usize,
) -> Vec6<T> {
    let n = size::<N>(n);
    // Column form (vectorises over the rows); each entry sums in order of k. Entry by
    // entry: nalgebra's column views times a scalar went through stack temporaries for
    // lanes (see `halves`). The sums are a plain array, returned as a vector at the end:
    // summed in the vector (bounds-checked indexing), they stayed on the stack for lanes,
    // a store-forwarding round trip per term (measured: 3 % of a batch's time).
    let mut y = [T::zero(); 6];
    for (r, y) in y.iter_mut().enumerate() {
        *y = j[(r, 0)] * x[0];
    }
    for k in 1..n {
        for (r, y) in y.iter_mut().enumerate() {
            *y += j[(r, k)] * x[k];
        }
    }
    Vec6::from(y)
}

/// `J^T y` (n joint rows; the rest zero).
#[inline]
pub fn jac_t_mul<T: Real>(j: &Jac<T>, y: &Vec6<T>, n: usize) -> JVec<T> {
    with_n!(n, N => jac_t_mul_k::<T, N>(j, y, n))
}

#[inline(always)]
pub(crate) fn jac_t_mul_k<T: Real, const N: usize>(j: &Jac<T>, y: &Vec6<T>, n: usize) -> JVec<T> {
    let mut out = JVec::<T>::zeroed();
    jac_t_mul_into_k::<T, N>(j, y, n, &mut out.data.0[0]);
    out
}

/// `J^T y` written into the first n entries of `out` (the rest untouched).
#[inline(always)]
pub(crate) fn jac_t_mul_into_k<T: Real, const N: usize>(
    j: &Jac<T>,
    y: &Vec6<T>,
    n: usize,
    out: &mut [T; MAX_JOINTS],
) {
    let n = size::<N>(n);
    for c in 0..n {
        let mut s = j[(0, c)] * y[0];
        for k in 1..6 {
            s += j[(k, c)] * y[k];
        }
        out[c] = s;
    }
}

/// `J B` for an n x 6 `B`: a 6 x 6 matrix.
#[inline]
pub fn jac_mul_mat<T: Real>(j: &Jac<T>, b: &JacT<T>, n: usize) -> Mat6<T> {
    with_n!(n, N => jac_mul_mat_k::<T, N>(j, b, n))
}

#[inline(always)]
pub(crate) fn jac_mul_mat_k<T: Real, const N: usize>(j: &Jac<T>, b: &JacT<T>, n: usize) -> Mat6<T> {
    let n = size::<N>(n);
    let mut out = Mat6::<T>::zeroed();
    for c in 0..6 {
        let mut col: Vec6<T> = j.fixed_view::<6, 1>(0, 0) * b[(0, c)];
        for k in 1..n {
            col += j.fixed_view::<6, 1>(0, k) * b[(k, c)];
        }
        out.set_column(c, &col);
    }
    out
}

/// `out += B^T B` for an n x 6 `B` and a symmetric `out`: the 6 x 6 Gram matrix of its
/// columns (21 sums), each entry added as `out_rc + s` (the bits of `out + B^T B`).
#[inline(always)]
pub(crate) fn jact_gram_add_k<T: Real, const N: usize>(b: &JacT<T>, n: usize, out: &mut Mat6<T>) {
    let n = size::<N>(n);
    for c in 0..6 {
        for r in c..6 {
            let mut s = b[(0, r)] * b[(0, c)];
            for k in 1..n {
                s += b[(k, r)] * b[(k, c)];
            }
            let v = out[(r, c)] + s;
            out[(r, c)] = v;
            out[(c, r)] = v;
        }
    }
}

/// `B^T x` for an n x 6 `B` and an n-vector: a 6-vector.
#[inline(always)]
pub(crate) fn jact_t_mul_k<T: Real, const N: usize>(
    b: &JacT<T>,
    x: &[T; MAX_JOINTS],
    n: usize,
) -> Vec6<T> {
    let n = size::<N>(n);
    Vec6::<T>::from_fn(|c, _| {
        let mut s = b[(0, c)] * x[0];
        for k in 1..n {
            s += b[(k, c)] * x[k];
        }
        s
    })
}

/// `B y` for an n x 6 `B` and a 6-vector: an n-vector.
#[inline]
pub fn jact_mul<T: Real>(b: &JacT<T>, y: &Vec6<T>, n: usize) -> JVec<T> {
    with_n!(n, N => jact_mul_k::<T, N>(b, y, n))
}

#[inline(always)]
pub(crate) fn jact_mul_k<T: Real, const N: usize>(b: &JacT<T>, y: &Vec6<T>, n: usize) -> JVec<T> {
    let n = size::<N>(n);
    // The sums in a plain array (see `jac_mul_k`).
    let mut out = [T::zero(); MAX_JOINTS];
    for r in 0..n {
        out[r] = b[(r, 0)] * y[0];
    }
    for k in 1..6 {
        for r in 0..n {
            out[r] += b[(r, k)] * y[k];
        }
    }
    JVec::from(out)
}

/// `M x` for the top-left n x n block.
#[inline]
pub fn jmat_mul<T: Real>(m: &JMat<T>, x: &JVec<T>, n: usize) -> JVec<T> {
    with_n!(n, N => jmat_mul_k::<T, N>(m, x, n))
}

#[inline(always)]
fn jmat_mul_k<T: Real, const N: usize>(m: &JMat<T>, x: &JVec<T>, n: usize) -> JVec<T> {
    let n = size::<N>(n);
    let mut out = JVec::<T>::zeroed();
    for r in 0..n {
        out[r] = m[(r, 0)] * x[0];
    }
    for k in 1..n {
        for r in 0..n {
            out[r] += m[(r, k)] * x[k];
        }
    }
    out
}

/// The 3 x 3 matrix with entries `e(i, j)` (written out: nalgebra's `from_fn` goes
/// through the same slow fill for lanes as its `zeros`, see [`Zeroed`]).
#[inline(always)]
fn mat3_of<T: Real>(e: impl Fn(usize, usize) -> T) -> Mat3<T> {
    Mat3::new(
        e(0, 0),
        e(0, 1),
        e(0, 2),
        e(1, 0),
        e(1, 1),
        e(1, 2),
        e(2, 0),
        e(2, 1),
        e(2, 2),
    )
}

/// `A B` for 3 x 3 matrices, written out with nalgebra's summation order
/// (`((a_i0 b_0j + a_i1 b_1j) + a_i2 b_2j)`, the same bits). nalgebra's generic product
/// is not inlined for [`Lanes`] and multiplies by its `alpha = 1` and `beta` there.
#[inline(always)]
pub fn mul3<T: Real>(a: &Mat3<T>, b: &Mat3<T>) -> Mat3<T> {
    mat3_of(|i, j| a[(i, 0)] * b[(0, j)] + a[(i, 1)] * b[(1, j)] + a[(i, 2)] * b[(2, j)])
}

/// `A B^T` for 3 x 3 matrices (as `A * B.transpose()`, the same bits).
#[inline(always)]
pub fn mul3_t<T: Real>(a: &Mat3<T>, b: &Mat3<T>) -> Mat3<T> {
    mat3_of(|i, j| a[(i, 0)] * b[(j, 0)] + a[(i, 1)] * b[(j, 1)] + a[(i, 2)] * b[(j, 2)])
}

/// `A v` for a 3 x 3 matrix (nalgebra's summation order, the same bits).
#[inline(always)]
pub fn mul3v<T: Real>(a: &Mat3<T>, v: &Vec3<T>) -> Vec3<T> {
    let e = |i: usize| a[(i, 0)] * v[0] + a[(i, 1)] * v[1] + a[(i, 2)] * v[2];
    Vec3::new(e(0), e(1), e(2))
}

/// `u v^T` (as nalgebra's `u * v.transpose()`, the same bits).
#[inline(always)]
pub fn outer3<T: Real>(u: &Vec3<T>, v: &Vec3<T>) -> Mat3<T> {
    mat3_of(|i, j| u[i] * v[j])
}

/// `R I R^T` for a symmetric `I` (an inertia to world axes): `T = R I`, then only the
/// six entries of the symmetric result, `(T R^T)_ab = T_a . R_b` for `a <= b` (45 + 30
/// flops instead of 90).
#[inline(always)]
pub fn rotate_symmetric<T: Real>(r: &Mat3<T>, i: &Mat3<T>) -> Mat3<T> {
    let t = mul3(r, i);
    let e =
        |a: usize, b: usize| t[(a, 0)] * r[(b, 0)] + t[(a, 1)] * r[(b, 1)] + t[(a, 2)] * r[(b, 2)];
    let (xx, xy, xz, yy, yz, zz) = (e(0, 0), e(0, 1), e(0, 2), e(1, 1), e(1, 2), e(2, 2));
    Mat3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz)
}

/// `a . b` over the first `n` entries (nalgebra's summation order).
#[inline]
pub fn dot_n<T: Real, const C: usize>(a: &SVector<T, C>, b: &SVector<T, C>, n: usize) -> T {
    a.rows(0, n).dot(&b.rows(0, n))
}

/// [`arm_view`], mutable: for kernels that write an arm's first n entries in place.
#[inline(always)]
pub fn arm_view_mut<T: nalgebra::Scalar>(
    v: &mut ChainVec<T>,
    offset: usize,
) -> &mut [T; MAX_JOINTS] {
    let all: &mut [T; MAX_CHAIN_DOFS] = &mut v.data.0[0];
    let (_, rest) = all.split_at_mut(offset.min(MAX_JOINTS));
    match rest.first_chunk_mut::<MAX_JOINTS>() {
        Some(window) => window,
        None => unreachable!("a chain vector holds MAX_JOINTS entries past any offset"),
    }
}

/// Arm `i`'s part of a stacked chain vector (`offset` = n_1 for arm 2, 0 for arm 1).
#[inline]
pub fn arm_part<T: Real>(v: &ChainVec<T>, offset: usize, n: usize) -> JVec<T> {
    let mut out = JVec::<T>::zeroed();
    out.rows_mut(0, n).copy_from(&v.rows(offset, n));
    out
}

/// Stacks two arms' vectors: `[a (n_1); b (n_2)]`.
#[inline]
pub fn stack_arms<T: Real>(a: &JVec<T>, n1: usize, b: &JVec<T>, n2: usize) -> ChainVec<T> {
    let mut v = ChainVec::<T>::zeroed();
    v.rows_mut(0, n1).copy_from(&a.rows(0, n1));
    v.rows_mut(n1, n2).copy_from(&b.rows(0, n2));
    v
}

/// A stacked vector from two slices (arm 1, then arm 2); `None` if they do not fit.
pub fn chain_vec(a: &[f64], b: &[f64]) -> Option<ChainVec> {
    if a.len() > MAX_JOINTS || b.len() > MAX_JOINTS {
        return None;
    }
    let mut v = ChainVec::zeroed();
    v.as_mut_slice()[..a.len()].copy_from_slice(a);
    v.as_mut_slice()[a.len()..a.len() + b.len()].copy_from_slice(b);
    Some(v)
}

/// A joint vector from a slice of at most [`MAX_JOINTS`] values (the rest zero).
pub fn jvec(a: &[f64]) -> JVec {
    let mut v = JVec::zeroed();
    for (k, x) in a.iter().take(MAX_JOINTS).enumerate() {
        v[k] = *x;
    }
    v
}

/// A rigid transform `X_A_B`: pose of frame B in frame A (rotation matrix and origin).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame<T = f64> {
    pub rot: Mat3<T>,
    pub pos: Vec3<T>,
}

impl Frame {
    pub const IDENTITY: Frame = Frame {
        rot: Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        pos: Vector3::new(0.0, 0.0, 0.0),
    };

    /// From a (unit) quaternion and a position.
    pub fn from_quat(q: &Quat, pos: Vec3) -> Self {
        Self {
            rot: quat_to_matrix(q),
            pos,
        }
    }

    /// The orientation as a unit quaternion (sign: nalgebra's choice; callers that need a
    /// particular sign flip it themselves).
    pub fn quat(&self) -> Quat {
        matrix_to_quat(&self.rot)
    }
}

impl<T: Real> Default for Frame<T> {
    fn default() -> Self {
        Self::identity()
    }
}

impl<T: Real> Frame<T> {
    pub fn new(rot: Mat3<T>, pos: Vec3<T>) -> Self {
        Self { rot, pos }
    }

    /// The identity transform.
    #[inline]
    pub fn identity() -> Self {
        Self {
            rot: identity3(),
            pos: Vec3::<T>::zeroed(),
        }
    }

    /// A model frame in every lane.
    #[inline(always)]
    pub fn lift(f: &Frame) -> Self {
        Self {
            rot: T::lift(&f.rot),
            pos: T::lift(&f.pos),
        }
    }

    /// Lane `k`.
    #[inline]
    pub fn lane(&self, k: usize) -> Frame {
        Frame {
            rot: lane_of(&self.rot, k),
            pos: lane_of(&self.pos, k),
        }
    }

    /// [`Frame::lane`], written into `out`.
    #[inline]
    pub fn lane_into(&self, k: usize, out: &mut Frame) {
        lane_into(&self.rot, k, &mut out.rot);
        lane_into(&self.pos, k, &mut out.pos);
    }

    /// `X_A_C = X_A_B * X_B_C`.
    #[inline]
    pub fn compose(&self, other: &Frame<T>) -> Frame<T> {
        Frame {
            rot: mul3(&self.rot, &other.rot),
            pos: self.pos + mul3v(&self.rot, &other.pos),
        }
    }

    /// [`Self::compose`] written into `out` (for lanes, a frame is 12 vectors: returned
    /// as a value into a field it went through a `memcpy`).
    #[inline]
    pub fn compose_into(&self, other: &Frame<T>, out: &mut Frame<T>) {
        out.rot = mul3(&self.rot, &other.rot);
        out.pos = self.pos + mul3v(&self.rot, &other.pos);
    }

    #[inline]
    pub fn inverse(&self) -> Frame<T> {
        let rt = self.rot.transpose();
        Frame {
            rot: rt,
            pos: -mul3v(&rt, &self.pos),
        }
    }

    #[inline]
    pub fn transform_point(&self, p: &Vec3<T>) -> Vec3<T> {
        self.pos + mul3v(&self.rot, p)
    }
}

/// Rotation matrix of a unit quaternion.
#[inline]
pub fn quat_to_matrix(q: &Quat) -> Mat3 {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    let (xx, yy, zz) = (x * x, y * y, z * z);
    let (xy, xz, yz) = (x * y, x * z, y * z);
    let (wx, wy, wz) = (w * x, w * y, w * z);
    Matrix3::new(
        1.0 - 2.0 * (yy + zz),
        2.0 * (xy - wz),
        2.0 * (xz + wy),
        2.0 * (xy + wz),
        1.0 - 2.0 * (xx + zz),
        2.0 * (yz - wx),
        2.0 * (xz - wy),
        2.0 * (yz + wx),
        1.0 - 2.0 * (xx + yy),
    )
}

/// Rotation about a unit `axis` by `angle` (Rodrigues).
pub fn axis_angle_matrix(axis: &Vec3, angle: f64) -> Mat3 {
    let (s, c) = angle.sin_cos();
    let k = skew(axis);
    Mat3::identity() + k * s + k * k * (1.0 - c)
}

/// `R = Rz(yaw) Ry(pitch) Rx(roll)`: the URDF `rpy` convention.
pub fn rpy_matrix(roll: f64, pitch: f64, yaw: f64) -> Mat3 {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    let rz = Mat3::new(cy, -sy, 0.0, sy, cy, 0.0, 0.0, 0.0, 1.0);
    let ry = Mat3::new(cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp);
    let rx = Mat3::new(1.0, 0.0, 0.0, 0.0, cr, -sr, 0.0, sr, cr);
    rz * ry * rx
}

/// A rotation taking the z axis to the unit vector `a` (any one of them; the smallest
/// rotation, or a half turn about x when `a = -z`).
pub fn rotation_z_to(a: &Vec3) -> Mat3 {
    let z = Vec3::z();
    let c = z.dot(a);
    if c > 1.0 - 1e-15 {
        return Mat3::identity();
    }
    if c < -1.0 + 1e-15 {
        return Mat3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
    }
    let axis = z.cross(a).normalize();
    axis_angle_matrix(&axis, c.clamp(-1.0, 1.0).acos())
}

/// Unit quaternion of a rotation matrix (numerically robust branch selection).
#[inline]
pub fn matrix_to_quat(r: &Mat3) -> Quat {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r)).into_inner()
}

/// Quaternions over the scalar `T` ([`Real`]): nalgebra's operations on `Quaternion<f64>`
/// written out in its order of operations, so that each lane has the bits of the scalar
/// computation (nalgebra's own need `SimdRealField`, which [`Lanes`] is not). Their sign
/// choices and branches are masks: a batch evaluates them in SIMD lanes instead of lane
/// by lane with the scalar code (measured, those per-lane conversions were about 5 % of a
/// batch's time).
pub mod lane_quat {
    use super::*;

    /// Coordinates `[i, j, k, w]` (nalgebra's storage order).
    #[inline(always)]
    fn of<T: Real>(w: T, i: T, j: T, k: T) -> Quaternion<T> {
        Quaternion::from(nalgebra::Vector4::new(i, j, k, w))
    }

    /// `a` where bit `k` of `mask` is set, else `b`, per lane.
    #[inline(always)]
    pub fn select<T: Real>(mask: u32, a: &Quaternion<T>, b: &Quaternion<T>) -> Quaternion<T> {
        Quaternion::from(a.coords.zip_map(&b.coords, |x, y| T::select(mask, x, y)))
    }

    /// [`matrix_to_quat`]: nalgebra's `UnitQuaternion::from_rotation_matrix` (four cases
    /// by the trace and the diagonal). Each case that some lane takes is evaluated for all
    /// lanes and kept where its mask is set (one case for every lane, as a rule).
    #[inline(always)]
    pub fn from_rotation<T: Real>(m: &Mat3<T>) -> Quaternion<T> {
        if T::LANES == 1 {
            // One run takes its one case by a branch (the masks and selects below cost
            // it 0.7 % of its instructions); `tests/batch_lanes.rs` checks the two agree.
            return quat_gather(|k| matrix_to_quat(&lane_of(m, k)));
        }
        let (one, two, quarter) = (T::one(), T::splat(2.0), T::splat(0.25));
        let all = all_lanes::<T>();
        let tr = m[(0, 0)] + m[(1, 1)] + m[(2, 2)];
        let c0 = tr.above(T::zero());
        let c1 = all & !c0 & m[(0, 0)].above(m[(1, 1)]) & m[(0, 0)].above(m[(2, 2)]);
        let c2 = all & !c0 & !c1 & m[(1, 1)].above(m[(2, 2)]);
        let c3 = all & !(c0 | c1 | c2);
        let mut q = of(T::zero(), T::zero(), T::zero(), T::zero());
        if c0 != 0 {
            let d = (tr + one).sqrt() * two;
            let v = of(
                quarter * d,
                (m[(2, 1)] - m[(1, 2)]) / d,
                (m[(0, 2)] - m[(2, 0)]) / d,
                (m[(1, 0)] - m[(0, 1)]) / d,
            );
            q = select(c0, &v, &q);
        }
        if c1 != 0 {
            let d = (one + m[(0, 0)] - m[(1, 1)] - m[(2, 2)]).sqrt() * two;
            let v = of(
                (m[(2, 1)] - m[(1, 2)]) / d,
                quarter * d,
                (m[(0, 1)] + m[(1, 0)]) / d,
                (m[(0, 2)] + m[(2, 0)]) / d,
            );
            q = select(c1, &v, &q);
        }
        if c2 != 0 {
            let d = (one + m[(1, 1)] - m[(0, 0)] - m[(2, 2)]).sqrt() * two;
            let v = of(
                (m[(0, 2)] - m[(2, 0)]) / d,
                (m[(0, 1)] + m[(1, 0)]) / d,
                quarter * d,
                (m[(1, 2)] + m[(2, 1)]) / d,
            );
            q = select(c2, &v, &q);
        }
        if c3 != 0 {
            let d = (one + m[(2, 2)] - m[(0, 0)] - m[(1, 1)]).sqrt() * two;
            let v = of(
                (m[(1, 0)] - m[(0, 1)]) / d,
                (m[(0, 2)] + m[(2, 0)]) / d,
                (m[(1, 2)] + m[(2, 1)]) / d,
                quarter * d,
            );
            q = select(c3, &v, &q);
        }
        q
    }

    /// `a * b` (nalgebra's Hamilton product).
    #[inline(always)]
    pub fn mul<T: Real>(a: &Quaternion<T>, b: &Quaternion<T>) -> Quaternion<T> {
        let (a, b) = (&a.coords, &b.coords);
        of(
            a[3] * b[3] - a[0] * b[0] - a[1] * b[1] - a[2] * b[2],
            a[3] * b[0] + a[0] * b[3] + a[1] * b[2] - a[2] * b[1],
            a[3] * b[1] - a[0] * b[2] + a[1] * b[3] + a[2] * b[0],
            a[3] * b[2] + a[0] * b[1] - a[1] * b[0] + a[2] * b[3],
        )
    }

    /// `-q`.
    #[inline(always)]
    pub fn neg<T: Real>(q: &Quaternion<T>) -> Quaternion<T> {
        Quaternion::from(-q.coords)
    }

    /// The conjugate `{w, -v}`.
    #[inline(always)]
    pub fn conjugate<T: Real>(q: &Quaternion<T>) -> Quaternion<T> {
        let c = &q.coords;
        of(c[3], -c[0], -c[1], -c[2])
    }

    /// `q . r` (nalgebra's order for 4-vectors: `(q0 r0 + q2 r2) + (q1 r1 + q3 r3)`).
    #[inline(always)]
    pub fn dot<T: Real>(q: &Quaternion<T>, r: &Quaternion<T>) -> T {
        let (q, r) = (&q.coords, &r.coords);
        (q[0] * r[0] + q[2] * r[2]) + (q[1] * r[1] + q[3] * r[3])
    }

    /// [`positive_scalar`].
    #[inline(always)]
    pub fn positive_scalar<T: Real>(q: &Quaternion<T>) -> Quaternion<T> {
        select(T::zero().above(q.coords[3]), &neg(q), q)
    }

    /// [`same_hemisphere`].
    #[inline(always)]
    pub fn same_hemisphere<T: Real>(q: &Quaternion<T>, reference: &Quaternion<T>) -> Quaternion<T> {
        select(T::zero().above(dot(q, reference)), &neg(q), q)
    }

    /// [`rotation_vector`] (its half angle [`quat_half_angle`]: `s / w` in SIMD lanes when
    /// every lane's is small, as the drift's is in a regulated run; else lane by lane).
    #[inline(always)]
    pub fn rotation_vector<T: Real>(q: &Quaternion<T>) -> Vec3<T> {
        let q = positive_scalar(q);
        let c = &q.coords;
        let s = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
        let t = s / c[3];
        // 0 <= t < 2^-27 (not a NaN, not the -inf of a w of -0).
        let small = T::splat(HALF_ANGLE_RATIO_MAX).above(t) & !T::zero().above(t);
        let angle = if small == all_lanes::<T>() {
            t
        } else {
            T::from_lanes(|k| quat_half_angle(s.lane(k), c[3].lane(k)))
        };
        let f = T::splat(2.0) * angle / s;
        let v = Vec3::new(c[0] * f, c[1] * f, c[2] * f);
        let tiny = T::splat(1e-300).above(s);
        v.map(|x| T::select(tiny, T::zero(), x))
    }
}

/// Rotation angle of a unit quaternion, in [0, pi], independent of its sign.
#[inline]
pub fn quat_angle(q: &Quat) -> f64 {
    2.0 * q.imag().norm().atan2(q.w.abs())
}

/// `q` or `-q`, whichever has a non-negative scalar part.
#[inline]
pub fn positive_scalar(q: Quat) -> Quat {
    if q.w < 0.0 { -q } else { q }
}

/// `q` flipped, if needed, into the hemisphere of `reference` (`q . reference >= 0`).
#[inline]
pub fn same_hemisphere(q: Quat, reference: &Quat) -> Quat {
    if q.dot(reference) < 0.0 { -q } else { q }
}

/// The principal square root `Q_x` with `Q_x * Q_x = q` and `eta_x >= 0`
/// (Property A.1). Returns `None` for `q = {-1, 0}` (rotation by pi with `eta = -1`
/// after normalisation, or any `eta <= -1 + tol`), where no unique root exists.
pub fn quat_sqrt(q: &Quat, tol: f64) -> Option<Quat> {
    let eta = q.w;
    if eta + 1.0 <= tol {
        return None;
    }
    let eta_x = ((1.0 + eta) / 2.0).sqrt();
    Some(Quat::from_parts(eta_x, q.imag() / (2.0 * eta_x)))
}

/// Skew-symmetric matrix S(v) with S(v) w = v x w.
#[inline]
pub fn skew<T: Real>(v: &Vec3<T>) -> Mat3<T> {
    let o = T::zero();
    Matrix3::new(o, -v.z, v.y, v.z, o, -v.x, -v.y, v.x, o)
}

/// `2^-27`: below it `s / w` is the half angle of [`quat_half_angle`].
pub const HALF_ANGLE_RATIO_MAX: f64 = 1.0 / 134_217_728.0;

/// The half angle `atan2(s, w)` of a unit quaternion `{w, v}` with `s = |v| >= 0` and
/// `w >= 0`: `s / w` when that ratio `t` is below [`HALF_ANGLE_RATIO_MAX`] (`2^-27`), else
/// the platform's `atan2`.
///
/// Why: `atan(t) = t (1 - t^2/3 + ..)` and `t^2/3 < 2^-55.6` there, at most 1/6 of an ulp
/// of `t`; with the one rounding of `s / w` the result is within 2/3 ulp of the exact
/// angle (fdlibm's `atan`, and Rust's `libm` port in wasm32, return `t` itself there). A
/// regulated run's drift rotation is that small evaluation after evaluation, and a batch
/// then divides in SIMD lanes instead of calling `atan2` lane by lane (2 % of a four-lane
/// sweep's instructions). `tests/batch_lanes.rs` checks the bound against libm, and the
/// lanes against this function.
#[inline(always)]
pub fn quat_half_angle(s: f64, w: f64) -> f64 {
    let t = s / w;
    if (0.0..HALF_ANGLE_RATIO_MAX).contains(&t) {
        t
    } else {
        s.atan2(w)
    }
}

/// Rotation vector (axis times angle, [rad]) of a unit quaternion, taken with eta >= 0.
pub fn rotation_vector(q: &Quat) -> Vec3 {
    let q = positive_scalar(*q);
    let s = q.imag().norm();
    if s < 1e-300 {
        return Vec3::zeroed();
    }
    q.imag() * (2.0 * quat_half_angle(s, q.w) / s)
}

/// Converts a wire quaternion, normalising it (validation has bounded its norm).
pub fn quat_from_wire(q: &coopsim_api::Quat) -> Quat {
    Quat::new(q.w, q.x, q.y, q.z).normalize()
}

pub fn vec3(a: &[f64; 3]) -> Vec3 {
    Vec3::new(a[0], a[1], a[2])
}

pub fn frame_from_wire(p: &coopsim_api::Pose) -> Frame {
    Frame::from_quat(&quat_from_wire(&p.orientation), vec3(&p.position))
}

/// Splits a stacked 12-vector into its two 6-vector halves.
#[inline]
pub fn halves<T: Real>(v: &Vec12<T>) -> [Vec6<T>; 2] {
    // Entry by entry: nalgebra's `fixed_rows().into_owned()` built the copies through
    // overlapping stack temporaries (for lanes, a store-forwarding stall per entry:
    // measured, most of the time of `ChainData::j_t_into`).
    let half = |o: usize| Vec6::<T>::new(v[o], v[o + 1], v[o + 2], v[o + 3], v[o + 4], v[o + 5]);
    [half(0), half(6)]
}

/// Stacks two 6-vectors.
#[inline]
pub fn stack<T: Real>(a: &Vec6<T>, b: &Vec6<T>) -> Vec12<T> {
    // Entry by entry (see `halves`).
    let mut v = Vec12::<T>::zeroed();
    for r in 0..6 {
        v[r] = a[r];
        v[6 + r] = b[r];
    }
    v
}

/// `[a; b]` of two 3-vectors.
#[inline]
pub fn vec6<T: Real>(a: &Vec3<T>, b: &Vec3<T>) -> Vec6<T> {
    Vec6::<T>::new(a.x, a.y, a.z, b.x, b.y, b.z)
}

#[inline]
pub fn lin<T: Real>(v: &Vec6<T>) -> Vec3<T> {
    Vec3::<T>::new(v[0], v[1], v[2])
}

#[inline]
pub fn ang<T: Real>(v: &Vec6<T>) -> Vec3<T> {
    Vec3::<T>::new(v[3], v[4], v[5])
}
