//! A time series reduced, as it streams in, to a bounded number of points that draw like the
//! whole series: its time is cut into buckets narrower than a pixel column, and each bucket
//! keeps its first, lowest, highest and last sample (and where it had gaps). Drawn as a line,
//! these trace every bucket's full vertical extent, so a spike of one sample or a failsafe's
//! jump stays visible however long the flight, where keeping every n-th sample would hide
//! it; and the y range of the figure is the series' own.
//!
//! The span is not known until the last sample, so buckets start narrow (a microsecond, the
//! flight log's time resolution) and two neighbours merge into one, doubling the width,
//! whenever the span outgrows [`MAX_BUCKETS`]. A long series ends with between half and all
//! of [`MAX_BUCKETS`] buckets, at least one per pixel column of the widest panel drawn; the
//! memory is that, whatever the series' length.

/// The most buckets a series keeps; at least half of them span a long series. More than twice
/// the widest plot area (`plot::draw_figure` panels are 700 px wide), so a bucket is at most
/// about half a pixel column.
pub const MAX_BUCKETS: usize = 2048;

/// The first bucket width, s: the flight log's time resolution (six decimals).
const FIRST_WIDTH_S: f64 = 1e-6;

/// `(t s, value)`.
type Point = (f64, f64);

/// What one bucket saw: the first, lowest, highest and last finite samples, and the first and
/// last times where the value was not finite (a gap in the line).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Bucket {
    first: Option<Point>,
    last: Option<Point>,
    min: Option<Point>,
    max: Option<Point>,
    gap: Option<(f64, f64)>,
}

impl Bucket {
    fn push(&mut self, p: Point) {
        if !p.1.is_finite() {
            self.gap = Some(self.gap.map_or((p.0, p.0), |(a, _)| (a, p.0)));
            return;
        }
        self.first.get_or_insert(p);
        self.last = Some(p);
        // Ties keep the earlier sample, as the later bucket of a merge does below.
        if self.min.is_none_or(|m| p.1 < m.1) {
            self.min = Some(p);
        }
        if self.max.is_none_or(|m| p.1 > m.1) {
            self.max = Some(p);
        }
    }

    /// `self` followed by `later`.
    fn merge(self, later: Bucket) -> Bucket {
        let pick = |a: Option<Point>, b: Option<Point>, better: fn(f64, f64) -> bool| match (a, b) {
            (Some(a), Some(b)) if better(b.1, a.1) => Some(b),
            (None, b) => b,
            (a, _) => a,
        };
        Bucket {
            first: self.first.or(later.first),
            last: later.last.or(self.last),
            min: pick(self.min, later.min, |b, a| b < a),
            max: pick(self.max, later.max, |b, a| b > a),
            gap: match (self.gap, later.gap) {
                (Some((a, _)), Some((_, b))) => Some((a, b)),
                (g, None) | (None, g) => g,
            },
        }
    }

    /// The bucket's points in time order; a gap is a NaN point at its time.
    fn points(&self, out: &mut Vec<Point>) {
        let mut p: Vec<Point> = [self.first, self.min, self.max, self.last]
            .into_iter()
            .flatten()
            .collect();
        if let Some((a, b)) = self.gap {
            p.push((a, f64::NAN));
            if b != a {
                p.push((b, f64::NAN));
            }
        }
        p.sort_by(|x, y| x.0.total_cmp(&y.0));
        p.dedup_by(|x, y| x.0 == y.0 && x.1.to_bits() == y.1.to_bits());
        out.extend(p);
    }
}

/// A series' envelope; see the module documentation.
#[derive(Debug, Clone, PartialEq)]
pub struct Envelope {
    /// The first sample's time: bucket `k` covers `[t0 + k w, t0 + (k + 1) w)`.
    t0_s: Option<f64>,
    width_s: f64,
    buckets: Vec<Bucket>,
}

impl Default for Envelope {
    fn default() -> Self {
        Self::new()
    }
}

