//! `coopsim presets`: the built-in presets, or one preset's scenario JSON.

use super::{Failure, invalid};
use coopsim_sim::presets;

#[derive(clap::Args)]
pub struct PresetsArgs {
    /// Preset to print.
    name: Option<String>,
}

/// The failure for a preset name that is not one (`run --preset` and `presets NAME`).
pub fn unknown_preset(name: &str) -> Failure {
    invalid(format!(
        "unknown preset {name:?}; available: {}",
        presets::preset_names().join(", ")
    ))
}

pub fn list_presets(args: PresetsArgs) -> Result<(), Failure> {
    let PresetsArgs { name } = args;
    match name {
        Some(name) => {
            let p = presets::preset(&name).ok_or_else(|| unknown_preset(&name))?;
            let json = serde_json::to_string_pretty(&p.scenario).map_err(|e| Failure {
                message: format!("cannot serialise the preset: {e}"),
                code: 1,
            })?;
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
