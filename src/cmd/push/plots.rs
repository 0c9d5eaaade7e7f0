//! `amber eval push`'s plots: the response around the push (states, torques, contact forces,
//! as the paper's Fig. 5), a stick-figure strip of the walk, the largest push survived against
//! the horizon beside the paper's.

use hw_driver::campaign::push::PushSetup;

use super::eval::{Outcome, Trial};
use super::report::write;
use super::PushArgs;
use crate::plot::{Figure, PALETTE};
use crate::runplot::{range_of, response_figure, stick_strip};

/// Each configuration's response at its largest force survived (Fig. 5) and at the first force
/// it failed at, a stick-figure strip of the walk, the summary figure; the files written.
pub(super) fn write_plots(a: &PushArgs, s: &PushSetup, results: &[Outcome]) -> Result<Vec<String>, String> {
    let mut written = Vec::new();
    for o in results {
        if let Some(t) = o.best() {
            let title = format!("{}: push of {} N (survived)", o.config.name(), t.force);
            let p = a.out.join(format!("fig5_{}.svg", o.config.file_stem()));
            let (w, pushes) = plot_window(t, a);
            write(&p, &response_figure(&s.model, &title, &t.trace, w, &pushes).to_svg())?;
            written.push(p.display().to_string());
            let p = a.out.join(format!("walk_{}.svg", o.config.file_stem()));
            write(
                &p,
                &stick_strip(
                    &s.model,
                    &format!("{}: the walk around a {} N push", o.config.name(), t.force),
                    &t.trace,
                    ((a.push_at - 1.0).max(0.0), t.trace.end()),
                    0.2,
                    &[(a.push_at, a.push_at + a.push_duration)],
                )
                .to_svg(),
            )?;
            written.push(p.display().to_string());
        }
        if let Some(t) = o.first_failure() {
            let title =
                format!("{}: push of {} N ({})", o.config.name(), t.force, t.reason.as_deref().unwrap_or("failed"));
            let p = a.out.join(format!("fig5_{}_fail.svg", o.config.file_stem()));
            let (w, pushes) = plot_window(t, a);
            write(&p, &response_figure(&s.model, &title, &t.trace, w, &pushes).to_svg())?;
            written.push(p.display().to_string());
        }
    }
    let p = a.out.join("table2.svg");
    write(&p, &summary_figure(a, results).to_svg())?;
    written.push(p.display().to_string());
    Ok(written)
}

/// The pushes of a trial, and the window of its response plot: from 1.5 s before the push (or
/// 3 s before the end of a trial that ended earlier) to its end.
fn plot_window(t: &Trial, a: &PushArgs) -> ((f64, f64), [(f64, f64); 1]) {
    let end = t.trace.end();
    (((a.push_at - 1.5).min(end - 3.0).max(0.0), end), [(a.push_at, a.push_at + a.push_duration)])
}

/// Largest force survived against the horizon, ours and the paper's.
fn summary_figure(a: &PushArgs, results: &[Outcome]) -> Figure {
    let mut fig = Figure::new("Table II: largest push survived", 1, 1);
    fig.width = 900.0;
    fig.row_height = 420.0;
    let ax = fig.axes(0, 0);
    ax.title = "solid: this project (MuJoCo), dashed: the paper; 0 = fails without a push".into();
    ax.xlabel = "MPC horizon (s)".into();
    ax.ylabel = "largest force survived (N)".into();
    // A line with a dot at every point.
    let dotted = |ax: &mut crate::plot::Axes, label: &str, x: &[f64], y: &[f64], color: &str, dashed: bool| {
        ax.line(label, x, y, Some(color)).dashed = dashed;
        ax.line("", x, y, Some(color)).markers = true;
    };
    for (i, &c) in a.controllers.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        let mine: Vec<&Outcome> = results.iter().filter(|o| o.config.controller == c).collect();
        let (paper, _) = c.paper();
        if c.uses_mpc() {
            let mut pts: Vec<(f64, f64)> = mine
                .iter()
                .filter_map(|o| Some((o.config.horizon?, o.best().map(|t| t.force).unwrap_or(0.0))))
                .collect();
            pts.sort_by(|x, y| x.0.total_cmp(&y.0));
            let (x, y): (Vec<f64>, Vec<f64>) = pts.into_iter().unzip();
            dotted(ax, c.label(), &x, &y, color, false);
            let (px, py): (Vec<f64>, Vec<f64>) =
                [2.0, 0.5, 0.2].iter().zip(paper).map(|(&h, p)| (h, p.unwrap_or(0.0))).rev().unzip();
            dotted(ax, "", &px, &py, color, true);
        } else if let Some(o) = mine.first() {
            let f = o.best().map(|t| t.force).unwrap_or(0.0);
            let (lo, hi) = range_of(a.horizons.iter());
            ax.line(&format!("{} (no horizon)", c.label()), &[lo, hi], &[f, f], Some(color));
            if let Some(p) = paper[0] {
                ax.line("", &[lo, hi], &[p, p], Some(color)).dashed = true;
            }
        }
    }
    // Head room for the legend (top right) above the highest force.
    let (_, top) = range_of(ax.series.iter().flat_map(|s| s.y.iter()));
    if top.is_finite() {
        ax.ylim = Some((-2.0, 1.4 * top.max(10.0)));
    }
    fig
}
