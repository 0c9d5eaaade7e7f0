//! A small SVG plotting module (no plotting crate): a [`Figure`] is a grid of [`Axes`], each with
//! line series (legend, axis labels, ticks) and/or polylines drawn with equal aspect ratio (stick
//! figures, paths in the sagittal plane).
//!
//! ```ignore
//! let mut fig = Figure::new("Gait at 0.5 m/s", 2, 1);
//! let ax = fig.axes(0, 0);
//! ax.title = "hip".into();
//! ax.xlabel = "t (s)".into();
//! ax.ylabel = "rad".into();
//! ax.line("left", &t, &q, None);
//! fig.axes(1, 0).equal_aspect = true;
//! fig.axes(1, 0).polyline(&points, "#333", 2.0);
//! std::fs::write("out.svg", fig.to_svg())?;
//! ```

use std::fmt::Write;

use models::kinematics::forward_kinematics;
use models::Model;

/// Drawn length of the torso in stick figures, m.
const TORSO_DRAW: f64 = 0.4999;

/// Draw the robot at `q` as a stick figure (torso grey, left leg blue, right leg orange) on axes
/// with equal aspect.
pub fn stick_figure<const NQ: usize>(ax: &mut Axes, model: &Model, q: &[f64; NQ]) {
    let kin = forward_kinematics(model, q);
    let base = [q[0], q[1]];
    let w = |p: [f64; 2]| [p[0] + base[0], p[1] + base[1]];
    let (s, c) = q[2].sin_cos();
    let top = [base[0] + s * TORSO_DRAW, base[1] + c * TORSO_DRAW];
    ax.polyline(&[base, top], "#333333", 2.5);
    for (leg, color) in [(0, "#0072b2"), (1, "#d55e00")] {
        // Hip, every joint below it, the foot.
        let mut line = vec![base];
        line.extend(model.leg_links(leg).skip(1).map(|l| w(kin.joint_pos[l])));
        line.push(w(kin.feet[leg]));
        ax.polyline(&line, color, 2.0);
    }
}

/// The default colour cycle (colour-blind friendly).
pub const PALETTE: [&str; 8] = ["#0072b2", "#d55e00", "#009e73", "#cc79a7", "#e69f00", "#56b4e9", "#000000", "#999999"];

/// A line series.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend label (empty: not in the legend).
    pub label: String,
    /// Abscissae.
    pub x: Vec<f64>,
    /// Ordinates.
    pub y: Vec<f64>,
    /// SVG colour.
    pub color: String,
    /// Stroke width, px.
    pub width: f64,
    /// Dashed line.
    pub dashed: bool,
    /// Draw a dot at every point instead of a line.
    pub markers: bool,
}

/// A polyline in data coordinates (e.g. a link of a stick figure).
#[derive(Clone, Debug)]
pub struct Polyline {
    /// Points (x, y).
    pub points: Vec<[f64; 2]>,
    /// SVG colour.
    pub color: String,
    /// Stroke width, px.
    pub width: f64,
}

/// One subplot.
#[derive(Clone, Debug, Default)]
pub struct Axes {
    /// Title above the plot.
    pub title: String,
    /// x-axis label.
    pub xlabel: String,
    /// y-axis label.
    pub ylabel: String,
    /// Line series.
    pub series: Vec<Series>,
    /// Polylines.
    pub polylines: Vec<Polyline>,
    /// Same scale on both axes (for stick figures).
    pub equal_aspect: bool,
    /// Show the legend (when a series has a label).
    pub legend: bool,
    /// Fixed x range (default: the data's).
    pub xlim: Option<(f64, f64)>,
    /// Fixed y range (default: the data's).
    pub ylim: Option<(f64, f64)>,
}

impl Axes {
    /// Add a line series; colour from the palette when `None`.
    pub fn line(&mut self, label: &str, x: &[f64], y: &[f64], color: Option<&str>) -> &mut Series {
        let c = color.map(str::to_string).unwrap_or_else(|| PALETTE[self.series.len() % PALETTE.len()].to_string());
        self.legend |= !label.is_empty();
        self.series.push(Series {
            label: label.into(),
            x: x.to_vec(),
            y: y.to_vec(),
            color: c,
            width: 1.5,
            dashed: false,
            markers: false,
        });
        self.series.last_mut().expect("just pushed")
    }

