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
use crate::model::{ArmModel, Body, Joint, JointGeometry, JointType};

/// Kinematic quantities of one arm at one configuration (the "data" of one state).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmKinematics<T = f64> {
    /// A point on joint j's axis, world [m]; `point[n]` is the last body's frame origin.
    pub point: [Vec3<T>; MAX_JOINTS + 1],
    /// Unit axis of joint j, world.
    pub axis: [Vec3<T>; MAX_JOINTS],
    /// `X_W_T`: the tool frame (the paper's end effector).
    pub tool: Frame<T>,
    /// Centres of mass of the bodies, world [m].
    pub com: [Vec3<T>; MAX_JOINTS],
    /// Body inertias about their centres of mass, world axes [kg m^2].
    pub inertia: [Mat3<T>; MAX_JOINTS],
    /// Geometric Jacobian of the tool origin, rows [linear; angular], world axes (6 x n).
    pub jacobian: Jac<T>,
}

impl<T: Real> Default for ArmKinematics<T> {
    fn default() -> Self {
        Self {
            point: [Vec3::zeroed(); MAX_JOINTS + 1],
            axis: [Vec3::zeroed(); MAX_JOINTS],
            tool: Frame::identity(),
            com: [Vec3::zeroed(); MAX_JOINTS],
            inertia: [Mat3::zeroed(); MAX_JOINTS],
            jacobian: Jac::zeroed(),
        }
    }
}

impl<T: Real> ArmKinematics<T> {
    /// Lane `k`'s kinematics.
    pub fn lane(&self, k: usize) -> ArmKinematics {
        let mut out = ArmKinematics::default();
        self.lane_into(k, MAX_JOINTS, &mut out);
        out
    }

    /// [`ArmKinematics::lane`] of the first `n` joints (the arm's, whose entries are the
    /// only ones the kinematics writes), written into `out`; its entries beyond them are
    /// left as they are.
    pub fn lane_into(&self, k: usize, n: usize, out: &mut ArmKinematics) {
        let n = n.min(MAX_JOINTS);
        for j in 0..=n {
            lane_into(&self.point[j], k, &mut out.point[j]);
        }
        for j in 0..n {
            lane_into(&self.axis[j], k, &mut out.axis[j]);
            lane_into(&self.com[j], k, &mut out.com[j]);
            lane_into(&self.inertia[j], k, &mut out.inertia[j]);
            for r in 0..6 {
                out.jacobian[(r, j)] = self.jacobian[(r, j)].lane(k);
            }
        }
        self.tool.lane_into(k, &mut out.tool);
    }
}

/// Forward kinematics: body frames, joint axes and points, tool frame, centres of mass and
/// inertias in world axes, and the geometric Jacobian `J` (`v = [p_dot; omega] = J q_dot`;
/// revolute column `[z x (p - o); z]`, prismatic `[z; 0]`).
pub fn forward_kinematics<T: Real>(
    model: &ArmModel,
    q: &(impl JointValues<T> + ?Sized),
    kin: &mut ArmKinematics<T>,
) {
    let q = q.values();
    with_n!(model.n, N => fk::<T, N>(model, q, kin))
}

