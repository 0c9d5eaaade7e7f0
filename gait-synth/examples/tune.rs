//! Tuning bench for the Ipopt settings: gaits (steps of at most 0.5 s, as `amber synth` makes
//! them) each from the default guess, or as one continuation chain, with extra Ipopt options.
//!
//! `cargo run --release -p gait-synth --example tune -- SPEEDS [name=value ...] [w:name=value ...]`
//!
//! SPEEDS is a comma list (in the order of the chain). `name=value` is added to
//! `library::default_settings()` (and so to the continuation steps' settings derived from them),
//! `w:name=value` to the continuation steps' settings only; `hessian=exact|limited-memory` sets
//! the Hessian. Environment: `GS_CHAIN=1` solves the speeds as one chain (`library::sweep_with`),
//! `GS_STAB=1` adds the Poincare analysis, `GS_N` sets the intervals, `GS_QUIET=1` prints the
//! total only. Example, the two chains of `amber synth`:
//! `GS_CHAIN=1 tune 0.3,0.4,0.2,0.5,0.1` and `GS_CHAIN=1 tune 0.8,0.9,0.7,1.0,0.6`.

use std::ops::ControlFlow;
use std::time::Instant;

use gait_synth::collocation::GaitOptions;
use gait_synth::ipopt::{HessianMode, OptionValue};
use gait_synth::library::{default_settings, solve_gait, sweep_with, warm_start_settings, SweepResult};

fn main() {
    let model = models::Model::amber3m();
    let mut args = std::env::args().skip(1);
    let speeds: Vec<f64> = args.next().unwrap_or("0.5".into()).split(',').map(|s| s.parse().expect("speed")).collect();
    let mut opts = GaitOptions::new(0.0);
    opts.max_step_duration = Some(0.5);
    if let Some(n) = std::env::var("GS_N").ok().and_then(|s| s.parse().ok()) {
        opts.intervals = n;
    }
    let mut s = default_settings();
    let mut warm_extra = Vec::new();
    for a in args {
        let (k, val) = a.split_once('=').expect("name=value");
        if let Some(k) = k.strip_prefix("w:") {
            warm_extra.push((k.to_string(), val.to_string()));
            continue;
        }
        if k == "hessian" {
            s.hessian = if val == "exact" { HessianMode::Exact } else { HessianMode::LimitedMemory };
            continue;
        }
        if k == "log" {
            s.log_file = Some((val.into(), 5));
            continue;
        }
        s.extra.push((k.into(), option_value(val.into())));
    }
    let mut ws = warm_start_settings(&s);
    for (k, val) in warm_extra {
        if k == "hessian" {
            ws.hessian = if val == "exact" { HessianMode::Exact } else { HessianMode::LimitedMemory };
            continue;
        }
        ws.extra.push((k, option_value(val)));
    }
    let t0 = Instant::now();
    let results: Vec<SweepResult> = if std::env::var_os("GS_CHAIN").is_some() {
        sweep_with(&model, &opts, &speeds, &s, &ws, |_, _| {})
    } else {
        speeds
            .iter()
            .map(|&v| {
                solve_gait(&model, &GaitOptions { speed: v, ..opts.clone() }, None, &s, |_| ControlFlow::Continue(()))
            })
            .collect()
    };
    let solve_wall = t0.elapsed().as_secs_f64();
    let (mut iters, mut fails, mut viol, mut stab) = (0, 0, 0.0f64, 0.0);
    for (v, r) in speeds.iter().zip(&results) {
        match r {
            Ok(g) => {
                iters += g.iterations;
                viol = viol.max(g.max_violation);
                let mut line = format!(
                    "{v} m/s: {} iterations, {:.3} s, objective {:.6}, violation {:.1e}, T {:.4}, obj {:?}",
                    g.iterations,
                    g.time_s,
                    g.objective,
                    g.max_violation,
                    g.duration(),
                    g.objective
                );
                if std::env::var_os("GS_STAB").is_some() {
                    let t = Instant::now();
                    let gait = g.to_gait(&model);
                    let st = gait_synth::poincare::analyse_gait(&model, &gait).unwrap();
                    stab += t.elapsed().as_secs_f64();
                    line += &format!(
                        " | stability {:.3} s: hzd {:.9} pd {:?} zero {:.9}",
                        t.elapsed().as_secs_f64(),
                        st.hzd.max_abs_eigenvalue,
                        st.joint_pd.as_ref().map(|p| p.max_abs_eigenvalue),
                        st.zero_dynamics_eigenvalue
                    );
                }
                if std::env::var_os("GS_QUIET").is_none() {
                    println!("{line}");
                }
            }
            Err(e) => {
                fails += 1;
                println!("{v} m/s: {e}");
            }
        }
    }
    println!(
        "TOTAL solve {solve_wall:.3} s, {iters} iterations, {fails} failed, max violation {viol:.1e}, stability {stab:.3} s"
    );
}

/// An Ipopt option value from text: integer, number or string.
fn option_value(val: String) -> OptionValue {
    if let Ok(i) = val.parse::<i32>() {
        OptionValue::Int(i)
    } else if let Ok(x) = val.parse::<f64>() {
        OptionValue::Num(x)
    } else {
        OptionValue::Str(val)
    }
}
