//! The closed kinematic chain: two arms rigidly holding one object, (8), (9), (12).
//!
//! State: the n_1 + n_2 joint positions and velocities, stacked `[q_1; q_2]`. The object
//! pose and twist follow from arm 1 through its rigid grasp (`X_W_O = X_W_T1 X_T1_O`); any
//! violation of the grasp therefore shows up at arm 2 as the constraint drift `c` (SPEC §5).
//!
//! At every evaluation joint accelerations, object acceleration and all 12 contact
//! wrenches are solved together from the KKT system (SPEC §5)
//! ```text
//! [ M   0    J^T ] [qdd ]   [ tau - C qd - F qd - g        ]
//! [ 0   M_o  -W  ] [vo_d] = [ -(g_o + C_o v_o)             ]
//! [ J  -W^T  0   ] [ h  ]   [ -Jdot qd + a_c - 2w c' - w^2 c ]
//! ```
//! in a Schur-complement form that uses its block structure. Arm 1's grasp row is exact
//! by construction (the object pose follows arm 1), so it eliminates the object:
//! `vo_dot = G_1^-T (J_1 qdd_1 - gamma_1)` and, from (9), `h_1 = G_1^-1 (M_o vo_dot - b_o -
//! G_2 h_2)`. Arm 1 then carries the object, `M_1' = M_1 + J_o^T M_o J_o` with `J_o =
//! G_1^-T J_1`, and one grasp is left, arm 2's, with the 6 x (n_1 + n_2) constraint
//! Jacobian `J_c = [-G_2^T J_o, J_2]`. Its Schur complement `A = J_c M'^-1 J_c^T` is 6 x 6
//! for any number of joints (Cholesky), and h_2 solves `A h_2 = J_c M'^-1 (tau - b') -
//! gamma_c`. J is never inverted: the solve stays valid through single-arm singularities
//! and for redundant arms; A is singular only where both arms lose rank in a common
//! direction. (The 12 x 12 complement on h of the whole system has the same solution;
//! this one is smaller and its factorisation waits on 6 pivots instead of 12.)
//!
//! With `M_i = L_i L_i^T` (arm 1's with the object) and `U_i = L_i^-1 J_ci^T` (forward
//! substitution only), arm i's block is the symmetric product `J_ci M_i^-1 J_ci^T = U_i^T
//! U_i`, and the joint accelerations are `qdd_i = L_i^-T (z_i - U_i h_2)` with `z_i = L_i^-1
//! (tau_i - b_i')` (`b_i' = C qd + F qd + g`, arm 1's with the object's share), whose
//! `J_ci M_i^-1 (tau_i - b_i') = U_i^T z_i` enters the right-hand side of the h_2 system.

use crate::control::grasp::Grasp;
use crate::dynamics::arm::*;
use crate::dynamics::cholesky::{Cholesky, NotPositiveDefinite};
use crate::dynamics::spatial::*;
use crate::model::ArmModel;
use nalgebra::Quaternion;

/// The held object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectModel {
    /// Mass [kg].
    pub mass: f64,
    /// Inertia about the centre of mass, object axes [kg m^2].
    pub inertia: Mat3,
}

/// Constraint stabilisation settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stabilization {
    /// Baumgarte rate omega [1/s] (critically damped `c'' + 2 w c' + w^2 c = 0`); 0 disables.
    pub baumgarte_rate: f64,
    /// Project q and qd onto the constraint manifold after every step.
    pub projection: bool,
}

/// The immutable model of the closed chain.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainModel {
    pub arms: [ArmModel; 2],
    pub object: ObjectModel,
    /// `X_O_Ti`: pose of tool frame i in the object frame.
    pub grasps: [Frame; 2],
    /// `X_Ti_O`.
    pub grasps_inv: [Frame; 2],
    /// Gravity acceleration, world [m/s^2].
    pub gravity: Vec3,
    pub stabilization: Stabilization,
}

impl ChainModel {
    /// Joints of each arm.
    #[inline]
    pub fn n(&self) -> [usize; 2] {
        [self.arms[0].n, self.arms[1].n]
    }

    /// Joints of both arms, n_1 + n_2.
    #[inline]
    pub fn dofs(&self) -> usize {
        self.arms[0].n + self.arms[1].n
    }

    /// Where arm `i`'s entries start in a stacked vector.
    #[inline]
    pub fn offset(&self, i: usize) -> usize {
        if i == 0 { 0 } else { self.arms[0].n }
    }

    /// Arm `i`'s part of a stacked joint vector.
    #[inline]
    pub fn part<T: Real>(&self, v: &ChainVec<T>, i: usize) -> JVec<T> {
        arm_part(v, self.offset(i), self.arms[i].n)
    }

