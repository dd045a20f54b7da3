//! Runs `N` closed-chain evaluations of a preset's moving state (the state the
//! `closed_loop_evaluation` benchmark times), for instruction counts that do not depend on
//! the machine's load:
//!
//! ```text
//! cargo build --release -p coopsim-sim --example count_evaluations
//! for n in 0 10000; do valgrind --tool=callgrind --callgrind-out-file=/dev/null \
//!   target/release/examples/count_evaluations inconsistent_pd $n 2>&1 | grep refs; done
//! ```
//!
//! (the difference of the two totals over 10 000 is the count of one evaluation).

use coopsim_sim::Simulation;
use coopsim_sim::dynamics::chain::ChainData;
use coopsim_sim::presets::preset;
use coopsim_sim::sim::closed_loop::{Evaluation, evaluate_into};
use std::hint::black_box;

fn main() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let name = args.next().unwrap_or_else(|| "inconsistent_pd".into());
    let n: u64 = match args.next() {
        Some(a) => a
            .parse()
            .map_err(|_| format!("N must be a count, got {a:?}"))?,
        None => 10_000,
    };
    let p = preset(&name).ok_or_else(|| format!("no preset {name:?}"))?;
    let sim = Simulation::new(&p.scenario).map_err(|e| e.to_string())?;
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
    let mut sum = 0.0;
    let mut e = Evaluation::default();
    for _ in 0..n {
        evaluate_into(
            &sim.model,
            &sim.controller,
            &cstate,
            black_box(&x),
            0.0,
            &mut data,
            &mut e,
        )
        .map_err(|e| e.to_string())?;
        sum += black_box(&e).h_int[0];
    }
    println!("{name}: {n} evaluations (checksum {sum:e})");
    Ok(())
}
