//! Is the model's structure rich enough? After the structured fit of a row, what is left over
//! is regressed on each input's own lags; a significant fit means the submodel's response has a
//! shape its structure cannot take (a second-order or S-shaped response behind a first-order
//! model, say). Such a submodel is then fitted as a second-order lag with dead time, so that its
//! misfit cannot leak into the other submodels of its row and be mistaken for their mismatch.

use std::ops::Range;

use statrs::distribution::{ContinuousCDF, FisherSnedecor};

use crate::ident::lagged_dots;
use crate::linalg::cholesky::{Cholesky, dropping_collinear};
use crate::linalg::dispatched_dot;
use crate::plant::{Fopdt, Perturbation, Rational, Submodel, TfMatrix};
use crate::reidentify::{FittedRow, ReidentifyError, RowFitSettings, RowProblem};
use crate::signal::{Samples, Signals};

/// The test of a submodel's structure: does what the row's fit leaves over follow the input's
/// lags?
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StructureTest {
    /// The F statistic of the lags against nothing.
    pub statistic: f64,
    /// Numerator (the lags) and denominator degrees of freedom.
    pub dof: (usize, usize),
    /// The statistic's p-value.
    pub p_value: f64,
    /// Whether the p-value is below the test's level: a shape the structure cannot take.
    pub significant: bool,
}

/// Lags of the input the structure test regresses on: long enough to cover the onset of a
/// process response sampled at a tenth of its time constant or finer.
const STRUCTURE_LAGS: usize = 20;

/// Second-to-first time-constant ratios tried for the richer submodel; the time constants keep
/// the model's sum, so the shape starts near the model's response.
const SECOND_ORDER_RATIOS: [f64; 6] = [0.1, 0.2, 0.35, 0.5, 0.75, 1.0];

/// Most golden-section steps refining the best grid ratio (each narrows the bracket to 0.618;
/// 40 reach 1e-8 of the bracket).
const MAX_GOLDEN_STEPS: usize = 40;

/// The refinement stops once both inner points' sums of squares are within this fraction of
/// the noise variance of the best fit: a shape error that costs less cannot lift another
/// submodel's F statistic by more than about this much, however high the signal-to-noise ratio.
const RATIO_TOLERANCE: f64 = 1e-3;

/// Most passes of golden-section search over the shapes of a row with several second-order
/// submodels, each with the others in place.
const SHAPE_PASSES: usize = 3;

/// Regresses `residual` (the row's target minus its fit, read on `rows`) on `STRUCTURE_LAGS` lags
/// of input `input` starting `delay_samples` back; an F test of the lags against nothing.
///
/// The regression uses the samples of `rows` from the oldest lag on (no padding) and is solved
/// through its normal equations, built run by run from lagged cross-products of the input in
/// `O(N)` per lag rather than per pair of lags: the test needs only the sum of squares the lags
/// explain, which does not depend on how they are combined. The input is known at every sample,
/// so a lag may reach into a gap of the residual. The residual variance the test divides by is
/// never taken below `variance_floor` (what the data can resolve, [`FittedRow::variance_floor`]).
pub fn structure_test(
    residual: &[f64],
    rows: &Samples,
    u: &Signals,
    input: usize,
    delay_samples: usize,
    alpha: f64,
    variance_floor: f64,
) -> Option<StructureTest> {
    let n = residual.len();
    let x = u.channel(input).get(..n)?;
    let nearest = delay_samples.max(1);
    let first = nearest + STRUCTURE_LAGS - 1;
    let rows = rows.within(first..n);
    // As many samples as the lags need, one per parameter and one more.
    if rows.len() < STRUCTURE_LAGS + 1
        || !rows.iter().all(|k| residual[k].is_finite())
        || !x.iter().all(|v| v.is_finite())
    {
        return None;
    }
    let lags = nearest..nearest + STRUCTURE_LAGS;
    let mut gram = vec![0.0; STRUCTURE_LAGS * STRUCTURE_LAGS];
    let mut cross = vec![0.0; STRUCTURE_LAGS];
    let mut total = 0.0;
    for run in rows.runs() {
        add(&mut gram, &lag_gram(x, nearest, STRUCTURE_LAGS, run));
        add(&mut cross, &lagged_dots(residual, 0, x, lags.clone(), run.clone()));
        total += dispatched_dot(&residual[run.clone()], &residual[run.clone()]);
    }
    let left = (total - explained_sum_of_squares(gram, &cross, STRUCTURE_LAGS)).max(0.0);
    let dof = rows.len().checked_sub(STRUCTURE_LAGS)?;
    let statistic = ((total - left).max(0.0) / STRUCTURE_LAGS as f64)
        / (left / dof as f64).max(variance_floor).max(f64::MIN_POSITIVE);
    let distribution = FisherSnedecor::new(STRUCTURE_LAGS as f64, dof as f64).ok()?;
    let p_value = distribution.sf(statistic);
    Some(StructureTest { statistic, dof: (STRUCTURE_LAGS, dof), p_value, significant: p_value < alpha })
}

