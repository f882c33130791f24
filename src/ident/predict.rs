//! Filtering kernels shared by fitted models and the order sweep. Samples before 0 are zero
//! (zero initial conditions at k = 0), as MATLAB's `sim` and `predict` assume by default.

use crate::signal::Signals;
use std::ops::Range;

/// `Σ_j B_j(q) u_j(k)` for `k` in `0..end`; `b[j][l]` multiplies `u_j(k − l)`.
///
/// By blocks of samples that stay in cache, and within a block coefficients outside and
/// samples inside, so that the inner loop is a contiguous `axpy` the compiler vectorises.
pub(crate) fn input_response(b: &[Vec<f64>], u: &Signals, end: usize) -> Vec<f64> {
    const BLOCK: usize = 2048;
    let mut out = vec![0.0; end];
    for (block, o) in out.chunks_mut(BLOCK).enumerate() {
        let k0 = block * BLOCK;
        let k1 = k0 + o.len();
        for (bj, uj) in b.iter().zip(u.channels()) {
            for (lag, &c) in bj.iter().enumerate() {
                // Samples k ≥ lag have u(k − lag); earlier ones see the zero prehistory.
                let first = k0.max(lag);
                if c == 0.0 || first >= k1 {
                    continue;
                }
                for (ok, x) in o[first - k0..].iter_mut().zip(&uj[first - lag..k1 - lag]) {
                    *ok += c * x;
                }
            }
        }
    }
    out
}

/// One-step-ahead prediction `ŷ(k) = bu(k) − Σ a_i y(k − i)` for `k` in `range`, from measured
/// past outputs; `bu` must cover `0..range.end`.
pub(crate) fn one_step(a: &[f64], bu: &[f64], y: &[f64], range: Range<usize>) -> Vec<f64> {
    let start = range.start;
    let mut out = bu[range.clone()].to_vec();
    for (i, &ai) in a.iter().enumerate().skip(1) {
        if ai == 0.0 {
            continue;
        }
        // Rows k ≥ i have a measured y(k − i); earlier ones see the zero prehistory.
        let first = start.max(i);
        if first >= range.end {
            continue;
        }
        for (o, x) in out[first - start..].iter_mut().zip(&y[first - i..range.end - i]) {
            *o -= ai * x;
        }
    }
    out
}

/// Simulation `y_s(k) = bu(k) − Σ a_i y_s(k − i)` for `k` in `0..bu.len()`: the output the
/// model gives from the inputs alone, computed in the input response's own buffer.
pub(crate) fn simulate(a: &[f64], bu: Vec<f64>) -> Vec<f64> {
    let na = a.len().saturating_sub(1);
    let mut ys = bu;
    if na == 0 {
        return ys;
    }
    let warm = na.min(ys.len());
    for k in 0..warm {
        let mut acc = ys[k];
        for i in 1..=k {
            acc -= a[i] * ys[k - i];
        }
        ys[k] = acc;
    }
    // a_na .. a_2 against ys[k − na .. k − 1]: those terms do not wait for ys(k − 1), so they
    // are summed (in two independent halves) while it is computed; only a_1 ys(k − 1) is on the
    // recursion's critical path.
    let older: Vec<f64> = a[2..].iter().rev().copied().collect();
    let half = older.len() / 2;
    for k in warm..ys.len() {
        let past = &ys[k - na..k - 1];
        let (p0, p1) = past.split_at(half);
        let (c0, c1) = older.split_at(half);
        let s0: f64 = p0.iter().zip(c0).map(|(y, c)| y * c).sum();
        let s1: f64 = p1.iter().zip(c1).map(|(y, c)| y * c).sum();
        ys[k] = (ys[k] - (s0 + s1)) - a[1] * ys[k - 1];
    }
    ys
}

