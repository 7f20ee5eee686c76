//! PNG figures like the paper's: each quantity against scenario time over the measured part,
//! no-swing and AADC overlaid.

use std::path::Path;

use super::trace::TraceRow;
use crate::plot::{Line, Panel, RGBColor, draw_figure};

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

fn line(
    label: String,
    color: RGBColor,
    dashed: bool,
    rows: &[TraceRow],
    f: impl Fn(&TraceRow) -> Option<f64>,
) -> Line {
    let mut l = Line::new(label, color, dashed);
    l.points = rows
        .iter()
        .filter_map(|r| f(r).map(|v| (r.t_s, v)))
        .collect();
    l
}

/// One panel with one solid line per run of `f`.
fn per_run(
    runs: &[RunSeries<'_>],
    title: impl Into<String>,
    y_label: &'static str,
    f: impl Fn(&TraceRow) -> f64,
) -> Panel {
    Panel::new(
        title,
        y_label,
        runs.iter()
            .map(|r| {
                line(r.label.to_string(), r.color, false, r.rows, |row| {
                    Some(f(row))
                })
            })
            .collect(),
    )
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
        "motor_speeds" => (0..runs
            .first()
            .and_then(|r| r.rows.first())
            .map_or(0, |r| r.motor_speeds().len()))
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
                Panel::new(format!("Joint {}", j + 1), "angle (rad)", lines)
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
                Panel::new(
                    format!(
                        "{} torque: estimated lumped vs the swing's",
                        capitalise(AXES[a])
                    ),
                    "torque (N·m)",
                    lines,
                )
            })
            .collect(),
        "objective" => vec![Panel::new(
            "Swing NLP objective F at the solution",
            "F",
            runs.iter()
                .map(|r| {
                    line(r.label.to_string(), r.color, false, r.rows, |row| {
                        row.objective
                    })
                })
                .filter(|l| !l.points.is_empty())
                .collect(),
        )],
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

/// Writes every figure of [`FIGURES`] into `dir`, showing scenario time 0 to `duration_s`.
pub fn write_all(
    dir: &Path,
    runs: &[RunSeries<'_>],
    duration_s: f64,
) -> anyhow::Result<Vec<&'static Figure>> {
    anyhow::ensure!(!runs.is_empty(), "no runs to draw");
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
        if panels.iter().all(Panel::is_empty) {
            continue; // e.g. the objective of a no-swing run: nothing was solved
        }
        draw_figure(&dir.join(figure.file), &panels, *grid, (0.0, duration_s))?;
        written.push(figure);
    }
    Ok(written)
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
