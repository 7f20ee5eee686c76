//! PNG figures like the paper's: each quantity against scenario time over the measured part,
//! no-swing and AADC overlaid.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

use super::trace::TraceRow;

/// The embedded font (DejaVu Sans, licence in `fonts/LICENSE-DejaVu.txt`): no system font
/// lookup, so figures look the same on every machine.
static FONT: &[u8] = include_bytes!("fonts/DejaVuSans.ttf");
const FAMILY: &str = "sans-serif";

fn register_font() -> anyhow::Result<()> {
    static ONCE: Once = Once::new();
    let mut ok = true;
    ONCE.call_once(|| ok = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    anyhow::ensure!(ok, "the embedded DejaVu Sans font could not be loaded");
    Ok(())
}

/// One run to draw: its rows, a legend label and a colour.
pub struct RunSeries<'a> {
    pub label: &'a str,
    pub color: RGBColor,
    pub rows: &'a [TraceRow],
}

/// The colour of each mode, the same in every figure.
pub const NO_SWING_COLOR: RGBColor = RGBColor(205, 70, 40);
pub const AADC_COLOR: RGBColor = RGBColor(30, 90, 200);
const TRUTH_COLOR: RGBColor = RGBColor(40, 40, 40);

/// A figure written by [`write_all`]: its file name and what it shows.
pub struct Figure {
    pub file: &'static str,
    pub caption: &'static str,
}

struct Line {
    label: String,
    color: RGBColor,
    dashed: bool,
    points: Vec<(f64, f64)>,
}

struct Panel {
    title: String,
    y_label: &'static str,
    lines: Vec<Line>,
}

fn line(
    label: String,
    color: RGBColor,
    dashed: bool,
    rows: &[TraceRow],
    f: impl Fn(&TraceRow) -> Option<f64>,
) -> Line {
    Line {
        label,
        color,
        dashed,
        points: rows
            .iter()
            .filter_map(|r| f(r).map(|v| (r.t_s, v)))
            .collect(),
    }
}

