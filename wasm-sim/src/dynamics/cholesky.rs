//! A small dense Cholesky factorisation for the hot path: the n x n joint-space mass
//! matrices (capacity [`crate::dynamics::spatial::MAX_JOINTS`], run-time n) and the 6 x 6
//! Schur complement of the closed-chain KKT system ([`crate::dynamics::chain`]).
//! nalgebra's generic one is about three times slower at these sizes, mostly in the
//! multi-right-hand-side solve.
//!
//! The kernels are specialised for the common sizes through [`with_n`]. At a size fixed
//! at compile time, the column (factor) and row (substitution) steps are written out one
//! by one ([`steps`]), so that the triangular inner loops, `0..j` for step `j`, have
//! constant trip counts and unroll; the arithmetic and its order are those of the loops.

use crate::dynamics::real::{MAX_LANES, Real};
use crate::dynamics::spatial::{size, steps, with_n};
use nalgebra::{SMatrix, SVector};

/// A pivot below this fraction of the largest diagonal entry counts as singular: the
/// factorised matrix is then numerically rank deficient (about 1e-12 of its scale).
pub const PIVOT_TOLERANCE: f64 = 1e-12;

/// `A = L L^T` of the top-left `n x n` block of a symmetric positive-definite matrix of
/// capacity `CAP`, over the scalar `T` ([`Real`]: one matrix, or one per lane).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cholesky<const CAP: usize, T = f64> {
    /// Lower triangle, row-major: `rows[i][j]` for `j <= i < n`.
    rows: [[T; CAP]; CAP],
    inv_diag: [T; CAP],
    n: usize,
    /// Lanes whose last factorisation failed (bit k: lane k).
    faults: u32,
    /// Per failed lane: its first pivot that was not positive, and that pivot.
    fault_index: [usize; MAX_LANES],
    fault_pivot: [f64; MAX_LANES],
}

/// Why a factorisation failed: the first pivot `index` that was not positive (or NaN).
/// For a factorisation of lanes, `index` and `pivot` are those of the lowest failed lane,
/// `lanes` has a bit per failed lane and [`Cholesky::fault`] gives each lane's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NotPositiveDefinite {
    pub index: usize,
    pub pivot: f64,
    /// The lanes that failed: bit k for lane k (bit 0 for one matrix).
    pub lanes: u32,
}

impl<const CAP: usize, T: Real> Default for Cholesky<CAP, T> {
    fn default() -> Self {
        Self {
            rows: [[T::zero(); CAP]; CAP],
            inv_diag: [T::zero(); CAP],
            n: 0,
            faults: 0,
            fault_index: [0; MAX_LANES],
            fault_pivot: [0.0; MAX_LANES],
        }
    }
}

impl<const CAP: usize> Cholesky<CAP> {
    /// Factorises the whole `CAP x CAP` matrix; `None` if not positive definite.
    #[inline]
    pub fn new(a: &SMatrix<f64, CAP, CAP>) -> Option<Self> {
        let mut c = Self::default();
        c.factor::<CAP>(a, CAP).ok()?;
        Some(c)
    }

    /// Factorises the top-left `n x n` block (only its lower triangle is read).
    #[inline]
    pub fn new_n(a: &SMatrix<f64, CAP, CAP>, n: usize) -> Result<Self, NotPositiveDefinite> {
        let mut c = Self::default();
        c.factor_n(a, n)?;
        Ok(c)
    }

    /// `A^-1 B` for a matrix right-hand side (rows beyond n untouched).
    #[inline]
    pub fn solve_matrix<const M: usize>(&self, b: &SMatrix<f64, CAP, M>) -> SMatrix<f64, CAP, M> {
        let mut cols: [[f64; CAP]; M] = std::array::from_fn(|c| std::array::from_fn(|r| b[(r, c)]));
        self.solve_columns(&mut cols);
        let mut out = *b;
        for c in 0..M {
            for r in 0..self.n {
                out[(r, c)] = cols[c][r];
            }
        }
        out
    }
}

