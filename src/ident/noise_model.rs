//! Noise models of one output's residual in closed loop, for a prediction-error fit of the
//! output's submodels.
//!
//! Why: real records carry coloured noise and unmeasured load disturbances, and the controller
//! moves `u` against them, so `u` is correlated with the output's disturbance. An output-error
//! fit then takes part of the disturbance for plant dynamics (the closed-loop bias), and its
//! F tests, which assume white errors, flag right submodels. The direct prediction-error method
//! is consistent in closed loop once the noise model is flexible enough (Ljung 1999, ch. 13;
//! Forssell & Ljung 1999): the one-step prediction error is then the innovation, which no past
//! input can depend on.
//!
//! The model of output `i`'s residual `w_i` is a high-order autoregression, optionally on
//! first differences (`D = 1 − q⁻¹`, for random-walk and step loads, which no
//! stationary model whitens) with a moving-average term `c`:
//!
//! `D w_i(k) = Σ_{l=1..p} a_l D w_i(k − l) + (1 + c q⁻¹) ε_i(k)`,
//!
//! and, when [`NoiseModelSettings::cross_outputs`] asks for it, the same lags of every other
//! output's residual.
//!
//! The moving average matters for the commonest load of all, a few steps under white
//! measurement noise: differenced white noise has a unit root in its moving average
//! (`c = −1`), which no finite autoregression on differences can whiten, while an
//! autoregression on levels cannot follow the steps. With `c` near −1 the model is the
//! filter that tracks a level and forgets the noise. `c` is chosen on a grid; for each value
//! every residual is prefiltered by `D / (1 + c q⁻¹)` and the rest is linear least squares.
//!
//! The other outputs' lags would carry what they saw of a load first (a feed disturbance
//! reaches one output minutes before the other). They are off by default: those residuals
//! hold the other row's estimate, whose misfit is a function of the inputs, and on Wood-Berry
//! data with random-walk loads the multivariable model flagged 6 of 10 clean records where
//! the model of each output's own residual flagged none. The order `p` and the
//! differencing are chosen by BIC from one Gram matrix of the largest model, with the
//! regressors interleaved by lag so that every order is a leading block of one Cholesky factor.
//! The Gram is summed from lagged cross-products ([`LaggedGram`]), one pass over the rows per
//! source rather than one per pair of regressors.

use nalgebra::{DMatrix, DVector};

use crate::ident::gram::LaggedGram;
use crate::signal::Samples;

/// Knobs of the noise-model search.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseModelSettings {
    /// Largest autoregressive order tried.
    pub max_order: usize,
    /// The model is estimated on at most this many leading rows: its few coefficients are
    /// precise long before a long record ends, and the cost stays bounded.
    pub max_rows: usize,
    /// Whether the other outputs' residuals are regressors too (see the module doc for why
    /// not by default).
    pub cross_outputs: bool,
}

impl Default for NoiseModelSettings {
    fn default() -> Self {
        Self { max_order: 10, max_rows: 50_000, cross_outputs: false }
    }
}

/// A fitted noise model of output `output`'s residual.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseModel {
    /// 0-based output whose residual the model predicts.
    pub output: usize,
    /// Whether the residuals are differenced before the autoregression.
    pub differenced: bool,
    /// Moving-average coefficient `c` of the differenced model (0 without differencing).
    pub moving_average: f64,
    /// Autoregressive order `p`.
    pub order: usize,
    /// `coefficients[o][l − 1]` is `a_{o,l}`: how output `o`'s residual at lag `l` predicts this
    /// output's.
    pub coefficients: Vec<Vec<f64>>,
    /// Variance of the innovations `ε_i` on the rows the model was estimated on.
    pub innovation_variance: f64,
}

impl NoiseModel {
    /// No model at all: the residual is taken as white (the output-error fit).
    pub fn white(output: usize, n_outputs: usize) -> Self {
        Self {
            output,
            differenced: false,
            moving_average: 0.0,
            order: 0,
            coefficients: vec![Vec::new(); n_outputs],
            innovation_variance: f64::NAN,
        }
    }

