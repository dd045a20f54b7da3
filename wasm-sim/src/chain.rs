//! The closed kinematic chain: two arms rigidly holding one object, (8), (9), (12).
//!
//! State: the 12 joint positions and velocities. The object pose and twist follow from
//! arm 1 through its rigid grasp (`X_W_O = X_W_T1 X_T1_O`); any violation of the grasp
//! therefore shows up at arm 2 as the constraint drift `c` (SPEC §5).
//!
//! At every evaluation joint accelerations, object acceleration and all 12 contact
//! wrenches are solved together from the KKT system
//! ```text
//! [ M   0    J^T ] [qdd ]   [ tau - C qd - F qd - g        ]
//! [ 0   M_o  -W  ] [vo_d] = [ -(g_o + C_o v_o)             ]
//! [ J  -W^T  0   ] [ h  ]   [ -Jdot qd + a_c - 2w c' - w^2 c ]
//! ```
//! by its Schur complement on h, `A = J M^-1 J^T + W^T M_o^-1 W` (12x12, Cholesky).
//! J is never inverted: the solve stays valid through single-arm singularities.

use crate::cholesky::Cholesky;
use crate::grasp::Grasp;
use crate::robot::*;
use crate::spatial::*;

/// The held object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectModel {
    /// Mass [kg].
    pub mass: f64,
    /// Inertia about the centre of mass, object axes [kg m^2].
    pub inertia: Mat3,
    pub inertia_inv: Mat3,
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

/// Everything computed at one state (positions and velocities), grouped by stage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChainData {
    // --- kinematics (positions) ---
    pub kin: [ArmKinematics; 2],
    /// `X_W_O` from arm 1.
    pub object: Frame,
    /// Virtual sticks r_i = p_i - p_o.
    pub grasp: Grasp,
    /// Constraint violation `c` of arm 2: [p_2 - p_2*; rotation vector of R_2 R_2*^T].
    pub drift: Vec6,
    // --- velocities ---
    /// Tool twists v_i = J_i qd_i.
    pub v_ee: [Vec6; 2],
    /// Object twist at the object point (from arm 1).
    pub v_o: Vec6,
    /// Constraint velocity `c' = v_2 - G_2^T v_o`.
    pub drift_rate: Vec6,
    // --- dynamics terms ---
    pub mass: [Mat6; 2],
    /// `C qd + g` per arm.
    pub bias: [Vec6; 2],
    /// `g(q)` per arm (true model).
    pub gravity_torque: [Vec6; 2],
    /// `Jdot qd` per arm.
    pub jdot_qd: [Vec6; 2],
}

impl Default for ChainData {
    fn default() -> Self {
        Self {
            kin: [ArmKinematics::default(); 2],
            object: Frame::IDENTITY,
            grasp: Grasp::default(),
            drift: Vec6::zeros(),
            v_ee: [Vec6::zeros(); 2],
            v_o: Vec6::zeros(),
            drift_rate: Vec6::zeros(),
            mass: [Mat6::zeros(); 2],
            bias: [Vec6::zeros(); 2],
            gravity_torque: [Vec6::zeros(); 2],
            jdot_qd: [Vec6::zeros(); 2],
        }
    }
}

impl ChainData {
    /// Stacked joint-space Jacobian product `J x` for a 12-vector.
    #[inline]
    pub fn j(&self, x: &Vec12) -> Vec12 {
        let [a, b] = halves(x);
        stack(&(self.kin[0].jacobian * a), &(self.kin[1].jacobian * b))
    }

    /// `J^T y` for a stacked 12-vector of wrenches.
    #[inline]
    pub fn j_t(&self, y: &Vec12) -> Vec12 {
        let [a, b] = halves(y);
        stack(
            &(self.kin[0].jacobian.transpose() * a),
            &(self.kin[1].jacobian.transpose() * b),
        )
    }

    /// Position of tool i [m].
    pub fn p(&self, i: usize) -> Vec3 {
        self.kin[i].tool.pos
    }
}

/// Positions stage: forward kinematics, object pose, virtual sticks and drift.
pub fn update_positions(model: &ChainModel, q: &Vec12, data: &mut ChainData) {
    let [q1, q2] = halves(q);
    forward_kinematics(&model.arms[0], &q1, &mut data.kin[0]);
    forward_kinematics(&model.arms[1], &q2, &mut data.kin[1]);
    data.object = data.kin[0].tool.compose(&model.grasps_inv[0]);
    let p_o = data.object.pos;
    data.grasp = Grasp::new(data.kin[0].tool.pos - p_o, data.kin[1].tool.pos - p_o);
    let target = data.object.compose(&model.grasps[1]);
    let rot_err = positive_scalar(data.kin[1].tool.quat() * target.quat().conjugate());
    data.drift = vec6(
        &(data.kin[1].tool.pos - target.pos),
        &rotation_vector(&rot_err),
    );
}