    /// Arm `i`'s part of a stacked joint vector as a view, without a copy (its entries
    /// past n_i are not zeros: see [`arm_view`]).
    #[inline]
    pub fn view<'a, T: Real>(&self, v: &'a ChainVec<T>, i: usize) -> &'a [T; MAX_JOINTS] {
        arm_view(v, self.offset(i))
    }

    /// `[a; b]` stacked.
    #[inline]
    pub fn stack<T: Real>(&self, a: &JVec<T>, b: &JVec<T>) -> ChainVec<T> {
        stack_arms(a, self.arms[0].n, b, self.arms[1].n)
    }
}

/// Everything computed at one state (positions and velocities), grouped by stage; over
/// the scalar `T` ([`Real`]): one run's state, or one per lane of a batch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChainData<T: Real = f64> {
    // --- kinematics (positions) ---
    pub kin: [ArmKinematics<T>; 2],
    /// The tools' orientations `R_i` as quaternions ([`lane_quat::from_rotation`], sign
    /// not chosen): the drift and the control law both need them.
    pub tool_quat: [Quaternion<T>; 2],
    /// `X_W_O` from arm 1.
    pub object: Frame<T>,
    /// Virtual sticks r_i = p_i - p_o.
    pub grasp: Grasp<T>,
    /// Constraint violation `c` of arm 2: [p_2 - p_2*; rotation vector of R_2 R_2*^T].
    pub drift: Vec6<T>,
    // --- velocities ---
    /// Tool twists v_i = J_i qd_i.
    pub v_ee: [Vec6<T>; 2],
    /// Object twist at the object point (from arm 1).
    pub v_o: Vec6<T>,
    /// Constraint velocity `c' = v_2 - G_2^T v_o`.
    pub drift_rate: Vec6<T>,
    // --- dynamics terms (per arm, n_i joints) ---
    pub mass: [JMat<T>; 2],
    /// `C qd + g` per arm.
    pub bias: [JVec<T>; 2],
    /// `g(q)` per arm (true model).
    pub gravity_torque: [JVec<T>; 2],
    /// `Jdot qd` per arm.
    pub jdot_qd: [Vec6<T>; 2],
    /// Joints of each arm (copied from the model by the positions stage).
    pub n: [usize; 2],
    // --- KKT stage ---
    /// The factorised KKT system ([`update_kkt`]).
    pub kkt: ChainFactor<T>,
}

impl<T: Real> Default for ChainData<T> {
    fn default() -> Self {
        Self {
            kin: [ArmKinematics::default(); 2],
            tool_quat: [Quaternion::new(T::one(), T::zero(), T::zero(), T::zero()); 2],
            object: Frame::identity(),
            grasp: Grasp::default(),
            drift: Vec6::zeroed(),
            v_ee: [Vec6::zeroed(); 2],
            v_o: Vec6::zeroed(),
            drift_rate: Vec6::zeroed(),
            mass: [JMat::zeroed(); 2],
            bias: [JVec::zeroed(); 2],
            gravity_torque: [JVec::zeroed(); 2],
            jdot_qd: [Vec6::zeroed(); 2],
            n: [0; 2],
            kkt: ChainFactor::default(),
        }
    }
}

impl<T: Real> ChainData<T> {
    /// `J x` for a stacked joint vector: the 12 tool twists.
    #[inline]
    pub fn j(&self, x: &ChainVec<T>) -> Vec12<T> {
        let [n1, n2] = self.n;
        stack(
            &jac_mul(&self.kin[0].jacobian, arm_view(x, 0), n1),
            &jac_mul(&self.kin[1].jacobian, arm_view(x, n1), n2),
        )
    }

    /// `J^T y` for a stacked 12-vector of wrenches: a stacked joint vector.
    #[inline]
    pub fn j_t(&self, y: &Vec12<T>) -> ChainVec<T> {
        let mut out = ChainVec::<T>::zeroed();
        self.j_t_into(y, &mut out);
        out
    }

    /// [`Self::j_t`] written into `out` (all of it: the rows past n_1 + n_2 zeroed).
    /// Each arm's rows are written in place: stacked from two products and returned,
    /// they were copied three times.
    pub fn j_t_into(&self, y: &Vec12<T>, out: &mut ChainVec<T>) {
        let halves = halves(y);
        let mut offset = 0;
        for i in 0..2 {
            let n = self.n[i];
            let rows = arm_view_mut(out, offset);
            with_n!(n, N => jac_t_mul_into_k::<T, N>(&self.kin[i].jacobian, &halves[i], n, rows));
            offset += n;
        }
        for r in offset..MAX_CHAIN_DOFS {
            out[r] = T::zero();
        }
    }

    /// Position of tool i [m].
    pub fn p(&self, i: usize) -> Vec3<T> {
        self.kin[i].tool.pos
    }

