//! Algorithms over one serial arm: forward kinematics with the geometric Jacobian, RNEA
//! (with `Jdot qd`), CRBA, gravity torque and potential energy; [`ArmKinematics`] is the
//! per-state data they share.
//!
//! Everything is computed in world axes with the classical (non-spatial) recursions. Joint
//! `j` (0-based) moves body `j` about (along) the world axis `axis[j]` through the point
//! `point[j]`; `point[n]` is the origin of the last body's frame. For a DH arm `point[j]`
//! is the origin of DH frame j and `axis[j]` its z axis (the paper's `z_{j-1}` in 1-based
//! numbering), so these are the textbook recursions of Siciliano et al.

use crate::dynamics::spatial::*;
use crate::model::{ArmModel, JointGeometry, JointType};

/// Kinematic quantities of one arm at one configuration (the "data" of one state).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmKinematics {
    /// `frames[0] = X_W_B` (the base); `frames[j + 1] = X_W_j`, the frame of body j.
    pub frames: [Frame; MAX_JOINTS + 1],
    /// A point on joint j's axis, world [m]; `point[n]` is the last body's frame origin.
    pub point: [Vec3; MAX_JOINTS + 1],
    /// Unit axis of joint j, world.
    pub axis: [Vec3; MAX_JOINTS],
    /// `X_W_T`: the tool frame (the paper's end effector).
    pub tool: Frame,
    /// Centres of mass of the bodies, world [m].
    pub com: [Vec3; MAX_JOINTS],
    /// Body inertias about their centres of mass, world axes [kg m^2].
    pub inertia: [Mat3; MAX_JOINTS],
    /// Geometric Jacobian of the tool origin, rows [linear; angular], world axes (6 x n).
    pub jacobian: Jac,
}

impl Default for ArmKinematics {
    fn default() -> Self {
        Self {
            frames: [Frame::IDENTITY; MAX_JOINTS + 1],
            point: [Vec3::zeros(); MAX_JOINTS + 1],
            axis: [Vec3::zeros(); MAX_JOINTS],
            tool: Frame::IDENTITY,
            com: [Vec3::zeros(); MAX_JOINTS],
            inertia: [Mat3::zeros(); MAX_JOINTS],
            jacobian: Jac::zeros(),
        }
    }
}

/// Forward kinematics: body frames, joint axes and points, tool frame, centres of mass and
/// inertias in world axes, and the geometric Jacobian `J` (`v = [p_dot; omega] = J q_dot`;
/// revolute column `[z x (p - o); z]`, prismatic `[z; 0]`).
pub fn forward_kinematics(model: &ArmModel, q: &JVec, kin: &mut ArmKinematics) {
    with_n!(model.n, N => fk::<N>(model, q, kin))
}

#[inline(always)]
fn fk<const N: usize>(model: &ArmModel, q: &JVec, kin: &mut ArmKinematics) {
    let n = size::<N>(model.n);
    let mut x = model.base;
    kin.frames[0] = x;
    // Joint steps written out at compile-time n (`steps`): measured to pay here, in `crba`
    // and in `rnea_k`'s inward pass, not in its outward pass (BENCHMARKS.md, issue 11).
    steps!(N, n, j => {
        x = model.joints[j].advance(&x, q[j]);
        kin.frames[j + 1] = x;
        let body = &model.bodies[j];
        kin.com[j] = x.transform_point(&body.com);
        kin.inertia[j] = rotate_symmetric(&x.rot, &body.inertia);
    });
    kin.point[n] = x.pos;
    kin.tool = x.compose(&model.tool);
    let p = kin.tool.pos;
    steps!(N, n, j => {
        // A DH joint moves about the z axis of the frame before it; a joint in AxisZ form
        // about the z axis of its own body frame (the motion leaves that axis in place).
        let f = match model.joints[j].geometry {
            JointGeometry::Dh { .. } => &kin.frames[j],
            JointGeometry::AxisZ { .. } => &kin.frames[j + 1],
        };
        let (z, o) = (f.rot.column(2).into_owned(), f.pos);
        kin.axis[j] = z;
        kin.point[j] = o;
        let column = match model.joints[j].kind {
            JointType::Revolute => vec6(&z.cross(&(p - o)), &z),
            JointType::Prismatic => vec6(&z, &Vec3::zeros()),
        };
        kin.jacobian.fixed_view_mut::<6, 1>(0, j).copy_from(&column);
    });
}