/// Rotation vector (axis times angle) of a unit quaternion with eta >= 0.
fn rotation_vector(q: &Quat) -> Vec3 {
    let s = q.imag().norm();
    if s < 1e-300 {
        return Vec3::zeros();
    }
    q.imag() * (2.0 * s.atan2(q.w) / s)
}

/// Velocities and dynamics stage (after [`update_positions`]): twists, `M`, `C qd + g`,
/// `g`, `Jdot qd`.
pub fn update_dynamics(model: &ChainModel, qd: &Vec12, data: &mut ChainData) {
    let qds = halves(qd);
    for i in 0..2 {
        let arm = &model.arms[i];
        let kin = &data.kin[i];
        data.v_ee[i] = kin.jacobian * qds[i];
        data.mass[i] = mass_matrix(arm, kin);
        let (bias, jdot_qd) = rnea(arm, kin, &qds[i], &Vec6::zeros(), &model.gravity);
        data.bias[i] = bias;
        data.jdot_qd[i] = jdot_qd;
        data.gravity_torque[i] = gravity_torque(arm, kin, &model.gravity, &[1.0; 6]);
    }
    data.v_o = data.grasp.g_inv_t(0, &data.v_ee[0]);
    data.drift_rate = data.v_ee[1] - data.grasp.g_t(1, &data.v_o);
}

/// The solved closed-chain accelerations and contact wrenches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChainAccel {
    /// Joint accelerations [rad/s^2].
    pub qdd: Vec12,
    /// Object acceleration [p_o_ddot; omega_o_dot] at the object point.
    pub vo_dot: Vec6,
    /// Contact wrenches h_i that arm i applies on the object, at tool origin i [N, N m].
    pub h: Vec12,
}

/// The closed chain is singular at this state (both arms lose rank in a common direction):
/// the contact wrenches are not determined.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SingularChain;

/// The factorised KKT system at one state; solving it for several torques is cheap.
pub struct ChainFactor {
    chol_m: [Cholesky<6>; 2],
    /// `M_i^-1 J_i^T`.
    minv_jt: [Mat6; 2],
    chol_a: Cholesky<12>,
    /// `-W^T M_o^-1 (g_o + C_o v_o) ... ` part of the right-hand side independent of tau.
    rhs_const: Vec12,
    /// `M_o^-1 b_o` with `b_o = -(g_o + C_o v_o)`.
    mo_inv_bo: Vec6,
    mo_inv_lin: f64,
    mo_inv_ang: Mat3,
    /// `F qd + C qd + g`.
    passive: Vec12,
}

impl ChainFactor {
    /// Factorises the KKT system at the state in `data` (positions and dynamics stages done).
    pub fn new(model: &ChainModel, qd: &Vec12, data: &ChainData) -> Result<Self, SingularChain> {
        let qds = halves(qd);
        let chol_m = [
            Cholesky::new(&data.mass[0]).ok_or(SingularChain)?,
            Cholesky::new(&data.mass[1]).ok_or(SingularChain)?,
        ];
        let minv_jt = [
            chol_m[0].solve_matrix(&data.kin[0].jacobian.transpose()),
            chol_m[1].solve_matrix(&data.kin[1].jacobian.transpose()),
        ];
        let obj = &model.object;
        let r_o = data.object.rot;
        let mo_inv_lin = 1.0 / obj.mass;
        let mo_inv_ang = r_o * obj.inertia_inv * r_o.transpose();
        let inertia_w = r_o * obj.inertia * r_o.transpose();
        // A = blockdiag(J_i M_i^-1 J_i^T) + W^T M_o^-1 W, with the object block written out:
        // G_i^T M_o^-1 G_j = [[a I - S_i B S_j, -S_i B], [B S_j, B]], M_o^-1 = diag(a I, B).
        let mut a = Mat12::zeros();
        let s = [skew(&data.grasp.r[0]), skew(&data.grasp.r[1])];
        let b_s = [mo_inv_ang * s[0], mo_inv_ang * s[1]];
        for i in 0..2 {
            let s_b = s[i] * mo_inv_ang;
            for j in 0..2 {
                let (r, c) = (6 * i, 6 * j);
                let top_left = Mat3::from_diagonal_element(mo_inv_lin) - s[i] * b_s[j];
                a.fixed_view_mut::<3, 3>(r, c).copy_from(&top_left);
                a.fixed_view_mut::<3, 3>(r, c + 3).copy_from(&(-s_b));
                a.fixed_view_mut::<3, 3>(r + 3, c).copy_from(&b_s[j]);
                a.fixed_view_mut::<3, 3>(r + 3, c + 3)
                    .copy_from(&mo_inv_ang);
            }
        }
        for i in 0..2 {
            let block = data.kin[i].jacobian * minv_jt[i];
            let mut view = a.fixed_view_mut::<6, 6>(6 * i, 6 * i);
            view += block;
        }
        let chol_a = Cholesky::new(&a).ok_or(SingularChain)?;
        // Object side: b_o = -(g_o + C_o v_o), g_o = [-m g; 0], C_o v_o = [0; w x (I w)].
        let omega = ang(&data.v_o);
        let b_o = -vec6(
            &(-obj.mass * model.gravity),
            &omega.cross(&(inertia_w * omega)),
        );
        let mo_inv_bo = vec6(&(lin(&b_o) * mo_inv_lin), &(mo_inv_ang * ang(&b_o)));
        // Constraint side: gamma_i = -Jdot_i qd_i + [w x (w x r_i); 0] - stabilisation.
        let mut gamma = Vec12::zeros();
        for i in 0..2 {
            let r = data.grasp.r[i];
            let centripetal = vec6(&omega.cross(&omega.cross(&r)), &Vec3::zeros());
            gamma
                .fixed_rows_mut::<6>(6 * i)
                .copy_from(&(centripetal - data.jdot_qd[i]));
        }
        let rate = model.stabilization.baumgarte_rate;
        if rate > 0.0 {
            let stab = data.drift_rate * (2.0 * rate) + data.drift * (rate * rate);
            let mut g2 = gamma.fixed_rows_mut::<6>(6);
            g2 -= stab;
        }
        let rhs_const = -data.grasp.w_t(&mo_inv_bo) - gamma;
        let mut passive = Vec12::zeros();
        for i in 0..2 {
            let f = model.arms[i].friction.component_mul(&qds[i]);
            passive
                .fixed_rows_mut::<6>(6 * i)
                .copy_from(&(data.bias[i] + f));
        }
        Ok(Self {
            chol_m,
            minv_jt,
            chol_a,
            rhs_const,
            mo_inv_bo,
            mo_inv_lin,
            mo_inv_ang,
            passive,
        })
    }