    /// Lane `k`'s kinematics, velocities and dynamics terms, as one run's data (the KKT
    /// factor is not carried over: it stays default).
    pub fn lane(&self, k: usize) -> ChainData {
        let mut out = ChainData::default();
        self.lane_into(k, &mut out);
        out
    }

    /// [`ChainData::lane`], written into `out` (whose KKT factor is left as it is), of
    /// the arms' joints only (the stages write no other entries; those of `out` are left
    /// as they are). A batch takes a lane's data out at every recorded sample: kilobytes
    /// that, made anew and returned each time, and copied for all [`MAX_JOINTS`] joints,
    /// cost a few percent of a batch.
    pub fn lane_into(&self, k: usize, out: &mut ChainData) {
        for i in 0..2 {
            self.kin[i].lane_into(k, self.n[i], &mut out.kin[i]);
        }
        out.tool_quat = self.tool_quat.map(|q| quat_lane(&q, k));
        self.object.lane_into(k, &mut out.object);
        out.grasp = self.grasp.lane(k);
        lane_into(&self.drift, k, &mut out.drift);
        lanes_into(&self.v_ee, k, &mut out.v_ee);
        lane_into(&self.v_o, k, &mut out.v_o);
        lane_into(&self.drift_rate, k, &mut out.drift_rate);
        for i in 0..2 {
            let n = self.n[i].min(MAX_JOINTS);
            for c in 0..n {
                for r in 0..n {
                    out.mass[i][(r, c)] = self.mass[i][(r, c)].lane(k);
                }
                out.bias[i][c] = self.bias[i][c].lane(k);
                out.gravity_torque[i][c] = self.gravity_torque[i][c].lane(k);
            }
        }
        lanes_into(&self.jdot_qd, k, &mut out.jdot_qd);
        out.n = self.n;
    }
}

/// The rotation part of the drift: the rotation vector of `R_2 R_2*^T`, from the
/// quaternions `q2` of `R_2` and of `R_2*` (sign choices as masks, [`lane_quat`]).
#[inline(always)]
fn drift_rotation<T: Real>(q2: &Quaternion<T>, target: &Mat3<T>) -> Vec3<T> {
    use lane_quat::*;
    let q = mul(q2, &conjugate(&from_rotation(target)));
    rotation_vector(&positive_scalar(&q))
}

/// Positions stage: forward kinematics, object pose, virtual sticks and drift.
pub fn update_positions<T: Real>(model: &ChainModel, q: &ChainVec<T>, data: &mut ChainData<T>) {
    data.n = model.n();
    forward_kinematics(&model.arms[0], model.view(q, 0), &mut data.kin[0]);
    forward_kinematics(&model.arms[1], model.view(q, 1), &mut data.kin[1]);
    // Each tool's quaternion once (the control law reads them too).
    for i in 0..2 {
        data.tool_quat[i] = lane_quat::from_rotation(&data.kin[i].tool.rot);
    }
    let (kin, object) = (&data.kin, &mut data.object);
    kin[0]
        .tool
        .compose_into(&Frame::lift(&model.grasps_inv[0]), object);
    let p_o = data.object.pos;
    data.grasp = Grasp::new(data.kin[0].tool.pos - p_o, data.kin[1].tool.pos - p_o);
    let target = data.object.compose(&Frame::lift(&model.grasps[1]));
    let rotation = drift_rotation(&data.tool_quat[1], &target.rot);
    data.drift = vec6(&(data.kin[1].tool.pos - target.pos), &rotation);
}

/// Velocities and dynamics stage (after [`update_positions`]): twists, `M`, `C qd + g`,
/// `g`, `Jdot qd`.
pub fn update_dynamics<T: Real>(model: &ChainModel, qd: &ChainVec<T>, data: &mut ChainData<T>) {
    for i in 0..2 {
        let arm = &model.arms[i];
        let kin = &data.kin[i];
        let qd_i = model.view(qd, i);
        data.v_ee[i] = jac_mul(&kin.jacobian, qd_i, arm.n);
        mass_matrix_and_gravity_into(
            arm,
            kin,
            &model.gravity,
            &mut data.mass[i],
            &mut data.gravity_torque[i],
        );
        let zero = [T::zero(); MAX_JOINTS];
        data.jdot_qd[i] = rnea_into(arm, kin, qd_i, &zero, &model.gravity, &mut data.bias[i]);
    }
    data.v_o = data.grasp.g_inv_t(0, &data.v_ee[0]);
    data.drift_rate = data.v_ee[1] - data.grasp.g_t(1, &data.v_o);
}

