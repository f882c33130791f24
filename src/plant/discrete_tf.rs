//! Discrete SISO transfer functions in `z` and the exact ZOH discretisation of one submodel.

use super::model::{Fopdt, Submodel};
use super::zoh::{split_delay, zoh_block};

/// A discrete SISO transfer function `num(z)/den(z)`, coefficients highest power of `z` first.
///
/// As built by [`discretise`]: `den` is monic (`den[0] == 1`), `num` has no leading zeros and is
/// no longer than `den` (causal), and the dead time is folded into `den` as trailing zeros, one
/// per sample (`12.8e^-s/(16.7s+1)` at `ts = 1` is `0.744 / (z² − 0.942 z)`, i.e. `num = [0.744]`,
/// `den = [1, −0.942, 0]`). No common factor of `z` is left in both. A submodel without a path is
/// `num = []`, `den = [1]`.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteTf {
    /// Numerator coefficients in `z`, highest power first.
    pub num: Vec<f64>,
    /// Denominator coefficients in `z`, highest power first, monic.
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

/// A first-order lag with dead time sampled under a zero-order hold, in closed form:
/// `y[k] = a y[k−1] + b0 u[k−m] + b1 u[k−m−1]`, `m` = [`SampledLag::lag`].
///
/// With `delay = d·ts + θ` (`0 ≤ θ < ts`, split as [`discretise`] splits it), `a = e^{−ts/τ}`,
/// `c = e^{−(ts−θ)/τ}`, `b0 = K(1 − c)`, `b1 = K(c − a)` and `m = d + 1`: the input `u(k−m)`
/// is held for the last `ts − θ` of the sample, `u(k−m−1)` for the first `θ`. For `τ = 0` it is
/// the delayed gain `y[k] = K u[k−m]` (`a = b1 = 0`). It is the same system [`discretise`]
/// builds through the matrix exponential, without one: structured re-identification samples
/// first-order submodels thousands of times per analysis.
///
/// The partial derivatives of the coefficients come with it, so that the response's own
/// derivatives follow from the same recursion ([`SampledLag::sensitivities`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampledLag {
    /// The pole, `e^{−ts/τ}`.
    pub a: f64,
    /// The weight of `u[k−m]`.
    pub b0: f64,
    /// The weight of `u[k−m−1]`.
    pub b1: f64,
    /// Samples between an input and the first output it moves.
    pub lag: usize,
    /// `θ`, the part of the dead time beyond whole samples (`0` at a whole number of samples,
    /// where the response has a kink in the dead time).
    pub fraction: f64,
    /// `(∂a, ∂b0, ∂b1)` with respect to `ln τ` (that is, `τ ∂/∂τ`).
    pub d_ln_tau: [f64; 3],
    /// `∂b1 = −∂b0` with respect to the dead time, from above (a longer dead time within the
    /// same whole samples; `a` does not depend on it): the dead time moves weight from the newer
    /// input tap to the older one. The response is only piecewise smooth in the dead time, its
    /// kinks at whole samples.
    pub d_delay: f64,
}

impl Fopdt {
    /// This lag sampled every `ts` in closed form; `None` where [`discretise`] cannot realise it
    /// either (non-finite numbers, a negative time constant or dead time, `ts ≤ 0`).
    pub fn sampled(&self, ts: f64) -> Option<SampledLag> {
        let Fopdt { gain, tau, delay } = *self;
        let finite = [gain, tau, delay, ts].iter().all(|v| v.is_finite());
        if !finite || tau < 0.0 || delay < 0.0 || ts <= 0.0 {
            return None;
        }
        let (whole, fraction) = split_delay(delay, ts);
        if tau == 0.0 {
            // The held input that reaches the output at sample k is u(k − d), or u(k − d − 1)
            // when the dead time ends inside a sample.
            let lag = whole + usize::from(fraction.is_some());
            let fraction = fraction.unwrap_or(0.0);
            return Some(SampledLag { a: 0.0, b0: gain, b1: 0.0, lag, fraction, d_ln_tau: [0.0; 3], d_delay: 0.0 });
        }
        let theta = fraction.unwrap_or(0.0);
        let (alpha, rho) = (ts / tau, (ts - theta) / tau);
        let a = (-alpha).exp();
        let c = (-rho).exp();
        // expm1 keeps the digits of 1 − e^{−x} when the sample is short against τ.
        let b0 = -gain * (-rho).exp_m1();
        let b1 = -gain * c * (-theta / tau).exp_m1();
        let (da, dc) = (a * alpha, c * rho);
        let d_ln_tau = [da, -gain * dc, gain * (dc - da)];
        let d_delay = gain * c / tau;
        Some(SampledLag { a, b0, b1, lag: whole + 1, fraction: theta, d_ln_tau, d_delay })
    }
}