impl<const CAP: usize, T: Real> Cholesky<CAP, T> {
    /// Factorises the top-left `n x n` block into `self` (no copy of the factor).
    /// Lanes are factorised independently: a failed lane does not stop the others.
    #[inline]
    pub fn factor_n(
        &mut self,
        a: &SMatrix<T, CAP, CAP>,
        n: usize,
    ) -> Result<(), NotPositiveDefinite> {
        if n == CAP {
            self.factor::<CAP>(a, CAP)
        } else {
            with_n!(n, N => self.factor::<N>(a, n))
        }
    }

    /// [`Self::factor_n`] with the size fixed at compile time (`N`, see [`with_n`]): for
    /// kernels that are already specialised on the arm size.
    #[inline(always)]
    pub(crate) fn factor<const N: usize>(
        &mut self,
        a: &SMatrix<T, CAP, CAP>,
        n: usize,
    ) -> Result<(), NotPositiveDefinite> {
        let n = size::<N>(n);
        debug_assert!(n <= CAP);
        self.n = n;
        self.faults = 0;
        let scale = (0..n).fold(T::zero(), |m, i| m.max(a[(i, i)].abs()));
        let floor = scale * PIVOT_TOLERANCE;
        steps!(N, n, j => self.factor_column(a, j, n, floor));
        if self.faults == 0 {
            Ok(())
        } else {
            Err(self.first_fault())
        }
    }

