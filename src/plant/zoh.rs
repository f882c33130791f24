//! Exact zero-order-hold sampling of one continuous submodel.
//!
//! Every submodel goes through one route, whatever its form: a continuous state-space
//! realisation (controllable canonical form of `num/den`), the matrix exponential of the
//! augmented matrix `[[A, B], [0, 0]]·t`, and the dead time split into whole samples `d` and a
//! fraction `θ` (`delay = d·ts + θ`, `0 ≤ θ < ts`). Under a zero-order hold the delayed input is
//! `u(k−d−1)` for the first `θ` of each sample and `u(k−d)` for the rest, so the exact sampled
//! system reads two taps of the input history (the modified z-transform in state-space form):
//!
//! ```text
//! x(k+1) = Φ x(k) + Γ₀ u(k−d) + Γ₁ u(k−d−1)     Φ = e^{A·ts}
//! y(k)   = C x(k) + D u(k−d−1)                   Γ₀ = ∫₀^{ts−θ} e^{Aσ} dσ B
//!                                                Γ₁ = e^{A(ts−θ)} ∫₀^{θ} e^{Aσ} dσ B
//! ```
//!
//! With `θ = 0` this is the textbook `x(k+1) = Φ x + Γ u(k−d)`, `y = C x + D u(k−d)`. The
//! result, a [`ZohBlock`], is what both the transfer function ([`super::DiscreteTf`]) and the
//! MIMO realisation ([`super::DiscreteModel`]) are built from, so the two cannot disagree about
//! the sampling.

use nalgebra::{Complex, DMatrix, DVector, RowDVector};

use super::model::{Submodel, trim_leading_zeros};

/// Dead times within this fraction of a sample of a whole number of samples are taken as whole:
/// delays written in decimal (0.3 / 0.1 = 2.9999999999999996) must not grow a spurious
/// fractional tap, and a billionth of a sample is far below anything a sampled signal shows.
const WHOLE_SAMPLE_TOLERANCE: f64 = 1e-9;

/// One sampled submodel: `x(k+1) = Φ x(k) + Σ Γₜ u(k−t)`, `y(k) = C x(k) + D u(k−t_D)`.
#[derive(Debug, Clone)]
pub(crate) struct ZohBlock {
    pub phi: DMatrix<f64>,
    /// `(t, Γₜ)`: the state is driven by the input `t` samples ago. Empty for a pure gain.
    pub taps: Vec<(usize, DVector<f64>)>,
    pub c: RowDVector<f64>,
    /// `(t_D, D)`: the direct term reads the input `t_D` samples ago.
    pub feedthrough: (usize, f64),
    /// Characteristic polynomial of `Φ`, monic, highest power first (length `n + 1`).
    pub den: Vec<f64>,
}

impl ZohBlock {
    pub fn n_states(&self) -> usize {
        self.phi.nrows()
    }

    /// The oldest input sample this block reads (the length of input history it needs).
    pub fn max_tap(&self) -> usize {
        let feed = if self.feedthrough.1 != 0.0 { self.feedthrough.0 } else { 0 };
        self.taps.iter().map(|(t, _)| *t).fold(feed, usize::max)
    }

    /// The transfer function `num(z)/den(z)`, highest power first, `den` monic, common factors
    /// of `z` cancelled and leading zeros of `num` removed; `(vec![], vec![1.0])` when no input
    /// reaches the output.
    pub fn transfer_function(&self) -> (Vec<f64>, Vec<f64>) {
        let lag = self.max_tap().max(self.feedthrough.0);
        // G(z) = z^-lag · P(z) / den(z) with P = Σ z^(lag−t) Nₜ(z) + D z^(lag−t_D) den(z),
        // where Nₜ/den = C (zI − Φ)⁻¹ Γₜ.
        let mut terms: Vec<Vec<f64>> =
            self.taps.iter().map(|(t, gamma)| shift_up(&self.strictly_proper_numerator(gamma), lag - t)).collect();
        let (t_d, d) = self.feedthrough;
        terms.push(shift_up(&self.den.iter().map(|a| a * d).collect::<Vec<_>>(), lag - t_d));
        let num = sum_aligned_low(&terms);
        let den = shift_up(&self.den, lag);
        cancel_and_trim(num, den)
    }

