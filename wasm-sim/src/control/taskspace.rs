//! Cooperative task-space variables (1)-(7), the set-point mapping (14)-(19) and the
//! end-effector errors (21), with unit quaternions (Hamilton product).

use crate::dynamics::spatial::*;
use nalgebra::Quaternion;
use std::fmt;

/// Below this |eta_r| the relative rotation is taken as pi, where the absolute
/// orientation (4) is undefined: `Q_k = sqrt(Q_r)` then has no unique value. 1e-9
/// corresponds to a relative angle within 2e-9 rad of pi.
pub const RELATIVE_PI_TOLERANCE: f64 = 1e-9;

/// The relative rotation is pi: the absolute orientation is undefined.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AbsoluteOrientationUndefined {
    /// Relative rotation angle [rad].
    pub relative_angle: f64,
}

impl fmt::Display for AbsoluteOrientationUndefined {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "the relative rotation between the end effectors is {:.12} rad (pi): the absolute orientation (eq. 4) is undefined",
            self.relative_angle
        )
    }
}

impl std::error::Error for AbsoluteOrientationUndefined {}

/// Absolute and relative variables of the two end effectors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cooperative {
    /// p_a (1) [m].
    pub p_a: Vec3,
    /// Q_a = Q_1 * Q_k (4).
    pub q_a: Quat,
    /// p_r = p_2 - p_1 (5) [m].
    pub p_r: Vec3,
    /// Q_r = Q_1^-1 * Q_2 (7), in frame 1, with eta_r >= 0.
    pub q_r: Quat,
}

/// Eqs. (1)-(7). `Q_k` is the principal square root of `Q_r` taken with `eta_r >= 0`
/// (Property A.1).
pub fn cooperative(
    p1: &Vec3,
    q1: &Quat,
    p2: &Vec3,
    q2: &Quat,
) -> Result<Cooperative, AbsoluteOrientationUndefined> {
    let q_r = positive_scalar(q1.conjugate() * q2);
    if q_r.w < RELATIVE_PI_TOLERANCE {
        return Err(AbsoluteOrientationUndefined {
            relative_angle: quat_angle(&q_r),
        });
    }
    let q_k = quat_sqrt(&q_r, 0.0).expect("eta_r >= 0 has a root");
    Ok(Cooperative {
        p_a: (p1 + p2) * 0.5,
        q_a: q1 * q_k,
        p_r: p2 - p1,
        q_r,
    })
}

/// Desired end-effector poses.
/// (Over the scalar `T`: one run's, or one per lane of a batch.)
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EndEffectorSetpoints<T: Real = f64> {
    /// p_1d, p_2d (14)-(15) [m].
    pub p_d: [Vec3<T>; 2],
    /// Q_1d, Q_2d (18)-(19).
    pub q_d: [nalgebra::Quaternion<T>; 2],
}

/// Cooperative set-points as given by the user.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CooperativeSetpoints {
    pub p_ad: Vec3,
    pub q_ad: Quat,
    pub p_rd: Vec3,
    /// Desired relative orientation in frame 1d, normalised to eta_rd >= 0 (SPEC §3).
    pub q_rd: Quat,
}

impl CooperativeSetpoints {
    /// Normalises the quaternions (unit norm, eta_rd >= 0).
    ///
    /// At theta_rd = pi (eta_rd = 0) both signs of Q_rd satisfy eta_rd >= 0 and describe
    /// the same rotation, but (18) halves it toward opposite sides: Q_1d turns by -pi/2 or
    /// +pi/2 about k_rd. The sign given is kept (the vector part is not flipped), so the
    /// user chooses the branch; both are consistent with Q_rd.
    pub fn new(p_ad: Vec3, q_ad: Quat, p_rd: Vec3, q_rd: Quat) -> Self {
        Self {
            p_ad,
            q_ad: q_ad.normalize(),
            p_rd,
            q_rd: positive_scalar(q_rd.normalize()),
        }
    }

    /// Eqs. (14)-(19): `p_1d = p_ad - p_rd/2`, `p_2d = p_ad + p_rd/2`,
    /// `Q_1d = Q_ad * {cos(theta_rd/4), -k_rd sin(theta_rd/4)}`, `Q_2d = Q_1d * Q_rd`.
    /// With eta_rd >= 0, `{cos(theta_rd/4), k_rd sin(theta_rd/4)}` is the principal
    /// square root of Q_rd.
    pub fn end_effectors(&self) -> EndEffectorSetpoints {
        let half = quat_sqrt(&self.q_rd, 0.0).expect("eta_rd >= 0 has a root");
        let q1d = self.q_ad * half.conjugate();
        let q2d = q1d * self.q_rd;
        EndEffectorSetpoints {
            p_d: [self.p_ad - self.p_rd * 0.5, self.p_ad + self.p_rd * 0.5],
            q_d: [q1d, q2d],
        }
    }
}

/// End-effector error (21): `e_i = [p_id - p_i; R_i eps~_i^i]`. `R_i eps~_i^i` is the vector
/// part of the base-frame error `Q~_i = Q_id * Q_i^-1`, returned with it. The sign of `q`
/// (the controller's tracked sign) decides the sign of `Q~_i`.
#[inline]
pub fn ee_error(p_d: &Vec3, q_d: &Quat, p: &Vec3, q: &Quat) -> (Vec6, Quat) {
    let q_err = ee_error_quat(q_d, q);
    (vec6(&(p_d - p), &q_err.imag()), q_err)
}

/// The orientation part of (21): `Q~_i = Q_id * Q_i^-1`, over the scalar `T` (one run,
/// or one per lane: [`lane_quat`] has nalgebra's bits on each lane).
#[inline]
pub fn ee_error_quat<T: Real>(q_d: &Quaternion<T>, q: &Quaternion<T>) -> Quaternion<T> {
    lane_quat::mul(q_d, &lane_quat::conjugate(q))
}

/// Absolute orientation error angle: angle of `Q_ad * Q_a^-1`, in [0, pi].
pub fn abs_ori_err_angle(q_ad: &Quat, q_a: &Quat) -> f64 {
    quat_angle(&(q_ad * q_a.conjugate()))
}

/// Relative orientation error angle: angle of `Q_r^-1 * Q_rd`, in [0, pi].
pub fn rel_ori_err_angle(q_r: &Quat, q_rd: &Quat) -> f64 {
    quat_angle(&(q_r.conjugate() * q_rd))
}
