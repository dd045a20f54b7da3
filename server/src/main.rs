//! `coopsim`: the command line of the cooperative-manipulator simulator.
//!
//! * `coopsim run SCENARIO.json [--out RESULT.json]`: run a v1 scenario (or a reference
//!   fixture `{"scenario": ..., "expected": ...}`) and write the result JSON.
//! * `coopsim run --preset NAME`: run a built-in preset.
//! * `coopsim sweep SWEEP.json [--lanes L] [--threads N]`: run a grid or Monte Carlo
//!   sweep on this machine (runs that share their model in SIMD batches of L) and write
//!   its table, the job service's sweep result JSON.
//! * `coopsim presets [NAME]`: list the presets, or print one preset's scenario JSON.
//! * `coopsim urdf ROBOT.urdf [--base LINK] [--tip LINK]`: the link tree of a URDF, and the
//!   arm a chain of it makes (joints, limits, bodies) — to choose `base_link`/`tip_link`.
//! * `coopsim serve [--addr A] [--db PATH] [--workers N] ...`: the REST job service with
//!   the browser page (see the README and `/docs`).
//! * `coopsim lab list | show | variant | answers | sheet | grade`: the teaching labs;
//!   `coopsim lab grade LAB SHEET.csv PROGRESS.json...` prints a grade table.
//!
//! Each command, with its arguments, is a module of [`cli`] (`cli/run.rs`, `cli/sweep.rs`,
//! ...); this file only parses the command line and turns the outcome into an exit code.
//!
//! Exit codes: 0 success, 1 simulation failure, 2 invalid input or usage.

mod cli;

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = cli::Cli::parse();
    match cli.command.run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("error: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}