    /// Numerator of `C (zI − Φ)⁻¹ Γ` over `den`, from the Markov parameters `hₖ = C Φ^(k−1) Γ`:
    /// `N(z) = den(z) · Σ hₖ z^−k` truncated to its polynomial part (length `n`, degree `n−1`).
    fn strictly_proper_numerator(&self, gamma: &DVector<f64>) -> Vec<f64> {
        let n = self.n_states();
        let mut markov = Vec::with_capacity(n);
        let mut v = gamma.clone();
        for _ in 0..n {
            markov.push(self.c.dot(&v.transpose()));
            v = &self.phi * v;
        }
        (1..=n).map(|j| (0..j).map(|i| self.den[i] * markov[j - i - 1]).sum()).collect()
    }
}

/// Samples `sub` with a zero-order hold every `ts`; `None` when no input reaches the output
/// (a `Zero` submodel, a zero gain or a zero numerator).
///
/// `sub` is meant to satisfy the checks of [`super::TfMatrix::new`] and `ts` to be positive.
/// Input that cannot be realised at all (non-finite numbers, a negative delay, an improper
/// numerator, a non-positive `ts`) also gives `None` instead of a panic or a non-terminating
/// eigenvalue iteration; `TfMatrix::new` is where such input gets its error.
pub(crate) fn zoh_block(sub: &Submodel, ts: f64) -> Option<ZohBlock> {
    let (num, den, delay) = match sub {
        Submodel::Zero => return None,
        Submodel::Fopdt(f) => (vec![f.gain], vec![f.tau, 1.0], f.delay),
        Submodel::Rational(r) => (r.num.clone(), r.den.clone(), r.delay),
    };
    let (num, den) = (trim_leading_zeros(&num), trim_leading_zeros(&den));
    let finite = num.iter().chain(den).chain([&delay, &ts]).all(|c| c.is_finite());
    if !finite || delay < 0.0 || ts <= 0.0 || num.len() > den.len() {
        return None;
    }
    let continuous = ContinuousRealisation::new(num, den)?;
    let (whole, fraction) = split_delay(delay, ts);
    let n = continuous.a.nrows();
    let den = discrete_characteristic_polynomial(&continuous.a, ts);
    let (phi, taps, feed_tap) = if n == 0 {
        let feed_tap = if fraction.is_some() { whole + 1 } else { whole };
        (DMatrix::zeros(0, 0), Vec::new(), feed_tap)
    } else {
        match fraction {
            None => {
                let (phi, gamma) = continuous.sampled(ts);
                (phi, vec![(whole, gamma)], whole)
            }
            Some(theta) => {
                let (phi_late, gamma_late) = continuous.sampled(ts - theta);
                let (phi_early, gamma_early) = continuous.sampled(theta);
                let gamma_previous = &phi_late * gamma_early;
                (&phi_late * phi_early, vec![(whole, gamma_late), (whole + 1, gamma_previous)], whole + 1)
            }
        }
    };
    Some(ZohBlock { phi, taps, c: continuous.c, feedthrough: (feed_tap, continuous.d), den })
}

/// `delay = d·ts + θ`: `(d, None)` when `θ` is negligible, `(d, Some(θ))` with `0 < θ < ts` else.
pub(super) fn split_delay(delay: f64, ts: f64) -> (usize, Option<f64>) {
    let samples = delay / ts;
    let nearest = samples.round();
    if (samples - nearest).abs() <= WHOLE_SAMPLE_TOLERANCE * nearest.max(1.0) {
        // `as` saturates; validated delays are finite and non-negative.
        return (nearest as usize, None);
    }
    let whole = samples.floor();
    (whole as usize, Some(delay - whole * ts))
}

/// `ẋ = A x + B u`, `y = C x + D u` in controllable canonical form.
struct ContinuousRealisation {
    a: DMatrix<f64>,
    b: DVector<f64>,
    c: RowDVector<f64>,
    d: f64,
}

