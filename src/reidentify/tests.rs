use super::responses::simulate_response;
use super::*;
use crate::linalg::dot;
use crate::plant::wood_berry;

/// Wood-Berry under a rich open-loop excitation, with the plant's row 1 perturbed.
fn row_one_data(p11: Perturbation, p12: Perturbation, noise: f64) -> (TfMatrix, Vec<f64>, Signals) {
    row_data(1500, p11, p12, noise)
}

/// As [`row_one_data`], `n` samples long.
fn row_data(n: usize, p11: Perturbation, p12: Perturbation, noise: f64) -> (TfMatrix, Vec<f64>, Signals) {
    use rand::{Rng, SeedableRng};
    let model = wood_berry();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let level = |rng: &mut rand_chacha::ChaCha8Rng| if rng.random::<bool>() { 0.2 } else { -0.2 };
    let mut u = vec![vec![0.0; n], vec![0.0; n]];
    for ch in &mut u {
        let mut value = 0.0;
        for (k, x) in ch.iter_mut().enumerate() {
            if k % 40 == 0 {
                value = level(&mut rng);
            }
            *x = value;
        }
    }
    let u = Signals::from_channels(u).expect("equal lengths by construction");
    let plant = model
        .with_submodel(0, 0, model.submodel(0, 0).perturbed(&p11).unwrap())
        .and_then(|m| m.with_submodel(0, 1, m.submodel(0, 1).perturbed(&p12).unwrap()))
        .unwrap();
    let mut y = plant.discretise().simulate(&u).channel(0).to_vec();
    for v in &mut y {
        *v += noise * (rng.random::<f64>() - 0.5);
    }
    (model, y, u)
}

#[test]
fn noise_free_row_recovers_gain_tau_and_fractional_delay() {
    let p11 = Perturbation { gain_factor: 0.7692, tau_factor: 1.6, added_delay: 2.5 };
    let p12 = Perturbation::default();
    let (model, y, u) = row_one_data(p11, p12, 0.0);
    let problem = RowProblem::new(&model, 0, &y, &u, 0..y.len());
    let fit = problem.fit(&[], None, &RowFitSettings::default()).unwrap();
    let got = fit.perturbations[0];
    assert!((got.gain_factor - 0.7692).abs() < 1e-6, "{got:?}");
    assert!((got.tau_factor - 1.6).abs() < 1e-6, "{got:?}");
    assert!((got.added_delay - 2.5).abs() < 1e-5, "{got:?}");
    let other = fit.perturbations[1];
    assert!((other.gain_factor - 1.0).abs() < 1e-6 && other.added_delay.abs() < 1e-5, "{other:?}");
    assert!(fit.rss < 1e-12, "rss {}", fit.rss);
}

#[test]
fn levels_that_jump_at_the_breaks_are_fitted_with_the_submodels() {
    // A load that stepped twice, its transients left out of the rows: the row's level is
    // unknown after each break, and a noise-free row still gives the plant's parameters back.
    let p11 = Perturbation { gain_factor: 1.25, tau_factor: 0.8, added_delay: 1.0 };
    let (model, mut y, u) = row_one_data(p11, Perturbation::default(), 0.0);
    let (breaks, levels) = ([500, 1100], [0.3, -0.45]);
    for (k, v) in y.iter_mut().enumerate() {
        *v += 0.1 + breaks.iter().zip(levels).filter(|(b, _)| k >= **b).map(|(_, l)| l).sum::<f64>();
    }
    let rows = Samples::range(0..y.len()).without(&[500..540, 1100..1140]);
    let problem = RowProblem::new(&model, 0, &y, &u, rows.clone()).with_level_breaks(&breaks);
    let fit = problem.fit(&[], None, &RowFitSettings::default()).unwrap();
    let got = fit.perturbations[0];
    assert!((got.gain_factor - 1.25).abs() < 1e-6 && (got.tau_factor - 0.8).abs() < 1e-6, "{got:?}");
    assert!((got.added_delay - 1.0).abs() < 1e-5, "{got:?}");
    assert!(fit.rss < 1e-12, "rss {}", fit.rss);
    // Two levels beyond the offset, counted as parameters.
    let without = RowProblem::new(&model, 0, &y, &u, rows.clone()).fit(&[], None, &RowFitSettings::default()).unwrap();
    assert_eq!(fit.n_params, without.n_params + 2);
    assert!(without.rss > 1.0, "a single offset cannot follow the steps: {}", without.rss);
    // The prediction carries the levels, on every row.
    assert!(rows.iter().all(|k| (fit.prediction[k] - y[k]).abs() < 1e-6));
    // A level whose stretch holds no row is not estimated: rows that end before the second break.
    let early = RowProblem::new(&model, 0, &y, &u, rows.within(0..1000)).with_level_breaks(&breaks);
    let fit = early.fit(&[], None, &RowFitSettings::default()).unwrap();
    assert_eq!(fit.n_params, without.n_params + 1);
    assert!(fit.rss < 1e-12, "rss {}", fit.rss);
}

