//! Fixed-size types and the small amount of rotation algebra the scheme needs.
//!
//! Quaternions are `nalgebra::Quaternion` (Hamilton product, `R(Q1*Q2) = R(Q1) R(Q2)`),
//! used as *signed* quantities: the sign is part of the controller state (SPEC §6), so
//! they are deliberately not wrapped in `UnitQuaternion`, whose constructors pick a sign.

use nalgebra::{Matrix3, Quaternion, Rotation3, SMatrix, SVector, UnitQuaternion, Vector3};

pub type Vec3 = Vector3<f64>;
pub type Mat3 = Matrix3<f64>;
pub type Vec6 = SVector<f64, 6>;
pub type Mat6 = SMatrix<f64, 6, 6>;
pub type Vec12 = SVector<f64, 12>;
pub type Mat12 = SMatrix<f64, 12, 12>;
pub type Mat6x12 = SMatrix<f64, 6, 12>;
pub type Mat12x6 = SMatrix<f64, 12, 6>;
pub type Quat = Quaternion<f64>;

/// A rigid transform `X_A_B`: pose of frame B in frame A (rotation matrix and origin).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    pub rot: Mat3,
    pub pos: Vec3,
}

impl Frame {
    pub const IDENTITY: Frame = Frame {
        rot: Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        pos: Vector3::new(0.0, 0.0, 0.0),
    };

    pub fn new(rot: Mat3, pos: Vec3) -> Self {
        Self { rot, pos }
    }

    /// From a (unit) quaternion and a position.
    pub fn from_quat(q: &Quat, pos: Vec3) -> Self {
        Self {
            rot: quat_to_matrix(q),
            pos,
        }
    }

    /// `X_A_C = X_A_B * X_B_C`.
    #[inline]
    pub fn compose(&self, other: &Frame) -> Frame {
        Frame {
            rot: self.rot * other.rot,
            pos: self.pos + self.rot * other.pos,
        }
    }

    #[inline]
    pub fn inverse(&self) -> Frame {
        let rt = self.rot.transpose();
        Frame {
            rot: rt,
            pos: -(rt * self.pos),
        }
    }

    #[inline]
    pub fn transform_point(&self, p: &Vec3) -> Vec3 {
        self.pos + self.rot * p
    }

    /// The orientation as a unit quaternion (sign: nalgebra's choice; callers that need a
    /// particular sign flip it themselves).
    pub fn quat(&self) -> Quat {
        matrix_to_quat(&self.rot)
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

/// Unit quaternion of a rotation matrix (numerically robust branch selection).
#[inline]
pub fn matrix_to_quat(r: &Mat3) -> Quat {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r)).into_inner()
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
pub fn skew(v: &Vec3) -> Mat3 {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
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
pub fn halves(v: &Vec12) -> [Vec6; 2] {
    [
        v.fixed_rows::<6>(0).into_owned(),
        v.fixed_rows::<6>(6).into_owned(),
    ]
}

/// Stacks two 6-vectors.
#[inline]
pub fn stack(a: &Vec6, b: &Vec6) -> Vec12 {
    let mut v = Vec12::zeros();
    v.fixed_rows_mut::<6>(0).copy_from(a);
    v.fixed_rows_mut::<6>(6).copy_from(b);
    v
}

/// `[a; b]` of two 3-vectors.
#[inline]
pub fn vec6(a: &Vec3, b: &Vec3) -> Vec6 {
    Vec6::new(a.x, a.y, a.z, b.x, b.y, b.z)
}

#[inline]
pub fn lin(v: &Vec6) -> Vec3 {
    Vec3::new(v[0], v[1], v[2])
}

#[inline]
pub fn ang(v: &Vec6) -> Vec3 {
    Vec3::new(v[3], v[4], v[5])
}
