//! Motion profiles of XM430 position control, as pure functions of time: velocity-based
//! (trapezoid, triangle, rectangle) and time-based, re-planned from the present state when a
//! new goal arrives. Positions are raw pulses (f64), velocities pulses/s, time seconds.

/// The shape, as Moving Status bits 4-5 report it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProfileKind {
    Step = 0,
    Rectangular = 1,
    Triangular = 2,
    Trapezoidal = 3,
}

/// How a goal is reached.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ProfileSpec {
    /// Velocity-based: cruise at `v_max`, accelerate at `a_max` (`None`: at once).
    /// `v_max` ≤ 0 is a step.
    Velocity { v_max: f64, a_max: Option<f64> },
    /// Time-based: arrive after `total_s`, accelerating for `accel_s` (clamped to half).
    Time { total_s: f64, accel_s: f64 },
    /// Velocity mode: reach `v_goal` at `a_max` (`None`: at once) and keep it.
    Spin { v_goal: f64, a_max: Option<f64> },
}

/// A phase of constant acceleration.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment {
    t_start: f64,
    p_start: f64,
    v_start: f64,
    accel: f64,
    duration: f64,
}

/// Position, velocity and acceleration at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics {
    pub position: f64,
    pub velocity: f64,
    pub acceleration: f64,
}

/// A planned motion: segments from a start state, then rest at the end position (or the
/// last segment goes on forever, for velocity mode).
#[derive(Debug, Clone, PartialEq)]
pub struct Motion {
    start: Kinematics,
    t0: f64,
    segments: Vec<Segment>,
    end_position: f64,
    pub kind: ProfileKind,
}

impl Motion {
    /// Standing still at `position` from `t`.
    pub fn hold(t: f64, position: f64) -> Motion {
        let start = Kinematics {
            position,
            velocity: 0.0,
            acceleration: 0.0,
        };
        Motion {
            start,
            t0: t,
            segments: Vec::new(),
            end_position: position,
            kind: ProfileKind::Step,
        }
    }

    /// Plans from the state (`p0`, `v0`) at `t0` to `target` (ignored for `Spin`).
    pub fn plan(t0: f64, p0: f64, v0: f64, target: f64, spec: ProfileSpec) -> Motion {
        let mut b = Builder {
            t: t0,
            p: p0,
            v: v0,
            segments: Vec::new(),
        };
        let kind = match spec {
            ProfileSpec::Velocity { v_max, .. } if v_max <= 0.0 => {
                b.p = target;
                b.v = 0.0;
                ProfileKind::Step
            }
            ProfileSpec::Velocity { v_max, a_max: None } => {
                let d = target - b.p;
                if d != 0.0 {
                    b.push_velocity(v_max * d.signum(), d.abs() / v_max);
                }
                ProfileKind::Rectangular
            }
            ProfileSpec::Velocity {
                v_max,
                a_max: Some(a),
            } => b.velocity_based(target, v_max, a),
            ProfileSpec::Time { total_s, .. } if total_s <= 0.0 => {
                b.p = target;
                b.v = 0.0;
                ProfileKind::Step
            }
            ProfileSpec::Time { total_s, accel_s } => {
                b.time_based(target, total_s, accel_s.clamp(0.0, total_s / 2.0))
            }
            ProfileSpec::Spin { v_goal, a_max } => {
                match a_max {
                    Some(a) if a > 0.0 && v_goal != b.v => {
                        let dv = v_goal - b.v;
                        b.push_accel(a * dv.signum(), dv.abs() / a);
                    }
                    _ => {}
                }
                b.push_velocity(v_goal, f64::INFINITY);
                ProfileKind::Rectangular
            }
        };
        let end_position = match spec {
            ProfileSpec::Spin { .. } => f64::NAN,
            _ => target,
        };
        let start = Kinematics {
            position: p0,
            velocity: v0,
            acceleration: 0.0,
        };
        // A step starts at the target.
        let start = if kind == ProfileKind::Step {
            Kinematics {
                position: target,
                velocity: 0.0,
                ..start
            }
        } else {
            start
        };
        Motion {
            start,
            t0,
            segments: b.segments,
            end_position,
            kind,
        }
    }

    /// The state at `t` (before the start: the start state; after the end: at rest).
    pub fn at(&self, t: f64) -> Kinematics {
        if t < self.t0 {
            return self.start;
        }
        let Some(seg) = self
            .segments
            .iter()
            .rev()
            .find(|s| t >= s.t_start)
            .or(self.segments.first())
        else {
            return Kinematics {
                position: self.start.position,
                velocity: 0.0,
                acceleration: 0.0,
            };
        };
        let dt = t - seg.t_start;
        if dt >= seg.duration {
            // Past the last segment: at rest at the end position.
            return Kinematics {
                position: self.end_position,
                velocity: 0.0,
                acceleration: 0.0,
            };
        }
        Kinematics {
            position: seg.p_start + seg.v_start * dt + 0.5 * seg.accel * dt * dt,
            velocity: seg.v_start + seg.accel * dt,
            acceleration: seg.accel,
        }
    }