impl SampledLag {
    /// The first `y.len()` output samples for input `u` from zero initial conditions
    /// (`u` at least as long as `y`), through the filtered input `w[k] = a w[k−1] + u[k−m]`
    /// (one chain, two samples per step so that the chain is one multiply-add per two
    /// samples) and `y[k] = b0 w[k] + b1 w[k−1]`; zero before `m`.
    pub fn simulate_into(&self, u: &[f64], y: &mut [f64]) {
        let &Self { a, b0, b1, lag, .. } = self;
        let n = y.len();
        let head = lag.min(n);
        y[..head].fill(0.0);
        let a2 = a * a;
        let mut w_prev = 0.0;
        let mut pairs = y[head..].chunks_exact_mut(2);
        for (out, v) in (&mut pairs).zip(u[..n - head].chunks_exact(2)) {
            let w0 = a * w_prev + v[0];
            let w1 = a2 * w_prev + (a * v[0] + v[1]);
            out[0] = b0 * w0 + b1 * w_prev;
            out[1] = b0 * w1 + b1 * w0;
            w_prev = w1;
        }
        if let [last] = pairs.into_remainder() {
            let w = a * w_prev + u[n - 1 - head];
            *last = b0 * w + b1 * w_prev;
        }
    }

    /// The derivatives of this lag's response `y` to `u` (as [`SampledLag::simulate_into`]
    /// computes it, over `y.len()` samples), handed out a block of samples at a time.
    pub fn sensitivities<'a>(&self, u: &'a [f64], y: &'a [f64]) -> LagSensitivities<'a> {
        LagSensitivities {
            lag: *self,
            u,
            y,
            base: 0,
            w: Vec::new(),
            f_part: Vec::new(),
            computed: 0,
            w_prev: 0.0,
            f_prev: 0.0,
        }
    }
}

/// The derivatives of a lag's response with respect to `ln τ` and to the dead time, from above
/// and from below, for any increasing sequence of sample blocks: a fit adds up their products
/// block by block, so that a long record's derivatives are never stored whole.
///
/// Differentiating the recursion gives `s[k] = a s[k−1] + ∂a y[k−1] + ∂b0 u[k−m] + ∂b1 u[k−m−1]`
/// (no `y` term for the dead time, which leaves `a` alone). In terms of the filtered input
/// `w[k] = a w[k−1] + u[k−m]` of [`SampledLag::simulate_into`] and `F[k] = a F[k−1] + y[k]`
/// that is `s[k] = ∂b0 w[k] + ∂b1 w[k−1] + ∂a F[k−1]` (derivatives by `ln τ`) and, for the
/// dead time, `t[k] = q (w[k−1] − w[k])` with `q` = [`SampledLag::d_delay`]: two chains, `w`
/// and `F`, stepped two samples at a time like the response's own.
///
/// From below, at a whole-sample dead time (`fraction == 0`), the dead time ends a whole
/// sample earlier with `θ → ts`: the taps' derivative is `(−K/τ, K/τ)` on `u(k−m+1), u(k−m)`
/// where from above it is `(−K a/τ, K a/τ)` on `u(k−m), u(k−m−1)`, so the derivative from below
/// is the one from above one sample later, divided by `a` (the last sample takes one more step
/// of the recursion). Zero for a pure gain, whose response only jumps with its dead time.
#[derive(Debug, Clone)]
pub struct LagSensitivities<'a> {
    lag: SampledLag,
    u: &'a [f64],
    y: &'a [f64],
    /// The sample of `w[0]` and `f_part[0]`: what the blocks still to come may read.
    base: usize,
    w: Vec<f64>,
    /// `∂a F[k−1]`.
    f_part: Vec<f64>,
    /// Samples of both chains computed so far.
    computed: usize,
    /// The chains at the last sample computed.
    w_prev: f64,
    f_prev: f64,
}

