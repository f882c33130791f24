//! ARX/FIR least squares against the numpy reference (tests/fixtures/least_squares.json) and
//! against systems whose parameters are known exactly.

use mpmscope::ident::{ArxOrders, FitStatus, FittedArx, Prediction, fit_arx};
use mpmscope::signal::Signals;
use serde::Deserialize;

#[derive(Deserialize)]
struct Fixture {
    n_id: usize,
    /// samples × inputs, as numpy wrote it.
    u: Vec<Vec<f64>>,
    y: Vec<f64>,
    fits: Vec<ReferenceFit>,
}

#[derive(Deserialize)]
struct ReferenceFit {
    na: usize,
    nb: usize,
    nk: usize,
    a: Vec<f64>,
    b: Vec<Vec<f64>>,
    ppe_simulation_validation: f64,
    ppe_one_step_validation: f64,
}

fn fixture() -> (Fixture, Signals) {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/least_squares.json"))
        .expect("the fixture ships with the crate");
    let fixture: Fixture = serde_json::from_str(&text).expect("the fixture is valid JSON of this shape");
    let n_inputs = fixture.u[0].len();
    let channels = (0..n_inputs).map(|j| fixture.u.iter().map(|row| row[j]).collect()).collect();
    let u = Signals::from_channels(channels).expect("every fixture row has the same width");
    (fixture, u)
}

fn assert_close(what: &str, got: &[f64], expected: &[f64], tol: f64) {
    assert_eq!(got.len(), expected.len(), "{what}: length");
    for (i, (g, e)) in got.iter().zip(expected).enumerate() {
        assert!((g - e).abs() <= tol, "{what}[{i}]: {g} vs {e} (tolerance {tol})");
    }
}

fn reference_orders(fit: &ReferenceFit, n_inputs: usize) -> ArxOrders {
    ArxOrders::arx(fit.na, fit.nb, fit.nk, n_inputs)
}

#[test]
fn fit_arx_matches_the_numpy_reference_for_all_six_orders() {
    let (fixture, u) = fixture();
    for reference in &fixture.fits {
        let orders = reference_orders(reference, u.n_channels());
        let model = fit_arx(&fixture.y, &u, &orders, 0..fixture.n_id).expect("the fixture has enough samples");
        assert_close(&format!("{orders} a"), model.a(), &reference.a, 1e-10);
        for (j, (b, expected)) in model.b().iter().zip(&reference.b).enumerate() {
            assert_close(&format!("{orders} b{}", j + 1), b, expected, 1e-10);
        }
        assert_eq!(model.rows(), orders.first_row()..fixture.n_id);
        assert_eq!(model.status(), FitStatus::Solved, "{orders}");
    }
}

#[test]
fn validation_ppe_matches_the_reference_for_simulation_and_one_step() {
    let (fixture, u) = fixture();
    let validation = fixture.n_id..fixture.y.len();
    for reference in &fixture.fits {
        let orders = reference_orders(reference, u.n_channels());
        let model = fit_arx(&fixture.y, &u, &orders, 0..fixture.n_id).expect("the fixture has enough samples");
        let sim = model.ppe(&fixture.y, &u, validation.clone(), Prediction::Simulation).expect("valid rows");
        let one = model.ppe(&fixture.y, &u, validation.clone(), Prediction::OneStep).expect("valid rows");
        assert!((sim - reference.ppe_simulation_validation).abs() < 1e-10, "{orders}: simulation PPE {sim}");
        assert!((one - reference.ppe_one_step_validation).abs() < 1e-10, "{orders}: one-step PPE {one}");
    }
}