fn add(total: &mut [f64], part: &[f64]) {
    total.iter_mut().zip(part).for_each(|(t, p)| *t += p);
}

/// `G[a][b] = Σ_{k ∈ rows} x[k − nearest − a] x[k − nearest − b]` for `a, b < lags`, row-major;
/// `rows.start ≥ nearest + lags − 1`. Moving both lags by one moves the summation window by
/// one sample, so only the first row needs full sums (all its lags in one pass).
fn lag_gram(x: &[f64], nearest: usize, lags: usize, rows: &Range<usize>) -> Vec<f64> {
    let (k0, k1) = (rows.start, rows.end);
    let mut gram = vec![0.0; lags * lags];
    gram[..lags].copy_from_slice(&lagged_dots(x, nearest, x, nearest..nearest + lags, rows.clone()));
    for a in 1..lags {
        for b in a..lags {
            let (i, j) = (nearest + a, nearest + b);
            gram[a * lags + b] = gram[(a - 1) * lags + b - 1] + x[k0 - i] * x[k0 - j] - x[k1 - i] * x[k1 - j];
        }
    }
    for a in 0..lags {
        for b in 0..a {
            gram[a * lags + b] = gram[b * lags + a];
        }
    }
    gram
}

/// `bᵀ G⁺ b` for the `p × p` Gram `G` of some regressors and their products `b` with a target:
/// the sum of squares the regressors explain. Equilibrated Cholesky; a regressor the earlier
/// ones explain to within `linalg::cholesky::COLLINEAR_PIVOT` is left out, as a rank-revealing
/// solve would: the Gram's rounding is far smaller, so what is left of it is not a direction
/// the data resolve.
fn explained_sum_of_squares(gram: Vec<f64>, rhs: &[f64], p: usize) -> f64 {
    let Some(cholesky) = Cholesky::equilibrated(&gram, p, dropping_collinear) else {
        return f64::NAN;
    };
    let mut z: Vec<f64> = rhs.iter().zip(cholesky.scale()).map(|(b, s)| b / s).collect();
    cholesky.solve_lower_kept(&mut z);
    z.iter().map(|v| v * v).sum()
}

/// The second-order lag with `f`'s gain and dead time, time constants summing to `f.tau` in
/// the given ratio.
fn second_order(f: &Fopdt, ratio: f64) -> Submodel {
    let (tau1, tau2) = (f.tau / (1.0 + ratio), f.tau * ratio / (1.0 + ratio));
    Submodel::Rational(Rational { num: vec![f.gain], den: vec![tau1 * tau2, tau1 + tau2, 1.0], delay: f.delay })
}

/// The row fitted with submodel `j` of `structure` replaced by the second-order shape.
#[allow(clippy::too_many_arguments)]
fn fit_shape(
    problem: &RowProblem<'_>,
    structure: &TfMatrix,
    j: usize,
    f: &Fopdt,
    ratio: f64,
    start: Option<&[Perturbation]>,
    held: &[usize],
    settings: &RowFitSettings,
) -> Option<(FittedRow, TfMatrix)> {
    // A positive second-order lag with the model's dead time is always a valid submodel, and a
    // fit that fails for lack of samples fails the same for every shape: either way there is
    // no candidate.
    let candidate = structure.with_submodel(problem.output, j, second_order(f, ratio)).ok()?;
    let fit = problem.with_structure(&candidate).fit(held, start, settings).ok()?;
    Some((fit, candidate))
}