    /// Add a polyline.
    pub fn polyline(&mut self, points: &[[f64; 2]], color: &str, width: f64) {
        self.polylines.push(Polyline { points: points.to_vec(), color: color.into(), width });
    }

    fn data_range(&self) -> ((f64, f64), (f64, f64)) {
        let mut xr = (f64::INFINITY, f64::NEG_INFINITY);
        let mut yr = (f64::INFINITY, f64::NEG_INFINITY);
        let mut add = |x: f64, y: f64| {
            if x.is_finite() && y.is_finite() {
                xr = (xr.0.min(x), xr.1.max(x));
                yr = (yr.0.min(y), yr.1.max(y));
            }
        };
        for s in &self.series {
            for (&x, &y) in s.x.iter().zip(&s.y) {
                add(x, y);
            }
        }
        for p in &self.polylines {
            for q in &p.points {
                add(q[0], q[1]);
            }
        }
        let fix = |r: (f64, f64)| {
            if !r.0.is_finite() {
                (0.0, 1.0)
            } else if (r.1 - r.0).abs() < 1e-12 {
                (r.0 - 0.5, r.1 + 0.5)
            } else {
                r
            }
        };
        let (xr, yr) = (fix(xr), fix(yr));
        (self.xlim.unwrap_or(xr), self.ylim.unwrap_or(yr))
    }
}

/// A figure: a grid of axes.
#[derive(Clone, Debug)]
pub struct Figure {
    /// Title on top.
    pub title: String,
    /// Grid rows.
    pub rows: usize,
    /// Grid columns.
    pub cols: usize,
    /// Width, px.
    pub width: f64,
    /// Height of one row, px.
    pub row_height: f64,
    /// Per-row height multipliers (default 1).
    pub row_scale: Vec<f64>,
    /// Rows whose first axes spans the whole width (the others of the row are not drawn).
    pub full_width_rows: Vec<usize>,
    axes: Vec<Axes>,
}

/// "Nice" tick positions covering `[lo, hi]`.
pub fn ticks(lo: f64, hi: f64, target: usize) -> Vec<f64> {
    let span = hi - lo;
    if !(span > 0.0) || !span.is_finite() {
        return vec![lo];
    }
    let raw = span / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step =
        [1.0, 2.0, 2.5, 5.0, 10.0].iter().map(|m| m * mag).find(|s| span / s <= target as f64).unwrap_or(10.0 * mag);
    let start = (lo / step).ceil() * step;
    let mut v = Vec::new();
    let mut t = start;
    while t <= hi + 1e-9 * step {
        v.push(if t.abs() < 1e-12 * step { 0.0 } else { t });
        t += step;
    }
    v
}