/// `y(k) = B/A u(k)` without noise, from a seeded white input.
fn noise_free(a: &[f64], b: &[Vec<f64>], n: usize, seed: u64) -> (Vec<f64>, Signals) {
    let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    let mut next = move || {
        // A 64-bit LCG is plenty for an excitation that only needs to be persistently exciting.
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    let channels: Vec<Vec<f64>> = b.iter().map(|_| (0..n).map(|_| next()).collect()).collect();
    let mut y = vec![0.0; n];
    for k in 0..n {
        let mut acc = 0.0;
        for (bj, uj) in b.iter().zip(&channels) {
            for (l, c) in bj.iter().enumerate() {
                if k >= l {
                    acc += c * uj[k - l];
                }
            }
        }
        for (i, ai) in a.iter().enumerate().skip(1) {
            if k >= i {
                acc -= ai * y[k - i];
            }
        }
        y[k] = acc;
    }
    (y, Signals::from_channels(channels).expect("equal lengths by construction"))
}

fn assert_recovers(model: &FittedArx, a: &[f64], b: &[Vec<f64>]) {
    assert_close("a", model.a(), a, 1e-10);
    for (got, expected) in model.b().iter().zip(b) {
        assert_close("b", got, expected, 1e-10);
    }
}

#[test]
fn arx_recovers_true_parameters_from_noise_free_data() {
    let a = [1.0, -1.2, 0.5];
    let b = vec![vec![0.0, 1.0, 0.4], vec![0.0, -0.6, 0.3]];
    let (y, u) = noise_free(&a, &b, 400, 3);
    let model = fit_arx(&y, &u, &ArxOrders::arx(2, 2, 1, 2), 0..400).expect("enough samples");
    assert_recovers(&model, &a, &b);
    assert!(model.is_stable());
    assert!(model.rss() < 1e-20, "rss {}", model.rss());
    let sim = model.simulate(&u).expect("same inputs");
    assert_close("simulation", &sim, &y, 1e-9);
}

#[test]
fn fir_recovers_a_per_input_delay_structure() {
    let a = [1.0];
    let b = vec![vec![0.0, 0.0, 0.7, -0.2], vec![0.3, 0.1]];
    let (y, u) = noise_free(&a, &b, 200, 11);
    let orders = ArxOrders { na: 0, nb: vec![2, 2], nk: vec![2, 0] };
    let model = fit_arx(&y, &u, &orders, 0..200).expect("enough samples");
    assert_recovers(&model, &a, &b);
    assert_eq!(model.poles().len(), 0);
}

mod sweep {
    use super::*;
    use mpmscope::ident::{Criterion, OrderSweep, RowStart, SelectionStatus, SweepFamily, sweep_orders};

    fn halves(fixture: &Fixture) -> (std::ops::Range<usize>, std::ops::Range<usize>) {
        (0..fixture.n_id, fixture.n_id..fixture.y.len())
    }

    #[test]
    fn per_order_sweep_rows_reproduce_the_reference_ppe() {
        let (fixture, u) = fixture();
        let (id, val) = halves(&fixture);
        let arx = OrderSweep {
            family: SweepFamily::Arx { orders: 1..=3 },
            ..OrderSweep::arx(vec![1, 1], id.clone(), val.clone())
        };
        let fir = OrderSweep::fir(vec![1, 1], id, val);
        let arx_rows = sweep_orders(&fixture.y, &u, &arx).expect("valid sweep").rows;
        let fir_rows = sweep_orders(&fixture.y, &u, &fir).expect("valid sweep").rows;
        let mut matched = 0;
        for reference in fixture.fits.iter().filter(|f| f.nk == 1) {
            let orders = reference_orders(reference, u.n_channels());
            let rows = if reference.na == 0 { &fir_rows } else { &arx_rows };
            let row = rows.iter().find(|r| r.orders == orders).expect("the sweeps cover every nk = 1 reference");
            assert!((row.ppe_simulation - reference.ppe_simulation_validation).abs() < 1e-9, "{orders}");
            assert!((row.ppe_one_step - reference.ppe_one_step_validation).abs() < 1e-9, "{orders}");
            matched += 1;
        }
        assert_eq!(matched, 5);
    }

    #[test]
    fn every_sweep_row_equals_a_separate_fit_of_that_order() {
        let (fixture, u) = fixture();
        let (id, val) = halves(&fixture);
        for sweep in
            [OrderSweep::arx(vec![1, 0], id.clone(), val.clone()), OrderSweep::fir(vec![0, 2], id.clone(), val.clone())]
        {
            let result = sweep_orders(&fixture.y, &u, &sweep).expect("valid sweep");
            for row in &result.rows {
                let model = fit_arx(&fixture.y, &u, &row.orders, id.clone()).expect("valid orders");
                let one = model.ppe(&fixture.y, &u, val.clone(), Prediction::OneStep).expect("valid rows");
                let sim = model.ppe(&fixture.y, &u, val.clone(), Prediction::Simulation).expect("valid rows");
                assert!(
                    (row.ppe_one_step - one).abs() <= 1e-9 * one.max(1.0),
                    "{}: {} vs {one}",
                    row.orders,
                    row.ppe_one_step
                );
                assert!(
                    (row.ppe_simulation - sim).abs() <= 1e-9 * sim.max(1.0),
                    "{}: {} vs {sim}",
                    row.orders,
                    row.ppe_simulation
                );
                assert_eq!(row.n_rows, model.n_rows());
                assert!((row.aic - model.criteria().aic).abs() < 1e-8, "{}", row.orders);
            }
            let chosen = &result.rows[result.chosen];
            let separate = fit_arx(&fixture.y, &u, &chosen.orders, id.clone()).expect("valid orders");
            assert_close("chosen theta", result.chosen_model.theta(), separate.theta(), 1e-9);
            assert_close(
                "chosen standard errors",
                &result.chosen_model.standard_errors(),
                &separate.standard_errors(),
                1e-9,
            );
        }
    }

    #[test]
    fn simulation_ppe_picks_the_true_order_of_the_reference_system() {
        let (fixture, u) = fixture();
        let (id, val) = halves(&fixture);
        let sweep = OrderSweep { family: SweepFamily::Arx { orders: 1..=3 }, ..OrderSweep::arx(vec![1, 1], id, val) };
        let result = sweep_orders(&fixture.y, &u, &sweep).expect("valid sweep");
        assert_eq!(result.selection, SelectionStatus::BestValid);
        assert_eq!(result.rows[result.chosen].orders, ArxOrders::arx(2, 2, 1, 2));
        assert_close("a", result.chosen_model.a(), &fixture.fits[1].a, 1e-9);
    }

    #[test]
    fn common_row_start_fits_every_order_on_the_same_equations() {
        let (fixture, u) = fixture();
        let (id, val) = halves(&fixture);
        let sweep = OrderSweep {
            row_start: RowStart::Common,
            criterion: Criterion::Bic,
            ..OrderSweep::arx(vec![1, 1], id.clone(), val)
        };
        let result = sweep_orders(&fixture.y, &u, &sweep).expect("valid sweep");
        assert!(result.rows.iter().all(|r| r.n_rows == fixture.n_id - 12));
        // The same equations by QR: the model of order 2 fitted on rows 12.. directly.
        let row = &result.rows[1];
        let model = fit_arx(&fixture.y, &u, &row.orders, 12..fixture.n_id).expect("valid orders");
        assert!((row.bic - model.criteria().bic).abs() < 1e-8, "{} vs {}", row.bic, model.criteria().bic);
        let best = result.rows.iter().map(|r| r.bic).fold(f64::INFINITY, f64::min);
        assert_eq!(result.rows[result.chosen].bic, best);
    }
}

mod recovery {
    use super::*;
    use proptest::prelude::*;

    /// Monic A with the given real poles and complex pairs (radius, angle).
    fn polynomial(real: &[f64], pairs: &[(f64, f64)]) -> Vec<f64> {
        let mut a = vec![1.0];
        let mut multiply = |factor: &[f64]| {
            let mut next = vec![0.0; a.len() + factor.len() - 1];
            for (i, x) in a.iter().enumerate() {
                for (j, f) in factor.iter().enumerate() {
                    next[i + j] += x * f;
                }
            }
            a = next;
        };
        for &p in real {
            multiply(&[1.0, -p]);
        }
        for &(r, w) in pairs {
            multiply(&[1.0, -2.0 * r * w.cos(), r * r]);
        }
        a
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn arx_recovers_random_stable_two_input_systems_exactly(
            real in proptest::collection::vec(-0.9f64..0.9, 0..3),
            pairs in proptest::collection::vec((0.1f64..0.9, 0.2f64..2.9), 0..2),
            b in proptest::collection::vec(proptest::collection::vec(-2.0f64..2.0, 1..4), 2),
            nk in proptest::collection::vec(0usize..3, 2),
            seed in any::<u64>(),
        ) {
            let a = polynomial(&real, &pairs);
            let na = a.len() - 1;
            let nb: Vec<usize> = b.iter().map(Vec::len).collect();
            let b_full: Vec<Vec<f64>> = b.iter().zip(&nk).map(|(bj, &d)| std::iter::repeat_n(0.0, d).chain(bj.iter().copied()).collect()).collect();
            let (y, u) = noise_free(&a, &b_full, 300, seed);
            let orders = ArxOrders { na, nb, nk };
            let model = fit_arx(&y, &u, &orders, 0..300).expect("300 samples cover these orders");
            prop_assert!(model.is_stable());
            for (got, want) in model.a().iter().zip(&a) {
                prop_assert!((got - want).abs() < 1e-10, "a: {:?} vs {:?}", model.a(), a);
            }
            for (got, want) in model.b().iter().zip(&b_full) {
                for (g, w) in got.iter().zip(want) {
                    prop_assert!((g - w).abs() < 1e-10, "b: {:?} vs {:?}", model.b(), b_full);
                }
            }
        }
    }
}

pub(crate) mod paper_case {
    use super::*;
    use mpmscope::ident::{OrderSweep, SweepFamily, sweep_orders};
    use std::collections::HashMap;

    /// The columns of the paper-case CSV by name.
    pub(crate) fn columns() -> HashMap<String, Vec<f64>> {
        let text =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/paper_case_g11_gain.csv"))
                .expect("the fixture ships with the crate");
        let mut lines = text.lines();
        let names: Vec<String> = lines.next().expect("a header row").split(',').map(str::to_owned).collect();
        let mut data: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
        for line in lines {
            for (column, value) in data.iter_mut().zip(line.split(',')) {
                column.push(value.parse().expect("the fixture holds numbers"));
            }
        }
        names.into_iter().zip(data).collect()
    }

    fn reference_orders(structure: &str, name: &str) -> Vec<usize> {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/paper_case_g11_gain.reference.json"
        ))
        .expect("the fixture ships with the crate");
        let json: serde_json::Value = serde_json::from_str(&text).expect("valid JSON");
        serde_json::from_value(json["analysis"][structure]["chosen_orders"][name].clone()).expect("[na, nb, nk]")
    }

    /// Step (a) of the paper: each input regressed on both setpoints. The setpoints are
    /// proportional (r2 = −r1/10), so every order above 1 is rank deficient; the chosen orders
    /// must still be the Python reference's.
    #[test]
    fn setpoint_sweeps_choose_the_reference_orders_on_the_paper_case() {
        let data = columns();
        let r = Signals::from_channels(vec![data["r1"].clone(), data["r2"].clone()]).expect("equal lengths");
        let n = r.n_samples();
        for (structure, sweep_family) in [("arx", SweepFamily::arx()), ("fir", SweepFamily::fir())] {
            for input in ["u1", "u2"] {
                let sweep =
                    OrderSweep { family: sweep_family.clone(), ..OrderSweep::arx(vec![0, 0], 0..n / 2, n / 2..n) };
                let result = sweep_orders(&data[input], &r, &sweep).expect("valid sweep");
                let chosen = &result.rows[result.chosen].orders;
                let expected = reference_orders(structure, &format!("{input}_r"));
                assert_eq!(vec![chosen.na, chosen.nb[0], chosen.nk[0]], expected, "{structure} {input}");
            }
        }
    }
}

