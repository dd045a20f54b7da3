//! Built-in scenarios for teaching and demos. Geometry: two PUMA 560s facing each other
//! 1.3 m apart, holding a 3 kg box (the reference scenarios' set-up).

use crate::dynamics::spatial::*;
use coopsim_api::{
    ForceFeedbackMode, ForceFeedbackSpec, Pose, QuaternionBranch, Scenario, SensorSpec,
};

/// The reference geometry with inconsistent set-points under law (20).
const BASE_JSON: &str = include_str!("preset_base.json");
/// Two Pandas holding a bar from above (the geometry of the reference run dev5).
const PANDA_PAIR_JSON: &str = include_str!("preset_panda_pair.json");
/// A Panda and a UR5 holding a bar from above (the geometry of the reference run dev6).
const PANDA_UR5_JSON: &str = include_str!("preset_panda_ur5.json");

/// A named, described scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Preset {
    pub name: &'static str,
    pub title: &'static str,
    /// What it shows and which equations.
    pub description: &'static str,
    pub scenario: Scenario,
}

fn base() -> Scenario {
    scenario(BASE_JSON)
}

/// An embedded preset file (part of the build; every preset is compiled by the tests).
/// Read through `parse_scenario`, the one scenario deserializer of the crate (a second
/// one, from text, would double its code in the browser's module).
fn scenario(json: &str) -> Scenario {
    coopsim_api::parse_scenario(json).expect("embedded preset is a valid scenario")
}

/// The scenario with its arms' q0 replaced by the object's initial pose (rounded to
/// 0.1 mm and 1e-9), so that the configuration is solved by inverse kinematics.
fn from_object_pose(mut s: Scenario) -> Scenario {
    let sim = crate::Simulation::new(&s).expect("preset scenario compiles");
    let mut data = crate::dynamics::chain::ChainData::default();
    crate::dynamics::chain::update_positions(&sim.model, &sim.x0.q, &mut data);
    let x = data.object;
    let q = positive_scalar(x.quat());
    let round = |v: f64, step: f64| (v / step).round() * step;
    let (w, i, j, k) = (
        round(q.w, 1e-9),
        round(q.i, 1e-9),
        round(q.j, 1e-9),
        round(q.k, 1e-9),
    );
    s.object.pose0 = Some(Pose {
        position: [
            round(x.pos.x, 1e-4),
            round(x.pos.y, 1e-4),
            round(x.pos.z, 1e-4),
        ],
        orientation: coopsim_api::Quat {
            w,
            x: i,
            y: j,
            z: k,
        },
    });
    for arm in &mut s.arms {
        arm.q0 = None;
    }
    s
}

fn consistent(mut s: Scenario) -> Scenario {
    s.setpoint.p_rd = [0.0; 3];
    s.setpoint.q_rd = coopsim_api::Quat::IDENTITY;
    s
}

fn named(
    name: &'static str,
    title: &'static str,
    description: &'static str,
    mut scenario: Scenario,
) -> Preset {
    scenario.name = Some(name.to_string());
    scenario.description = Some(title.to_string());
    Preset {
        name,
        title,
        description,
        scenario,
    }
}

/// Moves both tool frames 0.1 m back along the flange axis and puts the grasps where
/// the old tool frames were: the same arms and q0, now with virtual sticks r_i != 0.
fn general_grasp(mut s: Scenario) -> Scenario {
    const STICK: f64 = 0.1;
    let mut g = [Vec3::zeros(); 2];
    for (i, arm) in s.arms.iter_mut().enumerate() {
        let tool = frame_from_wire(&arm.tool);
        g[i] = tool.rot.transpose() * Vec3::new(0.0, 0.0, -STICK);
        arm.tool.position[2] -= STICK;
        s.object.grasps[i] = Pose {
            position: g[i].into(),
            orientation: coopsim_api::Quat::IDENTITY,
        };
    }
    // Consistent relative position for this grasp is R_ad (g_2 - g_1); keep the base
    // scenario's inconsistency on top of it.
    let r_ad = quat_to_matrix(&quat_from_wire(&s.setpoint.q_ad));
    let consistent = r_ad * (g[1] - g[0]);
    for k in 0..3 {
        s.setpoint.p_rd[k] += consistent[k];
    }
    s
}

/// The cooperative variables (1)-(7) of the scenario's initial configuration.
fn initial_pose(s: &Scenario) -> crate::control::taskspace::Cooperative {
    let sim = crate::Simulation::new(s).expect("preset scenario compiles");
    let mut data = crate::dynamics::chain::ChainData::default();
    crate::dynamics::chain::update_positions(&sim.model, &sim.x0.q, &mut data);
    let (t1, t2) = (data.kin[0].tool, data.kin[1].tool);
    crate::control::taskspace::cooperative(&t1.pos, &t1.quat(), &t2.pos, &t2.quat())
        .expect("preset tools are not rotated by pi")
}

