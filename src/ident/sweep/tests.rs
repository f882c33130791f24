//! Order sweeps against direct fits, and the choice of an order.

use super::fit::gram_error;
use super::*;
use crate::ident::predict;

/// A first-order response with a small deterministic disturbance to a persistently exciting
/// input.
fn data(n: usize) -> (Vec<f64>, Signals) {
    let u: Vec<f64> = (0..n).map(|k| ((k * 37 % 23) as f64 - 11.0) / 11.0).collect();
    let mut y = vec![0.0; n];
    for k in 1..n {
        y[k] = 0.8 * y[k - 1] + 0.5 * u[k - 1] + 0.01 * ((k * 17 % 13) as f64 - 6.0);
    }
    (y, Signals::from_channels(vec![u]).expect("one channel is never ragged"))
}

fn row(stable: bool, ppe: f64) -> SweepRow {
    SweepRow {
        orders: ArxOrders::arx(1, 1, 1, 1),
        n_params: 2,
        n_rows: 10,
        ppe_one_step: ppe,
        ppe_simulation: ppe,
        aic: 0.0,
        bic: 0.0,
        fpe: 0.0,
        stable,
        status: FitStatus::Solved,
    }
}

#[test]
fn selection_skips_unstable_rows_and_falls_back_only_when_none_is_valid() {
    let c = Criterion::Ppe(Prediction::Simulation);
    let rows = [row(true, 5.0), row(false, 1.0), row(true, 3.0), row(true, 3.0)];
    assert_eq!(choose(&rows, c), (2, SelectionStatus::BestValid));
    let unstable = [row(false, 5.0), row(false, f64::NAN), row(false, 2.0)];
    assert_eq!(choose(&unstable, c), (2, SelectionStatus::NoValidOrder));
    let hopeless = [row(true, f64::NAN), row(false, f64::INFINITY)];
    assert_eq!(choose(&hopeless, c), (0, SelectionStatus::NoValidOrder));
}

#[test]
fn the_sweep_says_how_many_samples_its_largest_order_needs() {
    let (y, u) = data(40);
    let sweep = OrderSweep::arx(vec![1], 0..20, 20..40);
    match sweep_orders(&y, &u, &sweep) {
        // n0 = 12, then 24 parameters plus one.
        Err(IdentError::TooFewSamples { needed, available, field, .. }) => {
            assert_eq!((needed, available, field), (37, 20, "id_rows"))
        }
        other => panic!("expected TooFewSamples, got {other:?}"),
    }
}

#[test]
fn the_sweep_checks_its_settings_before_fitting() {
    let (y, u) = data(200);
    let base = OrderSweep::arx(vec![1], 0..100, 100..200);
    let field = |sweep: OrderSweep| sweep_orders(&y, &u, &sweep).expect_err("invalid").field();
    assert_eq!(field(OrderSweep { nk: vec![1, 1], ..base.clone() }), "nk");
    assert_eq!(field(OrderSweep { family: SweepFamily::Arx { orders: 0..=3 }, ..base.clone() }), "family.orders");
    #[allow(clippy::reversed_empty_ranges)]
    let backwards = SweepFamily::Fir { orders: 5..=3 };
    assert_eq!(field(OrderSweep { family: backwards, ..base.clone() }), "family.orders");
    assert_eq!(field(OrderSweep { val_rows: 150..250, ..base.clone() }), "val_rows");
    let flat: Vec<f64> = y.iter().enumerate().map(|(k, v)| if k >= 100 { 1.0 } else { *v }).collect();
    let err = sweep_orders(&flat, &u, &base).expect_err("constant validation output");
    assert_eq!(err, IdentError::ConstantOutput { field: "val_rows" });
    let mut bad = y.clone();
    bad[7] = f64::NAN;
    assert_eq!(sweep_orders(&bad, &u, &base).expect_err("non-finite").field(), "y");
}

#[test]
fn every_criterion_chooses_the_row_with_its_lowest_score() {
    let (y, u) = data(400);
    for criterion in [Criterion::Ppe(Prediction::OneStep), Criterion::Aic, Criterion::Bic, Criterion::Fpe] {
        let sweep = OrderSweep { criterion, ..OrderSweep::arx(vec![1], 0..200, 200..400) };
        let result = sweep_orders(&y, &u, &sweep).expect("valid sweep");
        assert_eq!(result.rows.len(), 12);
        let best = result.rows.iter().filter(|r| r.stable).map(|r| r.score(criterion)).fold(f64::INFINITY, f64::min);
        assert_eq!(result.rows[result.chosen].score(criterion), best, "{criterion:?}");
        assert_eq!(result.chosen_model.orders(), &result.rows[result.chosen].orders);
    }
}