/// Golden-section search of a time-constant ratio in `bracket` for the fit `fit(ratio, start)`
/// with the smallest RSS, from `found` (the best fit so far and its structure), each trial
/// warm-started from the best. Stops once both inner points' sums are within
/// [`RATIO_TOLERANCE`] noise variances of the best, after at most [`MAX_GOLDEN_STEPS`].
fn golden_ratio_search(
    bracket: Range<f64>,
    found: (FittedRow, TfMatrix),
    fit: impl Fn(f64, &[Perturbation]) -> Option<(FittedRow, TfMatrix)>,
) -> (FittedRow, TfMatrix) {
    let (mut a, mut b) = (bracket.start, bracket.end);
    let mut found = found;
    let golden = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..MAX_GOLDEN_STEPS {
        let (c, d) = (b - golden * (b - a), a + golden * (b - a));
        let start = found.0.perturbations.clone();
        let (at_c, at_d) = (fit(c, &start), fit(d, &start));
        let rss = |x: &Option<(FittedRow, TfMatrix)>| x.as_ref().map_or(f64::INFINITY, |(fit, _)| fit.rss);
        let (rss_c, rss_d) = (rss(&at_c), rss(&at_d));
        if rss_c < rss_d {
            b = d;
        } else {
            a = c;
        }
        for trial in [at_c, at_d].into_iter().flatten() {
            if trial.0.rss < found.0.rss {
                found = trial;
            }
        }
        if rss_c.max(rss_d) - found.0.rss < RATIO_TOLERANCE * found.0.noise_variance() {
            break;
        }
    }
    found
}

/// `held` (the row's fit with the submodels `inputs` held at the model's) with the ratio of
/// every second-order shape the structure chose searched again. The shapes were chosen with
/// every submodel free, and holding one moves the best shape of the others: a restricted fit
/// that kept the shapes would charge the held submodel with their misfit, and flag it.
pub fn refit_shapes_when_held(
    problem: &RowProblem<'_>,
    inputs: &[usize],
    held: FittedRow,
    settings: &RowFitSettings,
) -> FittedRow {
    let i = problem.output;
    let mut found = (held, problem.structure().clone());
    for k in (0..problem.model.n_inputs()).filter(|k| !inputs.contains(k)) {
        let (Submodel::Fopdt(f), Some(ratio)) = (problem.model.submodel(i, k), chosen_ratio(problem, k)) else {
            continue;
        };
        let base = found.1.clone();
        let bracket = (ratio / 2.0).max(SECOND_ORDER_RATIOS[0] / 4.0)..(ratio * 2.0).min(1.0);
        found = golden_ratio_search(bracket, found, |ratio, start| {
            fit_shape(problem, &base, k, f, ratio, Some(start), inputs, settings)
        });
    }
    found.0
}

/// The ratio of the second-order shape the structure chose for input `k`, if it chose one in
/// place of the model's first-order lag.
fn chosen_ratio(problem: &RowProblem<'_>, k: usize) -> Option<f64> {
    let (Submodel::Fopdt(_), Submodel::Rational(r)) =
        (problem.model.submodel(problem.output, k), problem.structure_submodel(k))
    else {
        return None;
    };
    // den = [τ₁τ₂, τ₁ + τ₂, 1]; the ratio is τ₂/τ₁ with τ₂ the smaller.
    let [product, sum, _] = r.den[..] else { return None };
    let root = (sum * sum - 4.0 * product).max(0.0).sqrt();
    let (tau1, tau2) = ((sum + root) / 2.0, (sum - root) / 2.0);
    (tau1 > 0.0).then(|| tau2 / tau1)
}

/// The row fitted with a first-order lag where the model has no path from input `j`: unit
/// gain (the fit scales it), the row's typical time constant (the fit scales it too) and no
/// dead time (the fit adds what the data show).
fn fit_missing_path(
    problem: &RowProblem<'_>,
    structure: &TfMatrix,
    j: usize,
    settings: &RowFitSettings,
) -> Option<(FittedRow, TfMatrix)> {
    let ts = structure.ts();
    let taus: Vec<f64> = structure.submodels()[problem.output]
        .iter()
        .filter_map(|s| match s {
            Submodel::Fopdt(f) if f.tau > 0.0 => Some(f.tau),
            _ => None,
        })
        .collect();
    let tau = if taus.is_empty() { 10.0 * ts } else { taus.iter().sum::<f64>() / taus.len() as f64 };
    let candidate = structure.with_submodel(problem.output, j, Submodel::fopdt(1.0, tau, 0.0)).ok()?;
    let fit = problem.with_structure(&candidate).fit(&[], None, settings).ok()?;
    Some((fit, candidate))
}

