//! Which samples a fit or a statistic reads: sorted, disjoint runs of sample indices.
//!
//! Measured records lose samples (a historian's bad-quality marks, a dropped link), and a
//! recursion over the record (a noise model's filter, a regression on lags) is only defined
//! where every sample it reaches back to was recorded. Such a set is a few long runs, so the
//! kernels keep their contiguous, vectorised loops and take one per run.

use std::iter::{Cloned, Flatten};
use std::ops::Range;

/// A set of sample indices as sorted, disjoint, non-empty runs.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Samples {
    runs: Vec<Range<usize>>,
}

impl Samples {
    /// The samples of `range` (none if it is empty).
    pub fn range(range: Range<usize>) -> Self {
        Self { runs: if range.is_empty() { Vec::new() } else { vec![range] } }
    }

    /// The samples `k` with `excluded[k]` false, in runs between the excluded ones.
    pub fn clean(excluded: &[bool]) -> Self {
        let mut runs = Vec::new();
        let mut start = None;
        for (k, &out) in excluded.iter().chain(std::iter::once(&true)).enumerate() {
            match (start, out) {
                (None, false) => start = Some(k),
                (Some(s), true) => {
                    runs.push(s..k);
                    start = None;
                }
                _ => {}
            }
        }
        Self { runs }
    }

    /// The runs, `[start, end)`, in order.
    pub fn runs(&self) -> &[Range<usize>] {
        &self.runs
    }

    /// How many samples the set holds.
    pub fn len(&self) -> usize {
        self.runs.iter().map(ExactSizeIterator::len).sum()
    }

    /// Whether the set holds no sample.
    pub fn is_empty(&self) -> bool {
        self.runs.is_empty()
    }

    /// Whether the set is one run without holes.
    pub fn is_contiguous(&self) -> bool {
        self.runs.len() <= 1
    }

    /// One past the last sample (0 for an empty set): how far a response must be simulated.
    pub fn end(&self) -> usize {
        self.runs.last().map_or(0, |r| r.end)
    }

    /// Every run without its first `lead` samples: where a recursion that reaches `lead`
    /// samples back is defined, restarted after each gap.
    pub fn trimmed(&self, lead: usize) -> Self {
        Self { runs: self.runs.iter().map(|r| r.start + lead..r.end).filter(|r| !r.is_empty()).collect() }
    }

    /// As [`Self::trimmed`], the run at the record's first sample losing `lead` and every
    /// other run `after_gap`: a recursion that started at rest with the record is defined
    /// once it has its history, one that runs across a gap needs longer to forget it.
    pub fn restarted(&self, lead: usize, after_gap: usize) -> Self {
        let skip = |r: &Range<usize>| if r.start == 0 { lead } else { after_gap };
        Self { runs: self.runs.iter().map(|r| r.start + skip(r)..r.end).filter(|r| !r.is_empty()).collect() }
    }

    /// The samples that also lie in `range`.
    pub fn within(&self, range: Range<usize>) -> Self {
        let runs = self
            .runs
            .iter()
            .map(|r| r.start.max(range.start)..r.end.min(range.end))
            .filter(|r| !r.is_empty())
            .collect();
        Self { runs }
    }

    /// The samples that lie in none of `ranges` (sorted and disjoint, as the runs are).
    pub fn without(&self, ranges: &[Range<usize>]) -> Self {
        let mut runs = Vec::with_capacity(self.runs.len() + ranges.len());
        for run in &self.runs {
            let mut start = run.start;
            for cut in ranges.iter().filter(|c| c.start < run.end && c.end > run.start) {
                if cut.start > start {
                    runs.push(start..cut.start);
                }
                start = start.max(cut.end);
            }
            if start < run.end {
                runs.push(start..run.end);
            }
        }
        Self { runs }
    }

    /// The first `count` samples of the set (all of them if it holds fewer).
    pub fn leading(&self, count: usize) -> Self {
        let mut left = count;
        let mut runs = Vec::new();
        for r in &self.runs {
            if left == 0 {
                break;
            }
            let take = r.len().min(left);
            runs.push(r.start..r.start + take);
            left -= take;
        }
        Self { runs }
    }

