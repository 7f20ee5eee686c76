//! The flight log's figures: an overview (the state timeline, roll and pitch, the torque
//! estimate), attitude, rates, torques (estimate, target, and what the commanded and measured
//! poses make), joints (commanded against measured, and a replay's planned goals) and solve
//! times, each over the whole log. Where the swing was not running (idle, failsafe, fault) the
//! torque and joint panels are shaded in the state's colour.

use std::path::Path;

use super::PoseTorque;
use super::summary::spells;
use crate::core::SupervisorState;
use crate::flightlog::read::{FlightLogData, LogRow};
use crate::plot::{Band, Line, Panel, RGBColor, draw_figure};

/// The colour of each state, the same in every figure.
pub fn state_color(s: SupervisorState) -> RGBColor {
    match s {
        SupervisorState::Idle => RGBColor(150, 150, 150),
        SupervisorState::Active => RGBColor(60, 170, 80),
        SupervisorState::Failsafe => RGBColor(240, 150, 30),
        SupervisorState::Fault => RGBColor(210, 40, 40),
    }
}

const ESTIMATE: RGBColor = RGBColor(30, 90, 200);
const TARGET: RGBColor = RGBColor(120, 60, 170);
const COMMANDED: RGBColor = RGBColor(205, 70, 40);
const MEASURED: RGBColor = RGBColor(40, 40, 40);
const PLANNED: RGBColor = RGBColor(0, 150, 160);
const AXES: [&str; 3] = ["Roll", "Pitch", "Yaw"];

/// A figure: its file, its caption, its grid.
pub struct Figure {
    pub file: &'static str,
    pub caption: &'static str,
    grid: (usize, usize),
}

pub const FIGURES: [Figure; 6] = [
    Figure {
        file: "overview.png",
        caption: "Overview: the daemon's state, roll and pitch, the estimated lumped torque",
        grid: (3, 1),
    },
    Figure {
        file: "attitude.png",
        caption: "Attitude: roll, pitch and yaw",
        grid: (3, 1),
    },
    Figure {
        file: "rates.png",
        caption: "Body rates",
        grid: (3, 1),
    },
    Figure {
        file: "torques.png",
        caption: "Torques: the estimated lumped torque, the target, and what the commanded and measured poses make (swing off shaded)",
        grid: (2, 1),
    },
    Figure {
        file: "joints.png",
        caption: "Joints: commanded (dashed) and measured (solid) (swing off shaded)",
        grid: (2, 2),
    },
    Figure {
        file: "solve_time.png",
        caption: "Solve time of each cycle that solved",
        grid: (1, 1),
    },
];

fn series(
    label: impl Into<String>,
    color: RGBColor,
    dashed: bool,
    rows: &[LogRow],
    f: impl Fn(&LogRow) -> f64,
) -> Line {
    let mut l = Line::new(label, color, dashed);
    l.points = rows.iter().map(|r| (r.t_s, f(r))).collect();
    l
}

/// One panel of an axis value's roll and pitch components.
fn roll_and_pitch(
    title: &str,
    unit: &'static str,
    rows: &[LogRow],
    f: impl Fn(&LogRow, usize) -> f64,
) -> Panel {
    let lines = [("roll", ESTIMATE), ("pitch", COMMANDED)]
        .into_iter()
        .enumerate()
        .map(|(a, (name, color))| series(name, color, false, rows, |r| f(r, a)))
        .collect();
    Panel::new(title, unit, lines)
}

/// One panel per axis (`titles`), each with one series (`labels`).
fn per_axis(
    titles: [&str; 3],
    labels: [String; 3],
    unit: &'static str,
    rows: &[LogRow],
    f: impl Fn(&LogRow, usize) -> f64,
) -> Vec<Panel> {
    titles
        .into_iter()
        .zip(labels)
        .enumerate()
        .map(|(a, (title, label))| {
            Panel::new(
                title,
                unit,
                vec![series(label, ESTIMATE, false, rows, |r| f(r, a))],
            )
        })
        .collect()
}

/// Shaded spells of the states in `which`.
fn bands(rows: &[LogRow], which: &[SupervisorState]) -> Vec<Band> {
    spells(rows)
        .into_iter()
        .filter(|s| which.contains(&s.state))
        .map(|s| Band {
            from_s: s.from_s,
            to_s: s.to_s,
            color: state_color(s.state),
        })
        .collect()
}

const SWING_OFF: [SupervisorState; 3] = [
    SupervisorState::Idle,
    SupervisorState::Failsafe,
    SupervisorState::Fault,
];

fn shaded(mut p: Panel, rows: &[LogRow]) -> Panel {
    p.bands = bands(rows, &SWING_OFF);
    p
}

