//! `coopsim run`: one scenario file or preset, the result JSON.

use super::presets::unknown_preset;
use super::{Failure, invalid, progress, write_result};
use coopsim_sim::{Simulation, presets};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct RunArgs {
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
}

/// `coopsim run`: reads the scenario (or takes the preset), runs it with a progress bar
/// on stderr, writes the result.
pub fn run(args: RunArgs) -> Result<(), Failure> {
    let RunArgs {
        scenario,
        preset,
        out,
        pretty,
        summary_only,
    } = args;
    let (scenario, source) = match (scenario, preset) {
        (_, Some(name)) => {
            let p = presets::preset(&name).ok_or_else(|| unknown_preset(&name))?;
            (p.scenario, format!("preset {name}"))
        }
        (Some(path), None) => {
            let text = std::fs::read_to_string(&path)
                .map_err(|e| invalid(format!("cannot read {}: {e}", path.display())))?;
            let mut s = coopsim_api::parse_scenario(&text)
                .map_err(|e| invalid(format!("invalid scenario {}:\n{e}", path.display())))?;
            let dir = path.parent().map(PathBuf::from).unwrap_or_default();
            read_urdf_files(&mut s, &dir)?;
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
    write_result(&result, out, pretty)
}

/// Replaces every arm's `urdf_file` (relative to the scenario file's folder) by the
/// document it names. Only the command line reads files; the server refuses them.
fn read_urdf_files(s: &mut coopsim_api::Scenario, dir: &std::path::Path) -> Result<(), Failure> {
    for (i, arm) in s.arms.iter_mut().enumerate() {
        if let coopsim_api::ArmModelSpec::Urdf(u) = &mut arm.model
            && let Some(file) = u.urdf_file.take()
        {
            let path = dir.join(&file);
            let text = std::fs::read_to_string(&path).map_err(|e| {
                invalid(format!(
                    "/arms/{i}/model/urdf_file: cannot read {}: {e}",
                    path.display()
                ))
            })?;
            if u.urdf.is_some() || u.builtin.is_some() {
                return Err(invalid(format!(
                    "/arms/{i}/model: give one of \"urdf\", \"urdf_file\" or \"builtin\", not several"
                )));
            }
            u.urdf = Some(text);
        }
    }
    Ok(())
}
