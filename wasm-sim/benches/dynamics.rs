//! Benchmarks of the hot path: one closed-chain evaluation (kinematics, Jacobians, M,
//! bias, contact wrenches, control law) and one RK4 step of the two-PUMA system.
//!
//! Run: `cargo bench -p coopsim-sim --bench dynamics`

use coopsim_sim::Simulation;
use coopsim_sim::chain::{ChainData, ChainFactor, update_dynamics, update_positions};
use coopsim_sim::closed_loop::{State, evaluate};
use coopsim_sim::presets::preset;
use coopsim_sim::robot::{ArmKinematics, forward_kinematics, mass_matrix, rnea};
use coopsim_sim::spatial::*;
use divan::black_box;

fn main() {
    divan::main();
}

/// The `inconsistent_pd` preset, moving (a state from its transient).
fn setup() -> (Simulation, State) {
    let sim = Simulation::new(&preset("inconsistent_pd").unwrap().scenario).unwrap();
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

#[divan::bench]
fn closed_loop_evaluation(bencher: divan::Bencher) {
    let (sim, x) = setup();
    let mut data = ChainData::default();
    let cstate = sim.initial_controller_state(&mut data);
    bencher.bench_local(|| {
        evaluate(
            &sim.model,
            &sim.controller,
            &cstate,
            black_box(&x),
            0.0,
            &mut data,
        )
        .unwrap()
    });
}

#[divan::bench]
fn rk4_step(bencher: divan::Bencher) {
    let (sim, x) = setup();
    let mut data = ChainData::default();
    let mut cstate = sim.initial_controller_state(&mut data);
    bencher.bench_local(|| {
        let eval = sim
            .evaluate_at(black_box(&x), &mut cstate, 0.0, &mut data)
            .unwrap();
        sim.step(&x, &eval, &cstate, 0.0, &mut data).unwrap()
    });
}

#[divan::bench]
fn stage_forward_kinematics(bencher: divan::Bencher) {
    let (sim, x) = setup();
    let mut kin = ArmKinematics::default();
    let q = halves(&x.q)[0];
    bencher.bench_local(|| forward_kinematics(&sim.model.arms[0], black_box(&q), &mut kin));
}

#[divan::bench]
fn stage_mass_matrix(bencher: divan::Bencher) {
    let (sim, x) = setup();
    let mut kin = ArmKinematics::default();
    forward_kinematics(&sim.model.arms[0], &halves(&x.q)[0], &mut kin);
    bencher.bench_local(|| mass_matrix(&sim.model.arms[0], black_box(&kin)));
}

#[divan::bench]
fn stage_rnea(bencher: divan::Bencher) {
    let (sim, x) = setup();
    let mut kin = ArmKinematics::default();
    forward_kinematics(&sim.model.arms[0], &halves(&x.q)[0], &mut kin);
    let qd = halves(&x.qd)[0];
    bencher.bench_local(|| {
        rnea(
            &sim.model.arms[0],
            black_box(&kin),
            &qd,
            &Vec6::zeros(),
            &sim.model.gravity,
        )
    });
}

#[divan::bench]
fn stage_chain_factor(bencher: divan::Bencher) {
    let (sim, x) = setup();
    let mut data = ChainData::default();
    update_positions(&sim.model, &x.q, &mut data);
    update_dynamics(&sim.model, &x.qd, &mut data);
    bencher.bench_local(|| ChainFactor::new(&sim.model, black_box(&x.qd), &data).unwrap());
}

#[divan::bench]
fn full_preset_one_simulated_second(bencher: divan::Bencher) {
    let mut s = preset("inconsistent_pd").unwrap().scenario;
    s.sim.duration = 1.0;
    let sim = Simulation::new(&s).unwrap();
    bencher.bench_local(|| sim.run(&mut coopsim_sim::NoObserver).unwrap());
}

#[divan::bench]
fn stage_cholesky12(bencher: divan::Bencher) {
    let mut a = Mat12::identity() * 3.0;
    for i in 0..12 {
        for j in 0..12 {
            a[(i, j)] += 1.0 / (1.0 + (i + j) as f64);
        }
    }
    bencher.bench_local(|| coopsim_sim::cholesky::Cholesky::new(&black_box(a)).unwrap());
}

#[divan::bench]
fn stage_cholesky6_solve6(bencher: divan::Bencher) {
    let mut a = Mat6::identity() * 3.0;
    for i in 0..6 {
        for j in 0..6 {
            a[(i, j)] += 1.0 / (1.0 + (i + j) as f64);
        }
    }
    bencher.bench_local(|| {
        coopsim_sim::cholesky::Cholesky::new(&black_box(a))
            .unwrap()
            .solve_matrix(&black_box(a))
    });
}

/// Compiling a scenario (validation, models, initial checks, the paper's prediction):
/// the serial part of every run and of a sweep's expansion.
#[divan::bench(args = ["inconsistent_pd", "object_mass_error", "general_grasp"])]
fn compile_scenario(bencher: divan::Bencher, name: &str) {
    let s = coopsim_sim::presets::preset(name).unwrap().scenario;
    bencher.bench(|| Simulation::new(divan::black_box(&s)).unwrap());
}
