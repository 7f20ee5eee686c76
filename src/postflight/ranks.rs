//! Exact order statistics (the median, nearest-rank percentiles) of a stream of values in
//! memory bounded independently of its length, for the summary of a flight log too long to
//! hold (a percentile of all values cannot be found exactly in one pass without keeping
//! them).
//!
//! The first pass counts the values per narrow bin of their order (a bin is the top bits of
//! a value's [`f64::total_cmp`] key, a 1/4096 of its power of two), and keeps each bin's first
//! [`DISTINCT_KEPT`] distinct values with their counts. A rank whose bin kept all of its
//! values is answered from the first pass alone; otherwise [`Query`] names the bins to look
//! at again, and a second pass over the same values collects just those bins' distinct
//! values. Either way the answer is the value a sort of all of them gives. The bins are
//! capped at [`MAX_BINS`] (widened, two into one, past that), so the first pass's memory is
//! bounded; the second's is the distinct values of the few wanted bins.

use std::collections::BTreeMap;

/// The most bins kept; past this, every bin doubles its width.
const MAX_BINS: usize = 1 << 14;

/// The distinct values a bin keeps before only counting them.
const DISTINCT_KEPT: usize = 32;

/// A bin is the key's top bits: the sign, the 11 exponent bits and 12 of the mantissa.
const FIRST_SHIFT: u32 = 40;

/// `v`'s position in [`f64::total_cmp`]'s order, as an unsigned integer.
fn key(v: f64) -> u64 {
    let b = v.to_bits();
    if b >> 63 == 1 { !b } else { b | 1 << 63 }
}

fn value(key: u64) -> f64 {
    f64::from_bits(if key >> 63 == 1 {
        key & !(1 << 63)
    } else {
        !key
    })
}

/// The 1-based rank of the nearest-rank `p` (0..=1) percentile of `n` (≥ 1) values.
pub fn nearest_rank(n: usize, p: f64) -> usize {
    ((p * n as f64).ceil() as usize).clamp(1, n)
}

#[derive(Debug, Clone, Default)]
struct Bin {
    count: u64,
    /// `(key, count)` of each distinct value, in key order; `None` once more than
    /// [`DISTINCT_KEPT`] were seen.
    distinct: Option<Vec<(u64, u64)>>,
}

impl Bin {
    fn add(&mut self, key: u64, count: u64) {
        self.count += count;
        let Some(d) = &mut self.distinct else { return };
        match d.binary_search_by_key(&key, |e| e.0) {
            Ok(i) => d[i].1 += count,
            Err(_) if d.len() >= DISTINCT_KEPT => self.distinct = None,
            Err(i) => d.insert(i, (key, count)),
        }
    }

    fn merge(&mut self, other: Bin) {
        match other.distinct {
            Some(d) => d.into_iter().for_each(|(k, n)| self.add(k, n)),
            None => {
                self.count += other.count;
                self.distinct = None;
            }
        }
    }
}

/// The first pass over a stream of values.
#[derive(Debug, Clone)]
pub struct OrderStats {
    bins: BTreeMap<u64, Bin>,
    shift: u32,
    len: usize,
}

impl Default for OrderStats {
    fn default() -> Self {
        Self {
            bins: BTreeMap::new(),
            shift: FIRST_SHIFT,
            len: 0,
        }
    }
}