/// The best second-order shape for the first-order submodel `j` of `found`'s structure, with the
/// rest of the structure as it is: the ratio grid from the fit's own start, then golden-section
/// search between the grid neighbours of the best ratio, warm-started from the best fit. `None`
/// when no shape fits better than `found`.
fn search_shape(
    problem: &RowProblem<'_>,
    found: (FittedRow, TfMatrix),
    j: usize,
    settings: &RowFitSettings,
) -> Option<(FittedRow, TfMatrix)> {
    let Submodel::Fopdt(f) = *problem.model.submodel(problem.output, j) else { return None };
    if f.tau <= 0.0 {
        return None;
    }
    let (found, base) = found;
    let mut best_grid: Option<(usize, (FittedRow, TfMatrix))> = None;
    for (index, ratio) in SECOND_ORDER_RATIOS.into_iter().enumerate() {
        let to_beat = best_grid.as_ref().map_or(found.rss, |(_, (fit, _))| fit.rss);
        if let Some(trial) = fit_shape(problem, &base, j, &f, ratio, None, &[], settings)
            && trial.0.rss < to_beat
        {
            best_grid = Some((index, trial));
        }
    }
    // The grid is coarse: at a high signal-to-noise ratio the misfit of a shape a little off
    // would still leak into the row's other submodels.
    let (index, grid_best) = best_grid?;
    Some(golden_ratio_search(grid_bracket(index), grid_best, |ratio, start| {
        fit_shape(problem, &base, j, &f, ratio, Some(start), &[], settings)
    }))
}

/// The ratios between the grid neighbours of `SECOND_ORDER_RATIOS[index]`.
fn grid_bracket(index: usize) -> Range<f64> {
    let a = if index == 0 { SECOND_ORDER_RATIOS[0] / 4.0 } else { SECOND_ORDER_RATIOS[index - 1] };
    let b = SECOND_ORDER_RATIOS.get(index + 1).copied().unwrap_or(SECOND_ORDER_RATIOS[index]);
    a..b
}

/// The shapes of the submodels `shaped` (those whose structure test is significant) of a row
/// searched together: every combination of grid ratios, then golden-section search of each
/// ratio with the others in place, for as long as a pass improves the fit. Each shape was
/// first searched with the shapes searched after it still first order; their misfit then
/// looks like dead time and a slower lag, which the earlier submodel's scales absorb, so that
/// with two second-order submodels in a row the one-at-a-time search settles on near
/// first-order shapes, or on none, with dead time, time constants and gains far off. Keeps
/// `found` unless a combination fits better.
fn search_shapes_jointly(
    problem: &RowProblem<'_>,
    found: (FittedRow, TfMatrix),
    shaped: &[usize],
    settings: &RowFitSettings,
) -> (FittedRow, TfMatrix) {
    let i = problem.output;
    let lags: Vec<(usize, Fopdt)> = shaped
        .iter()
        .filter_map(|&j| match problem.model.submodel(i, j) {
            Submodel::Fopdt(f) if f.tau > 0.0 => Some((j, *f)),
            _ => None,
        })
        .collect();
    let n = SECOND_ORDER_RATIOS.len();
    let mut best = found;
    let mut best_indices = None;
    for combination in 0..n.pow(lags.len() as u32) {
        let indices: Vec<usize> = (0..lags.len()).map(|k| combination / n.pow(k as u32) % n).collect();
        let candidate = lags.iter().zip(&indices).try_fold(best.1.clone(), |structure, (&(j, f), &index)| {
            structure.with_submodel(i, j, second_order(&f, SECOND_ORDER_RATIOS[index])).ok()
        });
        let Some(candidate) = candidate else { continue };
        if let Ok(fit) = problem.with_structure(&candidate).fit(&[], None, settings)
            && fit.rss < best.0.rss
        {
            (best, best_indices) = ((fit, candidate), Some(indices));
        }
    }
    let Some(indices) = best_indices else { return best };
    for _ in 0..SHAPE_PASSES {
        let before = best.0.rss;
        for (&(j, f), &index) in lags.iter().zip(&indices) {
            let base = best.1.clone();
            best = golden_ratio_search(grid_bracket(index), best, |ratio, start| {
                fit_shape(problem, &base, j, &f, ratio, Some(start), &[], settings)
            });
        }
        if before - best.0.rss < RATIO_TOLERANCE * best.0.noise_variance() {
            break;
        }
    }
    best
}