/// `Σ (y(k) − ŷ(k))²` over `rows` for the one-step prediction of the model `(a, b)`, straight
/// from the samples, in blocks that stay in cache: memory `O(1)` whatever the length.
pub(crate) fn one_step_sse(a: &[f64], b: &[Vec<f64>], y: &[f64], u: &Signals, rows: Range<usize>) -> f64 {
    blocked_sum_of_squares(rows, |k0, k1, e| {
        e.copy_from_slice(&y[k0..k1]);
        // Rows k ≥ lag have the sample k − lag; earlier ones see the zero prehistory.
        let mut subtract = |c: f64, s: &[f64], lag: usize| {
            let first = k0.max(lag);
            if c != 0.0 && first < k1 {
                for (ek, x) in e[first - k0..].iter_mut().zip(&s[first - lag..k1 - lag]) {
                    *ek -= c * x;
                }
            }
        };
        for (bj, uj) in b.iter().zip(u.channels()) {
            for (lag, &c) in bj.iter().enumerate() {
                subtract(c, uj, lag);
            }
        }
        for (lag, &c) in a.iter().enumerate().skip(1) {
            subtract(-c, y, lag);
        }
    })
}

/// `Σ e²` over `rows` of a series `fill(k0, k1, e)` writes a block `k0..k1` at a time into a
/// buffer that stays in cache: memory `O(1)` whatever the length.
pub(crate) fn blocked_sum_of_squares(rows: Range<usize>, mut fill: impl FnMut(usize, usize, &mut [f64])) -> f64 {
    const BLOCK: usize = 256;
    let mut buffer = [0.0; BLOCK];
    let mut total = 0.0;
    let mut k0 = rows.start;
    while k0 < rows.end {
        let k1 = (k0 + BLOCK).min(rows.end);
        let e = &mut buffer[..k1 - k0];
        fill(k0, k1, e);
        total += e.iter().map(|v| v * v).sum::<f64>();
        k0 = k1;
    }
    total
}

/// A model as `(a, b)` polynomials: monic `a`, and per input `b[j][l]` multiplying `u_j(k − l)`.
pub(crate) type Polynomials = (Vec<f64>, Vec<Vec<f64>>);

/// Models evaluated side by side, one per lane: independent recursions interleave, so neither
/// the simulation's feedback latency nor short per-model loops bound the speed.
const LANES: usize = 4;
type Lanes = [f64; LANES];

/// The error sums of one model from [`nested_arx_errors`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct ModelErrors {
    /// `Σ (y − y_sim)²` over the validation rows (simulation from zero initial conditions).
    pub simulation: f64,
    /// `Σ (y − ŷ)²` over the validation rows, one step ahead.
    pub one_step: f64,
    /// `Σ (y − ŷ)²` over the model's own identification equations, one step ahead.
    pub fit: f64,
}

/// Simulation and one-step errors of several ARX models `(a, b)` on the same data, in one pass
/// over the samples ([`LANES`] models side by side per group) and without allocating per
/// sample: the sums a sweep needs from every order. `fit_rows[m]` are model `m`'s
/// identification equations;
/// `needs[m]` says whether its validation and its identification one-step sums are wanted
/// (the simulation always is): a group of models none of which wants one skips that work,
/// and an unwanted sum is zero.
pub(crate) fn nested_arx_errors(
    models: &[Polynomials],
    y: &[f64],
    u: &Signals,
    val: Range<usize>,
    fit_rows: &[Range<usize>],
    needs: &[(bool, bool)],
) -> Vec<ModelErrors> {
    let end = fit_rows.iter().map(|r| r.end).fold(val.end, usize::max);
    let groups: Vec<LaneGroup> = models
        .chunks(LANES)
        .zip(fit_rows.chunks(LANES))
        .zip(needs.chunks(LANES))
        .map(|((chunk, rows), wants)| LaneGroup::new(chunk, rows, wants))
        .collect();
    let mut errors = dispatch_lane_errors(groups, y, u, &val, end);
    for (e, w) in errors.iter_mut().zip(needs) {
        if !w.0 {
            e.one_step = 0.0;
        }
    }
    errors
}