/// The solved closed-chain accelerations and contact wrenches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChainAccel<T = f64> {
    /// Joint accelerations [rad/s^2, m/s^2], stacked.
    pub qdd: ChainVec<T>,
    /// Object acceleration [p_o_ddot; omega_o_dot] at the object point.
    pub vo_dot: Vec6<T>,
    /// Contact wrenches h_i that arm i applies on the object, at tool origin i [N, N m].
    pub h: Vec12<T>,
}

impl<T: Real> Default for ChainAccel<T> {
    fn default() -> Self {
        Self {
            qdd: ChainVec::zeroed(),
            vo_dot: Vec6::zeroed(),
            h: Vec12::zeroed(),
        }
    }
}

/// Why the KKT system could not be factorised.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SingularChain {
    /// Arm `arm`'s joint-space mass matrix is not positive definite: joint `joint` moves
    /// no mass or inertia (a massless distal body, or a degenerate one). For arm 1 it is
    /// the matrix with the object it carries, `M_1'`, which the object's inertia can make
    /// definite where `M_1` alone is not (the scenario's start checks reject such arms).
    MassMatrix { arm: usize, joint: usize },
    /// The Schur complement `J_c M'^-1 J_c^T` of arm 2's grasp is singular: both arms lost
    /// rank in a common direction, so the contact wrenches are not determined.
    Constraint,
}

/// The factorised KKT system at one state; solving it for several torques is cheap.
///
/// Arm 1 carries the object (its grasp is exact by construction, SPEC §5), so what is
/// factorised is arm 1 with the object, `M_1' = M_1 + J_o^T M_o J_o`, arm 2's `M_2`, and the
/// 6 x 6 Schur complement `J_c M'^-1 J_c^T` of the one remaining grasp, arm 2's (see the
/// [module documentation](self)); `h_1` follows from the object's equation of motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChainFactor<T = f64> {
    /// `M_1'` (arm 1 with the object) and `M_2`, `M_i = L_i L_i^T`.
    chol_m: [Cholesky<MAX_JOINTS, T>; 2],
    /// `M_1'`'s lower triangle (n_1 x n_1), as [`carry_object`] writes it.
    mass_1: JMat<T>,
    /// `U_i = L_i^-1 J_ci^T` (n_i x 6), `J_c = [J_c1, J_c2] = [-G_2^T G_1^-T J_1, J_2]`.
    l_inv_jt: [JacT<T>; 2],
    /// `J_c M'^-1 J_c^T` (6 x 6), `M' = blockdiag(M_1', M_2)`.
    chol_a: Cholesky<6, T>,
    /// `-gamma_c`: the part of the right-hand side of the h_2 system independent of tau.
    rhs_const: Vec6<T>,
    /// `gamma_1 = -Jdot_1 qd_1 + [w x (w x r_1); 0]`.
    gamma1: Vec6<T>,
    /// `b_o = -(g_o + C_o v_o)`.
    b_o: Vec6<T>,
    /// The object's inertia in world axes and its mass: `M_o = diag(m I, I_w)`.
    inertia_w: Mat3<T>,
    object_mass: f64,
    /// `b_i' + F qd_i` per arm (`b_i' = C qd + g`, arm 1's with the object's share).
    passive: [JVec<T>; 2],
    /// Lanes whose factorisation failed (bit k: lane k), and why.
    faults: u32,
    fault_cause: [SingularChain; MAX_LANES],
}

impl<T: Real> Default for ChainFactor<T> {
    fn default() -> Self {
        Self {
            chol_m: [Cholesky::default(); 2],
            mass_1: JMat::zeroed(),
            l_inv_jt: [JacT::zeroed(); 2],
            chol_a: Cholesky::default(),
            rhs_const: Vec6::zeroed(),
            gamma1: Vec6::zeroed(),
            b_o: Vec6::zeroed(),
            inertia_w: Mat3::zeroed(),
            object_mass: 0.0,
            passive: [JVec::zeroed(); 2],
            faults: 0,
            fault_cause: [SingularChain::Constraint; MAX_LANES],
        }
    }
}

/// KKT stage (after [`update_dynamics`]): factorises the KKT system into `data.kkt`.
///
/// Lanes are factorised independently: the error names the lowest failed lane's cause,
/// and [`ChainFactor::fault`] each lane's; the other lanes' factors are valid.
pub fn update_kkt<T: Real>(
    model: &ChainModel,
    qd: &ChainVec<T>,
    data: &mut ChainData<T>,
) -> Result<(), SingularChain> {
    let ChainData {
        kin,
        object,
        grasp,
        drift,
        v_o,
        drift_rate,
        mass,
        bias,
        jdot_qd,
        kkt,
        ..
    } = data;
    let stages = Stages {
        kin,
        object,
        grasp,
        drift,
        v_o,
        drift_rate,
        mass,
        bias,
        jdot_qd,
    };
    kkt.update(model, qd, &stages)
}

