//! Benchmarks of the hot path: one closed-chain evaluation (kinematics, Jacobians, M,
//! bias, contact wrenches, control law) and one RK4 step, for each built-in arm pair
//! (two PUMA 560s, two Pandas, a Panda and a UR5), the stages of one arm, and the compile
//! step (URDF parse, chain, start checks, inverse kinematics, prediction).
//!
//! Run: `cargo bench -p coopsim-sim --bench dynamics`

use coopsim_sim::Simulation;
use coopsim_sim::dynamics::arm::{ArmKinematics, forward_kinematics, mass_matrix, rnea};
use coopsim_sim::dynamics::chain::{
    ChainAccel, ChainData, ChainFactor, update_dynamics, update_kkt, update_positions,
};
use coopsim_sim::dynamics::cholesky::Cholesky;
use coopsim_sim::dynamics::spatial::*;
use coopsim_sim::presets::preset;
use coopsim_sim::sim::closed_loop::{Evaluation, State, evaluate_into};
use divan::black_box;

fn main() {
    divan::main();
}

/// The arm pairs: the preset each one is timed on.
const PAIRS: [&str; 3] = ["puma", "panda", "panda_ur5"];

fn preset_of(pair: &str) -> &'static str {
    match pair {
        "puma" => "inconsistent_pd",
        "panda" => "panda_pair",
        _ => "panda_ur5",
    }
}

/// The pair's preset, moving (a state from its transient).
fn setup(pair: &str) -> (Simulation, State) {
    let sim = Simulation::new(&preset(preset_of(pair)).unwrap().scenario).unwrap();
    let mut data = ChainData::default();
    let mut cstate = sim.initial_controller_state(&mut data);
    let mut x = sim.x0;
    for n in 0..100 {
        let t = n as f64 * sim.dt;
        let eval = sim.evaluate_at(&x, &mut cstate, t, &mut data).unwrap();
        x = sim.step(&x, &eval, &cstate, t, &mut data).unwrap();
    }
    (sim, x)
}

#[divan::bench(args = PAIRS)]
fn closed_loop_evaluation(bencher: divan::Bencher, pair: &str) {
    let (sim, x) = setup(pair);
    let mut data = ChainData::default();
    let cstate = sim.initial_controller_state(&mut data);
    let mut out = Evaluation::default();
    bencher.bench_local(|| {
        evaluate_into(
            &sim.model,
            &sim.controller,
            &cstate,
            black_box(&x),
            0.0,
            &mut data,
            &mut out,
        )
        .unwrap();
        black_box(&out);
    });
}

/// The plant's part of an evaluation for one run: positions, dynamics, KKT factor and
/// one solve (no control law); compare with [`chain_dynamics_lanes`] per lane.
#[divan::bench(args = PAIRS)]
fn chain_dynamics(bencher: divan::Bencher, pair: &str) {
    let (sim, x) = setup(pair);
    let mut data = ChainData::default();
    let mut out = ChainAccel::default();
    let tau = ChainVec::repeat(1.0);
    bencher.bench_local(|| {
        let x = black_box(&x);
        update_positions(&sim.model, &x.q, &mut data);
        update_dynamics(&sim.model, &x.qd, &mut data);
        update_kkt(&sim.model, &x.qd, &mut data).unwrap();
        data.kkt.solve_into(&data, &tau, &mut out);
        black_box(&out);
    });
}

/// [`chain_dynamics`] for `L` runs at once, one per lane (`Lanes<L>`): divide by `L` for
/// the time per run.
/// (Three functions rather than divan's `consts`, which does not build for wasm32.)
fn chain_dynamics_lanes<const L: usize>(bencher: divan::Bencher, pair: &str) {
    let (sim, x) = setup(pair);
    let spread = |v: &ChainVec, k: usize| {
        ChainVec::<Lanes<L>>::from_fn(|r, _| {
            Lanes(std::array::from_fn(|l| v[r] + 1e-3 * (l + k) as f64))
        })
    };
    let (q, qd) = (spread(&x.q, 0), spread(&x.qd, 1));
    let mut data = ChainData::<Lanes<L>>::default();
    let mut out = ChainAccel::default();
    let tau = ChainVec::repeat(Lanes([1.0; L]));
    bencher.bench_local(|| {
        update_positions(&sim.model, black_box(&q), &mut data);
        update_dynamics(&sim.model, black_box(&qd), &mut data);
        update_kkt(&sim.model, &qd, &mut data).unwrap();
        data.kkt.solve_into(&data, &tau, &mut out);
        black_box(&out);
    });
}

#[divan::bench(args = PAIRS)]
fn chain_dynamics_lanes_2(bencher: divan::Bencher, pair: &str) {
    chain_dynamics_lanes::<2>(bencher, pair)
}

#[divan::bench(args = PAIRS)]
fn chain_dynamics_lanes_4(bencher: divan::Bencher, pair: &str) {
    chain_dynamics_lanes::<4>(bencher, pair)
}