/// One panel with one solid line per run of `f`.
fn per_run(
    runs: &[RunSeries<'_>],
    title: impl Into<String>,
    y_label: &'static str,
    f: impl Fn(&TraceRow) -> f64,
) -> Panel {
    Panel {
        title: title.into(),
        y_label,
        lines: runs
            .iter()
            .map(|r| {
                line(r.label.to_string(), r.color, false, r.rows, |row| {
                    Some(f(row))
                })
            })
            .collect(),
    }
}

const AXES: [&str; 3] = ["roll", "pitch", "yaw"];

fn panels_for(figure: &str, runs: &[RunSeries<'_>]) -> Vec<Panel> {
    match figure {
        "position" => vec![
            per_run(runs, "Position X (north)", "x (m)", |r| r.position_m[0]),
            per_run(runs, "Position Y (east)", "y (m)", |r| r.position_m[1]),
        ],
        "attitude" => vec![
            per_run(runs, "Roll", "roll (deg)", |r| {
                r.attitude_rad[0].to_degrees()
            }),
            per_run(runs, "Pitch", "pitch (deg)", |r| {
                r.attitude_rad[1].to_degrees()
            }),
        ],
        "control_torque" => vec![
            per_run(runs, "Propellers' roll torque", "torque (N·m)", |r| {
                r.control_torque_nm[0]
            }),
            per_run(runs, "Propellers' pitch torque", "torque (N·m)", |r| {
                r.control_torque_nm[1]
            }),
        ],
        "motor_speeds" => (0..6)
            .map(|i| {
                per_run(
                    runs,
                    format!("Motor {}", i + 1),
                    "speed (rad/s)",
                    move |r| r.motor_rad_s[i],
                )
            })
            .collect(),
        "joints" => (0..4)
            .map(|j| {
                let mut lines = Vec::new();
                for run in runs {
                    lines.push(line(
                        format!("{} actual", run.label),
                        run.color,
                        false,
                        run.rows,
                        |r| Some(r.joint_rad[j]),
                    ));
                    lines.push(line(
                        format!("{} desired", run.label),
                        run.color,
                        true,
                        run.rows,
                        |r| Some(r.joint_desired_rad[j]),
                    ));
                }
                Panel {
                    title: format!("Joint {}", j + 1),
                    y_label: "angle (rad)",
                    lines,
                }
            })
            .collect(),
        "torques" => (0..2)
            .map(|a| {
                let mut lines = vec![line(
                    "true disturbance".into(),
                    TRUTH_COLOR,
                    true,
                    runs[0].rows,
                    |r| Some(r.disturbance_nm[a]),
                )];
                for run in runs {
                    lines.push(line(
                        format!("{} estimated lumped", run.label),
                        run.color,
                        false,
                        run.rows,
                        |r| Some(r.lumped_estimate_nm[a]),
                    ));
                    lines.push(line(
                        format!("{} commanded pose torque", run.label),
                        run.color,
                        true,
                        run.rows,
                        |r| Some(r.swing_torque_nm[a]),
                    ));
                }
                Panel {
                    title: format!(
                        "{} torque: estimated lumped vs the swing's",
                        capitalise(AXES[a])
                    ),
                    y_label: "torque (N·m)",
                    lines,
                }
            })
            .collect(),
        "objective" => vec![Panel {
            title: "Swing NLP objective F at the solution".into(),
            y_label: "F",
            lines: runs
                .iter()
                .map(|r| {
                    line(r.label.to_string(), r.color, false, r.rows, |row| {
                        row.objective
                    })
                })
                .filter(|l| !l.points.is_empty())
                .collect(),
        }],
        other => unreachable!("no figure named {other}"),
    }
}

fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    c.next()
        .map(|f| f.to_uppercase().chain(c).collect())
        .unwrap_or_default()
}

/// The figures, in report order.
pub const FIGURES: [(&str, Figure, (usize, usize)); 7] = [
    (
        "position",
        Figure {
            file: "position.png",
            caption: "Horizontal position X and Y",
        },
        (2, 1),
    ),
    (
        "attitude",
        Figure {
            file: "attitude.png",
            caption: "Roll and pitch",
        },
        (2, 1),
    ),
    (
        "control_torque",
        Figure {
            file: "control_torque.png",
            caption: "The propellers' roll and pitch torque (control torque)",
        },
        (2, 1),
    ),
    (
        "motor_speeds",
        Figure {
            file: "motor_speeds.png",
            caption: "Rotor speeds",
        },
        (3, 2),
    ),
    (
        "joints",
        Figure {
            file: "joints.png",
            caption: "Joint angles: desired (dashed) and actual (solid)",
        },
        (2, 2),
    ),
    (
        "torques",
        Figure {
            file: "torques.png",
            caption: "Estimated lumped torque (solid), the torque the commanded pose makes (dashed), the true disturbance (black)",
        },
        (2, 1),
    ),
    (
        "objective",
        Figure {
            file: "objective.png",
            caption: "The swing NLP's objective",
        },
        (1, 1),
    ),
];

fn y_range(panel: &Panel) -> (f64, f64) {
    let (lo, hi) = panel
        .lines
        .iter()
        .flat_map(|l| l.points.iter().map(|p| p.1))
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let span = hi - lo;
    let pad = if span > 1e-9 {
        0.08 * span
    } else {
        0.5 * lo.abs().max(1e-3)
    };
    (lo - pad, hi + pad)
}

/// A panel's horizontal axis and where its legend goes.
struct Frame<'a> {
    x_label: &'a str,
    x_range: std::ops::Range<f64>,
    legend: SeriesLabelPosition,
}