/// The stage outputs the KKT factorisation reads.
struct Stages<'a, T> {
    kin: &'a [ArmKinematics<T>; 2],
    object: &'a Frame<T>,
    grasp: &'a Grasp<T>,
    drift: &'a Vec6<T>,
    v_o: &'a Vec6<T>,
    drift_rate: &'a Vec6<T>,
    mass: &'a [JMat<T>; 2],
    bias: &'a [JVec<T>; 2],
    jdot_qd: &'a [Vec6<T>; 2],
}

impl<T: Real> ChainFactor<T> {
    /// Factorises the KKT system at the state in `data` (positions and dynamics stages
    /// done). The simulation uses [`update_kkt`], which factorises in place.
    pub fn new(
        model: &ChainModel,
        qd: &ChainVec<T>,
        data: &ChainData<T>,
    ) -> Result<Self, SingularChain> {
        let mut f = Self::default();
        f.update(
            model,
            qd,
            &Stages {
                kin: &data.kin,
                object: &data.object,
                grasp: &data.grasp,
                drift: &data.drift,
                v_o: &data.v_o,
                drift_rate: &data.drift_rate,
                mass: &data.mass,
                bias: &data.bias,
                jdot_qd: &data.jdot_qd,
            },
        )?;
        Ok(f)
    }

    fn update(
        &mut self,
        model: &ChainModel,
        qd: &ChainVec<T>,
        data: &Stages<T>,
    ) -> Result<(), SingularChain> {
        let n = model.n();
        self.faults = 0;
        let obj = &model.object;
        let inertia_w = rotate_symmetric(&data.object.rot, &T::lift(&obj.inertia));
        let r = data.grasp.r;
        // Object side: b_o = -(g_o + C_o v_o), g_o = [-m g; 0], C_o v_o = [0; w x (I w)].
        let omega = ang(data.v_o);
        let b_o = -vec6(
            &T::lift(&(-obj.mass * model.gravity)),
            &omega.cross(&mul3v(&inertia_w, &omega)),
        );
        // gamma_i = -Jdot_i qd_i + [w x (w x r_i); 0], so that J_i qdd_i = G_i^T vo_dot + gamma_i.
        let gamma_of = |i: usize| {
            vec6(&omega.cross(&omega.cross(&r[i])), &Vec3::<T>::zeroed()) - data.jdot_qd[i]
        };
        let gamma = [gamma_of(0), gamma_of(1)];
        // Arm 1 carries the object: vo_dot = G_1^-T (J_1 qdd_1 - gamma_1). The object's
        // Newton-Euler equation then gives h_1 = G_1^-1 (M_o vo_dot - b_o - G_2 h_2), and
        // arm 1's equation becomes M_1' qdd_1 + b_1' = tau_1 + J_o^T G_2 h_2 with J_o =
        // G_1^-T J_1, M_1' = M_1 + J_o^T M_o J_o, b_1' = b_1 - J_o^T (M_o G_1^-T gamma_1 + b_o).
        let e_gamma1 = data.grasp.g_inv_t(0, &gamma[0]);
        let f_o = vec6(
            &(lin(&e_gamma1) * T::splat(obj.mass)),
            &mul3v(&inertia_w, &ang(&e_gamma1)),
        ) + b_o;
        // The remaining constraint, arm 2 on the object's grasp frame 2:
        // J_c qdd = J_2 qdd_2 - G_2^T J_o qdd_1 = gamma_2 - G_2^T G_1^-T gamma_1 - stabilisation.
        let mut gamma_c = gamma[1] - data.grasp.g_t(1, &e_gamma1);
        let rate = model.stabilization.baumgarte_rate;
        if rate > 0.0 {
            gamma_c -= data.drift_rate * T::splat(2.0 * rate) + data.drift * T::splat(rate * rate);
        }
        let mut a = Mat6::<T>::zeroed();
        for i in 0..2 {
            let (mass, jac) = (&data.mass[i], &data.kin[i].jacobian);
            let factored = with_n!(n[i], N => {
                // Arm i's J_ci^T into U_i's storage (and arm 1's M_1'), then its blocks.
                let mass = if i == 0 {
                    carry_object::<T, N>(
                        mass,
                        jac,
                        &r,
                        obj.mass,
                        &inertia_w,
                        &mut self.mass_1,
                        &mut self.l_inv_jt[0],
                        n[0],
                    );
                    &self.mass_1
                } else {
                    let u = &mut self.l_inv_jt[1];
                    for c in 0..6 {
                        for k in 0..size::<N>(n[1]) {
                            u[(k, c)] = jac[(c, k)];
                        }
                    }
                    mass
                };
                arm_blocks::<T, N>(&mut self.chol_m[i], &mut self.l_inv_jt[i], mass, n[i], &mut a)
            });
            if let Err(e) = factored {
                let chol = self.chol_m[i];
                self.record_faults(e.lanes, |k| SingularChain::MassMatrix {
                    arm: i,
                    joint: chol.fault(k).map_or(e.index, |f| f.index),
                });
            }
        }
        if let Err(e) = self.chol_a.factor::<6>(&a, 6) {
            self.record_faults(e.lanes, |_| SingularChain::Constraint);
        }
        self.rhs_const = -gamma_c;
        for i in 0..2 {
            let (friction, qd_i) = (&model.arms[i].friction, model.view(qd, i));
            for j in 0..n[i] {
                self.passive[i][j] = data.bias[i][j] + T::splat(friction[j]) * qd_i[j];
            }
        }
        self.passive[0] -= jac_t_mul(&data.kin[0].jacobian, &data.grasp.g_inv(0, &f_o), n[0]);
        self.gamma1 = gamma[0];
        self.b_o = b_o;
        self.inertia_w = inertia_w;
        self.object_mass = obj.mass;
        match self.fault(self.faults.trailing_zeros() as usize) {
            Some(cause) => Err(cause),
            None => Ok(()),
        }
    }

