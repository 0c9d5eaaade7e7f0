//! `amber`: the command-line front door of the AMBER-3M pipeline
//! (synthesize -> gait library -> MPC -> driver -> robot).

mod bench;
mod cmd;

use clap::{Parser, Subcommand};

/// AMBER-3M bipedal locomotion: robot model, HZD gait synthesis, whole-body NMPC, robot driver.
#[derive(Parser)]
#[command(name = "amber", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Inspect and evaluate the robot model.
    #[command(subcommand)]
    Model(cmd::model::ModelCmd),
    /// Benchmarks (median and p95 per call, on this machine).
    #[command(subcommand)]
    Bench(cmd::bench::BenchCmd),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Model(c) => cmd::model::run(c),
        Command::Bench(c) => cmd::bench::run(c),
    };
    if let Err(e) = result {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