impl LagSensitivities<'_> {
    /// The derivatives at samples `start..end` into the first `end − start` entries of
    /// `d_ln_tau`, `d_delay` (from above) and, when given, `d_delay_below`. Blocks must come
    /// in increasing order; samples between them are stepped over.
    pub fn fill(
        &mut self,
        start: usize,
        end: usize,
        d_ln_tau: &mut [f64],
        d_delay: &mut [f64],
        d_delay_below: Option<&mut [f64]>,
    ) {
        let n = self.y.len();
        let &SampledLag { a, lag, d_ln_tau: [_, p0, p1], d_delay: q, .. } = &self.lag;
        let head = lag.min(n);
        // Dropped before the chains step on, so that only the samples this block reads again
        // are moved to the front.
        let keep_from = start.saturating_sub(1).clamp(self.base, self.computed);
        self.w.drain(..keep_from - self.base);
        self.f_part.drain(..keep_from - self.base);
        self.base = keep_from;
        // The derivative from below reads the one from above a sample later.
        self.compute_to((end + 1).min(n));
        let (w, f_part, base) = (&self.w[..], &self.f_part[..], self.base);
        // Before the input reaches the output every derivative is zero; `w` holds zeros there,
        // so `w[head − 1]` reads as the zero the recursion starts from.
        let mut first = start.max(head).min(end);
        d_ln_tau[..first - start].fill(0.0);
        d_delay[..first - start].fill(0.0);
        if first == 0 && end > 0 {
            d_ln_tau[0] = f_part[0] + (p0 * w[0] + p1 * 0.0);
            d_delay[0] = q * (0.0 - w[0]);
            first = 1;
        }
        let outputs = d_ln_tau[first - start..end - start].iter_mut().zip(&mut d_delay[first - start..end - start]);
        let chains = w[first - 1 - base..end - base].windows(2).zip(&f_part[first - base..end - base]);
        for ((s, t), (pair, f)) in outputs.zip(chains) {
            let (w_prev, w_now) = (pair[0], pair[1]);
            *s = f + (p0 * w_now + p1 * w_prev);
            *t = q * (w_prev - w_now);
        }
        let Some(below) = d_delay_below else { return };
        if a == 0.0 {
            below[..end - start].fill(0.0);
            return;
        }
        let inverse = 1.0 / a;
        // From above at k + 1, divided by a; zero until k + 1 reaches `head`.
        let inner_end = end.min(n - 1);
        let computed_from = start.max(head.saturating_sub(1)).min(inner_end);
        below[..computed_from - start].fill(0.0);
        let later = w[computed_from - base..inner_end + 1 - base].windows(2);
        for (b, pair) in below[computed_from - start..inner_end - start].iter_mut().zip(later) {
            *b = q * (pair[0] - pair[1]) * inverse;
        }
        if inner_end < end {
            let (u0, u1) = lagged_pair(self.u, n, lag);
            let at_last = if n - 1 < head { 0.0 } else { q * (w[n - 2 - base] - w[n - 1 - base]) };
            below[n - 1 - start] = (a * at_last + q * (u1 - u0)) * inverse;
        }
    }

    /// Steps both chains on to sample `to`, as [`SampledLag::simulate_into`] steps `w`: in
    /// pairs from the first sample the input reaches, the last sample alone.
    fn compute_to(&mut self, to: usize) {
        if self.computed >= to {
            return;
        }
        let &SampledLag { a, lag, d_ln_tau: [pa, ..], .. } = &self.lag;
        let (u, y, n, base) = (self.u, self.y, self.y.len(), self.base);
        let head = lag.min(n);
        let a2 = a * a;
        // A pair may step one sample past `to`.
        let len = to + 1 - base;
        self.w.resize(len, 0.0);
        self.f_part.resize(len, 0.0);
        let (w, f_part) = (&mut self.w[..], &mut self.f_part[..]);
        let (mut k, mut w_prev, mut f_prev) = (self.computed, self.w_prev, self.f_prev);
        // Before `head` both chains are zero, as `resize` left them.
        k = k.max(head.min(to));
        while k < to {
            if k + 1 < n {
                let (v0, v1) = (u[k - head], u[k + 1 - head]);
                let (y0, y1) = (y[k], y[k + 1]);
                let w0 = a * w_prev + v0;
                let w1 = a2 * w_prev + (a * v0 + v1);
                let f0 = a * f_prev + y0;
                (w[k - base], w[k + 1 - base]) = (w0, w1);
                (f_part[k - base], f_part[k + 1 - base]) = (pa * f_prev, pa * f0);
                f_prev = a2 * f_prev + (a * y0 + y1);
                w_prev = w1;
                k += 2;
            } else {
                let w_last = a * w_prev + u[n - 1 - head];
                w[k - base] = w_last;
                f_part[k - base] = pa * f_prev;
                w_prev = w_last;
                k += 1;
            }
        }
        self.w.truncate(k - base);
        self.f_part.truncate(k - base);
        (self.computed, self.w_prev, self.f_prev) = (k, w_prev, f_prev);
    }
}