#[inline(always)]
fn fk<T: Real, const N: usize>(model: &ArmModel, q: &[T; MAX_JOINTS], kin: &mut ArmKinematics<T>) {
    let n = size::<N>(model.n);
    // The sines and cosines of all joints in one pass (in SIMD lanes across the joints for
    // `f64`; N = 0, a size known only at run time, takes them joint by joint).
    let mut angle = [T::zero(); N];
    steps!(N, n, j => if N > 0 { angle[j] = model.joints[j].angle(q[j]) });
    let (sin, cos) = T::sin_cos_all(&angle);
    // Joint steps written out at compile-time n (`steps`): measured to pay here, in `crba`
    // and in `rnea_k`'s inward pass, not in its outward pass (BENCHMARKS.md, issue 11).
    // The body frames are not kept (only what the dynamics reads is; [`body_frames`]
    // gives them for drawing). One run keeps the frame in registers from joint to joint.
    // A frame of lanes (12 vectors) is written in place from the one before it, in a ring
    // of two on the stack: built as a value, it went through the stack and a `memcpy` per
    // joint; kept for every body in `ArmKinematics`, it cost a batch the cache misses of
    // kilobytes written at every evaluation (issue 11).
    let base = Frame::<T>::lift(&model.base);
    let mut ring = [base; 2];
    let mut x = base;
    steps!(N, n, j => {
        let (joint, body) = (&model.joints[j], &model.bodies[j]);
        if N > 0 && T::LANES > 1 {
            let [a, b] = &mut ring;
            let (from, to) = if j.is_multiple_of(2) { (a, b) } else { (b, a) };
            joint.advance_sc_into(from, q[j], sin[j], cos[j], to);
            body_step(kin, j, joint, body, from, to);
        } else {
            let before = x;
            x = if N > 0 {
                joint.advance_sc(&before, q[j], sin[j], cos[j])
            } else {
                joint.advance(&before, q[j])
            };
            body_step(kin, j, joint, body, &before, &x);
        }
    });
    let last = if N > 0 && T::LANES > 1 {
        &ring[n % 2]
    } else {
        &x
    };
    kin.point[n] = last.pos;
    last.compose_into(&Frame::lift(&model.tool), &mut kin.tool);
    let p = kin.tool.pos;
    steps!(N, n, j => {
        let (z, o) = (kin.axis[j], kin.point[j]);
        let column = match model.joints[j].kind {
            JointType::Revolute => vec6(&z.cross(&(p - o)), &z),
            JointType::Prismatic => vec6(&z, &Vec3::<T>::zeroed()),
        };
        for r in 0..6 {
            kin.jacobian[(r, j)] = column[r];
        }
    });
}

/// What joint `j` adds to the kinematics, from the frames before (`X_W_{j-1}`) and after
/// (`X_W_j`) it: body j's centre of mass and inertia in world axes, and the joint's axis
/// and a point on it. A DH joint moves about the z axis of the frame before it; a joint
/// in AxisZ form about the z axis of its own body frame (the motion leaves that axis in
/// place).
#[inline(always)]
fn body_step<T: Real>(
    kin: &mut ArmKinematics<T>,
    j: usize,
    joint: &Joint,
    body: &Body,
    before: &Frame<T>,
    after: &Frame<T>,
) {
    kin.com[j] = after.transform_point(&T::lift(&body.com));
    kin.inertia[j] = rotate_symmetric(&after.rot, &T::lift(&body.inertia));
    let f = match joint.geometry {
        JointGeometry::Dh { .. } => before,
        JointGeometry::AxisZ { .. } => after,
    };
    kin.axis[j] = Vec3::new(f.rot[(0, 2)], f.rot[(1, 2)], f.rot[(2, 2)]);
    kin.point[j] = f.pos;
}

