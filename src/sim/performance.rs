//! Tracking performance of a closed-loop record, to compare controllers and models.

use crate::data::Dataset;

/// Tracking of one output over a record: sums over samples of the error `r − y` (multiply by
/// the sample time for time integrals).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutputTracking {
    /// Integral of squared error, `Σ (r − y)²`.
    pub ise: f64,
    /// Integral of absolute error, `Σ |r − y|`.
    pub iae: f64,
}

/// One [`OutputTracking`] per output, in output order.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackingPerformance {
    /// One entry per output.
    pub outputs: Vec<OutputTracking>,
}

/// ISE and IAE of every output of `data` over all its samples.
pub fn tracking_performance(data: &Dataset) -> TrackingPerformance {
    let outputs = data
        .r
        .channels()
        .iter()
        .zip(data.y.channels())
        .map(|(r, y)| {
            let (ise, iae) = r.iter().zip(y).fold((0.0, 0.0), |(ise, iae), (r, y)| {
                let e = r - y;
                (ise + e * e, iae + e.abs())
            });
            OutputTracking { ise, iae }
        })
        .collect();
    TrackingPerformance { outputs }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signal::Signals;

    #[test]
    fn ise_and_iae_sum_the_squared_and_absolute_errors_per_output() {
        let r = Signals::from_channels(vec![vec![1.0, 1.0, 1.0], vec![0.0, 0.0, 0.0]]).unwrap();
        let y = Signals::from_channels(vec![vec![0.0, 0.5, 1.0], vec![-2.0, 0.0, 1.0]]).unwrap();
        let u = Signals::zeros(1, 3);
        let data = Dataset::new(None, r, u, y, None).unwrap();
        let perf = tracking_performance(&data);
        assert_eq!(perf.outputs[0], OutputTracking { ise: 1.25, iae: 1.5 });
        assert_eq!(perf.outputs[1], OutputTracking { ise: 5.0, iae: 3.0 });
    }
}