    /// Step `j` of [`Self::factor`]: column `j` of `L` (`j < n`), from columns `0..j`.
    #[inline(always)]
    fn factor_column(&mut self, a: &SMatrix<T, CAP, CAP>, j: usize, n: usize, floor: T) {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= self.rows[j][k] * self.rows[j][k];
        }
        // Also rejects NaN. A failed lane goes on with a meaningless column (it is
        // reported, never used); the other lanes are unaffected.
        let bad = d.not_above(floor);
        if bad != 0 {
            self.record_faults(bad, j, d);
        }
        let rows = &mut self.rows;
        let djj = d.sqrt();
        rows[j][j] = djj;
        // 1/sqrt(d) as sqrt(d) (1/d): the square root and the division run side by side
        // instead of one after the other, on the factorisation's critical path (one run of
        // the PUMA pair 1-3 % faster, measured). Three correctly rounded operations: within
        // 1.5 ulp of the exact value, against 1 ulp for 1 / sqrt(d).
        let inv = djj * (T::one() / d);
        self.inv_diag[j] = inv;
        for i in j + 1..n {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= rows[i][k] * rows[j][k];
            }
            rows[i][j] = s * inv;
        }
    }

    #[cold]
    fn record_faults(&mut self, bad: u32, j: usize, d: T) {
        for k in 0..T::LANES {
            if bad & !self.faults & (1 << k) != 0 {
                self.fault_index[k] = j;
                self.fault_pivot[k] = d.lane(k);
            }
        }
        self.faults |= bad;
    }

    fn first_fault(&self) -> NotPositiveDefinite {
        let k = self.faults.trailing_zeros() as usize;
        NotPositiveDefinite {
            index: self.fault_index[k],
            pivot: self.fault_pivot[k],
            lanes: self.faults,
        }
    }

    /// Lane `k`'s failure in the last factorisation, if it failed.
    pub fn fault(&self, k: usize) -> Option<NotPositiveDefinite> {
        (self.faults & (1 << k) != 0).then(|| NotPositiveDefinite {
            index: self.fault_index[k],
            pivot: self.fault_pivot[k],
            lanes: self.faults,
        })
    }

    /// Size of the factorised block.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Solves `L y = b`, then `L^T x = y`, in place (`N` as in [`Self::factor`]).
    #[inline(always)]
    pub(crate) fn substitute<const N: usize>(&self, b: &mut [T; CAP]) {
        self.forward::<N>(b);
        self.backward::<N>(b);
    }

    /// Forward substitution: solves `L y = b` in place (`N` as in [`Self::factor`]).
    #[inline(always)]
    pub(crate) fn forward<const N: usize>(&self, b: &mut [T; CAP]) {
        let n = size::<N>(self.n);
        let mut x = *b;
        steps!(N, n, i => {
            let mut s = x[i];
            for k in 0..i {
                s -= self.rows[i][k] * x[k];
            }
            x[i] = s * self.inv_diag[i];
        });
        *b = x;
    }

    /// Back substitution: solves `L^T x = y` in place (`N` as in [`Self::factor`]).
    #[inline(always)]
    pub(crate) fn backward<const N: usize>(&self, b: &mut [T; CAP]) {
        let n = size::<N>(self.n);
        let mut x = *b;
        steps!(rev N, n, i => {
            let mut s = x[i];
            for k in i + 1..n {
                s -= self.rows[k][i] * x[k];
            }
            x[i] = s * self.inv_diag[i];
        });
        *b = x;
    }

    /// `x <- A^-1 x` for each of the `M` columns `x` (first n entries of each).
    #[inline]
    pub fn solve_columns<const M: usize>(&self, cols: &mut [[T; CAP]; M]) {
        if self.n == CAP {
            for x in cols.iter_mut() {
                self.substitute::<CAP>(x);
            }
        } else {
            with_n!(self.n, N => {
                for x in cols.iter_mut() {
                    self.substitute::<N>(x);
                }
            })
        }
    }

    /// `x <- A^-1 x` on the first n entries.
    #[inline(always)]
    pub fn solve_in_place(&self, x: &mut [T; CAP]) {
        if self.n == CAP {
            self.substitute::<CAP>(x)
        } else {
            with_n!(self.n, N => self.substitute::<N>(x))
        }
    }

    /// `A^-1 b` (entries beyond n are returned unchanged).
    #[inline]
    pub fn solve(&self, b: &SVector<T, CAP>) -> SVector<T, CAP> {
        let mut x: [T; CAP] = (*b).into();
        self.solve_in_place(&mut x);
        SVector::from(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::real::Lanes;
    use nalgebra::SMatrix;

    /// Backward error of a Cholesky factorisation: `|L L^T - A| <= c n eps |A|` entrywise
    /// with c a small constant (Higham, *Accuracy and Stability of Numerical Algorithms*,
    /// Thm. 10.3); 4 n eps of the largest entry covers c with room, and the computation of
    /// `1/sqrt(d)` from `sqrt(d)` and `1/d` is inside it.
    fn backward_tolerance(n: usize) -> f64 {
        4.0 * n as f64 * f64::EPSILON
    }

    /// A deterministic symmetric positive-definite `n x n` matrix in a 12 x 12 (B B^T + I/4
    /// with B's entries in [-1, 1): condition number below about 4 n^2 + 1).
    fn spd(n: usize, seed: u64) -> SMatrix<f64, 12, 12> {
        let mut state = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let b = SMatrix::<f64, 12, 12>::from_fn(|r, c| if r < n && c < n { next() } else { 0.0 });
        let mut a = b * b.transpose();
        for i in 0..n {
            a[(i, i)] += 0.25;
        }
        a
    }

    fn lower(c: &Cholesky<12>) -> SMatrix<f64, 12, 12> {
        SMatrix::from_fn(|r, k| if k <= r && r < c.n { c.rows[r][k] } else { 0.0 })
    }

    /// `L L^T = A` to the backward error, `inv_diag = 1 / L_jj`, and the solve's residual,
    /// for every size the kernels are specialised on and for the run-time path.
    #[test]
    fn factors_and_solves_spd_matrices() {
        for n in 1..=12 {
            for seed in 0..20 {
                let a = spd(n, seed);
                let c = Cholesky::new_n(&a, n).unwrap();
                let l = lower(&c);
                let scale = a.abs().max();
                let back = (l * l.transpose() - a).abs().max();
                assert!(
                    back <= backward_tolerance(n) * scale,
                    "n {n} seed {seed}: {back:e}"
                );
                for j in 0..n {
                    let rel = (c.inv_diag[j] * c.rows[j][j] - 1.0).abs();
                    // Two roundings of sqrt(d) (1/d) against sqrt(d): 3 half-ulps.
                    assert!(
                        rel <= 1.5 * f64::EPSILON,
                        "n {n} seed {seed} j {j}: {rel:e}"
                    );
                }
                let b =
                    SVector::<f64, 12>::from_fn(|i, _| if i < n { i as f64 - 3.5 } else { 7.0 });
                let x = c.solve(&b);
                assert_eq!(
                    x.rows(n, 12 - n),
                    b.rows(n, 12 - n),
                    "rows beyond n untouched"
                );
                let residual = (a * x - b).rows(0, n).abs().max();
                // A backward-stable solve: |A x - b| <= c n eps |A| |x|.
                let bound = backward_tolerance(n) * 4.0 * scale * x.rows(0, n).abs().max();
                assert!(
                    residual <= bound,
                    "n {n} seed {seed}: residual {residual:e}"
                );
            }
        }
    }

    /// The first pivot that is not positive is reported, with its index and value; a
    /// pivot that cancels to (nearly) zero counts, and so does a NaN.
    #[test]
    fn reports_the_first_failed_pivot() {
        let mut a = SMatrix::<f64, 12, 12>::identity();
        a[(2, 2)] = -1.0;
        a[(4, 4)] = -2.0;
        let e = Cholesky::new_n(&a, 6).unwrap_err();
        assert_eq!((e.index, e.pivot, e.lanes), (2, -1.0, 1));
        // [[1, 1], [1, 1]]: the second pivot is 1 - 1 = 0 (the matrix is singular).
        let mut a = SMatrix::<f64, 12, 12>::identity();
        a[(0, 1)] = 1.0;
        a[(1, 0)] = 1.0;
        assert_eq!(Cholesky::new_n(&a, 2).unwrap_err().index, 1);
        // Nearly singular: the pivot 1e-14 is below PIVOT_TOLERANCE of the diagonal's 1.
        a[(1, 1)] = 1.0 + 1e-14;
        assert_eq!(Cholesky::new_n(&a, 2).unwrap_err().index, 1);
        a[(1, 1)] = 1.0 + 1e-6;
        assert!(Cholesky::new_n(&a, 2).is_ok());
        let mut a = SMatrix::<f64, 12, 12>::identity();
        a[(3, 1)] = f64::NAN;
        a[(1, 3)] = f64::NAN;
        assert_eq!(Cholesky::new_n(&a, 5).unwrap_err().index, 3);
    }

    /// Each lane's factor and solve are its scalar ones bit for bit, and a lane that fails
    /// is reported alone, without touching the others.
    #[test]
    fn lanes_equal_their_scalar_factor_and_fail_alone() {
        for n in [6, 7, 12] {
            let mut mats: [SMatrix<f64, 12, 12>; 4] =
                std::array::from_fn(|k| spd(n, 100 + k as u64));
            mats[2][(n - 2, n - 2)] = -50.0;
            let a =
                SMatrix::<Lanes<4>, 12, 12>::from_fn(|r, c| Lanes::from_lanes(|k| mats[k][(r, c)]));
            let mut c = Cholesky::<12, Lanes<4>>::default();
            let e = c.factor_n(&a, n).unwrap_err();
            assert_eq!(e.lanes, 1 << 2);
            let scalar_fault = Cholesky::new_n(&mats[2], n).unwrap_err();
            assert_eq!(c.fault(2).map(|f| f.index), Some(scalar_fault.index));
            let b = SVector::<Lanes<4>, 12>::from_fn(|i, _| Lanes::from_lanes(|k| (i + k) as f64));
            let x = c.solve(&b);
            for k in [0, 1, 3] {
                assert_eq!(c.fault(k), None);
                let s = Cholesky::new_n(&mats[k], n).unwrap();
                for r in 0..n {
                    for j in 0..=r {
                        assert_eq!(c.rows[r][j].lane(k).to_bits(), s.rows[r][j].to_bits());
                    }
                }
                let xs = s.solve(&SVector::from_fn(|i, _| b[i].lane(k)));
                for i in 0..12 {
                    assert_eq!(
                        x[i].lane(k).to_bits(),
                        xs[i].to_bits(),
                        "n {n} lane {k} row {i}"
                    );
                }
            }
        }
    }
}