/// What [`enrich_row`] decided for one row.
#[derive(Debug, Clone, PartialEq)]
pub struct RowStructure {
    /// The structure test of each submodel (`None`: not testable, e.g. a pure gain the fit
    /// could not move, or too few samples for the lags).
    pub tests: Vec<Option<StructureTest>>,
    /// The submodel each input is fitted in: the model's, a second-order lag where the
    /// model's first-order one cannot express the data, or a first-order lag where the model
    /// has no path.
    pub submodels: Vec<Submodel>,
}

/// The structure test of every free submodel of `fit`'s row (and of every path the model
/// lacks), on what the fit leaves.
fn structure_tests(problem: &RowProblem<'_>, fit: &FittedRow, alpha: f64) -> Vec<Option<StructureTest>> {
    let (model, i, rows, u) = (problem.model, problem.output, &problem.rows, problem.u);
    let mut residual = vec![0.0; rows.end()];
    for k in rows.iter() {
        residual[k] = problem.target[k] - fit.prediction[k];
    }
    (0..model.n_inputs())
        .map(|j| {
            let sub = model.submodel(i, j);
            // A path the model does not have is tested from the first sample on.
            if matches!(sub, Submodel::Zero) {
                return structure_test(&residual, rows, u, j, 1, alpha, fit.variance_floor);
            }
            if !fit.free[j] {
                return None;
            }
            let delay = sub.delay() + fit.perturbations[j].added_delay.min(0.0);
            structure_test(
                &residual,
                rows,
                u,
                j,
                (delay / model.ts()).floor().max(0.0) as usize,
                alpha,
                fit.variance_floor,
            )
        })
        .collect()
}

