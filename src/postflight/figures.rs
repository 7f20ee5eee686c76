//! The flight log's figures: an overview (the state timeline, roll and pitch, the torque
//! estimate), attitude, rates, torques (estimate, target, and what the commanded and measured
//! poses make), joints (commanded against measured, and a replay's planned goals) and solve
//! times, each over the whole log. Where the swing was not running (idle, failsafe, fault) the
//! torque and joint panels are shaded in the state's colour. Each line is drawn from its
//! min/max [`Envelope`], so a long flight's figures take bounded memory and time and still
//! show every spike.

use std::path::Path;

use super::PoseTorque;
use super::summary::Stats;
use crate::core::SupervisorState;
use crate::flightlog::read::LogRow;
use crate::plot::{Band, Envelope, Line, Panel, RGBColor, draw_figure};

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
const PROPELLERS: RGBColor = RGBColor(230, 150, 0);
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
        caption: "Torques: the estimated lumped torque, the target, what the commanded and measured poses make, and the propellers' (swing off shaded)",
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

/// What a row gives the figures that takes work, computed once a row.
struct Derived {
    euler_deg: [f64; 3],
    cmd_pose_nm: [f64; 3],
    meas_pose_nm: [f64; 3],
}

/// A plotted value of a row.
type Pick = Box<dyn Fn(&LogRow, &Derived) -> f64>;

/// A line being gathered: what it plots of each row, and the envelope of that so far.
struct Gathered {
    line: Line,
    pick: Pick,
    envelope: Envelope,
}

fn series(
    label: impl Into<String>,
    color: RGBColor,
    dashed: bool,
    pick: impl Fn(&LogRow, &Derived) -> f64 + 'static,
) -> Gathered {
    Gathered {
        line: Line::new(label, color, dashed),
        pick: Box::new(pick),
        envelope: Envelope::new(),
    }
}

/// Which spells a panel shades.
#[derive(Clone, Copy, PartialEq)]
enum Shade {
    None,
    /// The swing's off spells ([`SWING_OFF`]).
    SwingOff,
    /// Every spell, with a legend of the states present: the state timeline.
    Timeline,
}

struct Planned {
    title: String,
    unit: &'static str,
    lines: Vec<Gathered>,
    shade: Shade,
}

fn panel(title: impl Into<String>, unit: &'static str, lines: Vec<Gathered>) -> Planned {
    Planned {
        title: title.into(),
        unit,
        lines,
        shade: Shade::None,
    }
}

/// One panel of an axis value's roll and pitch components.
fn roll_and_pitch(
    title: &str,
    unit: &'static str,
    f: impl Fn(&LogRow, &Derived, usize) -> f64 + Copy + 'static,
) -> Planned {
    let lines = [("roll", ESTIMATE), ("pitch", COMMANDED)]
        .into_iter()
        .enumerate()
        .map(|(a, (name, color))| series(name, color, false, move |r, d| f(r, d, a)))
        .collect();
    panel(title, unit, lines)
}

/// One panel per axis (`titles`), each with one series (`labels`).
fn per_axis(
    titles: [&str; 3],
    labels: [String; 3],
    unit: &'static str,
    f: impl Fn(&LogRow, &Derived, usize) -> f64 + Copy + 'static,
) -> Vec<Planned> {
    titles
        .into_iter()
        .zip(labels)
        .enumerate()
        .map(|(a, (title, label))| {
            panel(
                title,
                unit,
                vec![series(label, ESTIMATE, false, move |r, d| f(r, d, a))],
            )
        })
        .collect()
}

const SWING_OFF: [SupervisorState; 3] = [
    SupervisorState::Idle,
    SupervisorState::Failsafe,
    SupervisorState::Fault,
];

fn shaded(mut p: Planned) -> Planned {
    p.shade = Shade::SwingOff;
    p
}