impl ContinuousRealisation {
    /// `num` and `den` without leading zeros, `den` non-empty and at least as long as `num`;
    /// `None` when `num` is zero.
    fn new(num: &[f64], den: &[f64]) -> Option<Self> {
        if num.iter().all(|&c| c == 0.0) || den.is_empty() {
            return None;
        }
        let lead = den[0];
        let den: Vec<f64> = den.iter().map(|c| c / lead).collect();
        let n = den.len() - 1;
        let mut padded = vec![0.0; den.len() - num.len()];
        padded.extend(num.iter().map(|c| c / lead));
        // Split off the direct term so that the rest is strictly proper: num = d·den + rest.
        let d = padded[0];
        let rest: Vec<f64> = padded.iter().zip(&den).skip(1).map(|(b, a)| b - d * a).collect();
        let a = companion(&den);
        let mut b = DVector::zeros(n);
        if n > 0 {
            b[n - 1] = 1.0;
        }
        let c = RowDVector::from_iterator(n, (0..n).map(|j| rest[n - 1 - j]));
        Some(Self { a, b, c, d })
    }

    /// `(e^{A t}, ∫₀ᵗ e^{Aσ} dσ B)` from one exponential of the augmented matrix.
    ///
    /// nalgebra's exponential picks its own scaling from norms of powers of the matrix; past
    /// about 2^37 those overflow and the count of squarings it derives saturates, so a lag far
    /// faster than the sample time (τ = 1e-50 at ts = 1) would never finish. Such a matrix is
    /// scaled down here by a power of two to a norm nalgebra handles exactly as it handles
    /// ordinary ones, and its exponential squared back up, at most about a thousand times. A
    /// matrix no arithmetic can hold (an infinite entry) samples to NaN, which the model's
    /// checks then refuse.
    fn sampled(&self, t: f64) -> (DMatrix<f64>, DVector<f64>) {
        let n = self.a.nrows();
        let mut augmented = DMatrix::zeros(n + 1, n + 1);
        augmented.view_mut((0, 0), (n, n)).copy_from(&(&self.a * t));
        augmented.view_mut((0, n), (n, 1)).copy_from(&(&self.b * t));
        let norm = augmented.column_iter().map(|column| column.lp_norm(1)).fold(0.0, f64::max);
        let e = if !norm.is_finite() {
            DMatrix::from_element(n + 1, n + 1, f64::NAN)
        } else if norm <= LARGEST_UNSCALED_NORM {
            augmented.exp()
        } else {
            let squarings = (norm / LARGEST_UNSCALED_NORM).log2().ceil() as i32;
            let mut e = (augmented * 2f64.powi(-squarings)).exp();
            for _ in 0..squarings {
                e = &e * &e;
            }
            e
        };
        (e.view((0, 0), (n, n)).into_owned(), e.view((0, n), (n, 1)).column(0).into_owned())
    }
}

/// The largest one-norm of `A t` handed to nalgebra's exponential as it is: far above any
/// ordinary model's (Wood-Berry's is 1), far below where its powers overflow.
const LARGEST_UNSCALED_NORM: f64 = 1024.0;

/// The companion matrix of a monic polynomial (highest power first), whose eigenvalues are
/// its roots: ones above the diagonal, the negated coefficients in the last row.
fn companion(monic: &[f64]) -> DMatrix<f64> {
    let n = monic.len() - 1;
    let mut a = DMatrix::zeros(n, n);
    for i in 0..n.saturating_sub(1) {
        a[(i, i + 1)] = 1.0;
    }
    for j in 0..n {
        a[(n - 1, j)] = -monic[n - j];
    }
    a
}

/// The roots of a polynomial (highest power first, leading coefficient non-zero).
pub(crate) fn roots(poly: &[f64]) -> Vec<Complex<f64>> {
    if poly.len() < 2 {
        return Vec::new();
    }
    let monic: Vec<f64> = poly.iter().map(|c| c / poly[0]).collect();
    companion(&monic).complex_eigenvalues().iter().copied().collect()
}