/// The body frames of one arm at `q`, for drawing: `[X_W_B, X_W_1, .., X_W_n]` (the base,
/// then the frame of each body; entries past n are the identity). The kinematics does
/// not keep them ([`ArmKinematics`]): the dynamics needs only the joints' axes and
/// points, the centres of mass and the tool frame.
pub fn body_frames(
    model: &ArmModel,
    q: &(impl JointValues<f64> + ?Sized),
) -> [Frame; MAX_JOINTS + 1] {
    let q = q.values();
    let mut frames = [Frame::identity(); MAX_JOINTS + 1];
    frames[0] = model.base;
    for j in 0..model.n.min(MAX_JOINTS) {
        frames[j + 1] = model.joints[j].advance(&frames[j], q[j]);
    }
    frames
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
pub fn rnea<T: Real>(
    model: &ArmModel,
    kin: &ArmKinematics<T>,
    qd: &(impl JointValues<T> + ?Sized),
    qdd: &(impl JointValues<T> + ?Sized),
    gravity: &Vec3,
) -> (JVec<T>, Vec6<T>) {
    let mut tau = JVec::<T>::zeroed();
    let a_tool = rnea_into(model, kin, qd, qdd, gravity, &mut tau);
    (tau, a_tool)
}

/// [`rnea`] with `tau` written into `tau` (its first n entries; the rest untouched),
/// returning the tool acceleration: the hot path, with no copy of the result.
pub fn rnea_into<T: Real>(
    model: &ArmModel,
    kin: &ArmKinematics<T>,
    qd: &(impl JointValues<T> + ?Sized),
    qdd: &(impl JointValues<T> + ?Sized),
    gravity: &Vec3,
    tau: &mut JVec<T>,
) -> Vec6<T> {
    let (qd, qdd) = (qd.values(), qdd.values());
    // The bodies' forces and moments are kept for exactly N joints at a compile-time
    // size (S = N), so only those entries are zeroed first: zeroed for MAX_JOINTS, they
    // were about 1 % of a batch's instructions.
    with_n!(model.n, N => if N == 0 {
        rnea_k::<T, N, MAX_JOINTS>(model, kin, qd, qdd, gravity, tau)
    } else {
        rnea_k::<T, N, N>(model, kin, qd, qdd, gravity, tau)
    })
}

/// [`rnea_into`] at size `N` (see [`with_n`]), with room for `S >= n` bodies.
#[inline(always)]
fn rnea_k<T: Real, const N: usize, const S: usize>(
    model: &ArmModel,
    kin: &ArmKinematics<T>,
    qd: &[T; MAX_JOINTS],
    qdd: &[T; MAX_JOINTS],
    gravity: &Vec3,
    tau: &mut JVec<T>,
) -> Vec6<T> {
    let n = size::<N>(model.n);
    let gravity = T::lift(gravity);
    let mut w = Vec3::<T>::zeroed();
    let mut wd = Vec3::<T>::zeroed();
    let mut a = Vec3::<T>::zeroed();
    let mut force = [Vec3::<T>::zeroed(); S];
    let mut moment = [Vec3::<T>::zeroed(); S];
    let mut outward = |j: usize| {
        let z = kin.axis[j];
        let zqd = z * qd[j];
        match model.joints[j].kind {
            JointType::Revolute => {
                wd += z * qdd[j] + w.cross(&zqd);
                w += zqd;
            }
            JointType::Prismatic => {
                a += z * qdd[j] + w.cross(&zqd) * T::splat(2.0);
            }
        }
        let r = kin.point[j + 1] - kin.point[j];
        a += wd.cross(&r) + w.cross(&w.cross(&r));
        let rc = kin.com[j] - kin.point[j + 1];
        let ac = a + wd.cross(&rc) + w.cross(&w.cross(&rc));
        let body = &model.bodies[j];
        force[j] = (ac - gravity) * T::splat(body.mass);
        let iw = mul3v(&kin.inertia[j], &w);
        moment[j] = mul3v(&kin.inertia[j], &wd) + w.cross(&iw);
    };
    // Lanes take the steps written out (`steps`), each a call of `outward`, which the
    // compiler then keeps as a function: measured, 3 % fewer instructions in the RNEA of
    // a four-lane batch than the loop (the step inlined into it) or the steps inlined.
    // One run keeps the loop (the steps written out were no faster for it).
    if T::LANES > 1 {
        steps!(N, n, j => outward(j));
    } else {
        for j in 0..n {
            outward(j);
        }
    }
    let rt = kin.tool.pos - kin.point[n];
    let a_tool = a + wd.cross(&rt) + w.cross(&w.cross(&rt));
    let mut f = Vec3::<T>::zeroed();
    let mut nm = Vec3::<T>::zeroed();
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
    vec6(&a_tool, &wd)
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
pub fn mass_matrix<T: Real>(model: &ArmModel, kin: &ArmKinematics<T>) -> JMat<T> {
    let mut m = JMat::<T>::zeroed();
    mass_matrix_into(model, kin, &mut m);
    m
}

/// [`mass_matrix`] written into `m` (its top-left n x n block; the rest untouched).
pub fn mass_matrix_into<T: Real>(model: &ArmModel, kin: &ArmKinematics<T>, m: &mut JMat<T>) {
    let mut g = JVec::<T>::zeroed();
    with_n!(model.n, N => crba::<T, N>(model, kin, &Vec3::zeroed(), m, &mut g))
}

/// [`mass_matrix_into`] and the gravity torque `g(q)` of the true model ([`gravity_torque`]
/// with unit mass scales, the same bits) in one pass: the recursion accumulates the
/// composites' mass and first moment that `g(q)` needs anyway.
pub fn mass_matrix_and_gravity_into<T: Real>(
    model: &ArmModel,
    kin: &ArmKinematics<T>,
    gravity: &Vec3,
    m: &mut JMat<T>,
    g: &mut JVec<T>,
) {
    with_n!(model.n, N => crba::<T, N>(model, kin, gravity, m, g))
}

#[inline(always)]
fn crba<T: Real, const N: usize>(
    model: &ArmModel,
    kin: &ArmKinematics<T>,
    gravity: &Vec3,
    m: &mut JMat<T>,
    g: &mut JVec<T>,
) {
    let n = size::<N>(model.n);
    let gravity = &T::lift(gravity);
    let mut axes = [(Vec3::<T>::zeroed(), Vec3::<T>::zeroed()); MAX_JOINTS];
    for (j, s) in axes.iter_mut().enumerate().take(n) {
        let z = kin.axis[j];
        *s = match model.joints[j].kind {
            JointType::Revolute => (kin.point[j].cross(&z), z),
            JointType::Prismatic => (z, Vec3::zeroed()),
        };
    }
    // Composite: mass, first moment sum(m c), inertia about the world origin.
    let mut mass = 0.0;
    let mut first = Vec3::<T>::zeroed();
    let mut inertia_o = Mat3::<T>::zeroed();
    // Columns written out at compile-time n (`steps`), so the triangular `0..=j` unrolls.
    steps!(rev N, n, j => {
        let body = &model.bodies[j];
        let c = kin.com[j];
        let body_mass = T::splat(body.mass);
        mass += body.mass;
        first += c * body_mass;
        inertia_o += kin.inertia[j]
            + (identity3() * c.dot(&c) - outer3(&c, &c)) * body_mass;
        let (l, a) = &axes[j];
        let f = l * T::splat(mass) + a.cross(&first);
        let n0 = mul3v(&inertia_o, a) + first.cross(l);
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
            T::splat(mass),
            &first,
            gravity,
        );
    });
}

/// Row `j` of `g(q)` from the composite of bodies `j..n` (mass `mass`, first moment
/// `first`): `z_j . ((first - mass o_j) x (-gravity))` (revolute), `-mass z_j . gravity`
/// (prismatic).
#[inline(always)]
fn gravity_row<T: Real>(
    kind: JointType,
    z: &Vec3<T>,
    o: &Vec3<T>,
    mass: T,
    first: &Vec3<T>,
    gravity: &Vec3<T>,
) -> T {
    match kind {
        JointType::Revolute => z.dot(&(first - o * mass).cross(&(-gravity))),
        JointType::Prismatic => z.dot(&(-gravity * mass)),
    }
}

/// Gravity torque `g(q)` (the torque that balances gravity), with each body mass
/// multiplied by `mass_scale[j]` (all ones for the true model).
///
/// `g_j = z_j . ((sum_{k>=j} s_k m_k c_k - m_sub o_j) x (-gravity))` (revolute),
/// `g_j = -m_sub z_j . gravity` (prismatic).
pub fn gravity_torque<T: Real>(
    model: &ArmModel,
    kin: &ArmKinematics<T>,
    gravity: &Vec3,
    mass_scale: &JVec<T>,
) -> JVec<T> {
    let mut tau = JVec::<T>::zeroed();
    gravity_torque_into(model, kin, gravity, mass_scale, &mut tau.data.0[0]);
    tau
}

/// [`gravity_torque`] written into the first n entries of `tau` (a [`JVec`]'s storage, or
/// an arm's window of a stacked vector); the rest untouched.
pub fn gravity_torque_into<T: Real>(
    model: &ArmModel,
    kin: &ArmKinematics<T>,
    gravity: &Vec3,
    mass_scale: &JVec<T>,
    tau: &mut [T; MAX_JOINTS],
) {
    with_n!(model.n, N => gravity_k::<T, N>(model, kin, gravity, mass_scale, tau))
}

#[inline(always)]
fn gravity_k<T: Real, const N: usize>(
    model: &ArmModel,
    kin: &ArmKinematics<T>,
    gravity: &Vec3,
    mass_scale: &JVec<T>,
    tau: &mut [T; MAX_JOINTS],
) {
    let n = size::<N>(model.n);
    let gravity = &T::lift(gravity);
    let mut mass = T::zero();
    let mut first = Vec3::<T>::zeroed();
    for j in (0..n).rev() {
        let m = mass_scale[j] * model.bodies[j].mass;
        mass += m;
        first += kin.com[j] * m;
        tau[j] = gravity_row(
            model.joints[j].kind,
            &kin.axis[j],
            &kin.point[j],
            mass,
            &first,
            gravity,
        );
    }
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
