//! Discrete SISO transfer functions in `z` and the exact ZOH discretisation of one submodel.

use super::model::Submodel;
use super::zoh::zoh_block;

/// A discrete SISO transfer function `num(z)/den(z)`, coefficients highest power of `z` first.
///
/// As built by [`discretise`]: `den` is monic (`den[0] == 1`), `num` has no leading zeros and is
/// no longer than `den` (causal), and the dead time is folded into `den` as trailing zeros, one
/// per sample (`12.8e^-s/(16.7s+1)` at `ts = 1` is `0.744 / (z² − 0.942 z)`, i.e. `num = [0.744]`,
/// `den = [1, −0.942, 0]`). No common factor of `z` is left in both. A submodel without a path is
/// `num = []`, `den = [1]`.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteTf {
    pub num: Vec<f64>,
    pub den: Vec<f64>,
}

/// Exact zero-order-hold discretisation of `sub` sampled every `ts`, fractional dead time
/// included (see the module `zoh` for the derivation).
///
/// `sub` is expected to have passed [`super::TfMatrix::new`]'s checks (finite, non-negative
/// delay; proper, stable rational) and `ts` to be positive and finite, as in any `TfMatrix`:
/// build through `TfMatrix` to get a typed error. Input that cannot be realised (improper,
/// non-finite, negative delay, `ts ≤ 0`) discretises to [`DiscreteTf::zero`] rather than
/// panicking.
pub fn discretise(sub: &Submodel, ts: f64) -> DiscreteTf {
    match zoh_block(sub, ts) {
        Some(block) => {
            let (num, den) = block.transfer_function();
            DiscreteTf { num, den }
        }
        None => DiscreteTf::zero(),
    }
}

impl DiscreteTf {
    /// No path: every output sample is zero.
    pub fn zero() -> Self {
        Self { num: Vec::new(), den: vec![1.0] }
    }

    pub fn is_zero(&self) -> bool {
        self.num.iter().all(|&c| c == 0.0)
    }

    /// Samples between an input and the first output it can move (`den.len() − num.len()`): the
    /// dead time in samples plus one for a strictly proper lag. Zero for a path-less submodel.
    pub fn relative_degree(&self) -> usize {
        if self.is_zero() { 0 } else { self.den.len().saturating_sub(self.num.len()) }
    }

    /// Output for input `u` from zero initial conditions (`y[k]` depends on `u[0..=k]`):
    /// `y[k] = Σ num[j] u[k − r − j] − Σ_{i≥1} den[i] y[k − i]`, `r` the relative degree.
    pub fn simulate(&self, u: &[f64]) -> Vec<f64> {
        let mut y = vec![0.0; u.len()];
        if self.is_zero() {
            return y;
        }
        // Dividing by den[0] keeps a hand-built, non-monic denominator meaningful.
        let lead = self.den[0];
        let r = self.relative_degree();
        // Dead time sits in `den` as trailing zeros: skipping zero coefficients makes a long
        // delay cost nothing per sample. Structured re-identification simulates thousands of
        // candidate submodels per analysis, so this loop is hot.
        let taps: Vec<(usize, f64)> =
            self.num.iter().enumerate().filter(|(_, b)| **b != 0.0).map(|(j, b)| (r + j, b / lead)).collect();
        let poles: Vec<(usize, f64)> =
            self.den.iter().enumerate().skip(1).filter(|(_, a)| **a != 0.0).map(|(i, a)| (i, a / lead)).collect();
        let history = taps.iter().chain(&poles).map(|(lag, _)| *lag).max().unwrap_or(0);
        for k in 0..u.len() {
            let mut acc = 0.0;
            if k >= history {
                for &(lag, b) in &taps {
                    acc += b * u[k - lag];
                }
                for &(lag, a) in &poles {
                    acc -= a * y[k - lag];
                }
            } else {
                for &(lag, b) in &taps {
                    if let Some(past) = k.checked_sub(lag) {
                        acc += b * u[past];
                    }
                }
                for &(lag, a) in &poles {
                    if let Some(past) = k.checked_sub(lag) {
                        acc -= a * y[past];
                    }
                }
            }
            y[k] = acc;
        }
        y
    }