/// `det(zI − e^{A ts})` from the continuous poles: the eigenvalues of `e^{A ts}` are `e^{λ ts}`,
/// and mapping the poles keeps the discrete denominator as exact as the poles themselves.
fn discrete_characteristic_polynomial(a: &DMatrix<f64>, ts: f64) -> Vec<f64> {
    if a.nrows() == 0 {
        return vec![1.0];
    }
    let poles: Vec<Complex<f64>> = a.complex_eigenvalues().iter().map(|lambda| (lambda * ts).exp()).collect();
    let mut poly = vec![Complex::new(1.0, 0.0)];
    for pole in poles {
        poly.push(Complex::new(0.0, 0.0));
        for i in (1..poly.len()).rev() {
            let previous = poly[i - 1];
            poly[i] -= pole * previous;
        }
    }
    // Poles come in conjugate pairs, so the imaginary parts are rounding noise.
    poly.iter().map(|c| c.re).collect()
}

/// `z^m · p`: the same coefficients followed by `m` zeros (highest power first).
fn shift_up(p: &[f64], m: usize) -> Vec<f64> {
    let mut out = p.to_vec();
    out.resize(p.len() + m, 0.0);
    out
}

/// Sum of polynomials (highest power first) of different lengths, aligned at the constant term.
fn sum_aligned_low(terms: &[Vec<f64>]) -> Vec<f64> {
    let len = terms.iter().map(Vec::len).max().unwrap_or(0);
    let mut sum = vec![0.0; len];
    for term in terms {
        let offset = len - term.len();
        for (s, c) in sum[offset..].iter_mut().zip(term) {
            *s += c;
        }
    }
    sum
}