impl OrderStats {
    pub fn push(&mut self, v: f64) {
        let k = key(v);
        self.bins
            .entry(k >> self.shift)
            .or_insert_with(|| Bin {
                count: 0,
                distinct: Some(Vec::new()),
            })
            .add(k, 1);
        self.len += 1;
        if self.bins.len() > MAX_BINS {
            self.shift += 1;
            let old = std::mem::take(&mut self.bins);
            for (b, bin) in old {
                match self.bins.entry(b >> 1) {
                    std::collections::btree_map::Entry::Vacant(e) => {
                        e.insert(bin);
                    }
                    std::collections::btree_map::Entry::Occupied(mut e) => e.get_mut().merge(bin),
                }
            }
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The values of the 1-based `ranks` (each within `1..=len`), as far as this pass knows
    /// them.
    pub fn query(&self, ranks: &[usize]) -> Query {
        let mut wanted = Vec::new();
        for &rank in ranks {
            let mut before = 0u64;
            let rank = rank as u64;
            let found = self.bins.iter().find(|(_, bin)| {
                before += bin.count;
                before >= rank
            });
            let Some((&b, bin)) = found else {
                wanted.push(Wanted::Known(f64::NAN));
                continue;
            };
            let within = rank - (before - bin.count);
            wanted.push(match &bin.distinct {
                Some(d) => Wanted::Known(value(at_rank(d.iter().copied(), within))),
                None => Wanted::Bin {
                    bin: b,
                    within,
                    distinct: BTreeMap::new(),
                },
            });
        }
        Query {
            shift: self.shift,
            wanted,
        }
    }
}

/// The key of 1-based rank `within` among `(key, count)` in key order.
fn at_rank(distinct: impl Iterator<Item = (u64, u64)>, within: u64) -> u64 {
    let mut before = 0;
    let mut last = 0;
    for (k, n) in distinct {
        before += n;
        last = k;
        if before >= within {
            break;
        }
    }
    last
}

#[derive(Debug, Clone)]
enum Wanted {
    Known(f64),
    /// The rank is the `within`-th value of bin `bin`, whose distinct values the second pass
    /// counts.
    Bin {
        bin: u64,
        within: u64,
        distinct: BTreeMap<u64, u64>,
    },
}

/// Ranks asked of an [`OrderStats`]: known, or waiting for a second pass.
#[derive(Debug, Clone)]
pub struct Query {
    shift: u32,
    wanted: Vec<Wanted>,
}

impl Query {
    /// Whether [`Query::values`] needs the values again, through [`Query::push`].
    pub fn needs_second_pass(&self) -> bool {
        self.wanted.iter().any(|w| matches!(w, Wanted::Bin { .. }))
    }

    /// A value of the second pass: the same values as the first, in any order.
    pub fn push(&mut self, v: f64) {
        let k = key(v);
        for w in &mut self.wanted {
            if let Wanted::Bin { bin, distinct, .. } = w
                && k >> self.shift == *bin
            {
                *distinct.entry(k).or_insert(0) += 1;
            }
        }
    }

    /// The values of the ranks asked, in their order.
    pub fn values(&self) -> Vec<f64> {
        self.wanted
            .iter()
            .map(|w| match w {
                Wanted::Known(v) => *v,
                Wanted::Bin {
                    within, distinct, ..
                } if !distinct.is_empty() => {
                    value(at_rank(distinct.iter().map(|(k, n)| (*k, *n)), *within))
                }
                Wanted::Bin { .. } => f64::NAN,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every rank of `values` by two passes, against a sort of them all.
    fn check(values: &[f64]) -> bool {
        let mut stats = OrderStats::default();
        values.iter().for_each(|v| stats.push(*v));
        let ranks: Vec<usize> = (1..=values.len()).collect();
        let mut q = stats.query(&ranks);
        let second = q.needs_second_pass();
        if second {
            values.iter().for_each(|v| q.push(*v));
        }
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        let got = q.values();
        for (r, (g, s)) in got.iter().zip(&sorted).enumerate() {
            assert_eq!(g.to_bits(), s.to_bits(), "rank {}", r + 1);
        }
        second
    }

    #[test]
    fn ranks_are_those_of_a_sort() {
        // Few distinct values: one pass is enough.
        let few: Vec<f64> = (0..5000).map(|k| f64::from(3 + k % 7)).collect();
        assert!(!check(&few));
        // Jittered times and their differences, signed and zero: a second pass.
        let mut x = 12345u64;
        let mut jitter = || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        let t: Vec<f64> = (0..20_000)
            .map(|k| ((k as f64 * 0.01 + 1e-4 * jitter()) * 1e6).round() / 1e6)
            .collect();
        let dts: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        check(&dts);
        let spread: Vec<f64> = (0..20_000)
            .map(|_| (jitter() - 0.3) * 1e3 * jitter().powi(8))
            .chain([0.0, -0.0, 0.0])
            .collect();
        check(&spread);
        // Many distinct values in each bin: a second pass.
        let dense: Vec<f64> = (0..20_000).map(|_| 50.0 + jitter()).collect();
        assert!(check(&dense));
    }

    #[test]
    fn the_bins_stay_bounded() {
        let mut stats = OrderStats::default();
        for k in 0..200_000 {
            stats.push(1.0001f64.powi(k));
        }
        assert!(stats.bins.len() <= MAX_BINS, "{}", stats.bins.len());
        let n = stats.len();
        let mut q = stats.query(&[1, n / 2 + 1, n]);
        for k in 0..200_000 {
            q.push(1.0001f64.powi(k));
        }
        assert_eq!(
            q.values(),
            [1.0, 1.0001f64.powi(100_000), 1.0001f64.powi(199_999)]
        );
    }

    #[test]
    fn nearest_rank_is_the_ceiling() {
        assert_eq!(nearest_rank(100, 0.99), 99);
        assert_eq!(nearest_rank(50, 0.9), 45);
        assert_eq!(nearest_rank(1, 0.5), 1);
        assert_eq!(nearest_rank(3, 0.0), 1);
    }
}