    /// Whether the model changes anything.
    pub fn is_white(&self) -> bool {
        !self.differenced && self.order == 0
    }

    /// Samples of history the innovation at a sample needs: rows before this are not whitened.
    pub fn memory(&self) -> usize {
        self.order + usize::from(self.differenced)
    }

    /// Samples after a gap before the innovations stop remembering it: the
    /// [`Self::memory`], and with a moving average the samples `c^k` takes to fall below
    /// `GAP_ECHO`. Values filled into a gap are a guess, and the controller acted on the
    /// output it saw there, so a guess's error that lingers in the innovations correlates
    /// with the inputs that follow, as a load does.
    pub fn settling(&self) -> usize {
        let c = self.moving_average.abs();
        let echo = if c > 0.0 && c < 1.0 { (GAP_ECHO.ln() / c.ln()).ceil() as usize } else { 0 };
        self.memory() + echo
    }

    /// The samples of `recorded` whose innovation this model defines: past the filter's memory
    /// at the record's start, and [`Self::settling`] samples into every run after a gap.
    pub fn innovation_rows(&self, recorded: &Samples) -> Samples {
        recorded.restarted(self.memory(), self.settling())
    }

    /// `D x / (1 + c q⁻¹)`, what the autoregression runs on, with `x` zero before its first
    /// sample.
    pub fn prefilter(&self, x: &[f64]) -> Vec<f64> {
        prefilter(x, self.differenced, self.moving_average)
    }

    /// The whole whitening filter of the output's own residual,
    /// `(1 − Σ_l a_{i,l} q^−l) D / (1 + c q⁻¹)`, applied to `x`.
    pub fn filter(&self, x: &[f64]) -> Vec<f64> {
        let mut z = self.prefilter(x);
        let own = lagged_sum(&z, &self.coefficients[self.output]);
        z.iter_mut().zip(own).for_each(|(z, p)| *z -= p);
        z
    }

    /// The residual this model makes of `innovations` on its own output, from rest: the
    /// inverse of [`Self::filter`], `(1 + c q⁻¹) / ((1 − Σ_l a_{i,l} q^−l) D) ε`. It shows how
    /// a burst of innovations moves the output's level and how long the move takes to settle.
    pub fn colour(&self, innovations: &[f64]) -> Vec<f64> {
        let own = &self.coefficients[self.output];
        let mut v = innovations.to_vec();
        for k in 0..v.len() {
            v[k] += own.iter().enumerate().filter(|(l, _)| *l < k).map(|(l, a)| a * v[k - l - 1]).sum::<f64>();
        }
        let c = self.moving_average;
        let mut w: Vec<f64> = (0..v.len()).map(|k| v[k] + if k > 0 { c * v[k - 1] } else { 0.0 }).collect();
        if self.differenced {
            for k in 1..w.len() {
                w[k] += w[k - 1];
            }
        }
        w
    }

    /// What the other outputs' residuals predict of this output's prefiltered residual,
    /// `Σ_{o≠i} Σ_l a_{o,l} z_o(k − l)`, over every sample of `residuals`.
    pub fn cross_prediction(&self, residuals: &[Vec<f64>]) -> Vec<f64> {
        let n = residuals.first().map_or(0, Vec::len);
        let mut prediction = vec![0.0; n];
        for (o, w) in residuals.iter().enumerate() {
            if o == self.output || self.coefficients[o].iter().all(|a| *a == 0.0) {
                continue;
            }
            let part = lagged_sum(&self.prefilter(w), &self.coefficients[o]);
            prediction.iter_mut().zip(part).for_each(|(p, x)| *p += x);
        }
        prediction
    }

    /// The innovations of `residuals[output]` under this model, given every output's residual.
    pub fn innovations(&self, residuals: &[Vec<f64>]) -> Vec<f64> {
        let mut e = self.filter(&residuals[self.output]);
        for (e, c) in e.iter_mut().zip(self.cross_prediction(residuals)) {
            *e -= c;
        }
        e
    }
}

