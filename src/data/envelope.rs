//! A record thinned for a chart at the screen's resolution. A chart shows no more than a
//! couple of points per pixel column, yet a 10^6-sample record sent whole is over 100 MB of
//! JSON that a browser parses and draws for seconds. Each group of consecutive samples is
//! sent as its smallest and largest value, in the order they occur, so that every spike a
//! chart could show stays in it; a zoomed window is thinned again, down to every sample.

use std::ops::Range;

/// The samples of a window, thinned.
#[derive(Debug, Clone, PartialEq)]
pub struct Envelope {
    /// The samples covered, `start..end` of the record.
    pub samples: Range<usize>,
    /// Samples per group: 1 when every sample is kept.
    pub group: usize,
    /// Per point, the time of the sample it stands for: per group, its first and its last.
    pub time: Vec<f64>,
    /// Per column, one value per point; `None` where a group has no recorded value.
    pub columns: Vec<Vec<Option<f64>>>,
}

/// The samples whose time lies in `from..=to` (either end open when `None`), with one sample
/// beyond each edge where there is one, so that a chart's lines run to the edges of its
/// window. `time` increases.
pub fn window(time: &[f64], from: Option<f64>, to: Option<f64>) -> Range<usize> {
    let start = from.map_or(0, |from| time.partition_point(|&t| t < from).saturating_sub(1));
    let end = to.map_or(time.len(), |to| (time.partition_point(|&t| t <= to) + 1).min(time.len()));
    start..end.max(start)
}

/// `columns` (each as long as `time`) over `samples`, in no more than `points` points per
/// column: every sample when that many fit, otherwise `points / 2` groups of consecutive
/// samples as their extremes. A missing sample is NaN; it is passed over in a group, and kept
/// as `None` when every sample is kept.
pub fn envelope(time: &[f64], columns: &[&[f64]], samples: Range<usize>, points: usize) -> Envelope {
    let recorded = |v: f64| v.is_finite().then_some(v);
    let n = samples.len();
    let groups = (points / 2).max(1);
    if n <= points {
        return Envelope {
            time: time[samples.clone()].to_vec(),
            columns: columns.iter().map(|c| c[samples.clone()].iter().map(|&v| recorded(v)).collect()).collect(),
            samples,
            group: 1,
        };
    }
    let bounds = |g: usize| samples.start + g * n / groups;
    let mut thinned = Envelope {
        samples: samples.clone(),
        group: n.div_ceil(groups),
        time: Vec::with_capacity(2 * groups),
        columns: vec![Vec::with_capacity(2 * groups); columns.len()],
    };
    for g in 0..groups {
        let (first, last) = (bounds(g), bounds(g + 1) - 1);
        thinned.time.extend([time[first], time[last]]);
        for (column, out) in columns.iter().zip(&mut thinned.columns) {
            let extremes = extremes(&column[first..=last]);
            out.extend(extremes.map_or([None, None], |pair| pair.map(Some)));
        }
    }
    thinned
}

/// The smallest and largest recorded value of `values`, the earlier one first.
fn extremes(values: &[f64]) -> Option<[f64; 2]> {
    let mut found: Option<((usize, f64), (usize, f64))> = None;
    for (k, &v) in values.iter().enumerate().filter(|(_, v)| v.is_finite()) {
        let (low, high) = found.get_or_insert(((k, v), (k, v)));
        if v < low.1 {
            *low = (k, v);
        }
        if v > high.1 {
            *high = (k, v);
        }
    }
    found.map(|(low, high)| if low.0 <= high.0 { [low.1, high.1] } else { [high.1, low.1] })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(n: usize) -> (Vec<f64>, Vec<f64>) {
        let time: Vec<f64> = (0..n).map(|k| k as f64 * 0.5).collect();
        let values = (0..n).map(|k| (k as f64 / 300.0).sin()).collect();
        (time, values)
    }

    #[test]
    fn a_long_record_keeps_its_ends_and_every_extreme() {
        let (time, mut values) = record(100_000);
        values[31_337] = 50.0;
        values[77_777] = -40.0;
        let thinned = envelope(&time, &[&values], 0..time.len(), 1000);
        assert_eq!(thinned.time.len(), 1000);
        assert_eq!(thinned.group, 200);
        assert_eq!((thinned.time[0], *thinned.time.last().unwrap()), (0.0, time[99_999]));
        let column: Vec<f64> = thinned.columns[0].iter().map(|v| v.unwrap()).collect();
        assert_eq!(column.iter().copied().fold(f64::MIN, f64::max), 50.0);
        assert_eq!(column.iter().copied().fold(f64::MAX, f64::min), -40.0);
        // Each group's pair are its own extremes, the earlier first.
        let group = &values[31_200..31_400];
        let at = thinned.time.iter().position(|&t| t == time[31_200]).unwrap();
        let (lo, hi) = group.iter().fold((f64::MAX, f64::MIN), |(lo, hi), &v| (lo.min(v), hi.max(v)));
        let position = |x: f64| group.iter().position(|&v| v == x).unwrap();
        let expected = if position(lo) < position(hi) { [lo, hi] } else { [hi, lo] };
        assert_eq!([column[at], column[at + 1]], expected);
        assert_eq!(expected[0], 50.0, "the spike comes before the group's low");
    }

    #[test]
    fn a_short_window_is_every_sample_with_its_gaps() {
        let (time, mut values) = record(2000);
        values[1010] = f64::NAN;
        let samples = window(&time, Some(500.0), Some(520.0));
        assert_eq!(samples, 999..1042, "one sample beyond each edge");
        let thinned = envelope(&time, &[&values], samples.clone(), 1000);
        assert_eq!(thinned.group, 1);
        assert_eq!(thinned.time, time[samples.clone()]);
        assert_eq!(thinned.columns[0][1010 - 999], None);
        assert_eq!(thinned.columns[0][0], Some(values[999]));
    }

    #[test]
    fn a_group_without_a_recorded_value_is_a_gap() {
        let (time, mut values) = record(10_000);
        values[2000..2400].fill(f64::NAN);
        values[5000] = f64::NAN;
        let thinned = envelope(&time, &[&values], 0..time.len(), 100);
        let gaps = thinned.columns[0].iter().filter(|v| v.is_none()).count();
        assert_eq!(gaps, 2 * 2, "the two groups inside the gap, and no other");
    }

    #[test]
    fn windows_are_clipped_to_the_record() {
        let (time, _) = record(100);
        assert_eq!(window(&time, None, None), 0..100);
        assert_eq!(window(&time, Some(-10.0), Some(1e9)), 0..100);
        assert_eq!(window(&time, Some(1e9), None), 99..100);
        assert_eq!(window(&time, Some(30.0), Some(10.0)), 59..59);
    }
}
