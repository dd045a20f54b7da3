//! A small dense Cholesky factorisation for the fixed sizes of the hot path (6 and 12).
//! nalgebra's generic one is about three times slower at these sizes, mostly in the
//! multi-right-hand-side solve.

use nalgebra::{SMatrix, SVector};

/// A pivot below this fraction of the largest diagonal entry counts as singular: the
/// factorised matrix is then numerically rank deficient (about 1e-12 of its scale).
pub const PIVOT_TOLERANCE: f64 = 1e-12;

/// `A = L L^T` of a symmetric positive-definite `N x N` matrix.
#[derive(Debug, Clone, Copy)]
pub struct Cholesky<const N: usize> {
    /// Lower triangle, row-major: `l[i][j]` for `j <= i`.
    l: [[f64; N]; N],
    inv_diag: [f64; N],
}

impl<const N: usize> Cholesky<N> {
    /// Factorises `a` (only its lower triangle is read); `None` if not positive definite.
    #[inline]
    pub fn new(a: &SMatrix<f64, N, N>) -> Option<Self> {
        let mut l = [[0.0; N]; N];
        let mut inv_diag = [0.0; N];
        let scale = (0..N).fold(0.0f64, |m, i| m.max(a[(i, i)].abs()));
        let floor = PIVOT_TOLERANCE * scale;
        for j in 0..N {
            let mut d = a[(j, j)];
            for k in 0..j {
                d -= l[j][k] * l[j][k];
            }
            // Also rejects NaN.
            if d.is_nan() || d <= floor {
                return None;
            }
            let djj = d.sqrt();
            l[j][j] = djj;
            let inv = 1.0 / djj;
            inv_diag[j] = inv;
            for i in j + 1..N {
                let mut s = a[(i, j)];
                for k in 0..j {
                    s -= l[i][k] * l[j][k];
                }
                l[i][j] = s * inv;
            }
        }
        Some(Self { l, inv_diag })
    }

    /// Solves `L y = b` in place.
    #[inline]
    fn forward(&self, b: &mut [f64; N]) {
        for i in 0..N {
            let mut s = b[i];
            for k in 0..i {
                s -= self.l[i][k] * b[k];
            }
            b[i] = s * self.inv_diag[i];
        }
    }

    /// Solves `L^T x = y` in place.
    #[inline]
    fn backward(&self, b: &mut [f64; N]) {
        for i in (0..N).rev() {
            let mut s = b[i];
            for k in i + 1..N {
                s -= self.l[k][i] * b[k];
            }
            b[i] = s * self.inv_diag[i];
        }
    }

    /// `A^-1 b`.
    #[inline]
    pub fn solve(&self, b: &SVector<f64, N>) -> SVector<f64, N> {
        let mut x: [f64; N] = (*b).into();
        self.forward(&mut x);
        self.backward(&mut x);
        SVector::from(x)
    }

    /// `A^-1 B` for a matrix right-hand side.
    #[inline]
    pub fn solve_matrix<const M: usize>(&self, b: &SMatrix<f64, N, M>) -> SMatrix<f64, N, M> {
        let mut out = SMatrix::<f64, N, M>::zeros();
        for c in 0..M {
            let mut x: [f64; N] = std::array::from_fn(|r| b[(r, c)]);
            self.forward(&mut x);
            self.backward(&mut x);
            for r in 0..N {
                out[(r, c)] = x[r];
            }
        }
        out
    }
}
