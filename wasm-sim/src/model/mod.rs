//! Arm models: a serial chain of n joints (revolute or prismatic) carrying one rigid body
//! each, built once from a DH table ([`dh`]), a URDF chain ([`urdf`]) or a built-in robot
//! ([`builtin`]), and the compile step that turns a whole scenario into a
//! [`crate::Simulation`] ([`compile`], with the inverse-kinematics set-up in [`ik`]).
//!
//! The model is immutable; everything computed at a state lives in
//! [`crate::dynamics::arm::ArmKinematics`].

pub mod builtin;
pub mod compile;
pub mod dh;
pub mod ik;
pub mod urdf;

use crate::dynamics::spatial::*;

/// How a joint moves its body.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum JointType {
    /// Rotation about the joint axis [rad].
    #[default]
    Revolute,
    /// Translation along the joint axis [m].
    Prismatic,
}

impl JointType {
    pub fn as_str(self) -> &'static str {
        match self {
            JointType::Revolute => "revolute",
            JointType::Prismatic => "prismatic",
        }
    }
}

/// Where a joint sits and how its motion composes with it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointGeometry {
    /// Standard DH, from the previous body's (DH) frame:
    /// `Rz(q + offset) Tz(d) Tx(a) Rx(alpha)` (revolute) or
    /// `Rz(offset) Tz(q + d) Tx(a) Rx(alpha)` (prismatic). The axis is the z axis of the
    /// previous frame.
    Dh {
        a: f64,
        d: f64,
        alpha: f64,
        offset: f64,
        cos_alpha: f64,
        sin_alpha: f64,
    },
    /// A fixed transform from the previous body's frame to the joint frame, then the motion
    /// about (along) the joint frame's z axis: `X_prev_joint Rz(q)` or `X_prev_joint Tz(q)`.
    /// URDF joints take this form: their body frames are rotated so that the joint axis
    /// is z (see [`urdf`]).
    AxisZ { origin: Frame },
}

impl Default for JointGeometry {
    fn default() -> Self {
        JointGeometry::AxisZ {
            origin: Frame::IDENTITY,
        }
    }
}

/// `d` of a DH joint at `q`: the joint variable adds to `d` (prismatic) or not (revolute,
/// where it adds to `theta`: [`Joint::angle`]).
#[inline(always)]
fn dh_offset<T: Real>(kind: JointType, q: T, d: f64) -> T {
    match kind {
        JointType::Revolute => T::splat(d),
        JointType::Prismatic => q + T::splat(d),
    }
}

/// One joint of the chain.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Joint {
    pub kind: JointType,
    pub geometry: JointGeometry,
    /// Position limits `[lower, upper]` [rad, m]: reported when left, never enforced.
    pub limits: Option<[f64; 2]>,
}

impl Joint {
    /// A DH joint.
    pub fn dh(kind: JointType, a: f64, d: f64, alpha: f64, offset: f64) -> Self {
        Self {
            kind,
            geometry: JointGeometry::Dh {
                a,
                d,
                alpha,
                offset,
                cos_alpha: alpha.cos(),
                sin_alpha: alpha.sin(),
            },
            limits: None,
        }
    }

    /// The angle whose sine and cosine [`Joint::transform_sc`] and [`Joint::advance_sc`]
    /// take: `theta = q + offset` of a revolute DH joint, the constant `theta = offset` of a
    /// prismatic one, the joint variable of a revolute joint in AxisZ form (0 for a
    /// prismatic one, whose sine and cosine are not used).
    #[inline(always)]
    pub fn angle<T: Real>(&self, q: T) -> T {
        match (self.geometry, self.kind) {
            (JointGeometry::Dh { offset, .. }, JointType::Revolute) => q + T::splat(offset),
            (JointGeometry::Dh { offset, .. }, JointType::Prismatic) => T::splat(offset),
            (JointGeometry::AxisZ { .. }, JointType::Revolute) => q,
            (JointGeometry::AxisZ { .. }, JointType::Prismatic) => T::zero(),
        }
    }

    /// `X_prev_body(q)`: the pose of this joint's body in the previous body's frame.
    #[inline(always)]
    pub fn transform<T: Real>(&self, q: T) -> Frame<T> {
        let (s, c) = self.angle(q).sin_cos();
        self.transform_sc(q, s, c)
    }