fn draw_panel(
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    panel: &Panel,
    frame: &Frame<'_>,
) -> anyhow::Result<()> {
    let (lo, hi) = y_range(panel);
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, (FAMILY, 20))
        .margin(8)
        .margin_right(24)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(frame.x_range.clone(), lo..hi)
        .map_err(|e| anyhow::anyhow!("chart: {e}"))?;
    chart
        .configure_mesh()
        .x_desc(frame.x_label)
        .y_desc(panel.y_label)
        .label_style((FAMILY, 14))
        .axis_desc_style((FAMILY, 15))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|e| anyhow::anyhow!("axes: {e}"))?;
    for l in &panel.lines {
        let style = l.color.stroke_width(2);
        let color = l.color;
        let anno = if l.dashed {
            chart.draw_series(DashedLineSeries::new(l.points.iter().copied(), 6, 4, style))
        } else {
            chart.draw_series(LineSeries::new(l.points.iter().copied(), style))
        }
        .map_err(|e| anyhow::anyhow!("series: {e}"))?;
        let dashed = l.dashed;
        anno.label(&l.label).legend(move |(x, y)| {
            let end = if dashed { x + 8 } else { x + 20 };
            PathElement::new(vec![(x, y), (end, y)], color.stroke_width(2))
        });
    }
    if !panel.lines.is_empty() {
        chart
            .configure_series_labels()
            .label_font((FAMILY, 13))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(180, 180, 180))
            .position(frame.legend.clone())
            .draw()
            .map_err(|e| anyhow::anyhow!("legend: {e}"))?;
    }
    Ok(())
}

fn draw_figure(
    path: &Path,
    panels: &[Panel],
    grid: (usize, usize),
    t_max: f64,
) -> anyhow::Result<()> {
    let (rows, cols) = grid;
    let size = (700 * cols as u32, 330 * rows as u32);
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let frame = Frame {
        x_label: "time (s)",
        x_range: 0.0..t_max,
        legend: SeriesLabelPosition::UpperRight,
    };
    for (area, panel) in root.split_evenly((rows, cols)).iter().zip(panels) {
        draw_panel(area, panel, &frame)?;
    }
    root.present()
        .map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))?;
    Ok(())
}

/// Writes every figure of [`FIGURES`] into `dir`, showing scenario time 0 to `duration_s`.
pub fn write_all(
    dir: &Path,
    runs: &[RunSeries<'_>],
    duration_s: f64,
) -> anyhow::Result<Vec<&'static Figure>> {
    anyhow::ensure!(!runs.is_empty(), "no runs to draw");
    register_font()?;
    let measured: Vec<Vec<TraceRow>> = runs
        .iter()
        .map(|r| {
            r.rows
                .iter()
                .filter(|row| row.t_s >= 0.0 && row.t_s <= duration_s)
                .cloned()
                .collect()
        })
        .collect();
    let clipped: Vec<RunSeries<'_>> = runs
        .iter()
        .zip(&measured)
        .map(|(r, rows)| RunSeries {
            label: r.label,
            color: r.color,
            rows,
        })
        .collect();
    let mut written = Vec::new();
    for (name, figure, grid) in &FIGURES {
        let panels = panels_for(name, &clipped);
        if panels.iter().all(|p| p.lines.is_empty()) {
            continue; // e.g. the objective of a no-swing run: nothing was solved
        }
        draw_figure(&dir.join(figure.file), &panels, *grid, duration_s)?;
        written.push(figure);
    }
    Ok(written)
}

/// One curve of [`write_cdf`]: a label and its values.
pub struct Sample<'a> {
    pub label: &'a str,
    pub values: &'a [f64],
}