/// Up to [`LANES`] models evaluated side by side, with their state over one block of samples.
struct LaneGroup {
    n_models: usize,
    na: usize,
    /// `a_1`, on the recursion's critical path.
    a_first: Lanes,
    /// `a_2 .. a_na`, oldest first (the order of `history`).
    older: Vec<Lanes>,
    /// Coefficients by lag; a model shorter than the longest has zeros.
    a_lanes: Vec<Lanes>,
    b_lanes: Vec<Vec<Lanes>>,
    /// The simulated outputs of the current block and the `na` samples before it.
    history: Vec<Lanes>,
    /// The input response of the current block.
    bu: Vec<Lanes>,
    /// Each model's wanted identification rows (empty when that sum is not wanted).
    fit_rows: Vec<Range<usize>>,
    one_step_val: bool,
    /// Simulation, validation one-step and identification one-step sums.
    sums: [Lanes; 3],
}

/// Samples per block: the block's input responses and outputs stay in the first-level cache.
const LANE_BLOCK: usize = 256;

impl LaneGroup {
    fn new(models: &[Polynomials], fit_rows: &[Range<usize>], wants: &[(bool, bool)]) -> Self {
        let na = models.iter().map(|(a, _)| a.len() - 1).max().unwrap_or(0);
        let mut a_lanes = vec![[0.0; LANES]; na];
        let mut b_lanes: Vec<Vec<Lanes>> = Vec::new();
        for (m, (a, b)) in models.iter().enumerate() {
            for (i, &c) in a.iter().enumerate().skip(1) {
                a_lanes[i - 1][m] = c;
            }
            for (j, bj) in b.iter().enumerate() {
                if b_lanes.len() <= j {
                    b_lanes.push(Vec::new());
                }
                if b_lanes[j].len() < bj.len() {
                    b_lanes[j].resize(bj.len(), [0.0; LANES]);
                }
                for (l, &c) in bj.iter().enumerate() {
                    b_lanes[j][l][m] = c;
                }
            }
        }
        // Only the rows of the wanted sums; an empty range skips the one-step work.
        let fit_rows = fit_rows.iter().zip(wants).map(|(r, w)| if w.1 { r.clone() } else { r.end..r.end }).collect();
        Self {
            n_models: models.len(),
            na,
            a_first: a_lanes.first().copied().unwrap_or([0.0; LANES]),
            older: a_lanes.iter().skip(1).rev().copied().collect(),
            a_lanes,
            b_lanes,
            history: vec![[0.0; LANES]; na + LANE_BLOCK],
            bu: vec![[0.0; LANES]; LANE_BLOCK],
            fit_rows,
            one_step_val: wants.iter().any(|w| w.0),
            sums: [[0.0; LANES]; 3],
        }
    }

    /// `B(q) u` over samples `k0..k1`, four lags at a time, so that each sample's sum is loaded
    /// and stored once per four multiply-adds and no sample waits on another.
    #[inline(always)]
    fn input_response(&mut self, u: &Signals, k0: usize, k1: usize) {
        let bu = &mut self.bu[..k1 - k0];
        bu.fill([0.0; LANES]);
        for (bl, uj) in self.b_lanes.iter().zip(u.channels()) {
            for (quad, cs) in bl.chunks(4).enumerate() {
                let lag0 = 4 * quad;
                let first = k0.max(lag0 + cs.len() - 1).min(k1);
                // The first samples of the recording see part of the zero prehistory.
                for k in k0..first {
                    for (l, c) in cs.iter().enumerate().filter(|(l, _)| k >= lag0 + l) {
                        let x = uj[k - lag0 - l];
                        for t in 0..LANES {
                            bu[k - k0][t] += c[t] * x;
                        }
                    }
                }
                if first >= k1 {
                    continue;
                }
                if let [c0, c1, c2, c3] = cs {
                    for (o, x) in bu[first - k0..].iter_mut().zip(uj[first - lag0 - 3..k1 - lag0].windows(4)) {
                        for t in 0..LANES {
                            o[t] += (c0[t] * x[3] + c1[t] * x[2]) + (c2[t] * x[1] + c3[t] * x[0]);
                        }
                    }
                } else {
                    for (l, c) in cs.iter().enumerate() {
                        for (o, x) in bu[first - k0..].iter_mut().zip(&uj[first - lag0 - l..k1 - lag0 - l]) {
                            for t in 0..LANES {
                                o[t] += c[t] * x;
                            }
                        }
                    }
                }
            }
        }
    }

