//! `amber`: the command-line front door of the AMBER-3M pipeline
//! (synthesize -> gait library -> MPC -> driver -> robot).

mod bench;
mod cmd;
mod plot;
mod runplot;

use clap::{Parser, Subcommand};

/// AMBER-3M bipedal locomotion: robot model, HZD gait synthesis, whole-body NMPC, robot driver.
#[derive(Parser)]
#[command(name = "amber", version, about, long_about = None, after_help = cmd::outcome::EXIT_STATUS_HELP)]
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
    /// Serve the simulated robot (MuJoCo) over the UDP robot protocol.
    Robotd(cmd::robotd::RobotdArgs),
    /// Run the whole-body MPC on a robot (MuJoCo, or UDP) through the driver.
    #[command(after_help = cmd::outcome::EXIT_STATUS_HELP)]
    Run(Box<cmd::run::RunArgs>),
    /// A long lock-step walk (default 1 h) reporting resident memory and solve-time percentiles
    /// over time.
    Soak(cmd::soak::SoakArgs),
    /// The robot's settings (stand height, gains, MPC scales) scaled from AMBER-3M's, as JSON
    /// (`--settings FILE` reads them back).
    Settings(cmd::settings::SettingsArgs),
    /// Inspect MCAP logs.
    #[command(subcommand)]
    Log(cmd::log::LogCmd),
    /// Synthesize HZD gaits at chosen speeds into a gait library.
    Synth(cmd::synth::SynthArgs),
    /// Poincare stability of every gait of a library (non-zero exit if any is unstable).
    Stability(cmd::stability::StabilityArgs),
    /// Inspect and plot gait libraries.
    #[command(subcommand)]
    Gait(cmd::gait::GaitCmd),
    /// The whole pipeline: gait library (synthesized if missing), MPC + HZD walk in MuJoCo with a
    /// push, MCAP log, plots, summary.
    Demo(cmd::demo::DemoArgs),
    /// The paper's evaluations: Table I (freq), Poincare stability of the MPC closed loop.
    #[command(subcommand)]
    Eval(cmd::eval::EvalCmd),
}

fn main() {
    hw_driver::log::signal::default_sigpipe();
    let cli = Cli::parse();
    let done = |r: Result<(), String>| r.map(|()| 0);
    let result = match cli.command {
        Command::Run(a) => cmd::run::run(*a),
        Command::Model(c) => done(cmd::model::run(c)),
        Command::Bench(c) => done(cmd::bench::run(c)),
        Command::Robotd(a) => done(cmd::robotd::run(a)),
        Command::Soak(a) => done(cmd::soak::run(a)),
        Command::Log(c) => done(cmd::log::run(c)),
        Command::Settings(a) => done(cmd::settings::run(a)),
        Command::Synth(a) => done(cmd::synth::run(a)),
        Command::Stability(a) => done(cmd::stability::run(a)),
        Command::Gait(c) => done(cmd::gait::run(c)),
        Command::Demo(a) => done(cmd::demo::run(a)),
        Command::Eval(c) => done(cmd::eval::run(c)),
    };
    match result {
        Ok(status) => std::process::exit(status),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