/// The cumulative distributions of `samples` in one panel at `path`, with a dashed
/// vertical marker at `x_marker` (e.g. 1: as good as the control group).
pub fn write_cdf(
    path: &Path,
    title: &str,
    x_label: &str,
    samples: &[Sample<'_>],
    x_marker: f64,
) -> anyhow::Result<()> {
    register_font()?;
    const COLORS: [RGBColor; 4] = [
        AADC_COLOR,
        NO_SWING_COLOR,
        RGBColor(40, 150, 70),
        RGBColor(140, 70, 170),
    ];
    let mut lines: Vec<Line> = samples
        .iter()
        .zip(COLORS.iter().cycle())
        .map(|(s, &color)| {
            let mut sorted = s.values.to_vec();
            sorted.sort_by(f64::total_cmp);
            let n = sorted.len() as f64;
            Line {
                label: s.label.to_string(),
                color,
                dashed: false,
                points: sorted
                    .iter()
                    .enumerate()
                    .flat_map(|(i, &v)| [(v, i as f64 / n), (v, (i + 1) as f64 / n)])
                    .collect(),
            }
        })
        .collect();
    let x_max = lines
        .iter()
        .flat_map(|l| l.points.iter().map(|p| p.0))
        .fold(x_marker, f64::max)
        * 1.05;
    lines.push(Line {
        label: format!("ratio {x_marker}"),
        color: TRUTH_COLOR,
        dashed: true,
        points: vec![(x_marker, 0.0), (x_marker, 1.0)],
    });
    let panel = Panel {
        title: title.to_string(),
        y_label: "fraction of cases",
        lines,
    };
    let root = BitMapBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let frame = Frame {
        x_label,
        x_range: 0.0..x_max,
        legend: SeriesLabelPosition::LowerRight,
    };
    draw_panel(&root, &panel, &frame)?;
    root.present()
        .map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::trace::tests::still_row;
    use super::*;

    /// A made-up pair of runs shaped like sim2, the swing halving the offset.
    fn synthetic(gain: f64, swing: bool) -> Vec<TraceRow> {
        (-100..=3000)
            .map(|k| {
                let t = 0.01 * f64::from(k);
                let d = if (5.0..=20.0).contains(&t) {
                    1.2 * (std::f64::consts::PI * (t - 5.0) / 15.0).sin()
                } else {
                    0.0
                };
                let mut r = still_row(t);
                r.position_m = [0.3 * gain * d, -0.1 * gain * d, -1.0];
                r.attitude_rad = [0.01 * gain * d, 0.03 * gain * d, 0.0];
                r.motor_rad_s = std::array::from_fn(|i| 560.0 + 10.0 * gain * d * (i as f64 - 2.5));
                r.control_torque_nm = [0.1 * gain * d, -gain * d];
                r.disturbance_nm = [0.0, d, 0.0];
                r.lumped_estimate_nm = [0.0, 0.9 * d, 0.0];
                if swing {
                    r.swing_torque_nm = [0.0, -0.85 * d, 0.0];
                    r.joint_desired_rad = [0.0, 0.4 * d, -0.2 * d, 0.1];
                    r.joint_rad = [0.0, 0.38 * d, -0.19 * d, 0.1];
                    r.objective = Some(0.05 * d * d);
                }
                r
            })
            .collect()
    }

    #[test]
    fn writes_every_figure_as_png() {
        let dir = std::env::temp_dir().join(format!("aadc-sim-figures-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (ns, a) = (synthetic(1.0, false), synthetic(0.4, true));
        let runs = [
            RunSeries {
                label: "no swing",
                color: NO_SWING_COLOR,
                rows: &ns,
            },
            RunSeries {
                label: "AADC",
                color: AADC_COLOR,
                rows: &a,
            },
        ];
        let written = write_all(&dir, &runs, 30.0).unwrap();
        assert_eq!(written.len(), FIGURES.len());
        for f in written {
            let bytes = std::fs::read(dir.join(f.file)).unwrap();
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", f.file);
        }
        // A no-swing run alone has no objective to draw.
        let alone_dir = dir.join("alone");
        std::fs::create_dir_all(&alone_dir).unwrap();
        let alone = write_all(&alone_dir, &runs[..1], 30.0).unwrap();
        assert!(alone.iter().all(|f| f.file != "objective.png"));
        if std::env::var_os("AADC_KEEP_FIGURES").is_none() {
            std::fs::remove_dir_all(&dir).unwrap();
        }
    }
}
