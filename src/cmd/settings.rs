//! `amber settings [--urdf R.urdf | --model NAME] [-o settings.json]`: the robot's settings
//! (stand height, foot split, heuristic step and swing height, PD and HZD + PD gains, MPC force
//! and torque scales) scaled from AMBER-3M's to the robot (`models::robot_settings`), as the JSON
//! file `--settings` reads back, so that a user can start from it.

use std::path::PathBuf;

use clap::Args;

use super::model::ModelArgs;

/// Arguments of `amber settings`.
#[derive(Args)]
pub struct SettingsArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Write the settings to this file (default: print them).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
}

/// Run `amber settings`.
pub fn run(a: SettingsArgs) -> Result<(), String> {
    let model = a.model.load()?;
    let text = a.model.settings(&model)?.to_json();
    match &a.output {
        Some(p) => {
            models::files::write_atomic(p, text.as_bytes())?;
            eprintln!("wrote {} (the settings of {}; give it back with --settings)", p.display(), model.name);
        }
        None => print!("{text}"),
    }
    Ok(())
}
