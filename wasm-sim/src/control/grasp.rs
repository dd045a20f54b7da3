//! Grasp algebra (10)-(11) for general virtual sticks, matrix-free.
//!
//! With `r_i = p_i - p_o` (object point to tool origin i, world axes) and
//! `G_i = [[I, 0], [S(r_i), I]]` (wrench at tool i to wrench at the object point):
//!
//! * `W = [G_1 G_2]`                     (10): `h_ext = W h`
//! * `W^+ = 1/2 [G_1^-1; G_2^-1]`         a non-squeezing right inverse of W
//! * `V = [G_1^-1; -G_2^-1]`              spans the null space of W
//! * `V^+ = 1/2 [G_1, -G_2]`              `h_int = V^+ h`
//!
//! `[W; V^+]` is the exact inverse of `[W^+ V]` (SPEC §4). The Moore-Penrose pseudoinverse
//! is deliberately not used: for `r_i != 0` it creates internal forces.

use crate::dynamics::spatial::*;

/// The two virtual sticks `r_1`, `r_2` (world axes, m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grasp<T = f64> {
    pub r: [Vec3<T>; 2],
}

impl<T: Real> Default for Grasp<T> {
    fn default() -> Self {
        Self {
            r: [Vec3::zeroed(); 2],
        }
    }
}

/// Explicit matrices of the grasp algebra (for tests and users; the simulation uses the
/// matrix-free products of [`Grasp`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspMatrices {
    pub w: Mat6x12,
    pub w_pinv: Mat12x6,
    pub v: Mat12x6,
    pub v_pinv: Mat6x12,
}

impl<T: Real> Grasp<T> {
    pub fn new(r1: Vec3<T>, r2: Vec3<T>) -> Self {
        Self { r: [r1, r2] }
    }

    /// Lane `k`'s sticks.
    pub fn lane(&self, k: usize) -> Grasp {
        Grasp {
            r: self.r.each_ref().map(|r| lane_of(r, k)),
        }
    }

    /// `G_i x`: a wrench at tool i moved to the object point.
    #[inline]
    pub fn g(&self, i: usize, x: &Vec6<T>) -> Vec6<T> {
        let f = lin(x);
        vec6(&f, &(ang(x) + self.r[i].cross(&f)))
    }

    /// `G_i^-1 x`: a wrench at the object point moved to tool i.
    #[inline]
    pub fn g_inv(&self, i: usize, x: &Vec6<T>) -> Vec6<T> {
        let f = lin(x);
        vec6(&f, &(ang(x) - self.r[i].cross(&f)))
    }

    /// `G_i^T v_o`: the twist of tool i for the object twist `v_o` at the object point.
    #[inline]
    pub fn g_t(&self, i: usize, v: &Vec6<T>) -> Vec6<T> {
        let w = ang(v);
        vec6(&(lin(v) + w.cross(&self.r[i])), &w)
    }

    /// `G_i^-T v_i`: the object twist for the twist `v_i` of tool i.
    #[inline]
    pub fn g_inv_t(&self, i: usize, v: &Vec6<T>) -> Vec6<T> {
        let w = ang(v);
        vec6(&(lin(v) - w.cross(&self.r[i])), &w)
    }

    /// `h_ext = W h` (10).
    #[inline]
    pub fn w(&self, h: &Vec12<T>) -> Vec6<T> {
        let [h1, h2] = halves(h);
        self.g(0, &h1) + self.g(1, &h2)
    }

    /// `W^+ x`.
    #[inline]
    pub fn w_pinv(&self, x: &Vec6<T>) -> Vec12<T> {
        stack(&self.g_inv(0, x), &self.g_inv(1, x)) * T::splat(0.5)
    }

    /// `W^T v_o`: the tool twists of a rigidly grasped object moving with `v_o`.
    #[inline]
    pub fn w_t(&self, v: &Vec6<T>) -> Vec12<T> {
        stack(&self.g_t(0, v), &self.g_t(1, v))
    }

    /// `V y`.
    #[inline]
    pub fn v(&self, y: &Vec6<T>) -> Vec12<T> {
        stack(&self.g_inv(0, y), &(-self.g_inv(1, y)))
    }

    /// `h_int = V^+ h`.
    #[inline]
    pub fn v_pinv(&self, h: &Vec12<T>) -> Vec6<T> {
        let [h1, h2] = halves(h);
        (self.g(0, &h1) - self.g(1, &h2)) * T::splat(0.5)
    }

    /// The kinetostatic filter of (24): `(W^+ W + V Sigma V^+) u`.
    #[inline]
    pub fn filter(&self, sigma: &Vec6<T>, u: &Vec12<T>) -> Vec12<T> {
        self.w_pinv(&self.w(u)) + self.v(&sigma.component_mul(&self.v_pinv(u)))
    }
}

impl Grasp {
    /// The explicit matrices.
    pub fn matrices(&self) -> GraspMatrices {
        let mut w = Mat6x12::zeroed();
        let mut w_pinv = Mat12x6::zeroed();
        let mut v = Mat12x6::zeroed();
        let mut v_pinv = Mat6x12::zeroed();
        for k in 0..12 {
            let mut e = Vec12::zeroed();
            e[k] = 1.0;
            w.set_column(k, &self.w(&e));
            v_pinv.set_column(k, &self.v_pinv(&e));
        }
        for k in 0..6 {
            let mut e = Vec6::zeroed();
            e[k] = 1.0;
            w_pinv.set_column(k, &self.w_pinv(&e));
            v.set_column(k, &self.v(&e));
        }
        GraspMatrices {
            w,
            w_pinv,
            v,
            v_pinv,
        }
    }
}