    /// Notes `cause(k)` for each lane `k` in `lanes` that has not failed already (the
    /// first failure of a lane is its cause, as in the scalar run, which stops there).
    #[cold]
    fn record_faults(&mut self, lanes: u32, cause: impl Fn(usize) -> SingularChain) {
        for k in 0..T::LANES {
            if lanes & !self.faults & (1 << k) != 0 {
                self.fault_cause[k] = cause(k);
            }
        }
        self.faults |= lanes;
    }

    /// Lane `k`'s failure in the last factorisation, if it failed (lane 0 for one run).
    pub fn fault(&self, k: usize) -> Option<SingularChain> {
        (k < MAX_LANES && self.faults & (1 << k) != 0).then(|| self.fault_cause[k])
    }

    /// The lanes whose last factorisation failed (bit k: lane k).
    pub fn faults(&self) -> u32 {
        self.faults
    }

    /// Solves for accelerations and contact wrenches under joint torques `tau`.
    pub fn solve(&self, data: &ChainData<T>, tau: &ChainVec<T>) -> ChainAccel<T> {
        let mut out = ChainAccel::default();
        self.solve_into(data, tau, &mut out);
        out
    }

    /// [`Self::solve`] written into `out` (the hot path: no copy of the result).
    pub fn solve_into(&self, data: &ChainData<T>, tau: &ChainVec<T>, out: &mut ChainAccel<T>) {
        // In place, arm by arm, in the arms' windows of `out.qdd`: measured, the arms'
        // parts of tau and of qdd built and stacked as values were most of the solve's
        // copies. The kernels read and write an arm's first n_i entries only.
        let [n1, n2] = data.n;
        let offsets = [0, n1];
        let mut rhs = self.rhs_const;
        for i in 0..2 {
            let n = data.n[i];
            // z_i = L_i^-1 (tau_i - b_i'), and
            // U_i^T z_i = J_ci M_i^-1 (tau_i - b_i') into the right-hand side.
            let z = arm_view_mut(&mut out.qdd, offsets[i]);
            for j in 0..n {
                z[j] = tau[offsets[i] + j] - self.passive[i][j];
            }
            rhs += with_n!(n, N => {
                self.chol_m[i].forward::<N>(z);
                jact_t_mul_k::<T, N>(&self.l_inv_jt[i], z, n)
            });
        }
        // (J_c M'^-1 J_c^T) h_2 = J_c M'^-1 (tau - b') - gamma_c.
        let h2 = self.chol_a.solve(&rhs);
        // qdd_i = L_i^-T (z_i - U_i h_2).
        for i in 0..2 {
            let n = data.n[i];
            let qdd = arm_view_mut(&mut out.qdd, offsets[i]);
            with_n!(n, N => {
                let u_h2 = jact_mul_k::<T, N>(&self.l_inv_jt[i], &h2, n);
                for j in 0..n {
                    qdd[j] -= u_h2[j];
                }
                self.chol_m[i].backward::<N>(qdd);
            });
        }
        for r in n1 + n2..MAX_CHAIN_DOFS {
            out.qdd[r] = T::zero();
        }
        // The object moves with arm 1, and h_1 balances what is left of its Newton-Euler
        // equation M_o vo_dot = W h + b_o.
        let grasp = &data.grasp;
        let a1 = jac_mul(&data.kin[0].jacobian, arm_view(&out.qdd, 0), n1) - self.gamma1;
        out.vo_dot = grasp.g_inv_t(0, &a1);
        let m_vo_dot = vec6(
            &(lin(&out.vo_dot) * T::splat(self.object_mass)),
            &mul3v(&self.inertia_w, &ang(&out.vo_dot)),
        );
        let h1 = grasp.g_inv(0, &(m_vo_dot - self.b_o - grasp.g(1, &h2)));
        out.h = stack(&h1, &h2);
    }
}