/// Recursive Newton-Euler: `tau = M(q) qdd + C(q, qd) qd + g(q)` (no friction), and the
/// classical acceleration of the tool origin `[p_ddot; omega_dot]` for the given `qdd`
/// (with `qdd = 0` this is `Jdot qd`). `gravity` is the world gravity acceleration.
///
/// # Equations
/// Outward, with `a` the acceleration of the joint point: revolute
/// `w_j = w_{j-1} + z_j qd_j`, `wd_j = wd_{j-1} + z_j qdd_j + w_{j-1} x z_j qd_j`;
/// prismatic `a += z_j qdd_j + 2 w x z_j qd_j`; then `a_{o_{j+1}} = a_{o_j} + wd_j x r +
/// w_j x (w_j x r)`. Inward: Newton and Euler about the joint point, `tau_j = z_j . n_j`
/// (revolute) or `z_j . f_j` (prismatic).
pub fn rnea(
    model: &ArmModel,
    kin: &ArmKinematics,
    qd: &JVec,
    qdd: &JVec,
    gravity: &Vec3,
) -> (JVec, Vec6) {
    with_n!(model.n, N => rnea_k::<N>(model, kin, qd, qdd, gravity))
}

#[inline(always)]
fn rnea_k<const N: usize>(
    model: &ArmModel,
    kin: &ArmKinematics,
    qd: &JVec,
    qdd: &JVec,
    gravity: &Vec3,
) -> (JVec, Vec6) {
    let n = size::<N>(model.n);
    let mut w = Vec3::zeros();
    let mut wd = Vec3::zeros();
    let mut a = Vec3::zeros();
    let mut force = [Vec3::zeros(); MAX_JOINTS];
    let mut moment = [Vec3::zeros(); MAX_JOINTS];
    for j in 0..n {
        let z = kin.axis[j];
        let zqd = z * qd[j];
        match model.joints[j].kind {
            JointType::Revolute => {
                wd += z * qdd[j] + w.cross(&zqd);
                w += zqd;
            }
            JointType::Prismatic => {
                a += z * qdd[j] + w.cross(&zqd) * 2.0;
            }
        }
        let r = kin.point[j + 1] - kin.point[j];
        a += wd.cross(&r) + w.cross(&w.cross(&r));
        let rc = kin.com[j] - kin.point[j + 1];
        let ac = a + wd.cross(&rc) + w.cross(&w.cross(&rc));
        let body = &model.bodies[j];
        force[j] = body.mass * (ac - gravity);
        let iw = kin.inertia[j] * w;
        moment[j] = kin.inertia[j] * wd + w.cross(&iw);
    }
    let rt = kin.tool.pos - kin.point[n];
    let a_tool = a + wd.cross(&rt) + w.cross(&w.cross(&rt));
    let mut tau = JVec::zeros();
    let mut f = Vec3::zeros();
    let mut nm = Vec3::zeros();
    steps!(rev N, n, j => {
        let o = kin.point[j];
        // nm is the moment about point j+1; shift it to point j, add body j's own terms.
        nm += (kin.point[j + 1] - o).cross(&f) + moment[j] + (kin.com[j] - o).cross(&force[j]);
        f += force[j];
        tau[j] = match model.joints[j].kind {
            JointType::Revolute => kin.axis[j].dot(&nm),
            JointType::Prismatic => kin.axis[j].dot(&f),
        };
    });
    (tau, vec6(&a_tool, &wd))
}

/// Joint-space mass matrix `M(q)` (top-left n x n) by the composite-rigid-body algorithm.
///
/// # Equations
/// Joint `j`'s unit motion as a Plücker axis about the world origin, `s_j = [l_j; a_j]`:
/// `[o_j x z_j; z_j]` (revolute about the axis `z_j` through `o_j`) or `[z_j; 0]`
/// (prismatic). The composite of bodies `j..n` (mass `m`, first moment `h = sum m_k c_k`,
/// inertia `I_0` about the world origin) needs, for a unit `qdd_j` from rest, the wrench
/// about the world origin `f_j = m l_j + a_j x h`, `n_j = I_0 a_j + h x l_j` (its spatial
/// inertia times `s_j`, Featherstone, *Rigid Body Dynamics Algorithms*, 2008, §6.2); its
/// projection on joint `i <= j` is `M_ij = s_i . [f_j; n_j] = l_i . f_j + a_i . n_j`.
pub fn mass_matrix(model: &ArmModel, kin: &ArmKinematics) -> JMat {
    let mut m = JMat::zeros();
    mass_matrix_into(model, kin, &mut m);
    m
}

/// [`mass_matrix`] written into `m` (its top-left n x n block; the rest untouched).
pub fn mass_matrix_into(model: &ArmModel, kin: &ArmKinematics, m: &mut JMat) {
    let mut g = JVec::zeros();
    with_n!(model.n, N => crba::<N>(model, kin, &Vec3::zeros(), m, &mut g))
}

