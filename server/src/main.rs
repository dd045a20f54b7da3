//! `coopsim`: the command line of the cooperative-manipulator simulator.
//!
//! * `coopsim run SCENARIO.json [--out RESULT.json]`: run a v1 scenario (or a reference
//!   fixture `{"scenario": ..., "expected": ...}`) and write the result JSON.
//! * `coopsim run --preset NAME`: run a built-in preset.
//! * `coopsim presets [NAME]`: list the presets, or print one preset's scenario JSON.
//!
//! Exit codes: 0 success, 1 simulation failure, 2 invalid input or usage.

mod progress;

use clap::{Parser, Subcommand};
use coopsim_sim::{Simulation, presets};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "coopsim",
    version,
    about = "Two robot arms holding one object under task-space regulation (Caccavale, Chiacchio & Chiaverini 2000)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario file or a preset and write the result JSON (stdout by default).
    Run {
        /// Scenario file (format v1, or a reference fixture with a "scenario" key).
        #[arg(required_unless_present = "preset", conflicts_with = "preset")]
        scenario: Option<PathBuf>,
        /// Run a built-in preset instead of a file (see `coopsim presets`).
        #[arg(long)]
        preset: Option<String>,
        /// Write the result here instead of stdout.
        #[arg(long, short)]
        out: Option<PathBuf>,
        /// Indent the JSON.
        #[arg(long)]
        pretty: bool,
        /// Leave out the time series (summary and warnings only).
        #[arg(long)]
        summary_only: bool,
    },
    /// List the presets, or print the scenario JSON of one.
    Presets {
        /// Preset to print.
        name: Option<String>,
    },
}

/// A failure with its exit code.
struct Failure {
    message: String,
    code: u8,
}

fn invalid(message: impl Into<String>) -> Failure {
    Failure {
        message: message.into(),
        code: 2,
    }
}

fn unknown_preset(name: &str) -> Failure {
    invalid(format!(
        "unknown preset {name:?}; available: {}",
        presets::preset_names().join(", ")
    ))
}

fn run(
    scenario: Option<PathBuf>,
    preset: Option<String>,
    out: Option<PathBuf>,
    pretty: bool,
    summary_only: bool,
) -> Result<(), Failure> {
    let (scenario, source) = match (scenario, preset) {
        (_, Some(name)) => {
            let p = presets::preset(&name).ok_or_else(|| unknown_preset(&name))?;
            (p.scenario, format!("preset {name}"))
        }
        (Some(path), None) => {
            let text = std::fs::read_to_string(&path)
                .map_err(|e| invalid(format!("cannot read {}: {e}", path.display())))?;
            let s = coopsim_api::parse_scenario(&text)
                .map_err(|e| invalid(format!("invalid scenario {}:\n{e}", path.display())))?;
            (s, path.display().to_string())
        }
        (None, None) => return Err(invalid("give a scenario file or --preset NAME")),
    };
    let sim = Simulation::new(&scenario)
        .map_err(|e| invalid(format!("invalid scenario {source}:\n{e}")))?;
    let mut bar = progress::Progress::stderr();
    let result = sim.run(&mut |t, d| {
        bar.update(t, d);
        true
    });
    bar.finish();
    let mut result = result.map_err(|e| Failure {
        message: format!("simulation of {source} failed: {e}"),
        code: 1,
    })?;
    for w in &result.warnings {
        eprintln!("warning: {w}");
    }
    if summary_only {
        result.series.clear();
    }
    let json = if pretty {
        serde_json::to_string_pretty(&result)
    } else {
        serde_json::to_string(&result)
    }
    .map_err(|e| Failure {
        message: format!("cannot serialise the result: {e}"),
        code: 1,
    })?;
    match out {
        Some(path) => std::fs::write(&path, json + "\n")
            .map_err(|e| invalid(format!("cannot write {}: {e}", path.display()))),
        None => {
            println!("{json}");
            Ok(())
        }
    }
}

fn list_presets(name: Option<String>) -> Result<(), Failure> {
    match name {
        Some(name) => {
            let p = presets::preset(&name).ok_or_else(|| unknown_preset(&name))?;
            let json = serde_json::to_string_pretty(&p.scenario).expect("scenario serialises");
            println!("{json}");
        }
        None => {
            for p in presets::presets() {
                println!("{:<32} {}\n{:<32} {}\n", p.name, p.title, "", p.description);
            }
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let outcome = match cli.command {
        Command::Run {
            scenario,
            preset,
            out,
            pretty,
            summary_only,
        } => run(scenario, preset, out, pretty, summary_only),
        Command::Presets { name } => list_presets(name),
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("error: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}
