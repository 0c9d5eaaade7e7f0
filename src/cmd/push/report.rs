//! `amber eval push`'s report: Table II beside the paper's on the terminal, table2.csv (one row
//! per configuration) and trials.csv (one per trial), then the plots ([`super::plots`]).

use std::path::Path;

use hw_driver::campaign::push::{csv_opt, PushSetup, TRIALS_CSV_HEADER};

use super::eval::Outcome;
use super::plots;
use super::PushArgs;

fn fmt_force(f: Option<f64>) -> String {
    f.map(|f| format!("{f:.0} N")).unwrap_or_else(|| "-".into())
}

pub(super) fn report(a: &PushArgs, s: &PushSetup, results: &[Outcome], contact: &str) -> Result<(), String> {
    let push_t = a.push_at;
    // The table beside the paper's.
    let mut cols: Vec<f64> = a.horizons.clone();
    cols.dedup();
    println!("\nTable II: largest forward push survived (1 s on the torso, walking {} m/s), ours (paper)", a.speed);
    print!("{:<26}", "controller");
    for h in &cols {
        print!("{:>18}", format!("{h} s"));
    }
    println!("{:>26}", "step range (longest h)");
    for &c in &a.controllers {
        let (paper, paper_range) = c.paper();
        print!("{:<26}", c.label());
        let mine: Vec<&Outcome> = results.iter().filter(|o| o.config.controller == c).collect();
        for (i, h) in cols.iter().enumerate() {
            let o = mine.iter().find(|o| o.config.horizon == Some(*h) || (o.config.horizon.is_none() && i == 0));
            let p = [2.0, 0.5, 0.2].iter().position(|v| (v - h).abs() < 1e-9).and_then(|k| paper[k]);
            let paper_txt = if c.uses_mpc() || i == 0 { fmt_force(p) } else { String::new() };
            let cell = match o {
                Some(o) if o.error.is_some() && o.trials.is_empty() => "error".to_string(),
                Some(o) => fmt_force(o.best().map(|t| t.force)),
                None => String::new(),
            };
            let cell = if cell.is_empty() { String::new() } else { format!("{cell} ({paper_txt})") };
            print!("{cell:>18}");
        }
        let longest = mine.first();
        let range = longest.and_then(|o| o.best()).and_then(|t| t.step_extremes(push_t)).map(|(lo, hi)| hi - lo);
        let rt = format!(
            "{} ({})",
            range.map(|r| format!("{r:.2} m")).unwrap_or_else(|| "-".into()),
            paper_range.map(|r| format!("{r:.2} m")).unwrap_or_else(|| "-".into())
        );
        println!("{rt:>26}");
    }
    println!("({contact}; \"-\": fails without a push)");
    for o in results {
        if let Some(e) = &o.error {
            println!("{}: error: {e}", o.config.name());
        }
        if let Some(f) = o.first_failure() {
            println!("{}: first failure at {} N: {}", o.config.name(), f.force, f.reason.as_deref().unwrap_or("?"));
        }
    }
    // CSV.
    let mut csv = String::from(
        "controller,horizon_s,max_force_n,first_failed_n,failure,step_range_m,step_min_m,step_max_m,trials,paper_force_n,paper_step_range_m\n",
    );
    let mut trials_csv = format!("{TRIALS_CSV_HEADER}\n");
    for o in results {
        let c = o.config.controller;
        let (paper, paper_range) = c.paper();
        let h = o.config.horizon;
        let p = h.and_then(|h| [2.0, 0.5, 0.2].iter().position(|v| (v - h).abs() < 1e-9)).and_then(|k| paper[k]);
        let p = if c.uses_mpc() { p } else { paper[0] };
        let best = o.best();
        let ext = best.and_then(|t| t.step_extremes(push_t));
        let ff = o.first_failure();
        let opt = csv_opt;
        csv.push_str(&format!(
            "{},{},{},{},\"{}\",{},{},{},{},{},{}\n",
            c.key(),
            opt(h),
            opt(best.map(|t| t.force)),
            opt(ff.map(|t| t.force)),
            ff.and_then(|t| t.reason.clone()).or(o.error.clone()).unwrap_or_default().replace('"', "'"),
            opt(ext.map(|(lo, hi)| hi - lo)),
            opt(ext.map(|e| e.0)),
            opt(ext.map(|e| e.1)),
            o.trials.len(),
            opt(p),
            opt(if h == Some(2.0) || !c.uses_mpc() { paper_range } else { None }),
        ));
        for t in &o.trials {
            trials_csv.push_str(&t.csv_row(c.push(), h, push_t));
            trials_csv.push('\n');
        }
    }
    write(&a.out.join("table2.csv"), &csv)?;
    write(&a.out.join("trials.csv"), &trials_csv)?;
    let mut written =
        vec![a.out.join("table2.csv").display().to_string(), a.out.join("trials.csv").display().to_string()];
    written.extend(plots::write_plots(a, s, results)?);
    println!("wrote {}", written.join(", "));
    Ok(())
}

pub(super) fn write(p: &Path, text: &str) -> Result<(), String> {
    std::fs::write(p, text).map_err(|e| format!("{}: {e}", p.display()))
}