/// `Σ_{l=1..} a_l z(k − l)` at every sample, `z` zero before sample 0.
fn lagged_sum(z: &[f64], a: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; z.len()];
    for (l, al) in a.iter().enumerate() {
        let lag = l + 1;
        for k in lag..out.len() {
            out[k] += al * z[k - lag];
        }
    }
    out
}

/// `D x / (1 + c q⁻¹)` with `D = 1 − q⁻¹` when `differenced`, `x` zero before sample 0.
fn prefilter(x: &[f64], differenced: bool, c: f64) -> Vec<f64> {
    let mut z = x.to_vec();
    if differenced {
        for k in (1..z.len()).rev() {
            z[k] -= z[k - 1];
        }
    }
    if c != 0.0 {
        for k in 1..z.len() {
            z[k] -= c * z[k - 1];
        }
    }
    z
}

/// The prefilters the search tries, `(differenced, c)`, in its order: levels, then differences
/// under each moving average of [`MOVING_AVERAGE_GRID`].
fn candidate_prefilters() -> impl Iterator<Item = (bool, f64)> {
    std::iter::once((false, 0.0)).chain(MOVING_AVERAGE_GRID.iter().map(|&c| (true, c)))
}

/// `x` under every prefilter of [`candidate_prefilters`], in its order. Each moving average's
/// recursion waits on its own last value, so they run side by side, one lane each: the same
/// operations as [`prefilter`], in the time of one.
fn every_prefilter(x: &[f64]) -> Vec<Vec<f64>> {
    const GRID: usize = MOVING_AVERAGE_GRID.len();
    let differences = prefilter(x, true, 0.0);
    let mut filtered = vec![vec![0.0; x.len()]; GRID];
    let mut last = [0.0; GRID];
    for (k, &d) in differences.iter().enumerate() {
        for (lane, &c) in MOVING_AVERAGE_GRID.iter().enumerate() {
            // As `prefilter` runs it: the first sample has no past, and `c = 0` is no filter.
            let z = if k == 0 || c == 0.0 { d } else { d - c * last[lane] };
            filtered[lane][k] = z;
            last[lane] = z;
        }
    }
    std::iter::once(x.to_vec()).chain(filtered).collect()
}

/// How much of a gap's filled values the innovations may still carry where the samples after
/// the gap count again (see [`NoiseModel::settling`]).
pub const GAP_ECHO: f64 = 0.05;

/// Moving-average coefficients tried with differencing: from none to a nearly cancelled unit
/// root (a level that steps now and then under white noise).
const MOVING_AVERAGE_GRID: [f64; 7] = [0.0, -0.3, -0.6, -0.8, -0.9, -0.95, -0.98];