#[test]
fn holding_a_wrong_submodel_costs_far_more_than_holding_a_right_one() {
    let p11 = Perturbation { gain_factor: 1.3, ..Perturbation::default() };
    let (model, y, u) = row_one_data(p11, Perturbation::default(), 0.01);
    let problem = RowProblem::new(&model, 0, &y, &u, 0..y.len());
    let settings = RowFitSettings::default();
    let full = problem.fit(&[], None, &settings).unwrap();
    let hold_wrong = problem.fit(&[0], Some(&full.perturbations), &settings).unwrap();
    let hold_right = problem.fit(&[1], Some(&full.perturbations), &settings).unwrap();
    assert!(hold_wrong.rss > 100.0 * full.rss);
    assert!(hold_right.rss < 1.05 * full.rss);
    let se = full.std_errors[0].unwrap();
    assert!(se.gain_factor > 0.0 && se.gain_factor < 0.01, "{se:?}");
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| f64::max(m, x.abs()))
}

/// Free submodel `j`'s response at `d` over the problem's samples.
fn response_at(problem: &RowProblem<'_>, j: usize, d: Dynamics) -> Vec<f64> {
    let mut x = vec![0.0; problem.target.len()];
    simulate_response(problem, j, d, &mut x);
    x
}

#[test]
fn analytic_jacobian_columns_match_finite_differences_of_the_response() {
    let (model, y, u) = row_one_data(Perturbation::default(), Perturbation::default(), 0.0);
    let problem = RowProblem::new(&model, 0, &y, &u, 0..y.len());
    let freedom = vec![Freedom::Free { with_tau: true }; 2];
    // G11 with a fractional dead time (smooth), G12 at a whole sample (a kink).
    let start = [
        Perturbation { gain_factor: 1.1, tau_factor: 1.3, added_delay: 0.4 },
        Perturbation { gain_factor: 0.9, tau_factor: 0.8, added_delay: 1.0 },
    ];
    let state = FitState::new(&problem, freedom, Some(&start), problem.rows.clone(), 7, None);
    assert_eq!(state.current.segment[0].map(|s| s.at_kink), Some(false));
    assert_eq!(state.current.segment[1].map(|s| s.at_kink), Some(true));
    let h = 1e-6;
    for j in 0..2 {
        let d = state.dynamics[j];
        let up = response_at(&problem, j, Dynamics { ln_tau: d.ln_tau + h, ..d });
        let down = response_at(&problem, j, Dynamics { ln_tau: d.ln_tau - h, ..d });
        let later = response_at(&problem, j, Dynamics { delay: d.delay + h, ..d });
        let earlier = response_at(&problem, j, Dynamics { delay: d.delay - h, ..d });
        let base = response_at(&problem, j, d);
        assert_eq!(base, state.current.x[j], "the response of the columns is the response");
        // The derivatives the linearisation takes block by block, here in one block.
        let n = base.len();
        let lag = state.current.lags[j].expect("both submodels are first-order lags");
        let (mut d_ln_tau, mut d_delay, mut below) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        lag.sensitivities(u.channel(j), &state.current.x[j]).fill(0, n, &mut d_ln_tau, &mut d_delay, Some(&mut below));
        let (scale_tau, scale_delay) = (max_abs(&d_ln_tau), max_abs(&d_delay));
        for k in 0..n {
            let central = (up[k] - down[k]) / (2.0 * h);
            assert!((d_ln_tau[k] - central).abs() <= 1e-6 * scale_tau, "d/d ln f, input {j}, k {k}");
            let forward = (later[k] - base[k]) / h;
            assert!((d_delay[k] - forward).abs() <= 1e-5 * scale_delay, "d/d delay, input {j}, k {k}");
            if j == 1 {
                let backward = (base[k] - earlier[k]) / h;
                assert!((below[k] - backward).abs() <= 1e-5 * scale_delay, "from below, k {k}");
            }
        }
    }
}

#[test]
fn shifted_grid_points_equal_directly_simulated_responses() {
    let (model, y, u) = row_one_data(Perturbation::default(), Perturbation::default(), 0.0);
    let problem = RowProblem::new(&model, 0, &y, &u, 0..y.len());
    let settings = RowFitSettings::default();
    let grid = problem.start_grid(&settings);
    for (j, input) in grid.iter().enumerate() {
        // Every added dead time on the grid that keeps the total non-negative, at every
        // time-constant factor.
        let lowest = -model.submodel(0, j).delay();
        let delays = settings.delay_grid_samples.clone().filter(|&a| f64::from(a) >= lowest).count();
        assert_eq!(input.points.len(), delays * settings.tau_grid.len());
        for point in &input.points {
            let direct = response_at(&problem, j, point.dynamics);
            let mut shifted = vec![0.0; direct.len()];
            input.shifted(point).write_into(&mut shifted);
            let scale = max_abs(&direct);
            for (k, (a, b)) in shifted.iter().zip(&direct).enumerate() {
                assert!((a - b).abs() <= 1e-12 * scale, "input {j}, {:?}, k {k}", point.dynamics);
            }
            assert!((point.square - dot(&direct, &direct)).abs() <= 1e-9 * point.square);
        }
    }
}