    /// When the motion is over (infinite for velocity mode).
    pub fn end_time(&self) -> f64 {
        self.segments
            .last()
            .map_or(self.t0, |s| s.t_start + s.duration)
    }

    /// True while the profile still runs at `t`.
    pub fn is_running(&self, t: f64) -> bool {
        t < self.end_time()
    }

    /// The goal this motion ends at (NaN for velocity mode).
    pub fn end_position(&self) -> f64 {
        self.end_position
    }
}

/// The motions a servo has been on, each from the instant its goal arrived. The state at a
/// time is the one of the motion that had started by then: a caller on a clock behind the
/// bus's (the SITL's plant, stepping to an instant its pty server has already passed) sees
/// the servo as it was then, not a goal that had not yet arrived. A simulation on one clock
/// only ever asks about the present, where this is the latest motion.
#[derive(Debug, Clone, PartialEq)]
pub struct Timeline {
    /// Oldest first; the last is the present motion.
    motions: std::collections::VecDeque<Motion>,
}

impl Timeline {
    /// How far back a motion is kept after the next one replaced it, s: far more than a
    /// clock lags behind the bus (a tick, or a stall of a loaded machine).
    const HISTORY_S: f64 = 1.0;
    /// At most this many motions are kept, however short-lived.
    const MAX_MOTIONS: usize = 256;

    pub fn new(motion: Motion) -> Timeline {
        Timeline {
            motions: std::collections::VecDeque::from([motion]),
        }
    }

    /// The motion a goal (or a hold) starts at its own `t0`.
    pub fn push(&mut self, motion: Motion) {
        let newest = motion.t0;
        // A motion replaced at or before the new one's start can no longer be asked for.
        while self.motions.back().is_some_and(|m| m.t0 >= newest) {
            self.motions.pop_back();
        }
        self.motions.push_back(motion);
        while self.motions.len() > Self::MAX_MOTIONS
            || self
                .motions
                .get(1)
                .is_some_and(|next| next.t0 < newest - Self::HISTORY_S)
        {
            self.motions.pop_front();
        }
    }

    /// The present motion (the latest goal's).
    pub fn latest(&self) -> &Motion {
        self.motions
            .back()
            .expect("a timeline holds at least one motion")
    }

    /// The motion the servo was on at `t`.
    pub fn motion_at(&self, t: f64) -> &Motion {
        self.motions
            .iter()
            .rev()
            .find(|m| m.t0 <= t)
            .unwrap_or_else(|| self.motions.front().expect("at least one motion"))
    }

    /// The state at `t`.
    pub fn at(&self, t: f64) -> Kinematics {
        self.motion_at(t).at(t)
    }
}

struct Builder {
    t: f64,
    p: f64,
    v: f64,
    segments: Vec<Segment>,
}

impl Builder {
    fn push_accel(&mut self, accel: f64, duration: f64) {
        if duration.is_nan() || duration <= 0.0 || duration.is_infinite() {
            return;
        }
        self.segments.push(Segment {
            t_start: self.t,
            p_start: self.p,
            v_start: self.v,
            accel,
            duration,
        });
        self.t += duration;
        self.p += self.v * duration + 0.5 * accel * duration * duration;
        self.v += accel * duration;
    }

    fn push_velocity(&mut self, v: f64, duration: f64) {
        self.v = v;
        if duration.is_infinite() {
            self.segments.push(Segment {
                t_start: self.t,
                p_start: self.p,
                v_start: v,
                accel: 0.0,
                duration,
            });
            self.t = f64::INFINITY;
        } else {
            self.push_accel(0.0, duration);
        }
    }

