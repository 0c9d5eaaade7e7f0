//! `amber stability FILE`: Poincare analysis of every gait of a library (recomputed: fixed point,
//! eigenvalues under the HZD controller and under joint PD, zero-dynamics eigenvalue) and a
//! verdict; the exit status is non-zero if any gait is unstable or cannot be analysed.

use std::path::PathBuf;

use clap::Args;
use gait_synth::poincare::analyse_gait;
use models::gait::{GaitLibrary, Stability};

use super::model::ModelArgs;

/// Arguments of `amber stability`.
#[derive(Args)]
pub struct StabilityArgs {
    /// Gait library.
    pub file: PathBuf,
    /// Report the results stored in the file instead of recomputing them.
    #[arg(long)]
    pub stored: bool,
    /// The torque limit the library was synthesized with (`amber synth --torque-limit`), N m: it is
    /// part of the model identity.
    #[arg(long)]
    pub torque_limit: Option<f64>,
    #[command(flatten)]
    pub model: ModelArgs,
}

fn fmt_eigs(e: &[[f64; 2]], n: usize) -> String {
    e.iter()
        .take(n)
        .map(|c| if c[1].abs() < 1e-12 { format!("{:.4}", c[0]) } else { format!("{:.4}{:+.4}i", c[0], c[1]) })
        .collect::<Vec<_>>()
        .join(", ")
}

/// Run `amber stability`.
pub fn run(args: StabilityArgs) -> Result<(), String> {
    let model = args.model.load()?;
    let model = match args.torque_limit {
        Some(t) => model.with_torque_limit(t),
        None => model,
    };
    let lib = GaitLibrary::load(&args.file, &model).map_err(|e| e.to_string())?;
    // The analysis uses no solver: run the gaits on all cores.
    let results: Vec<Result<Stability, String>> = if args.stored {
        lib.gaits.iter().map(|g| g.stability.clone().ok_or_else(|| "no stability result stored".to_string())).collect()
    } else {
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1).max(1);
        let mut out: Vec<Option<Result<Stability, String>>> = vec![None; lib.gaits.len()];
        std::thread::scope(|s| {
            let chunks: Vec<_> = out.chunks_mut(lib.gaits.len().div_ceil(cores).max(1)).collect();
            let mut start = 0;
            for chunk in chunks {
                let gaits = &lib.gaits[start..start + chunk.len()];
                start += chunk.len();
                let model = &model;
                s.spawn(move || {
                    for (slot, g) in chunk.iter_mut().zip(gaits) {
                        *slot = Some(analyse_gait(model, g).map_err(|e| e.to_string()));
                    }
                });
            }
        });
        out.into_iter().map(|r| r.expect("every gait analysed")).collect()
    };
    let mut bad = Vec::new();
    println!("{} ({} gaits, model {} {})", args.file.display(), lib.gaits.len(), lib.model.name, lib.model.hash);
    for (g, r) in lib.gaits.iter().zip(&results) {
        match r {
            Ok(st) => {
                let pd = st.joint_pd.as_ref();
                let verdict = if st.hzd.stable { "STABLE" } else { "UNSTABLE" };
                println!(
                    "{:.2} m/s  {verdict:8}  HZD max|eig| {:.4} [{}]  zero dynamics {:.4}  HZD+PD max|eig| {}",
                    g.speed,
                    st.hzd.max_abs_eigenvalue,
                    fmt_eigs(&st.hzd.eigenvalues, 4),
                    st.zero_dynamics_eigenvalue,
                    pd.map(|p| format!("{:.4} [{}]", p.max_abs_eigenvalue, fmt_eigs(&p.eigenvalues, 3)))
                        .unwrap_or_else(|| "- (no fixed point)".into())
                );
                if !st.hzd.stable {
                    bad.push(format!("{} m/s unstable", g.speed));
                }
            }
            Err(e) => {
                println!("{:.2} m/s  FAILED    {e}", g.speed);
                bad.push(format!("{} m/s: {e}", g.speed));
            }
        }
    }
    for f in &lib.failures {
        println!("{:.2} m/s  MISSING   not synthesized ({}): {}", f.speed, f.status, f.message);
    }
    if bad.is_empty() {
        println!(
            "verdict: all {} gaits stable (every eigenvalue of the Poincare map inside the unit circle)",
            results.len()
        );
        Ok(())
    } else {
        println!("verdict: NOT all stable");
        Err(bad.join("; "))
    }
}
