//! The configured home pose against the joint limits and the propeller-plane constraint: the
//! daemon drives the arm there at start and in failsafe, so it must be a pose it may command.

use crate::cli::doctor::findings::{Finding, Topic};
use crate::cli::doctor::observations::HomePose;

pub fn check(home: &HomePose) -> Vec<Finding> {
    let fix = "choose servos.home_pose_rad inside arm.q_min_rad..arm.q_max_rad with every link \
        below the propeller plane (`aadc model --q ...` prints each link's centre of mass)";
    let mut wrong = Vec::new();
    for j in 0..4 {
        let (q, lo, hi) = (home.q_rad[j], home.q_min_rad[j], home.q_max_rad[j]);
        if !q.is_finite() {
            wrong.push(format!("joint {} is not a number", j + 1));
        } else if q < lo || q > hi {
            wrong.push(format!(
                "joint {} at {q:.3} rad is outside {lo:.3}..{hi:.3}",
                j + 1
            ));
        }
    }
    for (i, &z) in home.link_com_z_m.iter().enumerate() {
        if !(z.is_finite() && z >= home.d_s_m) {
            wrong.push(format!(
                "link {}'s centre of mass is at z = {z:.3} m, above the plane z = {:.3} m (d_s)",
                i + 1,
                home.d_s_m
            ));
        }
    }
    if wrong.is_empty() {
        vec![Finding::ok(
            Topic::HomePose,
            format!(
                "{:?} rad is inside the limits and below the propeller plane",
                home.q_rad
            ),
        )]
    } else {
        vec![Finding::problem(Topic::HomePose, wrong.join("; "), fix)]
    }
}

#[cfg(test)]
mod tests {
    use super::super::fixtures;
    use super::*;
    use crate::cli::doctor::findings::Severity;

    #[test]
    fn the_fixture_home_is_fine_and_each_violation_is_named() {
        let good = fixtures::healthy().home;
        assert_eq!(check(&good)[0].severity, Severity::Ok);

        let mut beyond = good.clone();
        beyond.q_rad[2] = 1.6;
        let f = check(&beyond);
        assert_eq!(f[0].severity, Severity::Problem);
        assert!(f[0].what.contains("joint 3"), "{}", f[0].what);

        let mut above = good.clone();
        above.link_com_z_m[3] = -0.01;
        let f = check(&above);
        assert!(f[0].what.contains("link 4"), "{}", f[0].what);

        let mut nan = good;
        nan.q_rad[0] = f64::NAN;
        assert_eq!(check(&nan)[0].severity, Severity::Problem);
    }
}