    /// Brake if moving away or unable to stop in time, then accelerate, cruise, decelerate.
    fn velocity_based(&mut self, target: f64, v_max: f64, a: f64) -> ProfileKind {
        let d = target - self.p;
        let overshoots = self.v * d.signum() > 0.0 && self.v * self.v / (2.0 * a) > d.abs();
        if self.v * d < 0.0 || overshoots || (d == 0.0 && self.v != 0.0) {
            self.push_accel(-a * self.v.signum(), self.v.abs() / a);
            self.v = 0.0;
        }
        let d = target - self.p;
        if d == 0.0 {
            return ProfileKind::Step;
        }
        let dir = d.signum();
        let mut s = d.abs();
        let mut u = (self.v * dir).max(0.0);
        if u > v_max {
            let t = (u - v_max) / a;
            self.push_accel(-a * dir, t);
            s -= (u + v_max) / 2.0 * t;
            u = v_max;
        }
        let d_acc = (v_max * v_max - u * u) / (2.0 * a);
        let d_dec = v_max * v_max / (2.0 * a);
        if d_acc + d_dec <= s {
            self.push_accel(a * dir, (v_max - u) / a);
            self.push_accel(0.0, (s - d_acc - d_dec) / v_max);
            self.push_accel(-a * dir, v_max / a);
            ProfileKind::Trapezoidal
        } else {
            let peak = ((2.0 * a * s + u * u) / 2.0).sqrt();
            self.push_accel(a * dir, (peak - u) / a);
            self.push_accel(-a * dir, peak / a);
            ProfileKind::Triangular
        }
    }