    /// `y_sim(k)` for the sample `k0 + i` of the block: the older feedback terms, in two
    /// independent halves, do not wait for `y_sim(k − 1)`, which comes last.
    #[inline(always)]
    fn simulate_step(&mut self, i: usize) {
        let at = self.na + i;
        let (mut s0, mut s1) = ([0.0; LANES], [0.0; LANES]);
        let past = &self.history[at - self.na..at - self.na.min(1)];
        let half = self.older.len() / 2;
        let (p0, p1) = past.split_at(half);
        let (c0, c1) = self.older.split_at(half);
        for (c, h) in c0.iter().zip(p0) {
            for t in 0..LANES {
                s0[t] += c[t] * h[t];
            }
        }
        for (c, h) in c1.iter().zip(p1) {
            for t in 0..LANES {
                s1[t] += c[t] * h[t];
            }
        }
        let previous = if self.na > 0 { self.history[at - 1] } else { [0.0; LANES] };
        let mut sim = self.bu[i];
        for t in 0..LANES {
            sim[t] = (sim[t] - (s0[t] + s1[t])) - self.a_first[t] * previous[t];
        }
        self.history[at] = sim;
    }

    /// The error sums over the block `k0..k1` once it is simulated; then its last `na` outputs
    /// become the next block's past.
    #[inline(always)]
    fn finish_block(&mut self, y: &[f64], val: &Range<usize>, k0: usize, k1: usize) {
        let na = self.na;
        // Two partial sums in registers: one running sum would wait on the adder each sample.
        let mut partial = [[0.0; LANES]; 2];
        let first = val.start.clamp(k0, k1);
        let rows = first..val.end.clamp(first, k1);
        let (y_val, sim_val) = (&y[rows.clone()], &self.history[na + rows.start - k0..na + rows.end - k0]);
        for (i, (yk, sim)) in y_val.iter().zip(sim_val).enumerate() {
            let acc = &mut partial[i % 2];
            for t in 0..LANES {
                acc[t] += (yk - sim[t]) * (yk - sim[t]);
            }
        }
        for ((sum, p0), p1) in self.sums[0].iter_mut().zip(partial[0]).zip(partial[1]) {
            *sum += p0 + p1;
        }
        let fit_start = self.fit_rows.iter().map(|r| r.start).min().unwrap_or(k1);
        let fit_end = self.fit_rows.iter().map(|r| r.end).max().unwrap_or(0);
        for k in k0..k1 {
            let in_val = self.one_step_val && val.contains(&k);
            let in_fit = k >= fit_start && k < fit_end;
            if !(in_val || in_fit) {
                continue;
            }
            let n = na.min(k);
            let mut one = self.bu[k - k0];
            for (c, &x) in self.a_lanes[..n].iter().rev().zip(&y[k - n..k]) {
                for t in 0..LANES {
                    one[t] -= c[t] * x;
                }
            }
            for (t, predicted) in one.iter().enumerate() {
                let eo = y[k] - predicted;
                if in_val {
                    self.sums[1][t] += eo * eo;
                }
                if self.fit_rows.get(t).is_some_and(|r| r.contains(&k)) {
                    self.sums[2][t] += eo * eo;
                }
            }
        }
        let len = na + (k1 - k0);
        self.history.copy_within(len - na..len, 0);
    }

    fn errors(&self) -> impl Iterator<Item = ModelErrors> + '_ {
        (0..self.n_models).map(|t| ModelErrors {
            simulation: self.sums[0][t],
            one_step: self.sums[1][t],
            fit: self.sums[2][t],
        })
    }
}