fn fmt_tick(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        format!("{v:.1e}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

impl Figure {
    /// A figure of `rows x cols` empty axes.
    pub fn new(title: &str, rows: usize, cols: usize) -> Self {
        Figure {
            title: title.into(),
            rows,
            cols,
            width: 520.0 * cols as f64,
            row_height: 260.0,
            row_scale: vec![1.0; rows],
            full_width_rows: Vec::new(),
            axes: vec![Axes::default(); rows * cols],
        }
    }

    /// Every axes of the grid, row by row (tests read a figure back; galleries reuse them).
    pub fn axes_iter(&self) -> impl Iterator<Item = &Axes> {
        self.axes.iter()
    }

    /// The axes at (row, col).
    pub fn axes(&mut self, row: usize, col: usize) -> &mut Axes {
        assert!(row < self.rows && col < self.cols, "axes ({row}, {col}) outside the {}x{} grid", self.rows, self.cols);
        &mut self.axes[row * self.cols + col]
    }

    /// Render as an SVG document.
    pub fn to_svg(&self) -> String {
        let top = if self.title.is_empty() { 10.0 } else { 40.0 };
        let heights: Vec<f64> = (0..self.rows).map(|r| self.row_height * self.row_scale[r]).collect();
        let total_h = top + heights.iter().sum::<f64>() + 10.0;
        let mut s = String::new();
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0}" height="{h:.0}" viewBox="0 0 {w:.0} {h:.0}" font-family="sans-serif" font-size="12">"#,
            w = self.width,
            h = total_h
        );
        let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
        if !self.title.is_empty() {
            let _ = writeln!(
                s,
                r#"<text x="{:.1}" y="26" text-anchor="middle" font-size="16" font-weight="bold">{}</text>"#,
                self.width / 2.0,
                esc(&self.title)
            );
        }
        let cell_w = self.width / self.cols as f64;
        let mut y0 = top;
        for r in 0..self.rows {
            if self.full_width_rows.contains(&r) {
                self.render_axes(&mut s, &self.axes[r * self.cols], 0.0, y0, self.width, heights[r]);
                y0 += heights[r];
                continue;
            }
            for c in 0..self.cols {
                self.render_axes(&mut s, &self.axes[r * self.cols + c], c as f64 * cell_w, y0, cell_w, heights[r]);
            }
            y0 += heights[r];
        }
        s.push_str("</svg>\n");
        s
    }

    fn render_axes(&self, s: &mut String, ax: &Axes, x0: f64, y0: f64, w: f64, h: f64) {
        if ax.series.is_empty() && ax.polylines.is_empty() && ax.title.is_empty() {
            return;
        }
        let (ml, mr, mt, mb) = (62.0, 16.0, 26.0, 44.0);
        let (pw, ph) = (w - ml - mr, h - mt - mb);
        let ((mut xa, mut xb), (mut ya, mut yb)) = ax.data_range();
        if ax.ylim.is_none() {
            let m = 0.05 * (yb - ya);
            ya -= m;
            yb += m;
        }
        if ax.equal_aspect {
            let sx = (xb - xa) / pw;
            let sy = (yb - ya) / ph;
            let sc = sx.max(sy);
            let (cx, cy) = (0.5 * (xa + xb), 0.5 * (ya + yb));
            xa = cx - 0.5 * sc * pw;
            xb = cx + 0.5 * sc * pw;
            ya = cy - 0.5 * sc * ph;
            yb = cy + 0.5 * sc * ph;
        }
        let px = |x: f64| x0 + ml + (x - xa) / (xb - xa) * pw;
        let py = |y: f64| y0 + mt + (1.0 - (y - ya) / (yb - ya)) * ph;
        let _ = writeln!(
            s,
            r##"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="none" stroke="#444"/>"##,
            x0 + ml,
            y0 + mt,
            pw,
            ph
        );
        if !ax.title.is_empty() {
            let _ = writeln!(
                s,
                r#"<text x="{:.1}" y="{:.1}" text-anchor="middle" font-weight="bold">{}</text>"#,
                x0 + ml + pw / 2.0,
                y0 + mt - 8.0,
                esc(&ax.title)
            );
        }
        for t in ticks(xa, xb, 8) {
            let x = px(t);
            let _ = writeln!(
                s,
                r##"<line x1="{x:.1}" y1="{:.1}" x2="{x:.1}" y2="{:.1}" stroke="#ddd"/><text x="{x:.1}" y="{:.1}" text-anchor="middle">{}</text>"##,
                y0 + mt,
                y0 + mt + ph,
                y0 + mt + ph + 15.0,
                fmt_tick(t)
            );
        }
        for t in ticks(ya, yb, 5) {
            let y = py(t);
            let _ = writeln!(
                s,
                r##"<line x1="{:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#ddd"/><text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"##,
                x0 + ml,
                x0 + ml + pw,
                x0 + ml - 5.0,
                y + 4.0,
                fmt_tick(t)
            );
        }
        if !ax.xlabel.is_empty() {
            let _ = writeln!(
                s,
                r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
                x0 + ml + pw / 2.0,
                y0 + mt + ph + 34.0,
                esc(&ax.xlabel)
            );
        }
        if !ax.ylabel.is_empty() {
            let (lx, ly) = (x0 + 16.0, y0 + mt + ph / 2.0);
            let _ = writeln!(
                s,
                r#"<text x="{lx:.1}" y="{ly:.1}" text-anchor="middle" transform="rotate(-90 {lx:.1} {ly:.1})">{}</text>"#,
                esc(&ax.ylabel)
            );
        }
        let _ = writeln!(
            s,
            r#"<clipPath id="c{:.0}_{:.0}"><rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}"/></clipPath><g clip-path="url(#c{:.0}_{:.0})">"#,
            x0,
            y0,
            x0 + ml,
            y0 + mt,
            pw,
            ph,
            x0,
            y0
        );
        for p in &ax.polylines {
            let pts: Vec<String> = p.points.iter().map(|q| format!("{:.2},{:.2}", px(q[0]), py(q[1]))).collect();
            let _ = writeln!(
                s,
                r#"<polyline points="{}" fill="none" stroke="{}" stroke-width="{}" stroke-linecap="round" stroke-linejoin="round"/>"#,
                pts.join(" "),
                p.color,
                p.width
            );
        }
        for se in &ax.series {
            if se.markers {
                for (&x, &y) in se.x.iter().zip(&se.y) {
                    if x.is_finite() && y.is_finite() {
                        let _ =
                            writeln!(s, r#"<circle cx="{:.2}" cy="{:.2}" r="2.2" fill="{}"/>"#, px(x), py(y), se.color);
                    }
                }
                continue;
            }
            let pts: Vec<String> =
                se.x.iter()
                    .zip(&se.y)
                    .filter(|(x, y)| x.is_finite() && y.is_finite())
                    .map(|(&x, &y)| format!("{:.2},{:.2}", px(x), py(y)))
                    .collect();
            let dash = if se.dashed { r#" stroke-dasharray="5,3""# } else { "" };
            let _ = writeln!(
                s,
                r#"<polyline points="{}" fill="none" stroke="{}" stroke-width="{}"{dash}/>"#,
                pts.join(" "),
                se.color,
                se.width
            );
        }
        s.push_str("</g>\n");
        if ax.legend {
            let labelled: Vec<&Series> = ax.series.iter().filter(|s| !s.label.is_empty()).collect();
            let lw = 12.0 + 7.0 * labelled.iter().map(|s| s.label.len()).max().unwrap_or(0) as f64 + 26.0;
            let (lx, ly) = (x0 + ml + pw - lw - 6.0, y0 + mt + 6.0);
            let _ = writeln!(
                s,
                r##"<rect x="{lx:.1}" y="{ly:.1}" width="{lw:.1}" height="{:.1}" fill="white" fill-opacity="0.85" stroke="#bbb"/>"##,
                8.0 + 16.0 * labelled.len() as f64
            );
            for (i, se) in labelled.iter().enumerate() {
                let y = ly + 14.0 + 16.0 * i as f64;
                let _ = writeln!(
                    s,
                    r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{}" stroke-width="2"/><text x="{:.1}" y="{:.1}">{}</text>"#,
                    lx + 6.0,
                    y - 4.0,
                    lx + 26.0,
                    y - 4.0,
                    se.color,
                    lx + 32.0,
                    y,
                    esc(&se.label)
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_nice_and_cover_the_range() {
        let t = ticks(0.0, 1.0, 5);
        assert_eq!(t.len(), 6);
        for (i, v) in t.iter().enumerate() {
            assert!((v - 0.2 * i as f64).abs() < 1e-12, "{t:?}");
        }
        let t = ticks(-0.37, 2.9, 6);
        assert!(t[0] >= -0.37 && *t.last().unwrap() <= 2.9 && t.len() >= 3 && t.len() <= 7, "{t:?}");
    }

    #[test]
    fn renders_series_legend_and_polylines() {
        let mut f = Figure::new("t<1>", 1, 2);
        f.axes(0, 0).line("sin", &[0.0, 1.0, 2.0], &[0.0, 0.8, 0.9], None);
        f.axes(0, 1).equal_aspect = true;
        f.axes(0, 1).polyline(&[[0.0, 0.0], [1.0, 2.0]], "#333", 2.0);
        let svg = f.to_svg();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("t&lt;1&gt;") && svg.contains(">sin</text>"));
        assert_eq!(svg.matches("<polyline").count(), 2);
    }
}
