//! A first look at a dataset before it is analysed: its columns in CSV order, each one's
//! recorded samples, smallest, largest and mean value, and its first rows. An operator reads
//! this to see that the right file (or simulation) is about to be analysed.

use super::{Dataset, TimeBase};

/// One column's values in summary. A missing sample (NaN in the store) is not counted, so that
/// `count` against `n_samples` says how much of the column was recorded.
#[derive(Debug, Clone, PartialEq)]
pub struct ColumnSummary {
    /// The column's CSV name: `k` or `t`, `r1`…, `u1`…, `y1`…, `ym1`….
    pub column: String,
    /// Recorded (finite) samples.
    pub count: usize,
    /// Smallest recorded value; `None` when nothing was recorded.
    pub min: Option<f64>,
    /// Largest recorded value.
    pub max: Option<f64>,
    /// Mean of the recorded values.
    pub mean: Option<f64>,
}

impl ColumnSummary {
    fn of(column: String, values: &[f64]) -> Self {
        let (mut count, mut sum, mut min, mut max) = (0usize, 0.0, f64::INFINITY, f64::NEG_INFINITY);
        for &v in values.iter().filter(|v| v.is_finite()) {
            count += 1;
            sum += v;
            min = min.min(v);
            max = max.max(v);
        }
        let recorded = count > 0;
        Self {
            column,
            count,
            min: recorded.then_some(min),
            max: recorded.then_some(max),
            mean: recorded.then(|| sum / count as f64),
        }
    }
}

impl Dataset {
    /// Every column with its CSV name, in the order the CSV writer uses: time, setpoints,
    /// inputs, outputs, then the controller's predictions when there are any.
    pub fn named_columns(&self) -> Vec<(String, &[f64])> {
        let time = if self.time_base == TimeBase::Index { "k" } else { "t" };
        let mut columns = vec![(time.to_owned(), self.time.as_slice())];
        for (prefix, signals) in
            [("r", Some(&self.r)), ("u", Some(&self.u)), ("y", Some(&self.y)), ("ym", self.ym.as_ref())]
        {
            for (k, channel) in signals.into_iter().flat_map(|s| s.channels().iter().enumerate()) {
                columns.push((format!("{prefix}{}", k + 1), channel.as_slice()));
            }
        }
        columns
    }

    /// The summary of every column of [`Dataset::named_columns`].
    pub fn column_summaries(&self) -> Vec<ColumnSummary> {
        self.named_columns().into_iter().map(|(name, values)| ColumnSummary::of(name, values)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signal::Signals;

    fn dataset() -> Dataset {
        let signals = |c: Vec<Vec<f64>>| Signals::from_channels(c).expect("channels of one length");
        Dataset::new(
            None,
            signals(vec![vec![1.0, 1.0, 1.0, 1.0]]),
            signals(vec![vec![-2.0, 4.0, f64::NAN, 0.0]]),
            signals(vec![vec![f64::NAN, f64::NAN, f64::NAN, f64::NAN]]),
            None,
        )
        .expect("a consistent dataset")
    }

    #[test]
    fn the_columns_come_in_csv_order_with_their_csv_names() {
        let names: Vec<String> = dataset().named_columns().into_iter().map(|(name, _)| name).collect();
        assert_eq!(names, ["k", "r1", "u1", "y1"]);
    }

    #[test]
    fn a_summary_counts_only_recorded_samples_and_has_no_extremes_for_an_empty_column() {
        let summaries = dataset().column_summaries();
        let u = &summaries[2];
        assert_eq!((u.count, u.min, u.max), (3, Some(-2.0), Some(4.0)));
        assert!((u.mean.expect("three recorded samples") - 2.0 / 3.0).abs() < 1e-12);
        let y = &summaries[3];
        assert_eq!((y.count, y.min, y.max, y.mean), (0, None, None, None));
    }
}