/// `(u[k − lag], u[k − lag − 1])`, zero before the first sample.
#[inline(always)]
fn lagged_pair(u: &[f64], k: usize, lag: usize) -> (f64, f64) {
    match k.checked_sub(lag) {
        Some(0) => (u[0], 0.0),
        Some(i) => (u[i], u[i - 1]),
        None => (0.0, 0.0),
    }
}

impl DiscreteTf {
    /// No path: every output sample is zero.
    pub fn zero() -> Self {
        Self { num: Vec::new(), den: vec![1.0] }
    }

    /// Whether there is no path (every numerator coefficient 0).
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

    /// A rich test input: steps of pseudo-random height every few samples, then a ramp.
    fn rich_input(n: usize) -> Vec<f64> {
        (0..n).map(|k| if k < n / 2 { ((k / 7 * 37 % 11) as f64 - 5.0) * 0.2 } else { k as f64 * 0.01 }).collect()
    }

    fn max_abs(v: &[f64]) -> f64 {
        v.iter().fold(0.0, |m, x| f64::max(m, x.abs()))
    }

    #[test]
    fn closed_form_lag_matches_the_matrix_exponential_route() {
        let u = rich_input(400);
        // Whole, fractional and decimal-rounded dead times, slow and fast lags, pure gains.
        let cases = [
            (12.8, 16.7, 1.0, 1.0),
            (-18.9, 21.0, 3.0, 1.0),
            (6.6, 10.9, 7.0 + 0.37, 1.0),
            (1.5, 0.8, 0.3, 0.1),
            (-2.0, 3.0, 2.999_999_999_9, 1.0),
            (0.7, 50.0, 0.05, 0.5),
            (-1.3, 0.0, 2.5, 1.0),
            (2.0, 0.0, 0.0, 1.0),
        ];
        for (gain, tau, delay, ts) in cases {
            let f = Fopdt { gain, tau, delay };
            let want = discretise(&Submodel::Fopdt(f), ts).simulate(&u);
            let mut got = vec![0.0; u.len()];
            f.sampled(ts).expect("realisable lag").simulate_into(&u, &mut got);
            let scale = max_abs(&want);
            for (k, (g, w)) in got.iter().zip(&want).enumerate() {
                assert!((g - w).abs() <= 1e-12 * scale, "{f:?} at ts {ts}, k {k}: {g} vs {w}");
            }
        }
    }

    #[test]
    fn sensitivities_match_finite_differences_of_the_discretised_response() {
        let u = rich_input(300);
        let ts = 1.0;
        let response = |f: Fopdt| discretise(&Submodel::Fopdt(f), ts).simulate(&u);
        // A fractional dead time well inside its sample, and a whole one (derivative from above).
        for delay in [2.4, 3.0] {
            let f = Fopdt { gain: -3.1, tau: 8.0, delay };
            let lag = f.sampled(ts).expect("realisable lag");
            let n = u.len();
            let [_, s, t, _] = with_sensitivities(&lag, &u);
            let h = 1e-6_f64;
            let up = response(Fopdt { tau: f.tau * h.exp(), ..f });
            let down = response(Fopdt { tau: f.tau * (-h).exp(), ..f });
            let later = response(Fopdt { delay: f.delay + h, ..f });
            let base = response(f);
            let (scale_s, scale_t) = (max_abs(&s), max_abs(&t));
            assert!(scale_s > 0.1 && scale_t > 0.1, "both derivatives are exercised");
            for k in 0..n {
                let central = (up[k] - down[k]) / (2.0 * h);
                let forward = (later[k] - base[k]) / h;
                assert!((s[k] - central).abs() <= 1e-6 * scale_s, "d/d ln tau at delay {delay}, k {k}");
                assert!((t[k] - forward).abs() <= 1e-5 * scale_t, "d/d delay at delay {delay}, k {k}");
            }
        }
    }