/// Tests the structure of every free submodel of `fit`'s row and gives the submodels whose
/// tests are significant a richer structure (the second-order shape that fits the row best, or
/// a path the model lacks) one at a time, the one that lowers the row's RSS most first, for as
/// long as the tests of the others, against the enriched fit, stay significant. Returns the
/// structure and the free fit in it.
pub fn enrich_row(
    problem: &RowProblem<'_>,
    fit: FittedRow,
    alpha: f64,
    settings: &RowFitSettings,
) -> Result<(RowStructure, FittedRow), ReidentifyError> {
    let model = problem.model;
    let i = problem.output;
    let tests = structure_tests(problem, &fit, alpha);
    let significant = |tests: &[Option<StructureTest>], j: usize| tests[j].is_some_and(|t| t.significant);
    let mut candidates: Vec<usize> = (0..tests.len()).filter(|&j| significant(&tests, j)).collect();
    let mut structure = model.clone();
    let mut best = fit;
    let mut shaped = Vec::new();
    // Forward selection: in closed loop the inputs are correlated, so one submodel's misfit
    // shows in the structure tests of its neighbours in the row too, at times more strongly
    // than in its own (a second-order G12 of the 3×3 column tested G11 at F 215 and itself at
    // 106). Each round gives the richer structure to the candidate whose shape lowers the
    // row's RSS most, then tests the others again against that fit: a neighbour that only
    // echoed the misfit is no longer significant and keeps the model's structure.
    let lacks_path = |j: usize| matches!(model.submodel(i, j), Submodel::Zero);
    while !candidates.is_empty() {
        let trial = |j: usize| {
            if lacks_path(j) {
                fit_missing_path(problem, &structure, j, settings).filter(|(trial, _)| trial.rss < best.rss)
            } else {
                search_shape(problem, (best.clone(), structure.clone()), j, settings)
            }
        };
        // The first of equal fits, as candidates are in input order.
        let chosen = candidates
            .iter()
            .filter_map(|&j| trial(j).map(|found| (j, found)))
            .min_by(|(_, (a, _)), (_, (b, _))| a.rss.total_cmp(&b.rss));
        let Some((j, found)) = chosen else { break };
        if !lacks_path(j) {
            shaped.push(j);
        }
        (best, structure) = found;
        let retested = structure_tests(problem, &best, alpha);
        candidates.retain(|&k| k != j && significant(&retested, k));
    }
    // What no shape of its own improved, though its test still holds, may need a neighbour's
    // shape beside it: the joint search below takes it too.
    shaped.extend(candidates.iter().filter(|&&j| !lacks_path(j)));
    // Searched one at a time, a shape may fit no better than the first-order lag while another
    // submodel's misfit is still in the row, though together they fit far better; what the
    // one-at-a-time search leaves then still has a shape the structure test sees.
    let still_shaped = || structure_tests(problem, &best, alpha).iter().any(|t| t.is_some_and(|t| t.significant));
    if shaped.len() > 1 && still_shaped() {
        (best, structure) = search_shapes_jointly(problem, (best, structure), &shaped, settings);
    }
    let submodels = structure.submodels()[i].clone();
    Ok((RowStructure { tests, submodels }, best))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ident::{ArxOrders, fit_arx};

    /// The F statistic of the same regression solved by `fit_arx` (Givens QR, rank-revealing).
    fn by_qr(residual: &[f64], u: &Signals, input: usize, delay: usize) -> f64 {
        let orders = ArxOrders { na: 0, nb: vec![STRUCTURE_LAGS], nk: vec![delay.max(1)] };
        let single = Signals::from_channels(vec![u.channel(input).to_vec()]).expect("one channel");
        let fitted = fit_arx(residual, &single, &orders, 0..residual.len()).expect("enough samples");
        let total: f64 = residual[fitted.rows()].iter().map(|r| r * r).sum();
        let dof = (fitted.n_rows() - STRUCTURE_LAGS) as f64;
        ((total - fitted.rss()) / STRUCTURE_LAGS as f64) / (fitted.rss() / dof)
    }

    fn pseudo_random(n: usize, seed: u64) -> Vec<f64> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n).map(|_| rng.random::<f64>() - 0.5).collect()
    }

    #[test]
    fn lagged_normal_equations_give_the_statistic_of_the_qr_fit() {
        let n = 800;
        // A held input (moves every fifth sample), and a residual with and without a lagged
        // response in it.
        let steps = pseudo_random(n / 5 + 1, 1);
        let held: Vec<f64> = (0..n).map(|k| steps[k / 5]).collect();
        let noise = pseudo_random(n, 2);
        let u = Signals::from_channels(vec![pseudo_random(n, 3), held.clone()]).expect("equal lengths");
        let shaped: Vec<f64> =
            (0..n).map(|k| noise[k] + if k >= 6 { 0.3 * held[k - 4] - 0.2 * held[k - 6] } else { 0.0 }).collect();
        for (residual, input, delay) in [(&noise, 0, 1), (&noise, 1, 3), (&shaped, 1, 2), (&shaped, 0, 0)] {
            let test = structure_test(residual, &(0..n).into(), &u, input, delay, 0.01, 0.0).expect("enough samples");
            let want = by_qr(residual, &u, input, delay);
            assert!((test.statistic - want).abs() <= 1e-8 * want.abs().max(1.0), "{} vs {want}", test.statistic);
        }
        let shaped_test = structure_test(&shaped, &(0..n).into(), &u, 1, 2, 0.01, 0.0).expect("enough samples");
        assert!(shaped_test.significant, "{shaped_test:?}");
    }

    #[test]
    fn a_constant_input_explains_no_more_than_one_lag_can() {
        let n = 300;
        let residual = pseudo_random(n, 4);
        let u = Signals::from_channels(vec![vec![0.7; n]]).expect("one channel");
        let test = structure_test(&residual, &(0..n).into(), &u, 0, 1, 0.01, 0.0).expect("enough samples");
        // Twenty identical lags span one direction: the explained part is the mean's.
        let rows = STRUCTURE_LAGS..n;
        let mean = residual[rows.clone()].iter().sum::<f64>() / rows.len() as f64;
        let total: f64 = residual[rows.clone()].iter().map(|r| r * r).sum();
        let explained = rows.len() as f64 * mean * mean;
        let dof = (rows.len() - STRUCTURE_LAGS) as f64;
        let want = (explained / STRUCTURE_LAGS as f64) / ((total - explained) / dof);
        assert!((test.statistic - want).abs() <= 1e-9 * want.max(1.0), "{} vs {want}", test.statistic);
    }

    #[test]
    fn too_short_or_non_finite_data_have_no_structure_test() {
        let u = Signals::from_channels(vec![pseudo_random(40, 5)]).expect("one channel");
        assert!(structure_test(&pseudo_random(40, 6), &(0..40).into(), &u, 0, 1, 0.01, 0.0).is_none());
        let mut residual = pseudo_random(40, 6);
        let long = Signals::from_channels(vec![pseudo_random(400, 5)]).expect("one channel");
        residual.extend(pseudo_random(360, 7));
        residual[100] = f64::NAN;
        assert!(structure_test(&residual, &(0..400).into(), &long, 0, 1, 0.01, 0.0).is_none());
    }
}