    /// Accelerate from the present velocity to a peak for `t1`, cruise, decelerate for
    /// `t1`, arriving at `total`: the peak solves d = v0·t1/2 + peak·(total − t1).
    fn time_based(&mut self, target: f64, total: f64, t1: f64) -> ProfileKind {
        let d = target - self.p;
        if t1 <= 0.0 {
            self.push_velocity(d / total, total);
            return ProfileKind::Rectangular;
        }
        let peak = (d - self.v * t1 / 2.0) / (total - t1);
        self.push_accel((peak - self.v) / t1, t1);
        self.push_accel(0.0, total - 2.0 * t1);
        self.push_accel(-peak / t1, t1);
        if total > 2.0 * t1 {
            ProfileKind::Trapezoidal
        } else {
            ProfileKind::Triangular
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Finite differences of position and velocity agree with the reported velocity and
    /// acceleration, and the motion ends at the target at rest.
    fn check_consistent(m: &Motion, target: f64) {
        let end = m.end_time();
        let h = 1e-6;
        let mut t = m.t0 + 1e-4;
        while t < end - 1e-4 {
            let (a, b) = (m.at(t - h), m.at(t + h));
            let k = m.at(t);
            assert!(
                ((b.position - a.position) / (2.0 * h) - k.velocity).abs()
                    < 1e-3 * (1.0 + k.velocity.abs()),
                "v at {t}"
            );
            // Skip the instants where the acceleration jumps.
            if (a.acceleration - b.acceleration).abs() < 1e-9 {
                assert!(
                    ((b.velocity - a.velocity) / (2.0 * h) - k.acceleration).abs()
                        < 1e-3 * (1.0 + k.acceleration.abs())
                );
            }
            t += 1e-3;
        }
        let fin = m.at(end + 1e-9);
        assert_eq!(fin.position, target);
        assert_eq!(fin.velocity, 0.0);
        // Continuity into the rest state.
        let before = m.at(end - 1e-7);
        assert!(
            (before.position - target).abs() < 1e-3,
            "{} vs {target}",
            before.position
        );
    }

    #[test]
    fn trapezoid_from_rest_reaches_peak_and_lasts_as_computed() {
        let m = Motion::plan(
            1.0,
            0.0,
            0.0,
            1000.0,
            ProfileSpec::Velocity {
                v_max: 500.0,
                a_max: Some(1000.0),
            },
        );
        assert_eq!(m.kind, ProfileKind::Trapezoidal);
        // 0.5 s up, 1.5 s cruise (1000 − 2·125 = 750 pulses at 500), 0.5 s down.
        assert!((m.end_time() - 3.5).abs() < 1e-12);
        assert_eq!(m.at(2.0).velocity, 500.0);
        check_consistent(&m, 1000.0);
    }

    #[test]
    fn short_moves_are_triangles() {
        let m = Motion::plan(
            0.0,
            100.0,
            0.0,
            50.0,
            ProfileSpec::Velocity {
                v_max: 500.0,
                a_max: Some(1000.0),
            },
        );
        assert_eq!(m.kind, ProfileKind::Triangular);
        let peak = (1000.0f64 * 50.0).sqrt();
        assert!((m.at(peak / 1000.0).velocity + peak).abs() < 1e-9);
        check_consistent(&m, 50.0);
    }

    #[test]
    fn replanning_from_motion_brakes_overshoots_and_returns() {
        let spec = ProfileSpec::Velocity {
            v_max: 500.0,
            a_max: Some(1000.0),
        };
        // Moving fast towards a target too close to stop: brake past it, come back.
        let m = Motion::plan(0.0, 0.0, 500.0, 10.0, spec);
        assert!(m.at(0.5).position > 10.0);
        check_consistent(&m, 10.0);
        // Moving away from the target.
        check_consistent(&Motion::plan(0.0, 0.0, -300.0, 400.0, spec), 400.0);
        // Faster than the new cruise speed.
        check_consistent(
            &Motion::plan(
                0.0,
                0.0,
                400.0,
                4000.0,
                ProfileSpec::Velocity {
                    v_max: 100.0,
                    a_max: Some(1000.0),
                },
            ),
            4000.0,
        );
        // Velocity is continuous at the re-plan.
        let first = Motion::plan(0.0, 0.0, 0.0, 1000.0, spec);
        let k = first.at(0.3);
        let second = Motion::plan(0.3, k.position, k.velocity, -200.0, spec);
        assert!((second.at(0.3 + 1e-9).velocity - k.velocity).abs() < 1e-3);
    }

    #[test]
    fn rectangular_and_step() {
        let m = Motion::plan(
            0.0,
            0.0,
            0.0,
            -300.0,
            ProfileSpec::Velocity {
                v_max: 600.0,
                a_max: None,
            },
        );
        assert_eq!(m.kind, ProfileKind::Rectangular);
        assert_eq!(m.at(0.25).velocity, -600.0);
        assert!((m.end_time() - 0.5).abs() < 1e-12);
        let s = Motion::plan(
            0.0,
            0.0,
            0.0,
            77.0,
            ProfileSpec::Velocity {
                v_max: 0.0,
                a_max: None,
            },
        );
        assert_eq!(s.at(0.0).position, 77.0);
    }

    #[test]
    fn time_based_arrives_on_time_from_any_start() {
        for (v0, accel) in [
            (0.0, 0.01),
            (0.0, 0.5),
            (300.0, 0.1),
            (-300.0, 0.1),
            (0.0, 0.0),
        ] {
            let m = Motion::plan(
                2.0,
                0.0,
                v0,
                200.0,
                ProfileSpec::Time {
                    total_s: 0.4,
                    accel_s: accel,
                },
            );
            assert!((m.end_time() - 2.4).abs() < 1e-12, "v0 {v0} accel {accel}");
            check_consistent(&m, 200.0);
        }
        let tri = Motion::plan(
            0.0,
            0.0,
            0.0,
            200.0,
            ProfileSpec::Time {
                total_s: 0.4,
                accel_s: 0.3,
            },
        );
        assert_eq!(tri.kind, ProfileKind::Triangular);
    }

    #[test]
    fn velocity_mode_spins_up_and_keeps_going() {
        let m = Motion::plan(
            0.0,
            0.0,
            0.0,
            f64::NAN,
            ProfileSpec::Spin {
                v_goal: 100.0,
                a_max: Some(1000.0),
            },
        );
        assert!(m.is_running(1e9));
        assert_eq!(m.at(10.0).velocity, 100.0);
        assert!((m.at(10.0).position - (100.0 * 10.0 - 5.0)).abs() < 1e-9);
    }

    /// Asked about an instant before the latest goal arrived, a timeline answers from the
    /// motion the servo was on then; across the goal's arrival the state is continuous.
    #[test]
    fn a_timeline_answers_for_the_instant_asked() {
        let spec = ProfileSpec::Velocity {
            v_max: 300.0,
            a_max: Some(3000.0),
        };
        let first = Motion::plan(0.0, 0.0, 0.0, 200.0, spec);
        let mut timeline = Timeline::new(first.clone());
        let t_w = 0.25;
        let k = first.at(t_w);
        let second = Motion::plan(t_w, k.position, k.velocity, -100.0, spec);
        timeline.push(second.clone());
        for t in [0.0, 0.1, t_w - 1e-3, t_w - 1e-9] {
            assert_eq!(timeline.at(t), first.at(t), "{t}");
        }
        for t in [t_w, t_w + 1e-3, 1.0] {
            assert_eq!(timeline.at(t), second.at(t), "{t}");
        }
        let (before, after) = (timeline.at(t_w - 1e-7), timeline.at(t_w + 1e-7));
        assert!((before.position - after.position).abs() < 1e-3);
        assert!((before.velocity - after.velocity).abs() < 1.0);
        assert_eq!(timeline.latest(), &second);
        // A motion long replaced is forgotten; the oldest kept answers for anything earlier.
        let mut t = t_w;
        for _ in 0..10 {
            t += 0.5;
            let k = timeline.at(t);
            timeline.push(Motion::plan(t, k.position, k.velocity, 0.0, spec));
        }
        assert!(timeline.motions.len() <= 4, "{}", timeline.motions.len());
        // A goal at or before the latest start replaces what came after it.
        timeline.push(Motion::hold(t, 5.0));
        assert_eq!(timeline.at(t + 1.0).position, 5.0);
        assert_eq!(timeline.motions.back().unwrap().t0, t);
    }
}