with_avx2! {
    /// [`lane_errors`], for AVX2 where the processor has it: the kernel is bound by the number
    /// of instructions, which 256-bit lanes (one instruction per four models instead of two,
    /// broadcasts in one) roughly halve.
    fn dispatch_lane_errors(
        groups: Vec<LaneGroup>,
        y: &[f64],
        u: &Signals,
        val: &Range<usize>,
        end: usize,
    ) -> Vec<ModelErrors> => lane_errors
}

/// [`nested_arx_errors`] for every group in one pass over the samples, block by block: each
/// group's input responses first (no sample waits on another), then the recursions of all
/// groups sample by sample, so that the groups' independent feedback chains overlap and the
/// speed is bound by the arithmetic, not by the latency of one chain.
#[inline(always)]
fn lane_errors(mut groups: Vec<LaneGroup>, y: &[f64], u: &Signals, val: &Range<usize>, end: usize) -> Vec<ModelErrors> {
    let mut k0 = 0;
    while k0 < end {
        let k1 = (k0 + LANE_BLOCK).min(end);
        for g in &mut groups {
            g.input_response(u, k0, k1);
        }
        for i in 0..k1 - k0 {
            for g in &mut groups {
                g.simulate_step(i);
            }
        }
        for g in &mut groups {
            g.finish_block(y, val, k0, k1);
        }
        k0 = k1;
    }
    groups.iter().flat_map(LaneGroup::errors).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn simulation_of_a_first_order_system_follows_the_recursion() {
        // y(k) = 0.5 y(k−1) + 2 u(k−1), unit step from k = 0.
        let u = Signals::from_channels(vec![vec![1.0; 5]]).expect("one channel is never ragged");
        let bu = input_response(&[vec![0.0, 2.0]], &u, 5);
        let ys = simulate(&[1.0, -0.5], bu);
        let expected = [0.0, 2.0, 3.0, 3.5, 3.75];
        for (a, b) in ys.iter().zip(&expected) {
            assert!((a - b).abs() < 1e-15, "{ys:?}");
        }
    }

    #[test]
    fn input_response_equals_the_convolution_for_every_length() {
        let u1: Vec<f64> = (0..23).map(|k| ((k * 7 % 5) as f64) - 2.0).collect();
        let u2: Vec<f64> = (0..23).map(|k| (k as f64 * 0.4).cos()).collect();
        let u = Signals::from_channels(vec![u1.clone(), u2.clone()]).expect("equal lengths");
        let b = vec![vec![0.0, 0.5, -1.0, 2.0, 0.25, 3.0, -0.5, 1.5, 0.75, -2.0], vec![1.0, 0.0, 2.0]];
        for end in [0, 2, 5, 23] {
            let got = input_response(&b, &u, end);
            for k in 0..end {
                let mut want = 0.0;
                for (bj, uj) in b.iter().zip([&u1, &u2]) {
                    for (l, c) in bj.iter().enumerate().filter(|(l, _)| k >= *l) {
                        want += c * uj[k - l];
                    }
                }
                assert!((got[k] - want).abs() < 1e-12, "end {end}, k {k}: {} vs {want}", got[k]);
            }
        }
    }

    /// Two inputs, an output that is neither of them, and models of orders 1..=6 (two lane
    /// groups, the second partly empty).
    fn models_and_data() -> (Vec<Polynomials>, Vec<f64>, Signals) {
        let n: usize = 300;
        let u1: Vec<f64> = (0..n).map(|k| ((k * 7 % 13) as f64) - 6.0).collect();
        let u2: Vec<f64> = (0..n).map(|k| (k as f64 * 0.21).sin()).collect();
        let y: Vec<f64> = (0..n).map(|k| (k as f64 * 0.05).cos() * 3.0 + u1[k.saturating_sub(1)]).collect();
        let models = (1..=6)
            .map(|order| {
                let a = std::iter::once(1.0).chain((1..=order).map(|i| -0.5 / i as f64)).collect();
                let b = (0..2)
                    .map(|j| (0..=order).map(|l| if l == 0 { 0.0 } else { 0.3 / (l + j) as f64 }).collect())
                    .collect();
                (a, b)
            })
            .collect();
        (models, y, Signals::from_channels(vec![u1, u2]).expect("equal lengths"))
    }

    #[test]
    fn all_models_in_one_pass_equal_each_model_simulated_and_predicted_alone() {
        let (models, y, u) = models_and_data();
        let fit_rows: Vec<Range<usize>> = (1..=6).map(|n| n..200).collect();
        let errors = nested_arx_errors(&models, &y, &u, 150..300, &fit_rows, &[(true, true); 6]);
        for ((a, b), (e, rows)) in models.iter().zip(errors.iter().zip(&fit_rows)) {
            let bu = input_response(b, &u, 300);
            let sim = simulate(a, bu.clone());
            let sum = |y_hat: &[f64], range: Range<usize>| -> f64 {
                range.clone().zip(y_hat).map(|(k, v)| (y[k] - v).powi(2)).sum()
            };
            let want_sim = sum(&sim[150..300], 150..300);
            let want_one = sum(&one_step(a, &bu, &y, 150..300), 150..300);
            let want_fit = sum(&one_step(a, &bu, &y, rows.clone()), rows.clone());
            for (got, want) in [(e.simulation, want_sim), (e.one_step, want_one), (e.fit, want_fit)] {
                assert!((got - want).abs() <= 1e-12 * want, "{got} vs {want}");
            }
            assert!((one_step_sse(a, b, &y, &u, 150..300) - want_one).abs() <= 1e-12 * want_one);
            assert!((one_step_sse(a, b, &y, &u, rows.clone()) - want_fit).abs() <= 1e-12 * want_fit);
        }
    }

    #[test]
    fn unwanted_one_step_sums_are_skipped_and_the_simulation_is_not() {
        let (models, y, u) = models_and_data();
        let fit_rows: Vec<Range<usize>> = (1..=6).map(|n| n..200).collect();
        let all = nested_arx_errors(&models, &y, &u, 150..300, &fit_rows, &[(true, true); 6]);
        let needs = [(false, false), (true, false), (false, true), (false, false), (false, false), (false, false)];
        let some = nested_arx_errors(&models, &y, &u, 150..300, &fit_rows, &needs);
        for ((a, s), (val, fit)) in all.iter().zip(&some).zip(needs) {
            assert_eq!(s.simulation, a.simulation);
            assert_eq!(s.one_step, if val { a.one_step } else { 0.0 });
            assert_eq!(s.fit, if fit { a.fit } else { 0.0 });
        }
    }

    #[test]
    fn the_avx2_build_of_the_kernel_gives_the_portable_results_bit_for_bit() {
        let (models, y, u) = models_and_data();
        let fit_rows: Vec<Range<usize>> = (1..=4).map(|n| n..200).collect();
        let group = || vec![LaneGroup::new(&models[..4], &fit_rows, &[(true, true); 4])];
        let portable = lane_errors(group(), &y, &u, &(150..300), 300);
        assert_eq!(dispatch_lane_errors(group(), &y, &u, &(150..300), 300), portable);
    }

    #[test]
    fn direct_error_sums_see_the_zero_prehistory() {
        let (models, y, u) = models_and_data();
        let (a, b) = &models[5];
        let bu = input_response(b, &u, 300);
        let want: f64 = one_step(a, &bu, &y, 0..300).iter().zip(&y).map(|(p, v)| (v - p).powi(2)).sum();
        assert!((one_step_sse(a, b, &y, &u, 0..300) - want).abs() <= 1e-12 * want);
    }

    #[test]
    fn one_step_prediction_uses_measured_outputs() {
        let u = Signals::from_channels(vec![vec![1.0, 0.0, 0.0, 0.0]]).expect("one channel is never ragged");
        let y = [0.0, 10.0, 20.0, 30.0];
        let bu = input_response(&[vec![0.0, 1.0]], &u, 4);
        let yhat = one_step(&[1.0, -0.5], &bu, &y, 1..4);
        assert_eq!(yhat, vec![1.0, 5.0, 10.0]);
    }
}