/// The panels of figure `file`, for a log with `extra_columns`.
fn panels_for(file: &str, extra_columns: &[String]) -> Vec<Planned> {
    let extra = |name: &str| extra_columns.iter().position(|c| c == name);
    // A replay's trace has no measured joints: its "measured" pose is what the replay assumed.
    let measured = if extra("solver_iterations").is_some() {
        "assumed"
    } else {
        "measured"
    };
    match file {
        "overview.png" => vec![
            Planned {
                shade: Shade::Timeline,
                ..panel("Daemon state", "", vec![])
            },
            roll_and_pitch("Roll and pitch", "angle (deg)", |_, d, a| d.euler_deg[a]),
            roll_and_pitch("Estimated lumped torque", "torque (N·m)", |r, _, a| {
                r.tau_lum_nm[a]
            }),
        ],
        "attitude.png" => per_axis(
            AXES,
            AXES.map(str::to_lowercase),
            "angle (deg)",
            |_, d, a| d.euler_deg[a],
        ),
        "rates.png" => {
            let names = ["p (roll rate)", "q (pitch rate)", "r (yaw rate)"];
            per_axis(names, names.map(String::from), "rate (deg/s)", |r, _, a| {
                r.rates_rad_s[a].to_degrees()
            })
        }
        "torques.png" => (0..2)
            .map(|a| {
                let mut lines = vec![
                    series("estimated lumped", ESTIMATE, false, move |r, _| {
                        r.tau_lum_nm[a]
                    }),
                    series("target", TARGET, true, move |r, _| r.tau_target_nm[a]),
                    series("commanded pose", COMMANDED, true, move |_, d| {
                        d.cmd_pose_nm[a]
                    }),
                    series(format!("{measured} pose"), MEASURED, false, move |_, d| {
                        d.meas_pose_nm[a]
                    }),
                ];
                lines.push(series("propellers", PROPELLERS, false, move |r, _| {
                    r.tau_prop_nm[a]
                }));
                let recorded = ["rec_tau_lum_x_nm", "rec_tau_lum_y_nm"][a];
                if let Some(c) = extra(recorded) {
                    lines.push(series(
                        "recorded daemon's estimate",
                        PLANNED,
                        true,
                        move |r, _| r.extra[c],
                    ));
                }
                shaded(panel(format!("{} torque", AXES[a]), "torque (N·m)", lines))
            })
            .collect(),
        "joints.png" => (0..4)
            .map(|j| {
                let mut lines = vec![
                    series(measured, MEASURED, false, move |r, _| r.q_meas_rad[j]),
                    series("commanded", COMMANDED, true, move |r, _| r.q_cmd_rad[j]),
                ];
                if let Some(c) = extra(&format!("q{}_plan_rad", j + 1)) {
                    lines.push(series("planned (solver)", PLANNED, true, move |r, _| {
                        r.extra[c]
                    }));
                }
                shaded(panel(format!("Joint {}", j + 1), "angle (rad)", lines))
            })
            .collect(),
        "solve_time.png" => vec![panel(
            "Solve time",
            "time (µs)",
            vec![series("solve", ESTIMATE, false, |r, _| {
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

/// The figures' series, gathered a cycle at a time ([`Series::push`]) as [`Envelope`]s: the
/// memory of a few thousand points a line, however long the log.
pub struct Series<'a> {
    pose: &'a PoseTorque,
    /// The panels of each of [`FIGURES`].
    figures: Vec<Vec<Planned>>,
}

impl<'a> Series<'a> {
    /// The series of a log with `extra_columns` (a replay's planned goals, say), the poses'
    /// torques computed with `pose`.
    pub fn new(extra_columns: &[String], pose: &'a PoseTorque) -> Self {
        Self {
            pose,
            figures: FIGURES
                .iter()
                .map(|f| panels_for(f.file, extra_columns))
                .collect(),
        }
    }

    /// Adds one cycle (rows in log order).
    pub fn push(&mut self, r: &LogRow) {
        let d = Derived {
            euler_deg: r.euler_rad().map(f64::to_degrees),
            cmd_pose_nm: self.pose.torque_nm(&r.q_cmd_rad, &r.attitude),
            meas_pose_nm: self.pose.torque_nm(&r.q_meas_rad, &r.attitude),
        };
        for g in self.figures.iter_mut().flatten().flat_map(|p| &mut p.lines) {
            g.envelope.push(r.t_s, (g.pick)(r, &d));
        }
    }

    /// Writes the figures of [`FIGURES`] that have something to show into `dir`, their spans
    /// shaded from `stats`' spells; returns them.
    pub fn write(self, dir: &Path, stats: &Stats) -> anyhow::Result<Vec<&'static Figure>> {
        let Some(span) = stats.span_s() else {
            return Ok(Vec::new());
        };
        let spells = stats.spells();
        let bands = |which: &[SupervisorState]| -> Vec<Band> {
            spells
                .iter()
                .filter(|s| which.contains(&s.state))
                .map(|s| Band {
                    from_s: s.from_s,
                    to_s: s.to_s,
                    color: state_color(s.state),
                })
                .collect()
        };
        let mut written = Vec::new();
        for (figure, planned) in FIGURES.iter().zip(self.figures) {
            let panels: Vec<Panel> = planned
                .into_iter()
                .map(|p| {
                    let lines = p
                        .lines
                        .into_iter()
                        .map(|g| Line {
                            points: g.envelope.points(),
                            ..g.line
                        })
                        .collect();
                    let mut panel = Panel::new(p.title, p.unit, lines);
                    match p.shade {
                        Shade::None => {}
                        Shade::SwingOff => panel.bands = bands(&SWING_OFF),
                        Shade::Timeline => {
                            panel.bands = bands(&SupervisorState::ALL);
                            panel.band_legend = SupervisorState::ALL
                                .into_iter()
                                .filter(|s| spells.iter().any(|p| p.state == *s))
                                .map(|s| (s.name().to_string(), state_color(s)))
                                .collect();
                        }
                    }
                    panel
                })
                .collect();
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    /// A row of a long log: level, still, one joint at `q1`.
    fn row(t_s: f64, q1: f64) -> LogRow {
        LogRow {
            q_cmd_rad: [q1, -1.0, 1.0, 0.0],
            q_meas_rad: [q1, -1.0, 1.0, 0.0],
            solve_us: 40.0,
            solver_status: "solved".into(),
            ..LogRow::quiet(t_s, SupervisorState::Active)
        }
    }

    #[test]
    fn a_spike_of_one_sample_in_a_long_log_is_in_the_plotted_series() {
        let config = Config::default();
        let pose = PoseTorque::new(&config);
        let mut series = Series::new(&[], &pose);
        // Half an hour at 100 Hz; joint 1 jumps to 0.9 rad for one cycle at t = 1456.78 s.
        for k in 0..180_000u32 {
            let t = f64::from(k) / 100.0;
            series.push(&row(
                t,
                if k == 145_678 {
                    0.9
                } else {
                    0.01 * (t / 60.0).sin()
                },
            ));
        }
        let joints = FIGURES.iter().position(|f| f.file == "joints.png").unwrap();
        let measured = &series.figures[joints][0].lines[0];
        assert_eq!(measured.line.label, "measured");
        let points = measured.envelope.points();
        assert!(points.len() < 10_000, "{} points", points.len());
        assert!(points.contains(&(1456.78, 0.9)), "the spike is drawn");
        // So is the torque the spike's pose makes.
        let torques = FIGURES
            .iter()
            .position(|f| f.file == "torques.png")
            .unwrap();
        let spike_nm = pose.torque_nm(&[0.9, -1.0, 1.0, 0.0], &[1.0, 0.0, 0.0, 0.0]);
        let pitch = series.figures[torques][1].lines[3].envelope.points();
        assert!(pitch.contains(&(1456.78, spike_nm[1])));
    }
}
