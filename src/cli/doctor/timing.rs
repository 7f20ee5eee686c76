//! Rate and regularity of a stream from its arrival and sender timestamps.

use super::observations::Arrival;

/// An interval further than this fraction from the median counts as irregular.
const IRREGULAR_FRACTION: f64 = 0.5;

/// A stream's timing within the measurement window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamTiming {
    /// Messages per second over the whole window.
    pub rate_hz: f64,
    /// Median time between samples, s (sender clock when it has one).
    pub median_interval_s: f64,
    /// Fraction of intervals more than 50% away from the median.
    pub irregular_fraction: f64,
    /// Longest time between two arrivals, or from the last arrival to the window's end, s.
    pub longest_gap_s: f64,
}

/// The timing of `arrivals` (their `at_s` counted from the window's start) during a window of
/// `window_s`; `None` with fewer than three samples (no interval statistics to speak of).
pub fn stream_timing(arrivals: &[Arrival], window_s: f64) -> Option<StreamTiming> {
    if arrivals.len() < 3 || window_s <= 0.0 {
        return None;
    }
    let sample_times: Vec<f64> = match arrivals
        .iter()
        .map(|a| a.sender_time_s)
        .collect::<Option<Vec<_>>>()
    {
        // The sender's clock is what the observer discretises with; a sender clock that goes
        // backwards (a reboot mid-window) is useless, so fall back to arrival times.
        Some(t) if t.windows(2).all(|w| w[1] > w[0]) => t,
        _ => arrivals.iter().map(|a| a.at_s).collect(),
    };
    let mut intervals: Vec<f64> = sample_times.windows(2).map(|w| w[1] - w[0]).collect();
    intervals.sort_by(f64::total_cmp);
    let median = intervals[intervals.len() / 2];
    let irregular = intervals
        .iter()
        .filter(|&&dt| (dt - median).abs() > IRREGULAR_FRACTION * median)
        .count();
    let arrival_gaps = arrivals.windows(2).map(|w| w[1].at_s - w[0].at_s);
    let tail = window_s - arrivals[arrivals.len() - 1].at_s;
    let longest_gap_s = arrival_gaps.fold(tail, f64::max);
    Some(StreamTiming {
        rate_hz: arrivals.len() as f64 / window_s,
        median_interval_s: median,
        irregular_fraction: irregular as f64 / intervals.len() as f64,
        longest_gap_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn regular(n: usize, dt: f64) -> Vec<Arrival> {
        (0..n)
            .map(|i| Arrival {
                at_s: i as f64 * dt,
                sender_time_s: Some(10.0 + i as f64 * dt),
            })
            .collect()
    }

    #[test]
    fn a_regular_stream_has_its_rate_and_no_irregular_intervals() {
        let a = regular(200, 0.01);
        let t = stream_timing(&a, 2.0).unwrap();
        assert!((t.rate_hz - 100.0).abs() < 1e-9);
        assert!((t.median_interval_s - 0.01).abs() < 1e-12);
        assert_eq!(t.irregular_fraction, 0.0);
        assert!((t.longest_gap_s - 0.01).abs() < 1e-9);
    }

    #[test]
    fn sender_clock_is_preferred_to_bunched_arrivals() {
        // A serial link delivers in bursts of two, the autopilot sampled evenly.
        let a: Vec<Arrival> = (0..100)
            .map(|i| Arrival {
                at_s: (i / 2) as f64 * 0.02,
                sender_time_s: Some(i as f64 * 0.01),
            })
            .collect();
        let t = stream_timing(&a, 1.0).unwrap();
        assert_eq!(t.irregular_fraction, 0.0);
        assert!((t.longest_gap_s - 0.02).abs() < 1e-9);
    }

    #[test]
    fn alternating_intervals_count_as_irregular() {
        let mut t_s = 0.0;
        let a: Vec<Arrival> = (0..101)
            .map(|i| {
                let arrival = Arrival {
                    at_s: t_s,
                    sender_time_s: None,
                };
                t_s += if i % 2 == 0 { 0.002 } else { 0.018 };
                arrival
            })
            .collect();
        let t = stream_timing(&a, 1.0).unwrap();
        assert!(t.irregular_fraction > 0.4, "{t:?}");
    }

    #[test]
    fn a_stream_that_stops_shows_the_gap_to_the_window_end() {
        let a = regular(50, 0.01);
        let t = stream_timing(&a, 2.0).unwrap();
        assert!((t.longest_gap_s - (2.0 - 0.49)).abs() < 1e-9);
        assert!((t.rate_hz - 25.0).abs() < 1e-9);
    }

    #[test]
    fn a_sender_clock_going_backwards_falls_back_to_arrivals() {
        let mut a = regular(10, 0.01);
        a[5].sender_time_s = Some(0.0);
        let t = stream_timing(&a, 0.1).unwrap();
        assert!((t.median_interval_s - 0.01).abs() < 1e-12);
    }

    #[test]
    fn too_few_samples_give_no_statistics() {
        assert_eq!(stream_timing(&regular(2, 0.01), 1.0), None);
    }
}