#[test]
fn a_validation_error_from_the_gram_is_the_direct_sum_within_its_round_off_estimate() {
    let (y, u) = data(300);
    let (lags, columns) = (lag_ranges(false, 6, &[1]), nested_columns(false, 6, &[1]));
    let stats = SharedStatistics::new(&[&y], &u, &lags).over(&columns, 100..300);
    let (g, rhs, _) = stats.target(0);
    let yy: f64 = y[100..300].iter().map(|v| v * v).sum();
    for theta in [vec![0.5], vec![0.5, 0.4, 0.3, 0.25], vec![0.1, -2.0, 3.0, 0.5, -0.7, 0.2]] {
        let orders = ArxOrders::fir(theta.len(), 1, 1);
        let (a, b) = polynomials(&orders, &theta);
        let direct = predict::one_step_sse(&a, &b, &y, &u, 100..300);
        let (error, bound) = gram_error(&theta, g, columns.len(), rhs, yy, 200);
        assert!((error - direct).abs() <= bound, "{error} vs {direct} (bound {bound})");
        assert!(bound < 1e-10 * direct, "{bound} vs {direct}");
    }
}

#[test]
fn fir_sweep_rows_from_sufficient_statistics_equal_separate_fits() {
    let (y, u) = data(400);
    for row_start in [RowStart::PerOrder, RowStart::Common] {
        let sweep = OrderSweep { row_start, ..OrderSweep::fir(vec![1], 0..200, 200..400) };
        let result = sweep_orders(&y, &u, &sweep).expect("valid sweep");
        for row in &result.rows {
            let start = if row_start == RowStart::Common { 200 - row.n_rows } else { 0 };
            let model = super::super::arx::fit_arx(&y, &u, &row.orders, start..200).expect("valid orders");
            let ppe = model.ppe(&y, &u, 200..400, Prediction::OneStep).expect("valid rows");
            assert!((row.ppe_one_step - ppe).abs() <= 1e-10 * ppe, "{}: {} vs {ppe}", row.orders, row.ppe_one_step);
            assert_eq!(row.ppe_simulation, row.ppe_one_step);
            assert!((row.aic - model.criteria().aic).abs() < 1e-8, "{}", row.orders);
        }
    }
}

/// Two inputs and two targets of them, the second input's first half constant (exactly
/// dependent lags there, as the paper's setpoints).
fn shared_data(n: usize) -> (Vec<Vec<f64>>, Signals) {
    let u1: Vec<f64> = (0..n).map(|k| ((k * 37 % 23) as f64 - 11.0) / 11.0).collect();
    let u2: Vec<f64> = (0..n).map(|k| if k < n / 2 { 0.5 } else { (k as f64 * 0.3).sin() }).collect();
    let targets = (0..2)
        .map(|t| {
            let mut y = vec![0.0; n];
            for k in 2..n {
                let g = 0.3 + 0.2 * t as f64;
                y[k] = 0.6 * y[k - 1] + g * u1[k - 1] - 0.4 * u2[k - 2] + 0.01 * ((k * (13 + t) % 7) as f64 - 3.0);
            }
            y
        })
        .collect();
    (targets, Signals::from_channels(vec![u1, u2]).expect("equal lengths"))
}

#[test]
fn sweeps_run_together_equal_separate_sweeps_bit_for_bit() {
    let (targets, u) = shared_data(400);
    let ys: Vec<&[f64]> = targets.iter().map(Vec::as_slice).collect();
    for row_start in [RowStart::PerOrder, RowStart::Common] {
        for family in [SweepFamily::Fir { orders: 1..=12 }, SweepFamily::Arx { orders: 1..=6 }] {
            let sweep = OrderSweep { row_start, family, ..OrderSweep::fir(vec![1, 0], 0..200, 200..400) };
            let together = sweep_orders_together(&ys, &u, &sweep).expect("valid sweeps");
            for (y, shared) in ys.iter().zip(&together) {
                assert_eq!(shared, &sweep_orders(y, &u, &sweep).expect("valid sweep"), "{:?}", sweep.family);
            }
        }
    }
}

#[test]
fn sweeps_run_together_name_the_target_that_fails() {
    let (mut targets, u) = shared_data(400);
    targets[1][300..].fill(1.0);
    targets[1][200..300].fill(1.0);
    let ys: Vec<&[f64]> = targets.iter().map(Vec::as_slice).collect();
    let sweep = OrderSweep::fir(vec![1, 0], 0..200, 200..400);
    let failure = sweep_orders_together(&ys, &u, &sweep).expect_err("a constant validation output");
    assert_eq!(failure, (1, IdentError::ConstantOutput { field: "val_rows" }));
    let short = [ys[0], &ys[1][..399]];
    assert_eq!(sweep_orders_together(&short, &u, &sweep).expect_err("ragged").0, 1);
}

#[test]
fn nested_columns_make_each_order_a_leading_block() {
    let cols = nested_columns(true, 3, &[1, 0]);
    let lags: Vec<(usize, usize)> = cols.iter().map(|c| (c.signal, c.lag)).collect();
    assert_eq!(lags, vec![(0, 1), (1, 1), (2, 0), (0, 2), (1, 2), (2, 1), (0, 3), (1, 3), (2, 2)]);
    let fir = nested_columns(false, 2, &[2]);
    assert_eq!(fir.iter().map(|c| c.lag).collect::<Vec<_>>(), vec![2, 3]);
}