/// [`mass_matrix_into`] and the gravity torque `g(q)` of the true model ([`gravity_torque`]
/// with unit mass scales, the same bits) in one pass: the recursion accumulates the
/// composites' mass and first moment that `g(q)` needs anyway.
pub fn mass_matrix_and_gravity_into(
    model: &ArmModel,
    kin: &ArmKinematics,
    gravity: &Vec3,
    m: &mut JMat,
    g: &mut JVec,
) {
    with_n!(model.n, N => crba::<N>(model, kin, gravity, m, g))
}

#[inline(always)]
fn crba<const N: usize>(
    model: &ArmModel,
    kin: &ArmKinematics,
    gravity: &Vec3,
    m: &mut JMat,
    g: &mut JVec,
) {
    let n = size::<N>(model.n);
    let mut axes = [(Vec3::zeros(), Vec3::zeros()); MAX_JOINTS];
    for (j, s) in axes.iter_mut().enumerate().take(n) {
        let z = kin.axis[j];
        *s = match model.joints[j].kind {
            JointType::Revolute => (kin.point[j].cross(&z), z),
            JointType::Prismatic => (z, Vec3::zeros()),
        };
    }
    // Composite: mass, first moment sum(m c), inertia about the world origin.
    let mut mass = 0.0;
    let mut first = Vec3::zeros();
    let mut inertia_o = Mat3::zeros();
    // Columns written out at compile-time n (`steps`), so the triangular `0..=j` unrolls.
    steps!(rev N, n, j => {
        let body = &model.bodies[j];
        let c = kin.com[j];
        mass += body.mass;
        first += body.mass * c;
        inertia_o +=
            kin.inertia[j] + body.mass * (c.norm_squared() * Mat3::identity() - c * c.transpose());
        let (l, a) = &axes[j];
        let f = l * mass + a.cross(&first);
        let n0 = inertia_o * a + first.cross(l);
        for i in 0..=j {
            let (li, ai) = &axes[i];
            let v = li.dot(&f) + ai.dot(&n0);
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
        g[j] = gravity_row(
            model.joints[j].kind,
            &kin.axis[j],
            &kin.point[j],
            mass,
            &first,
            gravity,
        );
    });
}

/// Row `j` of `g(q)` from the composite of bodies `j..n` (mass `mass`, first moment
/// `first`): `z_j . ((first - mass o_j) x (-gravity))` (revolute), `-mass z_j . gravity`
/// (prismatic).
#[inline(always)]
fn gravity_row(
    kind: JointType,
    z: &Vec3,
    o: &Vec3,
    mass: f64,
    first: &Vec3,
    gravity: &Vec3,
) -> f64 {
    match kind {
        JointType::Revolute => z.dot(&(first - mass * o).cross(&(-gravity))),
        JointType::Prismatic => z.dot(&(-gravity * mass)),
    }
}

/// Gravity torque `g(q)` (the torque that balances gravity), with each body mass
/// multiplied by `mass_scale[j]` (all ones for the true model).
///
/// `g_j = z_j . ((sum_{k>=j} s_k m_k c_k - m_sub o_j) x (-gravity))` (revolute),
/// `g_j = -m_sub z_j . gravity` (prismatic).
pub fn gravity_torque(
    model: &ArmModel,
    kin: &ArmKinematics,
    gravity: &Vec3,
    mass_scale: &JVec,
) -> JVec {
    with_n!(model.n, N => gravity_k::<N>(model, kin, gravity, mass_scale))
}

#[inline(always)]
fn gravity_k<const N: usize>(
    model: &ArmModel,
    kin: &ArmKinematics,
    gravity: &Vec3,
    mass_scale: &JVec,
) -> JVec {
    let n = size::<N>(model.n);
    let mut tau = JVec::zeros();
    let mut mass = 0.0;
    let mut first = Vec3::zeros();
    for j in (0..n).rev() {
        let m = model.bodies[j].mass * mass_scale[j];
        mass += m;
        first += m * kin.com[j];
        tau[j] = gravity_row(
            model.joints[j].kind,
            &kin.axis[j],
            &kin.point[j],
            mass,
            &first,
            gravity,
        );
    }
    tau
}

/// Potential energy of the bodies in the gravity field, relative to the world origin [J],
/// with scaled body masses.
pub fn potential_energy(
    model: &ArmModel,
    kin: &ArmKinematics,
    gravity: &Vec3,
    mass_scale: &JVec,
) -> f64 {
    (0..model.n)
        .map(|j| -model.bodies[j].mass * mass_scale[j] * gravity.dot(&kin.com[j]))
        .sum()
}