/// An arm's blocks of the factorisation, with its size `N` fixed at compile time (see
/// [`with_n`]): `M_i = L_i L_i^T` into `chol` and, in place of the `J_ci^T` that `u` holds
/// (n_i x 6, the transposed rows of the arm's constraint Jacobian `J_ci`), `U_i = L_i^-1
/// J_ci^T` (column by column); adds `J_ci M_i^-1 J_ci^T = U_i^T U_i` to `a` and returns
/// the factorisation's outcome (a failed lane's blocks are meaningless, never used). For
/// arm 1, `M_i` and `J_ci` are those of [`carry_object`].
#[inline(always)]
fn arm_blocks<T: Real, const N: usize>(
    chol: &mut Cholesky<MAX_JOINTS, T>,
    u: &mut JacT<T>,
    mass: &JMat<T>,
    n: usize,
    a: &mut Mat6<T>,
) -> Result<(), NotPositiveDefinite> {
    let n = size::<N>(n);
    let factored = chol.factor::<N>(mass, n);
    for c in 0..6 {
        chol.forward::<N>(column_array(u, c));
    }
    jact_gram_add_k::<T, N>(u, n, a);
    factored
}

/// Arm 1 carrying the object (see [`ChainFactor::update`]), size `N` fixed at compile time:
/// writes the lower triangle of `M_1' = M_1 + J_o^T M_o J_o` into `m1` (n x n; nothing else
/// of it is written or read), with the object Jacobian `J_o = G_1^-T J_1`, and the
/// transpose of arm 1's block of the constraint Jacobian, `J_c1 = -G_2^T J_o`, into `jc_t`
/// (n x 6). Column k of `J_1` is `[v; w]`: `J_o`'s is `[v_o; w]` with `v_o = v - w x r_1`,
/// so `(J_o^T M_o J_o)_rc = m v_o,r . v_o,c + w_r . I_w w_c`, and `J_c1`'s is `-[v_o + w x
/// r_2; w]`. `jc_t` holds `[v_o, I_w w]` per joint in between (no scratch to zero).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn carry_object<T: Real, const N: usize>(
    mass: &JMat<T>,
    jac: &Jac<T>,
    r: &[Vec3<T>; 2],
    object_mass: f64,
    inertia_w: &Mat3<T>,
    m1: &mut JMat<T>,
    jc_t: &mut JacT<T>,
    n: usize,
) {
    let n = size::<N>(n);
    let m_o = T::splat(object_mass);
    let w_of = |k: usize| Vec3::new(jac[(3, k)], jac[(4, k)], jac[(5, k)]);
    for k in 0..n {
        let (v, w) = (Vec3::new(jac[(0, k)], jac[(1, k)], jac[(2, k)]), w_of(k));
        let v_o = v - w.cross(&r[0]);
        let iw = mul3v(inertia_w, &w);
        for a in 0..3 {
            jc_t[(k, a)] = v_o[a];
            jc_t[(k, 3 + a)] = iw[a];
        }
    }
    // Columns written out at compile-time n (`steps`), so the triangular `c..n` unrolls.
    steps!(N, n, c => {
        for rr in c..n {
            let v = jc_t[(rr, 0)] * jc_t[(c, 0)]
                + jc_t[(rr, 1)] * jc_t[(c, 1)]
                + jc_t[(rr, 2)] * jc_t[(c, 2)];
            let w = w_of(rr);
            let iw = w[0] * jc_t[(c, 3)] + w[1] * jc_t[(c, 4)] + w[2] * jc_t[(c, 5)];
            m1[(rr, c)] = mass[(rr, c)] + (v * m_o + iw);
        }
    });
    for k in 0..n {
        let w = w_of(k);
        let v_o = Vec3::new(jc_t[(k, 0)], jc_t[(k, 1)], jc_t[(k, 2)]);
        let v2 = v_o + w.cross(&r[1]);
        for a in 0..3 {
            jc_t[(k, a)] = -v2[a];
            jc_t[(k, 3 + a)] = -w[a];
        }
    }
}

/// Column `c` of an n x 6 matrix as the array the Cholesky kernels work on (columns are
/// contiguous in nalgebra's column-major storage).
#[inline(always)]
fn column_array<T: Real>(b: &mut JacT<T>, c: usize) -> &mut [T; MAX_JOINTS] {
    let col = &mut b.as_mut_slice()[c * MAX_JOINTS..(c + 1) * MAX_JOINTS];
    col.try_into().expect("a column has MAX_JOINTS entries")
}