    /// The runs of `0..n` outside the set.
    pub fn gaps(&self, n: usize) -> Vec<Range<usize>> {
        let mut gaps = Vec::new();
        let mut from = 0;
        for run in self.runs.iter().take_while(|r| r.start < n) {
            if run.start > from {
                gaps.push(from..run.start);
            }
            from = run.end;
        }
        if from < n {
            gaps.push(from..n);
        }
        gaps
    }

    /// Every sample, in order. The iterator knows how many are left, so a column collected
    /// from it is allocated once at its length (a long record's column grown by doubling
    /// touched twice its memory and copied it as often).
    pub fn iter(&self) -> SampleIndices<'_> {
        SampleIndices { runs: self.runs.iter().cloned().flatten(), remaining: self.len() }
    }

    /// `x[k]` for every sample `k` of the set, in order.
    pub fn gather(&self, x: &[f64]) -> Vec<f64> {
        let mut gathered = Vec::with_capacity(self.len());
        for run in &self.runs {
            gathered.extend_from_slice(&x[run.clone()]);
        }
        gathered
    }
}

/// The indices of a [`Samples`], in order ([`Samples::iter`]).
pub struct SampleIndices<'s> {
    runs: Flatten<Cloned<std::slice::Iter<'s, Range<usize>>>>,
    remaining: usize,
}

impl Iterator for SampleIndices<'_> {
    type Item = usize;

    fn next(&mut self) -> Option<usize> {
        let k = self.runs.next()?;
        self.remaining -= 1;
        Some(k)
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        (self.remaining, Some(self.remaining))
    }
}

impl ExactSizeIterator for SampleIndices<'_> {}

impl From<Range<usize>> for Samples {
    fn from(range: Range<usize>) -> Self {
        Self::range(range)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clean_samples_run_between_the_excluded_ones() {
        let excluded = [true, false, false, true, true, false, false, false, true, false];
        let clean = Samples::clean(&excluded);
        assert_eq!(clean.runs(), &[1..3, 5..8, 9..10]);
        assert_eq!((clean.len(), clean.end()), (6, 10));
        assert_eq!(clean.iter().collect::<Vec<_>>(), vec![1, 2, 5, 6, 7, 9]);
        assert_eq!(clean.gaps(10), vec![0..1, 3..5, 8..9]);
        assert_eq!(clean.gaps(12), vec![0..1, 3..5, 8..9, 10..12]);
        assert_eq!(Samples::clean(&[false; 4]), Samples::range(0..4));
        assert!(Samples::clean(&[true; 4]).is_empty());
    }

    #[test]
    fn trimming_restarts_a_recursion_after_each_gap() {
        let clean = Samples::clean(&[false, false, false, true, false, false, false, false, true, false]);
        assert_eq!(clean.trimmed(2).runs(), &[2..3, 6..8]);
        assert_eq!(clean.trimmed(0), clean);
        assert_eq!(clean.restarted(1, 3).runs(), &[1..3, 7..8]);
        assert_eq!(Samples::range(2..9).restarted(1, 3), Samples::range(5..9));
    }

    #[test]
    fn cut_ranges_leave_the_samples_on_either_side() {
        let set = Samples::clean(&(0..30).map(|k| (10..12).contains(&k)).collect::<Vec<_>>());
        let cut = set.without(&[3..5, 11..15, 25..40]);
        assert_eq!(cut.runs(), &[0..3, 5..10, 15..25]);
        assert_eq!(set.without(&[]), set);
    }

    #[test]
    fn a_window_and_a_leading_count_cut_across_runs() {
        let set = Samples::clean(&[false, false, false, true, false, false, false, false]);
        assert_eq!(set.within(2..6).runs(), &[2..3, 4..6]);
        assert_eq!(set.leading(4).runs(), &[0..3, 4..5]);
        assert_eq!(set.leading(100), set);
        assert_eq!(set.gather(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]), vec![0.0, 1.0, 2.0, 4.0, 5.0, 6.0, 7.0]);
        assert!(Samples::range(3..3).is_empty() && Samples::range(0..5).is_contiguous());
    }
}