    /// `G(1) = num(1)/den(1)`: the steady-state response to a unit step.
    pub fn dc_gain(&self) -> f64 {
        if self.is_zero() {
            return 0.0;
        }
        self.num.iter().sum::<f64>() / self.den.iter().sum::<f64>()
    }

    /// The first `n` samples of the response to a unit step applied at `k = 0`.
    pub fn step_response(&self, n: usize) -> Vec<f64> {
        self.simulate(&vec![1.0; n])
    }
}

#[cfg(test)]
mod tests {
    use super::super::model::Rational;
    use super::*;

    #[test]
    fn wood_berry_g11_folds_its_one_sample_dead_time_into_the_denominator() {
        let tf = discretise(&Submodel::fopdt(12.8, 16.7, 1.0), 1.0);
        let a = (-1.0f64 / 16.7).exp();
        assert_eq!(tf.den.len(), 3);
        assert_eq!(tf.den[2], 0.0);
        assert!((tf.den[1] + a).abs() < 1e-15);
        assert!((tf.num[0] - 12.8 * (1.0 - a)).abs() < 1e-13);
        assert_eq!(tf.relative_degree(), 2);
    }

    #[test]
    fn pure_delay_steps_after_exactly_its_dead_time() {
        let tf = discretise(&Submodel::fopdt(-2.0, 0.0, 3.0), 1.0);
        assert_eq!(tf, DiscreteTf { num: vec![-2.0], den: vec![1.0, 0.0, 0.0, 0.0] });
        assert_eq!(tf.step_response(6), vec![0.0, 0.0, 0.0, -2.0, -2.0, -2.0]);
    }

    #[test]
    fn fractional_pure_delay_rounds_up_to_the_sample_that_sees_the_held_input() {
        // y(k·ts) = u(k·ts − 2.5): the held value at t = 0.5 is u[0], first seen at k = 3.
        let tf = discretise(&Submodel::fopdt(1.5, 0.0, 2.5), 1.0);
        assert_eq!(tf.step_response(5), vec![0.0, 0.0, 0.0, 1.5, 1.5]);
    }

    #[test]
    fn biproper_lead_lag_moves_its_output_at_the_first_sample() {
        // (4s + 1)/(2s + 1): starts at 2, settles at 1.
        let sub = Submodel::Rational(Rational { num: vec![4.0, 1.0], den: vec![2.0, 1.0], delay: 0.0 });
        let y = discretise(&sub, 0.5).step_response(200);
        assert!((y[0] - 2.0).abs() < 1e-14);
        let expected = |t: f64| 1.0 + (-t / 2.0).exp();
        for (k, yk) in y.iter().enumerate() {
            assert!((yk - expected(k as f64 * 0.5)).abs() < 1e-12, "k = {k}");
        }
    }

    #[test]
    fn dc_gain_equals_the_continuous_steady_state_gain() {
        let sub = Submodel::Rational(Rational { num: vec![10.1007, 0.87], den: vec![73.132, 22.69, 1.0], delay: 1.3 });
        assert!((discretise(&sub, 1.0).dc_gain() - 0.87).abs() < 1e-12);
        assert_eq!(discretise(&Submodel::Zero, 1.0).dc_gain(), 0.0);
    }

    #[test]
    fn zero_submodel_outputs_zeros() {
        let tf = discretise(&Submodel::Zero, 1.0);
        assert_eq!(tf, DiscreteTf::zero());
        assert_eq!(tf.simulate(&[1.0, -3.0, 2.0]), vec![0.0; 3]);
        assert_eq!(tf.relative_degree(), 0);
    }
}