/// The constraint Jacobian `J_c = [-G_2^T G_1^-T J_1, J_2]` with `c' = J_c qd` (6 x
/// (n_1 + n_2) used).
pub fn constraint_jacobian(data: &ChainData) -> SMatrix6xChain {
    let mut jc = SMatrix6xChain::zeroed();
    let [n1, n2] = data.n;
    for k in 0..n1 {
        let col1 = data.kin[0].jacobian.column(k).into_owned();
        let v_o = data.grasp.g_inv_t(0, &col1);
        jc.set_column(k, &(-data.grasp.g_t(1, &v_o)));
    }
    for k in 0..n2 {
        jc.set_column(n1 + k, &data.kin[1].jacobian.column(k).into_owned());
    }
    jc
}

/// A 6 x (n_1 + n_2) matrix (constraint Jacobian).
pub type SMatrix6xChain = nalgebra::SMatrix<f64, 6, MAX_CHAIN_DOFS>;

/// The projection onto the grasp constraint failed: `M` or `J_c M^-1 J_c^T` is singular
/// (a massless body, or both arms lost rank in a common direction).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProjectionFailed;

/// Projects `q` and then `qd` onto the constraint manifold (mass-weighted least change):
/// `dq = -M^-1 J_c^T (J_c M^-1 J_c^T)^-1 c`, iterated; `dqd` likewise with `J_c qd`.
/// Leaves `data` at the projected positions (dynamics stage not updated).
pub fn project(
    model: &ChainModel,
    q: &mut ChainVec,
    qd: &mut ChainVec,
    data: &mut ChainData,
) -> Result<(), ProjectionFailed> {
    /// Newton iterations are stopped once the drift is below this (m / rad).
    const PROJECTION_TOLERANCE: f64 = 1e-14;
    let nt = model.dofs();
    // With M^-1 block diagonal, the products run over each arm's block only; the sums
    // are those of the dense 12 x 12 product (its zero blocks add exact zeros), so a
    // 6 + 6 chain projects to the same bits as before.
    let correct = |data: &ChainData, c: &Vec6| -> Option<ChainVec> {
        let jc = constraint_jacobian(data);
        let mut minv = [JMat::zeroed(); 2];
        for i in 0..2 {
            let m = mass_matrix(&model.arms[i], &data.kin[i]);
            minv[i] = Cholesky::new_n(&m, model.arms[i].n)
                .ok()?
                .solve_matrix(&JMat::identity());
        }
        // T = J_c M^-1 (6 x nt) and B = M^-1 J_c^T (nt x 6).
        let mut t = SMatrix6xChain::zeroed();
        let mut b = SMatrix6xChain::zeroed();
        for i in 0..2 {
            let (o, n) = (model.offset(i), model.arms[i].n);
            for r in 0..6 {
                for col in 0..n {
                    let mut s = jc[(r, o)] * minv[i][(0, col)];
                    for k in 1..n {
                        s += jc[(r, o + k)] * minv[i][(k, col)];
                    }
                    t[(r, o + col)] = s;
                    let mut s = minv[i][(col, 0)] * jc[(r, o)];
                    for k in 1..n {
                        s += minv[i][(col, k)] * jc[(r, o + k)];
                    }
                    b[(r, o + col)] = s;
                }
            }
        }
        let mut s = Mat6::zeroed();
        for c in 0..6 {
            for r in 0..6 {
                let mut v = t[(r, 0)] * jc[(c, 0)];
                for k in 1..nt {
                    v += t[(r, k)] * jc[(c, k)];
                }
                s[(r, c)] = v;
            }
        }
        let lambda = Cholesky::new(&s)?.solve(c);
        let mut out = ChainVec::zeroed();
        for r in 0..nt {
            let mut v = b[(0, r)] * lambda[0];
            for k in 1..6 {
                v += b[(k, r)] * lambda[k];
            }
            out[r] = -v;
        }
        Some(out)
    };
    update_positions(model, q, data);
    for _ in 0..4 {
        if data.drift.norm() < PROJECTION_TOLERANCE {
            break;
        }
        let Some(dq) = correct(data, &data.drift) else {
            return Err(ProjectionFailed);
        };
        *q += dq;
        update_positions(model, q, data);
    }
    let jc = constraint_jacobian(data);
    let mut c_rate = Vec6::zeroed();
    for r in 0..6 {
        let mut v = jc[(r, 0)] * qd[0];
        for k in 1..nt {
            v += jc[(r, k)] * qd[k];
        }
        c_rate[r] = v;
    }
    let dqd = correct(data, &c_rate).ok_or(ProjectionFailed)?;
    *qd += dqd;
    Ok(())
}