    /// [`Joint::transform`] with `(st, ct)` the sine and cosine of [`Joint::angle`]`(q)`.
    #[inline(always)]
    pub fn transform_sc<T: Real>(&self, q: T, st: T, ct: T) -> Frame<T> {
        match self.geometry {
            JointGeometry::Dh {
                a,
                d,
                cos_alpha: ca,
                sin_alpha: sa,
                ..
            } => {
                let d = dh_offset(self.kind, q, d);
                let (sa, ca) = (T::splat(sa), T::splat(ca));
                Frame {
                    rot: Mat3::new(
                        ct,
                        -st * ca,
                        st * sa,
                        st,
                        ct * ca,
                        -ct * sa,
                        T::zero(),
                        sa,
                        ca,
                    ),
                    pos: Vec3::new(ct * a, st * a, d),
                }
            }
            JointGeometry::AxisZ { origin } => match self.kind {
                JointType::Revolute => {
                    let (s, c) = (st, ct);
                    let r = &T::lift(&origin.rot);
                    let c0 = r.column(0) * c + r.column(1) * s;
                    let c1 = r.column(1) * c - r.column(0) * s;
                    Frame {
                        rot: Mat3::from_columns(&[c0, c1, r.column(2).into_owned()]),
                        pos: T::lift(&origin.pos),
                    }
                }
                JointType::Prismatic => {
                    let origin = Frame::<T>::lift(&origin);
                    Frame {
                        rot: origin.rot,
                        pos: origin.pos + origin.rot.column(2) * q,
                    }
                }
            },
        }
    }

    /// `X_W_body = X_W_prev X_prev_body(q)` from the previous body's pose `x`: the same
    /// frame as `x.compose(&self.transform(q))`. A DH joint is applied as two column
    /// rotations of `x`'s axes, `R Rz(theta)` then `(.) Rx(alpha)`, and the offset
    /// `p + a x_body + d z_prev` (48 flops instead of the 63 of a general composition);
    /// the other forms compose.
    ///
    /// # Equations
    /// With `R = [c0 c1 c2]` and `T = Rz(theta) Tz(d) Tx(a) Rx(alpha)`:
    /// `c0' = ct c0 + st c1`, `t = ct c1 - st c0`, `c1' = ca t + sa c2`,
    /// `c2' = ca c2 - sa t`, `p' = p + a c0' + d c2`.
    #[inline(always)]
    pub fn advance<T: Real>(&self, x: &Frame<T>, q: T) -> Frame<T> {
        let (s, c) = self.angle(q).sin_cos();
        self.advance_sc(x, q, s, c)
    }

    /// [`Joint::advance`] with `(st, ct)` the sine and cosine of [`Joint::angle`]`(q)`
    /// (forward kinematics computes those of all joints at once).
    #[inline(always)]
    pub fn advance_sc<T: Real>(&self, x: &Frame<T>, q: T, st: T, ct: T) -> Frame<T> {
        let mut out = Frame::identity();
        self.advance_sc_into(x, q, st, ct, &mut out);
        out
    }

    /// [`Joint::advance_sc`] written into `out`: each joint form stores its frame there
    /// itself, so that a frame of lanes is not built on the stack and copied (the two
    /// forms' results met in one value did that, with a `memcpy` per joint).
    #[inline(always)]
    pub fn advance_sc_into<T: Real>(&self, x: &Frame<T>, q: T, st: T, ct: T, out: &mut Frame<T>) {
        match self.geometry {
            JointGeometry::Dh {
                a,
                d,
                cos_alpha: ca,
                sin_alpha: sa,
                ..
            } => {
                let d = dh_offset(self.kind, q, d);
                let (sa, ca) = (T::splat(sa), T::splat(ca));
                let r = &x.rot;
                let (c1, c2) = (r.column(1), r.column(2));
                let c0 = r.column(0) * ct + c1 * st;
                let t = c1 * ct - r.column(0) * st;
                let c1 = t * ca + c2 * sa;
                let c2 = c2 * ca - t * sa;
                out.pos = x.pos + c0 * T::splat(a) + r.column(2) * d;
                out.rot = Mat3::from_columns(&[c0, c1, c2]);
            }
            JointGeometry::AxisZ { .. } => {
                let step = self.transform_sc(q, st, ct);
                out.rot = mul3(&x.rot, &step.rot);
                out.pos = x.pos + mul3v(&x.rot, &step.pos);
            }
        }
    }
}

