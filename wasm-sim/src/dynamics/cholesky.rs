//! A small dense Cholesky factorisation for the hot path: the n x n joint-space mass
//! matrices (capacity [`crate::dynamics::spatial::MAX_JOINTS`], run-time n) and the 12 x 12
//! Schur complement of the closed-chain KKT system. nalgebra's generic one is about three
//! times slower at these sizes, mostly in the multi-right-hand-side solve.
//!
//! The kernels are specialised for the common sizes through [`with_n`]. At a size fixed
//! at compile time, the column (factor) and row (substitution) steps are written out one
//! by one ([`steps`]), so that the triangular inner loops, `0..j` for step `j`, have
//! constant trip counts and unroll; the arithmetic and its order are those of the loops.

use crate::dynamics::spatial::{size, steps, with_n};
use nalgebra::{SMatrix, SVector};

/// A pivot below this fraction of the largest diagonal entry counts as singular: the
/// factorised matrix is then numerically rank deficient (about 1e-12 of its scale).
pub const PIVOT_TOLERANCE: f64 = 1e-12;

/// `A = L L^T` of the top-left `n x n` block of a symmetric positive-definite matrix of
/// capacity `CAP`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cholesky<const CAP: usize> {
    /// Lower triangle, row-major: `rows[i][j]` for `j <= i < n`.
    rows: [[f64; CAP]; CAP],
    inv_diag: [f64; CAP],
    n: usize,
}

/// Why a factorisation failed: the first pivot `index` that was not positive (or NaN).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NotPositiveDefinite {
    pub index: usize,
    pub pivot: f64,
}

impl<const CAP: usize> Default for Cholesky<CAP> {
    fn default() -> Self {
        Self {
            rows: [[0.0; CAP]; CAP],
            inv_diag: [0.0; CAP],
            n: 0,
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

    /// Factorises the top-left `n x n` block into `self` (no copy of the factor).
    #[inline]
    pub fn factor_n(
        &mut self,
        a: &SMatrix<f64, CAP, CAP>,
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
        a: &SMatrix<f64, CAP, CAP>,
        n: usize,
    ) -> Result<(), NotPositiveDefinite> {
        let n = size::<N>(n);
        debug_assert!(n <= CAP);
        self.n = n;
        let scale = (0..n).fold(0.0f64, |m, i| m.max(a[(i, i)].abs()));
        let floor = PIVOT_TOLERANCE * scale;
        steps!(N, n, j => self.factor_column(a, j, n, floor)?);
        Ok(())
    }

    /// Step `j` of [`Self::factor`]: column `j` of `L` (`j < n`), from columns `0..j`.
    #[inline(always)]
    fn factor_column(
        &mut self,
        a: &SMatrix<f64, CAP, CAP>,
        j: usize,
        n: usize,
        floor: f64,
    ) -> Result<(), NotPositiveDefinite> {
        let rows = &mut self.rows;
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= rows[j][k] * rows[j][k];
        }
        // Also rejects NaN.
        if d.is_nan() || d <= floor {
            return Err(NotPositiveDefinite { index: j, pivot: d });
        }
        let djj = d.sqrt();
        rows[j][j] = djj;
        let inv = 1.0 / djj;
        self.inv_diag[j] = inv;
        for i in j + 1..n {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= rows[i][k] * rows[j][k];
            }
            rows[i][j] = s * inv;
        }
        Ok(())
    }

    /// Size of the factorised block.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Solves `L y = b`, then `L^T x = y`, in place (`N` as in [`Self::factor`]).
    #[inline(always)]
    pub(crate) fn substitute<const N: usize>(&self, b: &mut [f64; CAP]) {
        self.forward::<N>(b);
        self.backward::<N>(b);
    }

    /// Forward substitution: solves `L y = b` in place (`N` as in [`Self::factor`]).
    #[inline(always)]
    pub(crate) fn forward<const N: usize>(&self, b: &mut [f64; CAP]) {
        let n = size::<N>(self.n);
        steps!(N, n, i => {
            let mut s = b[i];
            for k in 0..i {
                s -= self.rows[i][k] * b[k];
            }
            b[i] = s * self.inv_diag[i];
        });
    }

    /// Back substitution: solves `L^T x = y` in place (`N` as in [`Self::factor`]).
    #[inline(always)]
    pub(crate) fn backward<const N: usize>(&self, b: &mut [f64; CAP]) {
        let n = size::<N>(self.n);
        steps!(rev N, n, i => {
            let mut s = b[i];
            for k in i + 1..n {
                s -= self.rows[k][i] * b[k];
            }
            b[i] = s * self.inv_diag[i];
        });
    }

    /// `x <- A^-1 x` for each of the `M` columns `x` (first n entries of each).
    #[inline]
    pub fn solve_columns<const M: usize>(&self, cols: &mut [[f64; CAP]; M]) {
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
    pub fn solve_in_place(&self, x: &mut [f64; CAP]) {
        if self.n == CAP {
            self.substitute::<CAP>(x)
        } else {
            with_n!(self.n, N => self.substitute::<N>(x))
        }
    }

    /// `A^-1 b` (entries beyond n are returned unchanged).
    #[inline]
    pub fn solve(&self, b: &SVector<f64, CAP>) -> SVector<f64, CAP> {
        let mut x: [f64; CAP] = (*b).into();
        self.solve_in_place(&mut x);
        SVector::from(x)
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
