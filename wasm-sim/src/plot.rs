//! Plots of a run, generic over the plotters drawing backend: SVG on the server,
//! an HTML canvas in the browser. One function per figure of the paper's discussion:
//! absolute errors, relative errors, internal forces (with the predicted steady state
//! (43)/(58) dashed), and the Lyapunov function (44)/(63). Sweeps: a summary quantity
//! against a swept parameter.

use coopsim_api::{SimResult, SweepResult};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

/// The figures of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlotKind {
    /// ||p_ad - p_a|| [m] and the angle of Q_ad Q_a^-1 [rad].
    AbsErrors,
    /// ||p_rd - p_r|| [m] and the angle of Q_r^-1 Q_rd [rad].
    RelErrors,
    /// h_int = V^+ h: forces [N] and moments [N m], predicted values dashed.
    InternalForces,
    /// V (44) or V_g (63) [J].
    Lyapunov,
}

impl PlotKind {
    pub const ALL: [PlotKind; 4] = [
        PlotKind::AbsErrors,
        PlotKind::RelErrors,
        PlotKind::InternalForces,
        PlotKind::Lyapunov,
    ];
    /// The name used in URLs and element ids: `abs-errors`, `rel-errors`,
    /// `internal-forces`, `lyapunov`.
    pub fn slug(self) -> &'static str {
        match self {
            PlotKind::AbsErrors => "abs-errors",
            PlotKind::RelErrors => "rel-errors",
            PlotKind::InternalForces => "internal-forces",
            PlotKind::Lyapunov => "lyapunov",
        }
    }
    pub fn from_slug(s: &str) -> Option<PlotKind> {
        PlotKind::ALL.into_iter().find(|k| k.slug() == s)
    }
}

/// An error of the drawing backend, as text (backends have their own error types).
pub type PlotError = String;

const AXIS_COLORS: [RGBColor; 3] = [
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(31, 119, 180),
];

fn font_size(area: (u32, u32)) -> u32 {
    // Readable on a phone (about 320 px wide) and on a desktop.
    (area.0.min(area.1 * 2) / 40).clamp(11, 18)
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let mag = lo.abs().max(hi.abs());
    if hi - lo <= 1e-7 * mag || hi - lo < 1e-300 {
        // Constant up to rounding (e.g. a relative orientation error that never moves):
        // show it as a flat line on a readable axis, not the rounding noise.
        let pad = (1e-3 * mag).max(1e-12);
        return (lo - pad, hi + pad);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

struct Line {
    label: String,
    color: RGBColor,
    points: Vec<(f64, f64)>,
    dashed: bool,
}

fn line(label: impl Into<String>, color: RGBColor, points: Vec<(f64, f64)>, dashed: bool) -> Line {
    Line {
        label: label.into(),
        color,
        points,
        dashed,
    }
}

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A captioned chart with labelled axes, sized for the area (one style for all figures).
fn axes<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    caption: &str,
    x_label: &str,
    y_label: &str,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
) -> Result<Chart<'a, DB>, PlotError> {
    let size = font_size(area.dim_in_pixel());
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", size + 2))
        .margin(size / 2)
        .x_label_area_size(size * 3)
        .y_label_area_size(size * 6)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| e.to_string())?;
    let y_fmt = tick_formatter(y0, y1);
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", size))
        .axis_desc_style(("sans-serif", size))
        .x_labels(6)
        .y_labels(6)
        .y_label_formatter(&y_fmt)
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(chart)
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    caption: &str,
    x_label: &str,
    y_label: &str,
    lines: &[Line],
    cursor: Option<f64>,
) -> Result<(), PlotError> {
    let size = font_size(area.dim_in_pixel());
    let x = range(lines.iter().flat_map(|l| l.points.iter().map(|p| p.0)));
    let (y0, y1) = range(lines.iter().flat_map(|l| l.points.iter().map(|p| p.1)));
    let mut chart = axes(area, caption, x_label, y_label, x, (y0, y1))?;
    for l in lines {
        let color = l.color;
        if l.dashed {
            chart
                .draw_series(DashedLineSeries::new(
                    l.points.iter().copied(),
                    6,
                    4,
                    color.stroke_width(1),
                ))
                .map_err(|e| e.to_string())?;
        } else {
            chart
                .draw_series(LineSeries::new(
                    l.points.iter().copied(),
                    color.stroke_width(2),
                ))
                .map_err(|e| e.to_string())?
                .label(l.label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2))
                });
        }
    }
    if let Some(t) = cursor.filter(|t| t.is_finite()) {
        chart
            .draw_series(LineSeries::new(
                [(t, y0), (t, y1)],
                BLACK.mix(0.4).stroke_width(1),
            ))
            .map_err(|e| e.to_string())?;
    }
    if lines.iter().any(|l| !l.dashed && !l.label.is_empty()) {
        chart
            .configure_series_labels()
            .label_font(("sans-serif", size))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK.mix(0.3))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// Tick labels with as many digits as the axis range needs (a small range around a large