    #[test]
    fn derivative_from_below_at_a_whole_sample_matches_a_backward_difference() {
        let u = rich_input(300);
        let ts = 1.0;
        let f = Fopdt { gain: 2.2, tau: 6.0, delay: 4.0 };
        let lag = f.sampled(ts).expect("realisable lag");
        assert_eq!(lag.fraction, 0.0);
        let n = u.len();
        let [_, _, t, below] = with_sensitivities(&lag, &u);
        let h = 1e-6;
        let response = |delay: f64| discretise(&Submodel::Fopdt(Fopdt { delay, ..f }), ts).simulate(&u);
        let (base, earlier) = (response(f.delay), response(f.delay - h));
        let scale = max_abs(&below);
        let differs = below.iter().zip(&t).any(|(b, a)| (b - a).abs() > 0.1 * scale);
        assert!(differs, "the two one-sided derivatives differ at the kink");
        for k in 0..n {
            let backward = (base[k] - earlier[k]) / h;
            assert!((below[k] - backward).abs() <= 1e-5 * scale, "k {k}: {} vs {backward}", below[k]);
        }
    }

    /// The response to `u` and its derivatives by `ln τ`, by the dead time from above and from
    /// below, over every sample in one block.
    fn with_sensitivities(lag: &SampledLag, u: &[f64]) -> [Vec<f64>; 4] {
        let n = u.len();
        let mut y = vec![0.0; n];
        lag.simulate_into(u, &mut y);
        let (mut s, mut t, mut below) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        lag.sensitivities(u, &y).fill(0, n, &mut s, &mut t, Some(&mut below));
        [y, s, t, below]
    }

    #[test]
    fn derivatives_block_by_block_are_the_bits_of_one_block() {
        let u = rich_input(301);
        let n = u.len();
        // Odd and even first samples, a kink, a pure gain, a dead time longer than the record.
        let lags = [(2.4, 8.0), (3.0, 8.0), (4.0, 0.5), (2.0, 0.0), (400.0, 3.0)]
            .map(|(delay, tau)| Fopdt { gain: -1.7, tau, delay }.sampled(1.0).expect("realisable lag"));
        for lag in &lags {
            let [y, s, t, below] = with_sensitivities(lag, &u);
            // Blocks of 1 to 9 samples, with gaps after some of them.
            let mut stream = lag.sensitivities(&u, &y);
            let (mut start, mut size) = (0, 1);
            while start < n {
                let end = (start + size).min(n);
                let (mut bs, mut bt, mut bb) = ([0.0; 9], [0.0; 9], [0.0; 9]);
                stream.fill(start, end, &mut bs, &mut bt, Some(&mut bb));
                for k in start..end {
                    let i = k - start;
                    assert_eq!(
                        [bs[i], bt[i], bb[i]].map(f64::to_bits),
                        [s[k], t[k], below[k]].map(f64::to_bits),
                        "{lag:?} at k {k} in {start}..{end}"
                    );
                }
                start = end + usize::from(size % 3 == 0) * 5;
                size = size % 9 + 1;
            }
        }
    }

    #[test]
    fn unrealisable_lags_have_no_closed_form() {
        assert!(Fopdt { gain: 1.0, tau: -1.0, delay: 0.0 }.sampled(1.0).is_none());
        assert!(Fopdt { gain: 1.0, tau: 1.0, delay: -0.5 }.sampled(1.0).is_none());
        assert!(Fopdt { gain: 1.0, tau: f64::INFINITY, delay: 0.0 }.sampled(1.0).is_none());
        assert!(Fopdt { gain: 1.0, tau: 1.0, delay: 0.0 }.sampled(0.0).is_none());
    }
}