mod rank_deficient {
    use super::*;
    use mpmscope::ident::{OrderSweep, RowStart, SweepFamily, sweep_orders};

    /// On the paper's setpoints (r1 constant over the identification half, so all its lags are
    /// one column) every sweep row, per-order or common, must equal a separate QR + SVD fit.
    #[test]
    fn sweep_rows_equal_separate_fits_when_regressors_are_collinear() {
        let data = paper_case::columns();
        let r = Signals::from_channels(vec![data["r1"].clone(), data["r2"].clone()]).expect("equal lengths");
        let y = &data["u1"];
        let n = r.n_samples();
        let (id, val) = (0..n / 2, n / 2..n);
        for family in [SweepFamily::Arx { orders: 1..=6 }, SweepFamily::Fir { orders: 1..=12 }] {
            for row_start in [RowStart::PerOrder, RowStart::Common] {
                let sweep = OrderSweep {
                    family: family.clone(),
                    row_start,
                    ..OrderSweep::arx(vec![0, 0], id.clone(), val.clone())
                };
                let result = sweep_orders(y, &r, &sweep).expect("valid sweep");
                let common_start = result.rows.last().expect("rows").orders.first_row();
                for row in &result.rows {
                    let rows = match row_start {
                        RowStart::PerOrder => id.clone(),
                        RowStart::Common => common_start..id.end,
                    };
                    let model = fit_arx(y, &r, &row.orders, rows).expect("valid orders");
                    assert_eq!(row.status, model.status(), "{}", row.orders);
                    let sim = model.ppe(y, &r, val.clone(), Prediction::Simulation).expect("valid rows");
                    assert!(
                        (row.ppe_simulation - sim).abs() <= 1e-8 * sim,
                        "{} {row_start:?}: {} vs {sim}",
                        row.orders,
                        row.ppe_simulation
                    );
                }
            }
        }
    }
}
