//! The coopsim side of the benchmark against Pinocchio (`scripts/bench-pinocchio.sh`,
//! issue 11). Bench-only: nothing in the project depends on it.
//!
//! ```text
//! pinocchio_pair export PRESET FILE      # the compiled system + one moving state + our results
//! pinocchio_pair time PRESET BATCHES B   # median ns of one closed-chain evaluation
//! ```
//!
//! The moving state is the one `count_evaluations` and the `closed_loop_evaluation`
//! benchmark use: 100 RK4 steps of the preset from its start.
//!
//! `export` writes the system as Pinocchio builds it (`scripts/pinocchio/constraint_dynamics.cpp`
//! reads it): every arm joint as a revolute joint about its own z axis, with its placement
//! in the parent joint's frame and its body (mass, centre of mass, inertia about the centre
//! of mass) in the joint frame, the tool frame in the last joint's frame, the object as a
//! free-flyer and the two grasps; then q, qd and tau (the control law's torques) of the state,
//! the object's pose and twist, and our closed-chain solution at that state with the Baumgarte
//! term switched off (`qdd`, object acceleration, the 12 contact wrenches) for the physics check.

use coopsim_sim::Simulation;
use coopsim_sim::dynamics::chain::ChainData;
use coopsim_sim::dynamics::spatial::*;
use coopsim_sim::model::{JointGeometry, JointType};
use coopsim_sim::presets::preset;
use coopsim_sim::sim::closed_loop::{State, evaluate};
use std::fmt::Write as _;
use std::hint::black_box;
use std::time::Instant;

fn moving_state(sim: &Simulation) -> Result<State, String> {
    let mut data = ChainData::default();
    let mut cstate = sim.initial_controller_state(&mut data);
    let mut x = sim.x0;
    for k in 0..100 {
        let t = k as f64 * sim.dt;
        let eval = sim
            .evaluate_at(&x, &mut cstate, t, &mut data)
            .map_err(|e| e.to_string())?;
        x = sim
            .step(&x, &eval, &cstate, t, &mut data)
            .map_err(|e| e.to_string())?;
    }
    Ok(x)
}

fn put(out: &mut String, label: &str, v: &[f64]) {
    out.push_str(label);
    for x in v {
        write!(out, " {x:.17e}").unwrap();
    }
    out.push('\n');
}

fn mat(m: &Mat3) -> [f64; 9] {
    [
        m[(0, 0)],
        m[(0, 1)],
        m[(0, 2)],
        m[(1, 0)],
        m[(1, 1)],
        m[(1, 2)],
        m[(2, 0)],
        m[(2, 1)],
        m[(2, 2)],
    ]
}

fn put_frame(out: &mut String, label: &str, f: &Frame) {
    let mut v = f.pos.as_slice().to_vec();
    v.extend_from_slice(&mat(&f.rot));
    put(out, label, &v);
}

fn rot_z(angle: f64) -> Frame {
    let (s, c) = angle.sin_cos();
    Frame::new(
        Mat3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0),
        Vec3::zeros(),
    )
}

