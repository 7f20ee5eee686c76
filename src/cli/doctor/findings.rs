//! What the doctor concludes, and how it says it.

use std::fmt::Write as _;

/// How a finding bears on being ready to fly.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Severity {
    Ok,
    /// Could not be judged now (e.g. hover thrust on the ground); not a reason to refuse.
    NotChecked,
    /// Worth knowing before a flight (a setting that changes what the swing achieves), not a
    /// reason to refuse.
    Note,
    Problem,
}

/// What a finding is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    Link,
    Stream(&'static str),
    Timing(&'static str),
    TorqueSource,
    /// The output mapping and thrust curve against the autopilot's parameters.
    MotorOutputs,
    Bus,
    Adapter,
    Servo(u8),
    HomePose,
    /// What the autopilot's tuning means for the swing.
    Tuning,
    /// Whether the swing can tell the ground from the air.
    LandedState,
}

/// One conclusion in plain words, with what to do about it.
#[derive(Debug, Clone, PartialEq)]
pub struct Finding {
    pub topic: Topic,
    pub severity: Severity,
    pub what: String,
    /// Empty when there is nothing to do.
    pub fix: String,
}

impl Finding {
    pub fn ok(topic: Topic, what: impl Into<String>) -> Self {
        Self {
            topic,
            severity: Severity::Ok,
            what: what.into(),
            fix: String::new(),
        }
    }

    pub fn not_checked(topic: Topic, what: impl Into<String>) -> Self {
        Self {
            topic,
            severity: Severity::NotChecked,
            what: what.into(),
            fix: String::new(),
        }
    }

    pub fn note(topic: Topic, what: impl Into<String>, fix: impl Into<String>) -> Self {
        Self {
            topic,
            severity: Severity::Note,
            what: what.into(),
            fix: fix.into(),
        }
    }

    pub fn problem(topic: Topic, what: impl Into<String>, fix: impl Into<String>) -> Self {
        Self {
            topic,
            severity: Severity::Problem,
            what: what.into(),
            fix: fix.into(),
        }
    }
}

/// Ready to fly: nothing is a problem.
pub fn ready(findings: &[Finding]) -> bool {
    findings.iter().all(|f| f.severity != Severity::Problem)
}

fn topic_label(topic: &Topic) -> String {
    match topic {
        Topic::Link => "autopilot link".into(),
        Topic::Stream(name) => format!("stream {name}"),
        Topic::Timing(name) => format!("timing {name}"),
        Topic::TorqueSource => "torque source".into(),
        Topic::MotorOutputs => "motor outputs".into(),
        Topic::Bus => "servo bus".into(),
        Topic::Adapter => "USB adapter".into(),
        Topic::Servo(id) => format!("servo {id}"),
        Topic::HomePose => "home pose".into(),
        Topic::Tuning => "autopilot tuning".into(),
        Topic::LandedState => "landed state".into(),
    }
}

/// The report a person reads: one line per finding, problems with their fix, and a verdict.
pub fn render(findings: &[Finding]) -> String {
    let mut out = String::new();
    for f in findings {
        let tag = match f.severity {
            Severity::Ok => "ok     ",
            Severity::NotChecked => "skipped",
            Severity::Note => "note   ",
            Severity::Problem => "PROBLEM",
        };
        let _ = writeln!(out, "{tag} {}: {}", topic_label(&f.topic), f.what);
        if !f.fix.is_empty() {
            let _ = writeln!(out, "        fix: {}", f.fix);
        }
    }
    let problems = findings
        .iter()
        .filter(|f| f.severity == Severity::Problem)
        .count();
    if problems == 0 {
        out.push_str("READY: nothing found that stops a flight.\n");
    } else {
        let _ = writeln!(out, "NOT READY: {problems} problem(s) to fix first.");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_problem_makes_the_vehicle_not_ready_and_the_fix_is_printed() {
        let findings = vec![
            Finding::ok(Topic::Link, "heartbeat"),
            Finding::not_checked(Topic::TorqueSource, "on the ground"),
            Finding::note(Topic::Tuning, "soft", "stiffen it"),
            Finding::problem(Topic::Servo(12), "silent", "power it"),
        ];
        assert!(!ready(&findings));
        let text = render(&findings);
        assert!(
            text.contains("PROBLEM servo 12: silent\n        fix: power it"),
            "{text}"
        );
        assert!(
            text.ends_with("NOT READY: 1 problem(s) to fix first.\n"),
            "{text}"
        );
        assert!(text.contains("note    autopilot tuning: soft\n        fix: stiffen it"));
        assert!(ready(&findings[..3]));
        assert!(render(&findings[..3]).ends_with("READY: nothing found that stops a flight.\n"));
    }
}
