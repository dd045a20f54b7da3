//! Runs `N` evaluations for `L` runs in lanes, for callgrind instruction counts per lane
//! (see count_evaluations): of the plant (positions, dynamics, KKT factor, one solve), or
//! with `loop` as the fourth argument of the whole closed loop (`evaluate_lanes_into`:
//! the plant, the control law, the force loop), the counterpart of count_evaluations.
use coopsim_sim::Simulation;
use coopsim_sim::dynamics::chain::*;
use coopsim_sim::dynamics::spatial::*;
use coopsim_sim::presets::preset;
use std::hint::black_box;

fn run<const L: usize>(sim: &Simulation, n: u64) -> f64 {
    let x = sim.x0;
    let spread = |v: &ChainVec, k: usize| {
        ChainVec::<Lanes<L>>::from_fn(|r, _| {
            Lanes(std::array::from_fn(|l| v[r] + 1e-3 * (l + k) as f64))
        })
    };
    let (q, qd) = (spread(&x.q, 0), spread(&x.qd, 1));
    let mut data = ChainData::<Lanes<L>>::default();
    let mut out = ChainAccel::default();
    let tau = ChainVec::repeat(Lanes([1.0; L]));
    let mut sum = 0.0;
    for _ in 0..n {
        update_positions(&sim.model, black_box(&q), &mut data);
        update_dynamics(&sim.model, black_box(&qd), &mut data);
        update_kkt(&sim.model, &qd, &mut data).unwrap();
        data.kkt.solve_into(&data, &tau, &mut out);
        sum += black_box(&out).h[0].0[0];
    }
    sum
}

fn run1(sim: &Simulation, n: u64) -> f64 {
    let x = sim.x0;
    let mut data = ChainData::default();
    let mut out = ChainAccel::default();
    let tau = ChainVec::repeat(1.0);
    let mut sum = 0.0;
    for _ in 0..n {
        update_positions(&sim.model, black_box(&x.q), &mut data);
        update_dynamics(&sim.model, black_box(&x.qd), &mut data);
        update_kkt(&sim.model, &x.qd, &mut data).unwrap();
        data.kkt.solve_into(&data, &tau, &mut out);
        sum += black_box(&out).h[0];
    }
    sum
}

fn run_loop<const L: usize>(sim: &Simulation, n: u64) -> f64 {
    use coopsim_sim::control::laws::{ControllerState, TaskSpaceLaw};
    use coopsim_sim::sim::closed_loop::{Evaluation, State, evaluate_lanes_into};
    let ctrls: Vec<TaskSpaceLaw> = (0..L)
        .map(|k| {
            let mut c = sim.controller.clone();
            c.kp *= 1.0 + 0.01 * k as f64;
            c
        })
        .collect();
    let ctrl = TaskSpaceLaw::<Lanes<L>>::gather(&ctrls.iter().collect::<Vec<_>>()).unwrap();
    let cstate0 = sim.initial_controller_state(&mut ChainData::default());
    let cstate = ControllerState::<Lanes<L>>::gather(&vec![&cstate0; L]);
    let x = State::<Lanes<L>>::gather(&vec![&sim.x0; L]);
    let mut data = ChainData::<Lanes<L>>::default();
    let mut out = Evaluation::default();
    let mut sum = 0.0;
    for _ in 0..n {
        evaluate_lanes_into(
            &sim.model,
            &ctrl,
            &mut &ctrl,
            &cstate,
            black_box(&x),
            Lanes([0.0; L]),
            coopsim_sim::control::controller::Stage::START,
            &mut data,
            &mut out,
            &mut |_, e| panic!("{e}"),
        );
        sum += black_box(&out).h_int[0].0[0];
    }
    sum
}

fn main() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let name = args.next().unwrap_or_else(|| "inconsistent_pd".into());
    let lanes: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(4);
    let n: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(1000);
    let closed_loop = args.next().as_deref() == Some("loop");
    let p = preset(&name).ok_or_else(|| format!("no preset {name:?}"))?;
    let sim = Simulation::new(&p.scenario).map_err(|e| e.to_string())?;
    let s = match (closed_loop, lanes) {
        (true, 1) => run_loop::<1>(&sim, n),
        (true, 2) => run_loop::<2>(&sim, n),
        (true, 4) => run_loop::<4>(&sim, n),
        (true, 8) => run_loop::<8>(&sim, n),
        (false, lanes) => match lanes {
            1 => run1(&sim, n),
            2 => run::<2>(&sim, n),
            4 => run::<4>(&sim, n),
            8 => run::<8>(&sim, n),
            _ => return Err("lanes: 1, 2, 4 or 8".into()),
        },
        _ => return Err("lanes: 1, 2, 4 or 8".into()),
    };
    println!("{name}: {n} x {lanes} lanes (checksum {s:e})");
    Ok(())
}