/// Consistent set-points at the initial pose turned by `angle` about `axis`, on the
/// antipodal quaternion branch: a small perturbation of the {-1, 0} equilibrium.
fn near_antipodal(mut s: Scenario, angle: f64, axis: Vec3) -> Scenario {
    s = consistent(s);
    let c = initial_pose(&s);
    let turn = Quat::from_parts((angle / 2.0).cos(), axis.normalize() * (angle / 2.0).sin());
    let q = c.q_a * turn;
    s.setpoint.p_ad = c.p_a.into();
    s.setpoint.q_ad = coopsim_api::Quat {
        w: q.w,
        x: q.i,
        y: q.j,
        z: q.k,
    };
    s.sim.quaternion_branch = QuaternionBranch::Antipodal;
    s
}

/// All presets, in teaching order.
pub fn presets() -> Vec<Preset> {
    let b = base();
    let mut out = Vec::new();
    out.push(named(
        "consistent",
        "Consistent set-points, law (20)",
        "The set-points agree with the grasp (p_rd = 0, Q_rd = identity). PD control with gravity compensation, law (20), drives every end-effector error (21) to zero; the absolute pose (40), (43) is reached and the internal wrench h_int = V^+ h vanishes, as (22)-(23) predict with e_ss = 0. The Lyapunov function (44) decreases monotonically.",
        consistent(b.clone()),
    ));
    out.push(named(
        "inconsistent_pd",
        "Inconsistent set-points, law (20): internal forces",
        "The desired relative pose (6 mm, 4 degrees) cannot be reached by a rigid grasp. Under law (20) the arms settle at the equilibrium (33), (37)-(38): each end effector misses its set-point by half the inconsistency, the absolute pose is still reached (40), (43), and the object is squeezed by h_int,ss = V^+ K_p e_ss (23).",
        b.clone(),
    ));
    let mut s = b.clone();
    s.controller.sigma = [0.0; 6];
    out.push(named(
        "inconsistent_filtered",
        "Kinetostatic filtering, Sigma = 0: no internal forces",
        "Same inconsistent set-points, now under law (24) with Sigma = 0: the filter W^+ W + V Sigma V^+ removes the control action's component in the internal-force space. The motion is identical to law (20) (Sigma changes only the internal wrench under a rigid grasp), but h_int,ss = Sigma V^+ K_p e_ss = 0 (26).",
        s,
    ));
    let mut s = b.clone();
    s.controller.sigma = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0];
    out.push(named(
        "partial_sigma",
        "Partial filtering: Sigma = diag(0, 0, 0, 1, 1, 1)",
        "Law (24) with the internal forces filtered and the internal moments kept: by (26) each component of h_int,ss is scaled by its sigma_i, so the three force components vanish while the moments equal those of law (20).",
        s,
    ));
    let mut s = b.clone();
    s.controller.sigma = [0.0; 6];
    s.controller.force_feedback = Some(ForceFeedbackSpec {
        kf: [1.0; 6],
        h_int_d: [10.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        mode: ForceFeedbackMode::Algebraic,
        sensor: None,
    });
    out.push(named(
        "force_feedback",
        "Internal-force feedback (55)-(56), algebraic loop",
        "Law (55)-(56) with Sigma = 0, K_f = I and a desired squeeze of 10 N along x. Under a rigid grasp the force loop is algebraic; it is solved exactly at every evaluation. By (58) the internal wrench settles at h_int,d exactly, while the motion is the same as without feedback.",
        s.clone(),
    ));
    let mut s2 = s.clone();
    if let Some(ff) = s2.controller.force_feedback.as_mut() {
        ff.mode = ForceFeedbackMode::Sampled;
        ff.kf = [0.5; 6];
        ff.sensor = Some(SensorSpec {
            noise_std: [0.2, 0.2, 0.2, 0.01, 0.01, 0.01],
            lowpass_time_constant: 0.005,
            seed: 7,
        });
    }
    out.push(named(
        "force_feedback_sampled",
        "Sampled force sensor with noise and low-pass",
        "The same loop closed the way a real controller does it: h_int is measured one control period (1 ms) earlier by a noisy sensor (0.2 N, 0.01 N m) behind a 5 ms low-pass filter, with K_f = 0.5 I. The internal wrench still settles around h_int,d (58); the noise shows in h_int but never in the motion.",
        s2,
    ));
    let mut s3 = s.clone();
    if let Some(ff) = s3.controller.force_feedback.as_mut() {
        ff.mode = ForceFeedbackMode::Sampled;
        ff.kf = [1.01; 6];
        ff.sensor = None;
    }
    s3.sim.duration = 1.0;
    out.push(named(
        "force_feedback_sampled_unstable",
        "Unstable sampled force loop: K_f = 1.01 I",
        "With a one-period delay the sampled internal-force loop h_int,k = ... - K_f h_int,k-1 is stable only if every eigenvalue of K_f is below 1. At K_f = 1.01 I the internal wrench oscillates with a growing amplitude (about 1% per millisecond) while the motion of the arms is unaffected: a rigid grasp never lets internal forces move the object.",
        s3,
    ));
    let mut s = consistent(b.clone());
    s.controller.gravity_compensation.object_mass = 2.5;
    out.push(named(
        "object_mass_error",
        "Imperfect gravity compensation: object mass 2.5 kg for 3 kg",
        "Law (60) with an underestimated object mass. By (61c) W K_p e_ss = W J^-T (g_e - g_e-hat): the object sags by p~_i = 1/2 K_pP^-1 (m - m-hat) g0 z = 3.07 mm at each end effector, and, since the object's gravity has no internal component, h_int,ss = 0 (62c). The function V_g (63) is non-increasing.",
        s,
    ));
    let mut s = consistent(b.clone());
    s.controller.gravity_compensation.link_mass_scale = Some(vec![
        1.0, 0.9, 0.9, 1.0, 1.0, 1.0, 1.0, 1.1, 1.1, 1.0, 1.0, 1.0,
    ]);
    out.push(named(
        "link_mass_error",
        "Imperfect gravity compensation: link masses off by 10%",
        "The controller's models of links 2 and 3 are 10% light on arm 1 and 10% heavy on arm 2. Now g_e - g_e-hat has an internal component: the steady state solves (61c) and the internal wrench follows (62c), h_int,ss = (I + K_f)^-1 [Sigma V^+ K_p e_ss - V^+ J^-T (g_e - g_e-hat)], predicted numerically.",
        s,
    ));
    out.push(named(
        "general_grasp",
        "General grasp with virtual sticks (r_i = 0.1 m)",
        "The tool frames sit 0.1 m from the object's centre of mass, so W = [G_1 G_2] with G_i = [[I, 0], [S(r_i), I]] and W^+ = 1/2 [G_1^-1; G_2^-1], V = [G_1^-1; -G_2^-1] (SPEC section 4). With inconsistent set-points under law (20) the absolute position is still reached but the absolute orientation is not; the equilibrium is predicted numerically from (61c) and (62c).",
        general_grasp(b.clone()),
    ));
    let mut s = near_antipodal(b.clone(), 0.05, Vec3::new(1.0, 1.0, 0.0));
    s.sim.duration = 10.0;
    out.push(named(
        "unstable_equilibrium",
        "Escape from the unstable equilibrium {-1, 0}",
        "The arms start 0.05 rad from a consistent set-point with the quaternion signs on the antipodal branch, eta~_i near -1: physically almost at rest at the set-point, but next to the equilibrium {-1, 0} of (39) where V = 8 k_pO (53). The perturbation puts V below that value (54), so the system cannot return: it leaves, turning the end effectors through a full turn to the stable equilibrium eta~_i = 1, with V decreasing all the way.",
        s,
    ));
    out.push(named(
        "panda_pair",
        "Two Franka Pandas (7 joints each), consistent set-points",
        "Two 7-joint arms from the Panda's URDF (panda_link0 to panda_hand, fingers locked 3 cm open and merged into the hand) hold a 1.5 kg bar from above. Law (20) is used as written with J^T of size 7 x 6; K_D also damps each arm's self-motion. The task-space errors and the internal wrench go to zero as for the PUMA pair; the final joint configuration depends on the transient (the arms are redundant), the task-space equilibrium does not.",
        scenario(PANDA_PAIR_JSON),
    ));
    out.push(named(
        "panda_ur5",
        "A Panda and a UR5: two different arms, inconsistent set-points",
        "A 7-joint Panda (arm 1) and a 6-joint UR5 (arm 2, base_link to tool0) hold a 2 kg bar; the set-points ask for a relative displacement of 1.1 cm and 4 degrees that the rigid grasp forbids. The steady internal wrench is the virtual-stick closed form (26), h_int = V^+ K_p e_ss, whatever the arms: the scheme lives in task space.",
        scenario(PANDA_UR5_JSON),
    ));
    out.push(named(
        "panda_pair_ik",
        "Two Pandas set up from the object's pose (inverse kinematics)",
        "The same two Pandas, but the scenario gives no joint angles: object.pose0 says where the bar starts, and each arm's configuration is solved by inverse kinematics (damped least squares on SE(3), redundancy resolved toward the Panda's ready pose) so that the closed chain closes at t = 0. The solved q0 is echoed in the result.",
        from_object_pose(scenario(PANDA_PAIR_JSON)),
    ));
    out
}

/// The preset of that name.
pub fn preset(name: &str) -> Option<Preset> {
    presets().into_iter().find(|p| p.name == name)
}

/// Names of all presets.
pub fn preset_names() -> Vec<&'static str> {
    presets().iter().map(|p| p.name).collect()
}