/// value, e.g. an angle settling at 0.0698 rad, still gets distinct labels).
fn tick_formatter(lo: f64, hi: f64) -> impl Fn(&f64) -> String {
    let step = ((hi - lo) / 6.0).abs().max(f64::MIN_POSITIVE);
    let mag = lo.abs().max(hi.abs());
    move |v: &f64| {
        if *v == 0.0 {
            "0".into()
        } else if !(1e-3..1e4).contains(&mag) {
            let digits = ((mag / step).log10().ceil() as usize).clamp(1, 8);
            format!("{:.*e}", digits, v)
        } else {
            let decimals = (-step.log10().floor() as i32).clamp(0, 10) as usize;
            format!("{:.*}", decimals, v)
        }
    }
}

/// Draws one figure of a run on `root` (cleared to white first). `cursor` draws a
/// vertical line at that time (the browser's scrubber).
pub fn draw_run<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    result: &SimResult,
    kind: PlotKind,
    cursor: Option<f64>,
) -> Result<(), PlotError> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let s = &result.series;
    let t = |f: &dyn Fn(&coopsim_api::Sample) -> f64| -> Vec<(f64, f64)> {
        s.iter().map(|x| (x.t, f(x))).collect()
    };
    let blue = AXIS_COLORS[2];
    match kind {
        PlotKind::AbsErrors | PlotKind::RelErrors => {
            let abs = kind == PlotKind::AbsErrors;
            let (name, pos, ori) = if abs {
                (
                    "absolute",
                    t(&|x| x.abs_pos_err_norm),
                    t(&|x| x.abs_ori_err_angle),
                )
            } else {
                (
                    "relative",
                    t(&|x| x.rel_pos_err_norm),
                    t(&|x| x.rel_ori_err_angle),
                )
            };
            let halves = root.split_evenly((2, 1));
            let p = if abs {
                "|p_ad − p_a|"
            } else {
                "|p_rd − p_r|"
            };
            let o = if abs {
                "angle(Q_ad Q_a⁻¹)"
            } else {
                "angle(Q_r⁻¹ Q_rd)"
            };
            panel(
                &halves[0],
                &format!("{name} position error"),
                "t [s]",
                "[m]",
                &[line(p, blue, pos, false)],
                cursor,
            )?;
            panel(
                &halves[1],
                &format!("{name} orientation error"),
                "t [s]",
                "[rad]",
                &[line(o, AXIS_COLORS[0], ori, false)],
                cursor,
            )?;
        }
        PlotKind::InternalForces => {
            let halves = root.split_evenly((2, 1));
            let pred = result.summary.prediction.as_ref().map(|p| p.h_int);
            let (t0, t1) = (
                s.first().map_or(0.0, |x| x.t),
                s.last().map_or(1.0, |x| x.t),
            );
            for (half, (off, what, unit)) in halves
                .iter()
                .zip([(0, "force", "[N]"), (3, "moment", "[N m]")])
            {
                let mut lines = Vec::new();
                for k in 0..3 {
                    let axis = ["x", "y", "z"][k];
                    let sym = if off == 0 { "f" } else { "μ" };
                    lines.push(line(
                        format!("{sym}_int,{axis}"),
                        AXIS_COLORS[k],
                        t(&|x| x.h_int[off + k]),
                        false,
                    ));
                    if let Some(p) = pred {
                        lines.push(line(
                            "",
                            AXIS_COLORS[k],
                            vec![(t0, p[off + k]), (t1, p[off + k])],
                            true,
                        ));
                    }
                }
                let caption = if pred.is_some() {
                    format!("internal {what} (dashed: predicted)")
                } else {
                    format!("internal {what}")
                };
                panel(half, &caption, "t [s]", unit, &lines, cursor)?;
            }
        }
        PlotKind::Lyapunov => {
            panel(
                root,
                "Lyapunov function",
                "t [s]",
                "[J]",
                &[line("V", blue, t(&|x| x.lyapunov), false)],
                cursor,
            )?;
        }
    }
    root.present().map_err(|e| e.to_string())
}