#[test]
fn a_long_record_fitted_on_a_leading_subset_reaches_the_full_data_optimum() {
    let p11 = Perturbation { gain_factor: 0.8, tau_factor: 1.2, added_delay: 1.0 };
    let (model, y, u) = row_data(8000, p11, Perturbation::default(), 0.05);
    let problem = RowProblem::new(&model, 0, &y, &u, 0..y.len());
    let whole = RowFitSettings { subset_rows: usize::MAX, ..RowFitSettings::default() };
    let subset = RowFitSettings { subset_rows: 2000, ..RowFitSettings::default() };
    let exact = problem.fit(&[], None, &whole).expect("enough samples");
    let fast = RowProblem::new(&model, 0, &y, &u, 0..y.len()).fit(&[], None, &subset).expect("enough samples");
    // Both are the full data's optimum: the same RSS to well within the F tests'
    // resolution, estimates within a small fraction of their standard errors.
    let sigma2 = exact.noise_variance();
    assert_eq!(fast.n_rows, y.len());
    assert!((fast.rss - exact.rss).abs() <= 0.01 * sigma2, "{} vs {}", fast.rss, exact.rss);
    for j in 0..2 {
        let (a, b, se) = (fast.perturbations[j], exact.perturbations[j], exact.std_errors[j].expect("free"));
        assert!((a.gain_factor - b.gain_factor).abs() <= 0.2 * se.gain_factor, "{a:?} vs {b:?}");
        assert!((a.tau_factor - b.tau_factor).abs() <= 0.2 * se.tau_factor, "{a:?} vs {b:?}");
    }
    let held = problem.fit_best_of(&[1], &[Some(&exact.perturbations), None], &whole).expect("enough samples");
    let held_fast = RowProblem::new(&model, 0, &y, &u, 0..y.len())
        .fit_best_of(&[1], &[Some(&exact.perturbations), None], &subset)
        .expect("enough samples");
    assert!((held_fast.rss - held.rss).abs() <= 0.01 * sigma2, "{} vs {}", held_fast.rss, held.rss);
}

#[test]
fn the_best_of_several_starts_is_the_lowest_of_their_fits() {
    let p11 = Perturbation { gain_factor: 1.2, added_delay: 3.0, ..Perturbation::default() };
    let (model, y, u) = row_one_data(p11, Perturbation::default(), 0.01);
    let problem = RowProblem::new(&model, 0, &y, &u, 0..y.len());
    let settings = RowFitSettings::default();
    // A start far off and the grid: the two fits end a rounding apart, and the best of
    // them is the lower one exactly.
    let wrong = [Perturbation { gain_factor: -0.5, tau_factor: 0.2, added_delay: 7.0 }; 2];
    let warm = problem.fit(&[1], Some(&wrong), &settings).expect("enough samples");
    let cold = problem.fit(&[1], None, &settings).expect("enough samples");
    let best = problem.fit_best_of(&[1], &[Some(&wrong), None], &settings).expect("enough samples");
    assert_eq!(best.rss, warm.rss.min(cold.rss));
    assert!((best.perturbations[0].added_delay - 3.0).abs() < 0.05, "{:?}", best.perturbations[0]);
}

#[test]
fn a_second_order_structure_is_fitted_through_the_general_sampling() {
    let model = wood_berry();
    let Submodel::Fopdt(f) = *model.submodel(0, 0) else { panic!("Wood-Berry is first order") };
    let shape = Submodel::Rational(crate::plant::Rational {
        num: vec![f.gain],
        den: vec![4.0 * 12.7, 16.7, 1.0],
        delay: f.delay,
    });
    let structure = model.with_submodel(0, 0, shape.clone()).expect("a stable second-order lag");
    let p11 = Perturbation { gain_factor: 0.9, tau_factor: 1.25, added_delay: 1.5 };
    let (_, _, u) = row_one_data(Perturbation::default(), Perturbation::default(), 0.0);
    let plant = structure.with_submodel(0, 0, shape.perturbed(&p11).expect("valid")).expect("stable");
    let y = plant.discretise().simulate(&u).channel(0).to_vec();
    let base = RowProblem::new(&model, 0, &y, &u, 0..y.len());
    let fit = base.with_structure(&structure).fit(&[], None, &RowFitSettings::default()).expect("enough samples");
    let got = fit.perturbations[0];
    assert!((got.gain_factor - 0.9).abs() < 1e-4, "{got:?}");
    assert!((got.tau_factor - 1.25).abs() < 1e-4, "{got:?}");
    assert!((got.added_delay - 1.5).abs() < 1e-3, "{got:?}");
}
