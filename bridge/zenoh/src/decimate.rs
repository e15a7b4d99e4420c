//! `--rate`: a service thinned on its period's grid, in the samples' own time.

use std::collections::BTreeMap;

/// Keeps at most one sample per period of the samples' own time, per source, on the
/// period's grid (30 Hz from a 100 Hz stream keeps 30 a second, not 25), and numbers the
/// kept ones anew per source.
#[derive(Clone, Debug)]
pub(crate) struct Decimator {
    pub(crate) period_ns: u64,
    /// Per source: when the next sample is due, and how many were kept.
    pub(crate) sources: BTreeMap<u64, (u64, u64)>,
}

impl Decimator {
    pub(crate) fn new(period_ns: u64) -> Self {
        Self {
            period_ns: period_ns.max(1),
            sources: BTreeMap::new(),
        }
    }

    /// The sequence number to send a sample of `source` at `time_ns` with, or `None` to
    /// skip it. A publisher that started again (`seq` 1, or time going back) starts anew.
    pub(crate) fn keep(&mut self, source: u64, seq: u64, time_ns: u64) -> Option<u64> {
        let p = self.period_ns;
        let (due, kept) = self.sources.entry(source).or_insert((time_ns, 0));
        if seq == 1 || time_ns.saturating_add(p) < *due {
            *due = time_ns;
        }
        if time_ns < *due {
            return None;
        }
        *due = due.saturating_add(p);
        if *due <= time_ns {
            // A silence longer than a period: the grid starts again here.
            *due = time_ns.saturating_add(p);
        }
        *kept += 1;
        Some(*kept)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rate_keeps_samples_on_its_grid_per_source_and_numbers_them_anew() {
        const MS: u64 = 1_000_000;
        // 30 Hz from 100 Hz: 30 of every 100, not 25 (a period from the last kept).
        let mut d = Decimator::new(1_000_000_000 / 30);
        let kept: Vec<u64> = (1..=100u64)
            .filter_map(|k| d.keep(7, k, k * 10 * MS))
            .collect();
        assert_eq!(kept, (1..=30).collect::<Vec<_>>());
        // Another source has its own grid and numbers.
        assert_eq!(d.keep(8, 1, 500 * MS), Some(1));
        assert_eq!(d.keep(8, 2, 510 * MS), None);
        // 10 Hz: exactly every tenth, the first one kept.
        let mut d = Decimator::new(100 * MS);
        let times: Vec<u64> = (1..=50u64)
            .filter(|k| d.keep(1, *k, k * 10 * MS).is_some())
            .collect();
        assert_eq!(times, [1, 11, 21, 31, 41]);
        // A silence: the grid starts again at the next sample.
        assert_eq!(d.keep(1, 51, 5_000 * MS), Some(6));
        assert_eq!(d.keep(1, 52, 5_050 * MS), None);
        assert_eq!(d.keep(1, 53, 5_100 * MS), Some(7));
        // A publisher that started again (time back to the start) is kept at once.
        assert_eq!(d.keep(1, 1, 10 * MS), Some(8));
        assert_eq!(d.keep(1, 2, 20 * MS), None);
    }
}