#[divan::bench(args = PAIRS)]
fn chain_dynamics_lanes_8(bencher: divan::Bencher, pair: &str) {
    chain_dynamics_lanes::<8>(bencher, pair)
}

#[divan::bench(args = PAIRS)]
fn rk4_step(bencher: divan::Bencher, pair: &str) {
    let (sim, x) = setup(pair);
    let mut data = ChainData::default();
    let mut cstate = sim.initial_controller_state(&mut data);
    bencher.bench_local(|| {
        let eval = sim
            .evaluate_at(black_box(&x), &mut cstate, 0.0, &mut data)
            .unwrap();
        sim.step(&x, &eval, &cstate, 0.0, &mut data).unwrap()
    });
}

#[divan::bench(args = PAIRS)]
fn full_preset_one_simulated_second(bencher: divan::Bencher, pair: &str) {
    let mut s = preset(preset_of(pair)).unwrap().scenario;
    s.sim.duration = 1.0;
    let sim = Simulation::new(&s).unwrap();
    bencher.bench_local(|| sim.run(&mut coopsim_sim::NoObserver).unwrap());
}

#[divan::bench(args = PAIRS)]
fn stage_forward_kinematics(bencher: divan::Bencher, pair: &str) {
    let (sim, x) = setup(pair);
    let mut kin = ArmKinematics::default();
    let q = sim.model.part(&x.q, 0);
    bencher.bench_local(|| forward_kinematics(&sim.model.arms[0], black_box(&q), &mut kin));
}

#[divan::bench(args = PAIRS)]
fn stage_mass_matrix(bencher: divan::Bencher, pair: &str) {
    let (sim, x) = setup(pair);
    let mut kin = ArmKinematics::default();
    forward_kinematics(&sim.model.arms[0], &sim.model.part(&x.q, 0), &mut kin);
    bencher.bench_local(|| mass_matrix(&sim.model.arms[0], black_box(&kin)));
}

#[divan::bench(args = PAIRS)]
fn stage_rnea(bencher: divan::Bencher, pair: &str) {
    let (sim, x) = setup(pair);
    let mut kin = ArmKinematics::default();
    forward_kinematics(&sim.model.arms[0], &sim.model.part(&x.q, 0), &mut kin);
    let qd = sim.model.part(&x.qd, 0);
    bencher.bench_local(|| {
        rnea(
            &sim.model.arms[0],
            black_box(&kin),
            &qd,
            &JVec::zeros(),
            &sim.model.gravity,
        )
    });
}

#[divan::bench(args = PAIRS)]
fn stage_chain_factor(bencher: divan::Bencher, pair: &str) {
    let (sim, x) = setup(pair);
    let mut data = ChainData::default();
    update_positions(&sim.model, &x.q, &mut data);
    update_dynamics(&sim.model, &x.qd, &mut data);
    bencher.bench_local(|| ChainFactor::new(&sim.model, black_box(&x.qd), &data).unwrap());
}

/// The 6 x 6 Cholesky of the closed chain's Schur complement alone.
#[divan::bench]
fn stage_cholesky6(bencher: divan::Bencher) {
    let mut a = Mat6::identity() * 3.0;
    for i in 0..6 {
        for j in 0..6 {
            a[(i, j)] += 1.0 / (1.0 + (i + j) as f64);
        }
    }
    bencher.bench_local(|| Cholesky::new(&black_box(a)).unwrap());
}

/// Factor and solve of an n x n joint-space matrix with 6 right-hand sides (M^-1 J^T).
#[divan::bench(args = [6, 7])]
fn stage_cholesky_n_solve6(bencher: divan::Bencher, n: usize) {
    let mut a = JMat::zeros();
    for i in 0..n {
        for j in 0..n {
            a[(i, j)] = 1.0 / (1.0 + (i + j) as f64) + if i == j { 3.0 } else { 0.0 };
        }
    }
    let b = JacT::from_fn(|r, c| if r < n { (r + c) as f64 } else { 0.0 });
    bencher.bench_local(|| {
        Cholesky::new_n(&black_box(a), n)
            .unwrap()
            .solve_matrix(&black_box(b))
    });
}

/// Compiling a scenario (validation, models, initial checks, the paper's prediction):
/// the serial part of every run and of a sweep's expansion. The Panda presets include
/// parsing the URDF and cutting the chain; `panda_pair_ik` solves both arms' inverse
/// kinematics from the object pose.
#[divan::bench(args = ["inconsistent_pd", "object_mass_error", "general_grasp", "panda_pair", "panda_ur5", "panda_pair_ik"])]
fn compile_scenario(bencher: divan::Bencher, name: &str) {
    let s = preset(name).unwrap().scenario;
    bencher.bench(|| Simulation::new(divan::black_box(&s)).unwrap());
}