/// The noise model of `residuals[output]` with the smallest BIC over orders `0..=max_order`,
/// with and without differencing, estimated on the samples of `recorded` whose lags are
/// recorded too (or their leading `max_rows`). The residuals are those of every output over
/// the same samples.
pub fn fit_noise_model(
    residuals: &[Vec<f64>],
    output: usize,
    recorded: &Samples,
    settings: &NoiseModelSettings,
) -> NoiseModel {
    let m = residuals.len();
    let sources: Vec<usize> = if settings.cross_outputs { (0..m).collect() } else { vec![output] };
    let m_eff = sources.len();
    let p_max = settings.max_order;
    let rows = recorded.trimmed(p_max + 1).leading(settings.max_rows);
    if rows.len() <= (p_max * m_eff + 1) * 2 {
        return NoiseModel::white(output, m);
    }
    let n = rows.len() as f64;
    let mut best: Option<(f64, NoiseModel)> = None;
    // Only the sources are regressors, and only up to the last row: the filter is causal, so
    // what it gives there does not depend on the samples after (a long record's rows end long
    // before the record does).
    let prefiltered: Vec<Vec<Vec<f64>>> =
        sources.iter().map(|&o| every_prefilter(&residuals[o][..rows.end()])).collect();
    // Columns (source, lag) interleaved by lag: (lag 1: every source), (lag 2: …), so order p
    // is the leading p·m columns. The last column is the target, the output at lag 0.
    let target = sources.iter().position(|&o| o == output).expect("the output is one of its sources");
    let lagged: Vec<(usize, usize)> =
        (1..=p_max).flat_map(|lag| (0..m_eff).map(move |s| (s, lag))).chain([(target, 0)]).collect();
    for (candidate, (differenced, moving_average)) in candidate_prefilters().enumerate() {
        let z: Vec<&[f64]> = prefiltered.iter().map(|by_candidate| by_candidate[candidate].as_slice()).collect();
        let extra = f64::from(u8::from(moving_average != 0.0));
        let k = lagged.len();
        let mut gram = DMatrix::<f64>::zeros(k, k);
        // Each run of rows adds its own products.
        for run in rows.runs() {
            let products = LaggedGram::new(&z, vec![0..p_max + 1; m_eff], run.clone());
            for (a, &(sa, la)) in lagged.iter().enumerate() {
                for (b, &(sb, lb)) in lagged.iter().enumerate().take(a + 1) {
                    gram[(a, b)] += products.get(sa, la, sb, lb);
                }
            }
        }
        gram.fill_upper_triangle_with_lower_triangle();
        // Exactly dependent regressors (a residual that is zero, or one output the copy of
        // another) must not break the factor: a ridge far below any innovation variance keeps
        // it definite and leaves every order's RSS as it is to round-off.
        let scale = (0..k).map(|a| gram[(a, a)]).fold(0.0, f64::max).max(f64::MIN_POSITIVE);
        for a in 0..k - 1 {
            gram[(a, a)] += 1e-12 * scale;
        }
        let Some(factor) = nalgebra::linalg::Cholesky::new(gram) else { continue };
        let l = factor.l();
        let last = k - 1;
        for p in 0..=p_max {
            let c = p * m_eff;
            let rss: f64 = (c..=last).map(|t| l[(last, t)].powi(2)).sum();
            let variance = (rss / n).max(f64::MIN_POSITIVE);
            let bic = n * variance.ln() + (c as f64 + extra) * n.ln();
            if best.as_ref().is_some_and(|(b, _)| *b <= bic) {
                continue;
            }
            let theta = if c == 0 {
                DVector::zeros(0)
            } else {
                let leading = l.view((0, 0), (c, c)).into_owned();
                let rhs = DVector::from_fn(c, |t, _| l[(last, t)]);
                match leading.transpose().solve_upper_triangular(&rhs) {
                    Some(theta) => theta,
                    None => continue,
                }
            };
            let mut coefficients = vec![vec![0.0; p]; m];
            for lag in 0..p {
                for (s, &o) in sources.iter().enumerate() {
                    coefficients[o][lag] = theta[lag * m_eff + s];
                }
            }
            best = Some((
                bic,
                NoiseModel {
                    output,
                    differenced,
                    moving_average,
                    order: p,
                    coefficients,
                    innovation_variance: rss / n,
                },
            ));
        }
    }
    best.map_or_else(|| NoiseModel::white(output, m), |(_, model)| model)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn white(n: usize, seed: u64) -> Vec<f64> {
        crate::signal::white_noise(n, 1.0, seed).expect("a unit standard deviation is valid")
    }

    #[test]
    fn an_ar1_residual_is_found_with_its_pole() {
        let e = white(4000, 1);
        let mut w = vec![0.0; e.len()];
        for k in 1..w.len() {
            w[k] = 0.9 * w[k - 1] + e[k];
        }
        let model = fit_noise_model(&[w.clone()], 0, &(0..w.len()).into(), &NoiseModelSettings::default());
        assert_eq!((model.order, model.differenced), (1, false), "{model:?}");
        assert!((model.coefficients[0][0] - 0.9).abs() < 0.03, "{model:?}");
        let innovations = model.innovations(&[w]);
        let tail = &innovations[10..];
        let variance = tail.iter().map(|x| x * x).sum::<f64>() / tail.len() as f64;
        assert!((variance - 1.0).abs() < 0.1, "innovation variance {variance}");
    }

    #[test]
    fn a_random_walk_is_differenced() {
        let e = white(4000, 2);
        let w: Vec<f64> = e
            .iter()
            .scan(0.0, |s, x| {
                *s += x;
                Some(*s)
            })
            .collect();
        let model = fit_noise_model(&[w], 0, &(0..4000).into(), &NoiseModelSettings::default());
        assert!(model.differenced && model.order == 0 && model.moving_average == 0.0, "{model:?}");
        assert_eq!(model.filter(&[1.0, 0.0, 0.0]), vec![1.0, -1.0, 0.0]);
    }

    #[test]
    fn colouring_innovations_undoes_the_whitening_filter() {
        let model = NoiseModel {
            output: 0,
            differenced: true,
            moving_average: -0.6,
            order: 2,
            coefficients: vec![vec![0.5, -0.2]],
            innovation_variance: 1.0,
        };
        let e = white(300, 4);
        let back = model.filter(&model.colour(&e));
        assert!(back.iter().zip(&e).all(|(b, e)| (b - e).abs() < 1e-9));
    }

    #[test]
    fn white_noise_stays_white() {
        let w = white(4000, 3);
        let model = fit_noise_model(&[w], 0, &(0..4000).into(), &NoiseModelSettings::default());
        assert!(model.is_white(), "{model:?}");
    }

    #[test]
    fn a_residual_led_by_another_output_takes_its_lags() {
        // Output 1 sees the load three samples after output 0.
        let d = white(4000, 4);
        let noise = white(4000, 5);
        let w0: Vec<f64> = d.iter().zip(white(4000, 6)).map(|(d, n)| d + 0.1 * n).collect();
        let w1: Vec<f64> = (0..4000).map(|k| if k >= 3 { d[k - 3] } else { 0.0 } + 0.1 * noise[k]).collect();
        let settings = NoiseModelSettings { cross_outputs: true, ..NoiseModelSettings::default() };
        let model = fit_noise_model(&[w0, w1], 1, &(0..4000).into(), &settings);
        assert!(model.order >= 3, "{model:?}");
        assert!((model.coefficients[0][2] - 1.0).abs() < 0.05, "{model:?}");
    }

    #[test]
    fn rare_steps_under_white_noise_take_a_nearly_cancelled_unit_root() {
        let e = white(4000, 7);
        let w: Vec<f64> =
            (0..4000).map(|k| 0.1 * e[k] + [500, 1700, 3100].iter().filter(|&&at| k >= at).count() as f64).collect();
        let model = fit_noise_model(&[w], 0, &(0..4000).into(), &NoiseModelSettings::default());
        assert!(model.differenced && model.moving_average <= -0.8, "{model:?}");
    }

    #[test]
    fn every_prefilter_at_once_gives_the_bits_of_each_alone() {
        let x = white(500, 8);
        for ((differenced, c), together) in candidate_prefilters().zip(every_prefilter(&x)) {
            let alone = prefilter(&x, differenced, c);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&together), bits(&alone), "differenced {differenced}, c {c}");
        }
    }

    #[test]
    fn the_filter_with_differencing_is_the_product_of_both() {
        let model = NoiseModel {
            output: 0,
            differenced: true,
            moving_average: 0.0,
            order: 1,
            coefficients: vec![vec![0.5]],
            innovation_variance: 1.0,
        };
        assert_eq!(model.filter(&[1.0, 0.0, 0.0, 0.0]), vec![1.0, -1.5, 0.5, 0.0]);
        let with_ma = NoiseModel { moving_average: -0.5, order: 0, coefficients: vec![Vec::new()], ..model };
        assert_eq!(with_ma.filter(&[1.0, 0.0, 0.0]), vec![1.0, -0.5, -0.25]);
    }
}
