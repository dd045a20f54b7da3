//! `coopsim sweep`: a grid or Monte Carlo sweep run on this machine, its table as JSON.

use super::{Failure, invalid, write_result};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct SweepArgs {
    /// The sweep: `{"sweep": {...}}` as submitted to POST /v1/jobs, or the sweep
    /// object itself.
    file: PathBuf,
    /// Write the result here instead of stdout.
    #[arg(long, short)]
    out: Option<PathBuf>,
    /// Indent the JSON.
    #[arg(long)]
    pretty: bool,
    /// Runs per SIMD batch (1: each run alone; 2, 4 or 8). Runs that share their
    /// model share a batch; each run's row is the same either way.
    #[arg(long, default_value_t = coopsim_sim::sim::batch::BATCH_LANES)]
    lanes: usize,
    /// Threads [default: the machine's cores].
    #[arg(long)]
    threads: Option<usize>,
    /// Most runs accepted.
    #[arg(long, default_value_t = 4096)]
    max_runs: usize,
}

/// `coopsim sweep`: plans the sweep as the job service does at submission, runs it here.
pub fn sweep(args: SweepArgs) -> Result<(), Failure> {
    let SweepArgs {
        file,
        out,
        pretty,
        lanes,
        threads,
        max_runs,
    } = args;
    let file = file.as_path();
    if ![1, 2, 4, 8].contains(&lanes) {
        return Err(invalid(format!(
            "--lanes must be 1, 2, 4 or 8, got {lanes}"
        )));
    }
    if threads == Some(0) {
        return Err(invalid("--threads must be at least 1"));
    }
    let text = std::fs::read_to_string(file)
        .map_err(|e| invalid(format!("cannot read {}: {e}", file.display())))?;
    let mut doc: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| invalid(format!("{} is not JSON: {e}", file.display())))?;
    let doc = match doc.get_mut("sweep") {
        Some(inner) => inner.take(),
        None => doc,
    };
    let spec: coopsim_api::SweepSpec = serde_json::from_value(doc)
        .map_err(|e| invalid(format!("invalid sweep {}: {e}", file.display())))?;
    let plan =
        coopsim_sim::sweep::plan_sweep(&spec, max_runs, coopsim_sim::sweep::Check::Submission)
            .map_err(|e| invalid(format!("invalid sweep {}:\n{e}", file.display())))?;
    let threads = threads.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    let total = plan.len();
    let result = coopsim_sim::sweep::run_plan(&plan, lanes, threads, &|done| {
        if done == total || done.is_multiple_of(16) {
            eprint!("\r{done}/{total} runs");
        }
    });
    eprintln!(
        "\r{} runs: {} succeeded, {} failed, in {:.2} s ({lanes} lanes, {threads} threads)",
        result.runs, result.succeeded, result.failed, result.wall_time_s
    );
    write_result(&result, out, pretty)
}