/// The state timeline: every spell in its state's colour, with a legend of those present.
fn timeline(rows: &[LogRow]) -> Panel {
    let mut p = Panel::new("Daemon state", "", vec![]);
    p.bands = bands(rows, &SupervisorState::ALL);
    p.band_legend = SupervisorState::ALL
        .into_iter()
        .filter(|s| rows.iter().any(|r| r.state == *s))
        .map(|s| (s.name().to_string(), state_color(s)))
        .collect();
    p
}

fn panels_for(file: &str, data: &FlightLogData, pose: &PoseTorque) -> Vec<Panel> {
    let rows = &data.rows;
    // A replay's trace has no measured joints: its "measured" pose is what the replay assumed.
    let measured = if data.extra("solver_iterations").is_some() {
        "assumed"
    } else {
        "measured"
    };
    match file {
        "overview.png" => vec![
            timeline(rows),
            roll_and_pitch("Roll and pitch", "angle (deg)", rows, |r, a| {
                r.euler_rad()[a].to_degrees()
            }),
            roll_and_pitch("Estimated lumped torque", "torque (N·m)", rows, |r, a| {
                r.tau_lum_nm[a]
            }),
        ],
        "attitude.png" => per_axis(
            AXES,
            AXES.map(str::to_lowercase),
            "angle (deg)",
            rows,
            |r, a| r.euler_rad()[a].to_degrees(),
        ),
        "rates.png" => {
            let names = ["p (roll rate)", "q (pitch rate)", "r (yaw rate)"];
            per_axis(
                names,
                names.map(String::from),
                "rate (deg/s)",
                rows,
                |r, a| r.rates_rad_s[a].to_degrees(),
            )
        }
        "torques.png" => (0..2)
            .map(|a| {
                let lines = vec![
                    series("estimated lumped", ESTIMATE, false, rows, |r| {
                        r.tau_lum_nm[a]
                    }),
                    series("target", TARGET, true, rows, |r| r.tau_target_nm[a]),
                    series("commanded pose", COMMANDED, true, rows, |r| {
                        pose.torque_nm(&r.q_cmd_rad, &r.attitude)[a]
                    }),
                    series(format!("{measured} pose"), MEASURED, false, rows, |r| {
                        pose.torque_nm(&r.q_meas_rad, &r.attitude)[a]
                    }),
                ];
                let mut lines = lines;
                let recorded = ["rec_tau_lum_x_nm", "rec_tau_lum_y_nm"][a];
                if let Some(c) = data.extra(recorded) {
                    lines.push(series(
                        "recorded daemon's estimate",
                        PLANNED,
                        true,
                        rows,
                        |r| r.extra[c],
                    ));
                }
                shaded(
                    Panel::new(format!("{} torque", AXES[a]), "torque (N·m)", lines),
                    rows,
                )
            })
            .collect(),
        "joints.png" => (0..4)
            .map(|j| {
                let mut lines = vec![
                    series(measured, MEASURED, false, rows, |r| r.q_meas_rad[j]),
                    series("commanded", COMMANDED, true, rows, |r| r.q_cmd_rad[j]),
                ];
                if let Some(c) = data.extra(&format!("q{}_plan_rad", j + 1)) {
                    lines.push(series("planned (solver)", PLANNED, true, rows, |r| {
                        r.extra[c]
                    }));
                }
                shaded(
                    Panel::new(format!("Joint {}", j + 1), "angle (rad)", lines),
                    rows,
                )
            })
            .collect(),
        "solve_time.png" => vec![Panel::new(
            "Solve time",
            "time (µs)",
            vec![series("solve", ESTIMATE, false, rows, |r| {
                if r.solve_us > 0.0 {
                    r.solve_us
                } else {
                    f64::NAN
                }
            })],
        )],
        other => unreachable!("no figure named {other}"),
    }
}

/// Writes the figures of [`FIGURES`] that have something to show into `dir`; returns them.
pub fn write_all(
    dir: &Path,
    data: &FlightLogData,
    pose: &PoseTorque,
) -> anyhow::Result<Vec<&'static Figure>> {
    let (Some(first), Some(last)) = (data.rows.first(), data.rows.last()) else {
        return Ok(Vec::new());
    };
    let span = (first.t_s, last.t_s);
    let mut written = Vec::new();
    for figure in &FIGURES {
        let panels = panels_for(figure.file, data, pose);
        let has_data = panels.iter().any(|p| {
            p.lines
                .iter()
                .any(|l| l.points.iter().any(|q| q.1.is_finite()))
                || (p.lines.is_empty() && !p.bands.is_empty())
        });
        if !has_data {
            continue; // e.g. no solve times in a flight that never swung
        }
        draw_figure(&dir.join(figure.file), &panels, figure.grid, span)?;
        written.push(figure);
    }
    Ok(written)
}
