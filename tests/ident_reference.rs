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
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/least_squares.json"
    ))
    .expect("the fixture ships with the crate");
    let fixture: Fixture =
        serde_json::from_str(&text).expect("the fixture is valid JSON of this shape");
    let n_inputs = fixture.u[0].len();
    let channels = (0..n_inputs)
        .map(|j| fixture.u.iter().map(|row| row[j]).collect())
        .collect();
    let u = Signals::from_channels(channels).expect("every fixture row has the same width");
    (fixture, u)
}

fn assert_close(what: &str, got: &[f64], expected: &[f64], tol: f64) {
    assert_eq!(got.len(), expected.len(), "{what}: length");
    for (i, (g, e)) in got.iter().zip(expected).enumerate() {
        assert!(
            (g - e).abs() <= tol,
            "{what}[{i}]: {g} vs {e} (tolerance {tol})"
        );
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
        let model = fit_arx(&fixture.y, &u, &orders, 0..fixture.n_id)
            .expect("the fixture has enough samples");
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
        let model = fit_arx(&fixture.y, &u, &orders, 0..fixture.n_id)
            .expect("the fixture has enough samples");
        let sim = model
            .ppe(&fixture.y, &u, validation.clone(), Prediction::Simulation)
            .expect("valid rows");
        let one = model
            .ppe(&fixture.y, &u, validation.clone(), Prediction::OneStep)
            .expect("valid rows");
        assert!(
            (sim - reference.ppe_simulation_validation).abs() < 1e-10,
            "{orders}: simulation PPE {sim}"
        );
        assert!(
            (one - reference.ppe_one_step_validation).abs() < 1e-10,
            "{orders}: one-step PPE {one}"
        );
    }
}

/// `y(k) = B/A u(k)` without noise, from a seeded white input.
fn noise_free(a: &[f64], b: &[Vec<f64>], n: usize, seed: u64) -> (Vec<f64>, Signals) {
    let mut state = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut next = move || {
        // A 64-bit LCG is plenty for an excitation that only needs to be persistently exciting.
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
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
    (
        y,
        Signals::from_channels(channels).expect("equal lengths by construction"),
    )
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
    let orders = ArxOrders {
        na: 0,
        nb: vec![2, 2],
        nk: vec![2, 0],
    };
    let model = fit_arx(&y, &u, &orders, 0..200).expect("enough samples");
    assert_recovers(&model, &a, &b);
    assert_eq!(model.poles().len(), 0);
}