impl Envelope {
    pub fn new() -> Self {
        Self {
            t0_s: None,
            width_s: FIRST_WIDTH_S,
            buckets: Vec::new(),
        }
    }

    /// Adds the sample `v` at `t_s` (finite); a value that is not finite is a gap. A time
    /// before the first sample's (a log whose clock stepped back) counts in the first bucket;
    /// a sample without a finite time is left out.
    pub fn push(&mut self, t_s: f64, v: f64) {
        if !t_s.is_finite() {
            return;
        }
        let t0 = *self.t0_s.get_or_insert(t_s);
        let index = |w: f64| ((t_s - t0) / w).max(0.0);
        while index(self.width_s) >= MAX_BUCKETS as f64 {
            self.halve();
        }
        let k = index(self.width_s) as usize;
        if self.buckets.len() <= k {
            self.buckets.resize(k + 1, Bucket::default());
        }
        self.buckets[k].push((t_s, v));
    }

    /// Doubles the bucket width: each pair of neighbours becomes one.
    fn halve(&mut self) {
        self.width_s *= 2.0;
        self.buckets = self
            .buckets
            .chunks(2)
            .map(|pair| pair.iter().fold(Bucket::default(), |a, b| a.merge(*b)))
            .collect();
    }

    /// The points to draw, in time order (a NaN value breaks the line there).
    pub fn points(&self) -> Vec<Point> {
        let mut out = Vec::with_capacity(4 * self.buckets.len());
        for b in &self.buckets {
            b.points(&mut out);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 2-hour series at 100 Hz: a slow sine with one sample of 50 in the middle and a gap.
    fn long(spike_at: usize) -> (Envelope, Vec<Point>) {
        let mut env = Envelope::new();
        let mut all = Vec::new();
        for k in 0..720_000 {
            let t = k as f64 / 100.0;
            let v = match k {
                _ if k == spike_at => 50.0,
                300_000..300_500 => f64::NAN,
                _ => (0.01 * t).sin(),
            };
            env.push(t, v);
            all.push((t, v));
        }
        (env, all)
    }

    #[test]
    fn a_spike_of_one_sample_in_a_long_series_is_kept() {
        let (env, all) = long(412_345);
        let points = env.points();
        assert!(
            env.buckets.len() > MAX_BUCKETS / 2 && env.buckets.len() <= MAX_BUCKETS,
            "{} buckets",
            env.buckets.len()
        );
        assert!(points.len() <= 6 * MAX_BUCKETS, "{} points", points.len());
        assert!(points.contains(&(4123.45, 50.0)), "the spike is drawn");
        // Plain decimation to as many points misses it.
        let step = all.len() / points.len() + 1;
        assert!(!all.iter().step_by(step).any(|p| p.1 == 50.0));
        // The same extremes as the whole series, and a gap where it had one.
        let finite = |p: &&Point| p.1.is_finite();
        let lo = |ps: &[Point]| {
            ps.iter()
                .filter(finite)
                .map(|p| p.1)
                .fold(f64::MAX, f64::min)
        };
        assert_eq!(lo(&points), lo(&all));
        assert!(
            points
                .iter()
                .any(|p| p.1.is_nan() && (3000.0..3005.0).contains(&p.0))
        );
        assert!(points.windows(2).all(|w| w[0].0 <= w[1].0), "in time order");
    }

    #[test]
    fn a_short_series_is_kept_whole() {
        let mut env = Envelope::new();
        let pts = [(0.0, 1.0), (0.5, 3.0), (1.0, f64::NAN), (1.5, 2.0)];
        for (t, v) in pts {
            env.push(t, v);
        }
        let got = env.points();
        assert_eq!(got.len(), 4);
        assert_eq!(got[..2], pts[..2]);
        assert!(got[2].1.is_nan() && got[2].0 == 1.0);
        assert_eq!(got[3], pts[3]);
    }
}