/// The rigid body a joint moves (URDF: its child link and every link merged into it).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Body {
    /// Mass [kg] (0 for a massless body).
    pub mass: f64,
    /// Centre of mass in the body frame [m].
    pub com: Vec3,
    /// Inertia about the centre of mass, body-frame axes [kg m^2].
    pub inertia: Mat3,
}

impl Body {
    /// The body of two rigidly joined bodies, both given in this body's frame.
    pub fn merged(&self, other: &Body) -> Body {
        let mass = self.mass + other.mass;
        if mass <= 0.0 {
            return Body {
                mass: 0.0,
                com: Vec3::zeros(),
                inertia: self.inertia + other.inertia,
            };
        }
        let com = (self.com * self.mass + other.com * other.mass) / mass;
        let shifted = |b: &Body| {
            let d = b.com - com;
            b.inertia + (Mat3::identity() * d.norm_squared() - d * d.transpose()) * b.mass
        };
        Body {
            mass,
            com,
            inertia: shifted(self) + shifted(other),
        }
    }

    /// This body expressed in another frame: `x` is the pose of this body's frame there.
    pub fn transformed(&self, x: &Frame) -> Body {
        Body {
            mass: self.mass,
            com: x.transform_point(&self.com),
            inertia: x.rot * self.inertia * x.rot.transpose(),
        }
    }
}

/// Where an arm model came from (for messages and the result's `arms[i].model`).
#[derive(Debug, Clone, PartialEq)]
pub enum ArmSource {
    Dh,
    Urdf {
        /// Every URDF link merged into each body, for error messages.
        body_links: Vec<Vec<String>>,
    },
}

/// An arm: immutable after construction. One model serves any number of states.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmModel {
    /// The robot's name (built-in name, DH robot name or URDF robot name).
    pub name: String,
    /// Number of joints.
    pub n: usize,
    pub joints: [Joint; MAX_JOINTS],
    pub bodies: [Body; MAX_JOINTS],
    pub joint_names: Vec<String>,
    /// `X_W_B`: the chain's base frame in the world (DH frame 0, or the URDF base_link).
    pub base: Frame,
    /// `X_n_T`: the tool frame in the last body's frame.
    pub tool: Frame,
    /// Diagonal viscous friction F [N m s/rad, N s/m].
    pub friction: JVec,
    /// Torque (force) limits [N m, N], for warnings and optional saturation.
    pub torque_limits: Option<JVec>,
    pub source: ArmSource,
}

impl ArmModel {
    /// A name for body `j` in messages: the URDF links merged into it, or "link j+1".
    pub fn body_name(&self, j: usize) -> String {
        match &self.source {
            ArmSource::Urdf { body_links } => match body_links.get(j).map(Vec::as_slice) {
                Some([link]) => format!("link {link:?}"),
                Some([link, merged @ ..]) => {
                    format!("link {link:?} (with {} merged)", merged.join(", "))
                }
                _ => format!("the body of joint {}", j + 1),
            },
            ArmSource::Dh => format!("link {}", j + 1),
        }
    }

    /// Warnings about physically inconsistent body inertias (triangle inequality).
    pub fn inertia_warnings(&self) -> Vec<String> {
        let mut out = Vec::new();
        for j in 0..self.n {
            let body = &self.bodies[j];
            let e = body.inertia.symmetric_eigen().eigenvalues;
            let (a, b, c) = (e[0], e[1], e[2]);
            let slack = 1e-12 * (a + b + c).abs().max(1e-300);
            if a + b < c - slack || a + c < b - slack || b + c < a - slack {
                out.push(format!(
                    "{} of {}: principal inertias ({a:.6}, {b:.6}, {c:.6}) kg m^2 violate the triangle inequality (physically inconsistent, kept as given)",
                    self.body_name(j),
                    self.name
                ));
            } else if a.min(b).min(c) < -slack {
                out.push(format!(
                    "{} of {}: the inertia has a negative principal value ({a:.6}, {b:.6}, {c:.6}) kg m^2 (not positive semi-definite, kept as given)",
                    self.body_name(j),
                    self.name
                ));
            }
        }
        out
    }
}