    /// Solves for accelerations and contact wrenches under joint torques `tau`.
    pub fn solve(&self, data: &ChainData, tau: &Vec12) -> ChainAccel {
        let rhs_q = halves(&(tau - self.passive));
        let y = [
            self.chol_m[0].solve(&rhs_q[0]),
            self.chol_m[1].solve(&rhs_q[1]),
        ];
        let mut rhs = self.rhs_const;
        for i in 0..2 {
            let mut r = rhs.fixed_rows_mut::<6>(6 * i);
            r += data.kin[i].jacobian * y[i];
        }
        let h = self.chol_a.solve(&rhs);
        let hs = halves(&h);
        let qdd = stack(
            &(y[0] - self.minv_jt[0] * hs[0]),
            &(y[1] - self.minv_jt[1] * hs[1]),
        );
        let wh = data.grasp.w(&h);
        let vo_dot =
            self.mo_inv_bo + vec6(&(lin(&wh) * self.mo_inv_lin), &(self.mo_inv_ang * ang(&wh)));
        ChainAccel { qdd, vo_dot, h }
    }
}

/// The constraint Jacobian `J_c = [-G_2^T G_1^-T J_1, J_2]` with `c' = J_c qd`.
pub fn constraint_jacobian(data: &ChainData) -> Mat6x12 {
    let mut jc = Mat6x12::zeros();
    for k in 0..6 {
        let col1 = data.kin[0].jacobian.column(k).into_owned();
        let v_o = data.grasp.g_inv_t(0, &col1);
        jc.set_column(k, &(-data.grasp.g_t(1, &v_o)));
        jc.set_column(6 + k, &data.kin[1].jacobian.column(k).into_owned());
    }
    jc
}

/// Projects `q` and then `qd` onto the constraint manifold (mass-weighted least change):
/// `dq = -M^-1 J_c^T (J_c M^-1 J_c^T)^-1 c`, iterated; `dqd` likewise with `J_c qd`.
/// Leaves `data` at the projected positions (dynamics stage not updated).
pub fn project(model: &ChainModel, q: &mut Vec12, qd: &mut Vec12, data: &mut ChainData) {
    /// Newton iterations are stopped once the drift is below this (m / rad).
    const PROJECTION_TOLERANCE: f64 = 1e-14;
    let correct = |data: &ChainData, c: &Vec6| -> Option<Vec12> {
        let jc = constraint_jacobian(data);
        let mut minv = Mat12::zeros();
        for i in 0..2 {
            let m = mass_matrix(&model.arms[i], &data.kin[i]);
            let inv = Cholesky::new(&m)?.solve_matrix(&Mat6::identity());
            minv.fixed_view_mut::<6, 6>(6 * i, 6 * i).copy_from(&inv);
        }
        let s = jc * minv * jc.transpose();
        let lambda = Cholesky::new(&s)?.solve(c);
        Some(-(minv * jc.transpose() * lambda))
    };
    update_positions(model, q, data);
    for _ in 0..4 {
        if data.drift.norm() < PROJECTION_TOLERANCE {
            break;
        }
        let Some(dq) = correct(data, &data.drift) else {
            return;
        };
        *q += dq;
        update_positions(model, q, data);
    }
    let c_rate = constraint_jacobian(data) * *qd;
    if let Some(dqd) = correct(data, &c_rate) {
        *qd += dqd;
    }
}