/// Draws a summary quantity of a sweep (a column of [`crate::sweep::scalar_columns`])
/// against the parameter at index `parameter` (numbers only; other values are skipped).
pub fn draw_sweep<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    result: &SweepResult,
    parameter: usize,
    quantity: &str,
) -> Result<(), PlotError> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let name = result
        .parameters
        .get(parameter)
        .cloned()
        .unwrap_or_default();
    let mut points: Vec<(f64, f64)> = result
        .rows
        .iter()
        .filter_map(|r| {
            let x = r.values.get(parameter)?.as_f64()?;
            let s = r.summary.as_ref()?;
            let y = crate::sweep::scalar_columns(s)
                .into_iter()
                .find(|(n, _)| n == quantity)?
                .1;
            Some((x, y))
        })
        .collect();
    points.sort_by(|a, b| a.0.total_cmp(&b.0));
    let x = range(points.iter().map(|p| p.0));
    let y = range(points.iter().map(|p| p.1));
    let caption = format!("{quantity} against {name}");
    let mut chart = axes(root, &caption, &name, quantity, x, y)?;
    let blue = AXIS_COLORS[2];
    chart
        .draw_series(points.iter().map(|&p| Circle::new(p, 3, blue.filled())))
        .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_resolve_small_ranges() {
        // An angle settling at 0.0698 rad with micro-radian wiggles: labels must differ.
        let f = tick_formatter(0.069795, 0.069810);
        let labels: Vec<String> = (0..7).map(|k| f(&(0.069795 + k as f64 * 2.5e-6))).collect();
        let mut unique = labels.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), labels.len(), "{labels:?}");
        assert_eq!(tick_formatter(0.0, 4.0)(&2.0), "2.0");
        assert_eq!(tick_formatter(0.0, 1e-6)(&5e-7), "5.0e-7");
        assert_eq!(tick_formatter(-3.0, 3.0)(&0.0), "0");
        // A value constant up to rounding gets a readable axis around it.
        let (lo, hi) = range([0.069813170079, 0.069813170080].into_iter());
        assert!(lo < 0.06975 && hi > 0.06987, "{lo} {hi}");
    }

    #[test]
    fn every_figure_renders_to_svg() {
        let mut s = crate::presets::preset("force_feedback").unwrap().scenario;
        s.sim.duration = 0.2;
        let r = crate::Simulation::new(&s)
            .unwrap()
            .run(&mut crate::NoObserver)
            .unwrap();
        for kind in PlotKind::ALL {
            assert_eq!(PlotKind::from_slug(kind.slug()), Some(kind));
            let mut svg = String::new();
            {
                let area = plotters::backend::SVGBackend::with_string(&mut svg, (640, 480))
                    .into_drawing_area();
                draw_run(&area, &r, kind, Some(0.1)).unwrap();
            }
            assert!(svg.contains("<polyline"), "{kind:?} drew no line");
            // Every line's points are finite and on the canvas, and some line moves (a
            // series of NaN, or one collapsed to a point, would pass the check above).
            let mut moving = false;
            for line in svg.split("<polyline").skip(1) {
                let points = line
                    .split_once("points=\"")
                    .and_then(|(_, rest)| rest.split_once('"'))
                    .map(|(p, _)| p)
                    .unwrap_or_else(|| panic!("{kind:?}: a polyline without points"));
                let xy: Vec<(f64, f64)> = points
                    .split_whitespace()
                    .map(|pair| {
                        let (x, y) = pair.split_once(',').expect("x,y");
                        (x.parse().expect("x"), y.parse().expect("y"))
                    })
                    .collect();
                for &(x, y) in &xy {
                    assert!(
                        (0.0..=640.0).contains(&x) && (0.0..=480.0).contains(&y),
                        "{kind:?}: point ({x}, {y}) off the canvas"
                    );
                }
                moving |= xy.windows(2).any(|w| w[0] != w[1]);
            }
            assert!(moving, "{kind:?}: no line has two different points");
        }
    }
}