/// Removes common factors of `z` (shared trailing zeros) and leading zeros of `num`.
fn cancel_and_trim(mut num: Vec<f64>, mut den: Vec<f64>) -> (Vec<f64>, Vec<f64>) {
    let num_start = num.iter().position(|&c| c != 0.0);
    let Some(num_start) = num_start else {
        return (Vec::new(), vec![1.0]);
    };
    num.drain(..num_start);
    while num.len() > 1 && den.len() > 1 && num.last() == Some(&0.0) && den.last() == Some(&0.0) {
        num.pop();
        den.pop();
    }
    (num, den)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * (1.0 + b.abs())
    }

    #[test]
    fn augmented_exponential_matches_closed_form_for_a_complex_pair() {
        // s² + 2ζω s + ω² with ζ = 0.3, ω = 2: underdamped, the hard case for Padé.
        let (zeta, omega) = (0.3, 2.0);
        let real = ContinuousRealisation::new(&[omega * omega], &[1.0, 2.0 * zeta * omega, omega * omega])
            .expect("non-zero numerator");
        let t = 0.7;
        let (phi, gamma) = real.sampled(t);
        let sigma = zeta * omega;
        let wd = omega * (1.0 - zeta * zeta).sqrt();
        let decay = (-sigma * t).exp();
        let (s, c) = (wd * t).sin_cos();
        // Companion form x = [y/ω², ẏ/ω²]: Φ from the free response, Γ from the step response.
        let expected_phi = [
            [decay * (c + sigma / wd * s), decay * s / wd],
            [-decay * omega * omega * s / wd, decay * (c - sigma / wd * s)],
        ];
        for i in 0..2 {
            for j in 0..2 {
                assert!(close(phi[(i, j)], expected_phi[i][j], 1e-14), "Φ[{i}{j}] = {}", phi[(i, j)]);
            }
        }
        let step = 1.0 - decay * (c + sigma / wd * s);
        assert!(close(gamma[0] * omega * omega, step, 1e-14));
        assert!(close(gamma[1], decay * s / wd, 1e-14));
    }

    #[test]
    fn a_lag_far_faster_than_the_sample_time_samples_to_its_static_gain() {
        // τ from below the sample time to the smallest normal number: e^{-t/τ} and the step
        // response after one sample, 1 − e^{-t/τ}, in closed form.
        for tau in [0.1, 1e-3, 1e-20, 1e-50, 1e-150, 1e-300, f64::MIN_POSITIVE] {
            let real = ContinuousRealisation::new(&[1.0 / tau], &[1.0, 1.0 / tau]).expect("non-zero numerator");
            let (phi, gamma) = real.sampled(1.0);
            let decay = (-1.0 / tau).exp();
            assert!(close(phi[(0, 0)], decay, 1e-13), "τ = {tau}: Φ = {}", phi[(0, 0)]);
            assert!(close(real.c[0] * gamma[0], 1.0 - decay, 1e-12), "τ = {tau}: step {}", real.c[0] * gamma[0]);
        }
    }

    #[test]
    fn a_realisation_no_float_can_hold_samples_to_nan() {
        let real = ContinuousRealisation::new(&[1.0], &[f64::MIN_POSITIVE, 1.0]).expect("non-zero numerator");
        let (phi, gamma) = real.sampled(1e10);
        assert!(phi[(0, 0)].is_nan() && gamma[0].is_nan());
    }

    #[test]
    fn delay_split_snaps_decimal_rounding_to_whole_samples() {
        assert_eq!(split_delay(0.3, 0.1), (3, None));
        assert_eq!(split_delay(0.0, 1.0), (0, None));
        let (whole, fraction) = split_delay(2.5, 1.0);
        assert_eq!(whole, 2);
        assert!(close(fraction.expect("half a sample"), 0.5, 1e-15));
    }

    #[test]
    fn first_order_lag_samples_to_the_textbook_coefficients() {
        let block = zoh_block(&Submodel::fopdt(2.0, 4.0, 0.0), 1.0).expect("non-zero gain");
        let a = (-0.25f64).exp();
        let (num, den) = block.transfer_function();
        assert_eq!(den.len(), 2);
        assert!(close(den[1], -a, 1e-15));
        assert_eq!(num.len(), 1);
        assert!(close(num[0], 2.0 * (1.0 - a), 1e-15));
    }

    #[test]
    fn biproper_submodel_keeps_its_direct_term_on_the_delayed_tap() {
        // (3s + 1)/(s + 1) = 3 − 2/(s + 1) with a fractional dead time of 0.4 samples.
        let sub = Submodel::Rational(super::super::Rational { num: vec![3.0, 1.0], den: vec![1.0, 1.0], delay: 0.4 });
        let block = zoh_block(&sub, 1.0).expect("non-zero numerator");
        assert_eq!(block.feedthrough.0, 1);
        assert!(close(block.feedthrough.1, 3.0, 1e-15));
        assert_eq!(block.max_tap(), 1);
        let (num, den) = block.transfer_function();
        // Nothing at k = 0; at k = 1 the impulse has passed the delay: y(1) = 3 − 2(1 − e^−0.6).
        assert_eq!(den.len(), num.len() + 1);
        assert!(close(num[0], 3.0 - 2.0 * (1.0 - (-0.6f64).exp()), 1e-14));
    }

    #[test]
    fn zero_gain_and_zero_submodels_have_no_block() {
        assert!(zoh_block(&Submodel::Zero, 1.0).is_none());
        assert!(zoh_block(&Submodel::fopdt(0.0, 3.0, 1.0), 1.0).is_none());
    }

    #[test]
    fn unrealisable_input_gives_no_block_instead_of_a_panic() {
        let improper =
            Submodel::Rational(super::super::Rational { num: vec![1.0, 0.0, 1.0], den: vec![1.0, 1.0], delay: 0.0 });
        assert!(zoh_block(&improper, 1.0).is_none());
        assert!(zoh_block(&Submodel::fopdt(1.0, f64::NAN, 1.0), 1.0).is_none());
        assert!(zoh_block(&Submodel::fopdt(1.0, 2.0, -1.0), 1.0).is_none());
        assert!(zoh_block(&Submodel::fopdt(1.0, 2.0, 1.0), 0.0).is_none());
    }
}
