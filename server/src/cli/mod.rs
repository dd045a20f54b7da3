//! The commands of `coopsim`, one module each with its clap arguments beside it, and
//! what they share: the failure with its exit code and the result writer.

mod lab;
mod presets;
mod progress;
mod run;
mod serve;
mod sweep;
mod urdf;

use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "coopsim",
    version,
    about = "Two robot arms holding one object under task-space regulation (Caccavale, Chiacchio & Chiaverini 2000)"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

// The variants' doc comments are the commands' help; the argument structs have none
// of their own, so the help is the variant's alone.
#[derive(Subcommand)]
pub enum Command {
    /// Run a scenario file or a preset and write the result JSON (stdout by default).
    Run(run::RunArgs),
    /// Run a parameter sweep (grid or Monte Carlo) on this machine and write its table
    /// (the sweep result JSON of the job service; stdout by default).
    Sweep(sweep::SweepArgs),
    /// List the presets, or print the scenario JSON of one.
    Presets(presets::PresetsArgs),
    /// Show a URDF's link tree, and the arm that the chain from --base to --tip makes.
    Urdf(urdf::UrdfArgs),
    /// Serve the REST job API (/v1, docs at /docs) and the browser page (/).
    Serve(serve::ServeArgs),
    /// Teaching labs: the labs, a student's variant and answers, a class sheet, grading.
    Lab {
        #[command(subcommand)]
        command: lab::LabCommand,
    },
}

impl Command {
    /// Runs the command.
    pub fn run(self) -> Result<(), Failure> {
        match self {
            Command::Run(args) => run::run(args),
            Command::Sweep(args) => sweep::sweep(args),
            Command::Presets(args) => presets::list_presets(args),
            Command::Urdf(args) => urdf::show_urdf(args),
            Command::Serve(args) => serve::serve(args),
            Command::Lab { command } => lab::lab(command),
        }
    }
}

/// A failure with its exit code.
pub struct Failure {
    pub message: String,
    pub code: u8,
}

fn invalid(message: impl Into<String>) -> Failure {
    Failure {
        message: message.into(),
        code: 2,
    }
}

/// Writes a result's JSON to `out` (stdout without it), indented with `pretty`.
fn write_result(
    result: &impl serde::Serialize,
    out: Option<PathBuf>,
    pretty: bool,
) -> Result<(), Failure> {
    let json = if pretty {
        serde_json::to_string_pretty(result)
    } else {
        serde_json::to_string(result)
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