fn export(sim: &Simulation, x: &State, file: &str) -> Result<(), String> {
    let m = &sim.model;
    let mut out = String::new();
    put(&mut out, "gravity", m.gravity.as_slice());
    put(
        &mut out,
        "baumgarte_rate",
        &[m.stabilization.baumgarte_rate],
    );
    put(&mut out, "object_mass", &[m.object.mass]);
    put(&mut out, "object_inertia", &mat(&m.object.inertia));
    for i in 0..2 {
        put_frame(&mut out, "grasp", &m.grasps[i]);
    }
    for (i, arm) in m.arms.iter().enumerate() {
        put(&mut out, "arm", &[arm.n as f64]);
        // Pinocchio's joint j frame: the frame the motion Rz(q_j) starts from. `body` is
        // the pose of body j's frame in joint j's frame (at q_j = 0 after the motion).
        let mut prev_body = arm.base; // in the parent joint frame (the world for joint 0)
        for j in 0..arm.n {
            let joint = &arm.joints[j];
            if joint.kind != JointType::Revolute {
                return Err(format!("arm {}: joint {} is not revolute", i + 1, j + 1));
            }
            let (placement, body) = match joint.geometry {
                JointGeometry::Dh { offset, .. } => (
                    prev_body.compose(&rot_z(offset)),
                    joint.transform(-offset), // Tz(d) Tx(a) Rx(alpha)
                ),
                JointGeometry::AxisZ { origin } => (prev_body.compose(&origin), Frame::IDENTITY),
            };
            put_frame(&mut out, "joint_placement", &placement);
            put_frame(&mut out, "body_placement", &body);
            let b = &arm.bodies[j];
            let mut v = vec![b.mass];
            v.extend_from_slice(b.com.as_slice());
            v.extend_from_slice(&mat(&b.inertia));
            put(&mut out, "body_inertia", &v);
            put(&mut out, "friction", &[arm.friction[j]]);
            prev_body = body;
        }
        put_frame(&mut out, "tool", &prev_body.compose(&arm.tool));
    }
    // The state, and our solution at it without the Baumgarte term.
    let nt = m.dofs();
    let mut data = ChainData::default();
    let cstate = sim.initial_controller_state(&mut data);
    let mut model0 = m.clone();
    model0.stabilization.baumgarte_rate = 0.0;
    let e = evaluate(&model0, &sim.controller, &cstate, x, 0.0, &mut data)
        .map_err(|e| e.to_string())?;
    put(&mut out, "q", &x.q.as_slice()[..nt]);
    put(&mut out, "qd", &x.qd.as_slice()[..nt]);
    put(&mut out, "tau", &e.tau.as_slice()[..nt]);
    put_frame(&mut out, "object_pose", &data.object);
    put(&mut out, "object_twist", data.v_o.as_slice());
    put(&mut out, "drift", data.drift.as_slice());
    put_frame(&mut out, "tool_pose", &data.kin[0].tool);
    put_frame(&mut out, "tool_pose", &data.kin[1].tool);
    put(&mut out, "expected_qdd", &e.accel.qdd.as_slice()[..nt]);
    put(&mut out, "expected_object_accel", e.accel.vo_dot.as_slice());
    put(&mut out, "expected_h", e.accel.h.as_slice());
    std::fs::write(file, out).map_err(|e| format!("{file}: {e}"))
}

fn time(sim: &Simulation, x: &State, batches: usize, batch: usize) -> Result<(), String> {
    let mut data = ChainData::default();
    let cstate = sim.initial_controller_state(&mut data);
    let mut per_eval = Vec::with_capacity(batches);
    let mut sum = 0.0;
    for _ in 0..batches {
        let start = Instant::now();
        for _ in 0..batch {
            let e = evaluate(
                &sim.model,
                &sim.controller,
                &cstate,
                black_box(x),
                0.0,
                &mut data,
            )
            .map_err(|e| e.to_string())?;
            sum += black_box(&e).accel.qdd[0];
        }
        per_eval.push(start.elapsed().as_nanos() as f64 / batch as f64);
    }
    per_eval.sort_by(f64::total_cmp);
    println!(
        "coopsim closed_loop_evaluation: median {:.1} ns, p10 {:.1} ns, fastest batch {:.1} ns ({batches} batches of {batch}; checksum {sum:e})",
        per_eval[per_eval.len() / 2],
        per_eval[per_eval.len() / 10],
        per_eval[0]
    );
    Ok(())
}

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: pinocchio_pair export PRESET FILE | time PRESET BATCHES BATCH";
    let (mode, name) = match (args.first(), args.get(1)) {
        (Some(m), Some(p)) => (m.as_str(), p.as_str()),
        _ => return Err(usage.into()),
    };
    let p = preset(name).ok_or_else(|| format!("no preset {name:?}"))?;
    let sim = Simulation::new(&p.scenario).map_err(|e| e.to_string())?;
    let x = moving_state(&sim)?;
    let count = |k: usize, default: usize| -> Result<usize, String> {
        args.get(k).map_or(Ok(default), |a| {
            a.parse().map_err(|_| format!("not a count: {a:?}"))
        })
    };
    match mode {
        "export" => export(&sim, &x, args.get(2).ok_or(usage)?),
        "time" => time(&sim, &x, count(2, 200)?, count(3, 1000)?),
        _ => Err(usage.into()),
    }
}
