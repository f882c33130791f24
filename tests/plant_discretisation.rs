//! The plant room against an outside reference (python-control's ZOH sampling, in
//! tests/fixtures/discretisation.json) and against truths that hold for any exact ZOH model.

use mpmscope::plant::{DiscreteModel, DiscreteTf, Rational, Submodel, TfMatrix, discretise, ogunnaike_ray, wood_berry};
use mpmscope::signal::Signals;
use nalgebra::DMatrix;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;

const TOLERANCE: f64 = 1e-9;

struct Case {
    name: String,
    submodel: Submodel,
    num: Option<Vec<f64>>,
    den: Option<Vec<f64>>,
    step: Vec<f64>,
}

fn numbers(value: &Value) -> Vec<f64> {
    value.as_array().expect("fixture arrays are arrays").iter().map(|v| v.as_f64().expect("numbers")).collect()
}

fn fixture() -> (f64, Vec<Case>) {
    let text = include_str!("fixtures/discretisation.json");
    let root: Value = serde_json::from_str(text).expect("the fixture is valid JSON");
    let ts = root["ts"].as_f64().expect("ts is a number");
    let cases = root["submodels"]
        .as_array()
        .expect("submodels is an array")
        .iter()
        .map(|entry| {
            let c = &entry["continuous"];
            let delay = c["delay"].as_f64().expect("every submodel has a delay");
            let submodel = if c.get("num").is_some() {
                Submodel::Rational(Rational { num: numbers(&c["num"]), den: numbers(&c["den"]), delay })
            } else {
                Submodel::fopdt(c["gain"].as_f64().expect("gain"), c["tau"].as_f64().expect("tau"), delay)
            };
            Case {
                name: entry["name"].as_str().expect("name").to_string(),
                submodel,
                num: entry.get("discrete_num_z").map(numbers),
                den: entry.get("discrete_den_z").map(numbers),
                step: numbers(&entry["step"]),
            }
        })
        .collect();
    (ts, cases)
}

/// The fixture writes `num` without leading zeros and the dead time as trailing zeros of `den`;
/// a representation with an extra common factor of `z` is the same transfer function.
fn canonical(num: &[f64], den: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let start = num.iter().position(|&c| c != 0.0).unwrap_or(num.len());
    let mut num = num[start..].to_vec();
    let mut den = den.to_vec();
    while num.len() > 1 && num.last() == Some(&0.0) && den.last() == Some(&0.0) {
        num.pop();
        den.pop();
    }
    (num, den)
}

fn assert_close(name: &str, what: &str, got: &[f64], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{name} {what}: length {} vs {}: {got:?} vs {want:?}", got.len(), want.len());
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        assert!((g - w).abs() <= TOLERANCE, "{name} {what}[{k}]: {g} vs {w} (diff {:e})", g - w);
    }
}

#[test]
fn discretisation_reproduces_the_python_control_coefficients() {
    let (ts, cases) = fixture();
    let mut compared = 0;
    for case in &cases {
        let (Some(num), Some(den)) = (&case.num, &case.den) else { continue };
        let tf = discretise(&case.submodel, ts);
        let (got_num, got_den) = canonical(&tf.num, &tf.den);
        let (want_num, want_den) = canonical(num, den);
        assert_close(&case.name, "num", &got_num, &want_num);
        assert_close(&case.name, "den", &got_den, &want_den);
        compared += 1;
    }
    assert_eq!(compared, 5, "the fixture has coefficients for G11..G22 and the lead-lag");
}

#[test]
fn discretisation_reproduces_the_reference_step_responses() {
    let (ts, cases) = fixture();
    assert_eq!(cases.len(), 6);
    for case in &cases {
        let tf: DiscreteTf = discretise(&case.submodel, ts);
        assert_close(&case.name, "step", &tf.step_response(case.step.len()), &case.step);
    }
}

#[test]
fn every_fixture_step_response_settles_at_its_continuous_gain() {
    let (ts, cases) = fixture();
    for case in &cases {
        let tf = discretise(&case.submodel, ts);
        let gain = case.submodel.steady_state_gain();
        // 600 samples is more than 30 of the slowest time constant (18.8 min) in the fixture.
        let settled = *tf.step_response(600).last().expect("600 samples");
        assert!((settled - gain).abs() < 1e-9 * gain.abs().max(1.0), "{}: {settled} vs {gain}", case.name);
        assert!((tf.dc_gain() - gain).abs() < 1e-12 * gain.abs().max(1.0), "{}", case.name);
    }
}

#[test]
fn a_pure_delay_passes_the_step_through_unchanged_after_its_dead_time() {
    // At ts = 0.5: 4.0 is 8 whole samples; 1.25 is 2.5 samples, first seen at k = 3.
    for (delay, first_nonzero) in [(0.0, 0), (4.0, 8), (1.25, 3)] {
        let step = discretise(&Submodel::fopdt(3.5, 0.0, delay), 0.5).step_response(12);
        for (k, y) in step.iter().enumerate() {
            let want = if k >= first_nonzero { 3.5 } else { 0.0 };
            assert_eq!(*y, want, "delay {delay}, k = {k}");
        }
    }
}

fn state_space_gain(model: &DiscreteModel) -> DMatrix<f64> {
    let ss = model.realise();
    let n = ss.n_states();
    let inverse = (DMatrix::identity(n, n) - &ss.a).try_inverse().expect("a stable model has no pole at z = 1");
    &ss.c * inverse * &ss.b + &ss.d
}

#[test]
fn mimo_dc_gain_equals_the_continuous_gain_matrix() {
    for continuous in [wood_berry(), ogunnaike_ray()] {
        let model = continuous.discretise();
        let from_state_space = state_space_gain(&model);
        for (i, row) in continuous.submodels().iter().enumerate() {
            for (j, sub) in row.iter().enumerate() {
                let want = sub.steady_state_gain();
                let tol = 1e-10 * want.abs().max(1.0);
                assert!((model.dc_gain()[i][j] - want).abs() < tol, "G{}{}", i + 1, j + 1);
                assert!((from_state_space[(i, j)] - want).abs() < tol, "G{}{} from (A, B, C, D)", i + 1, j + 1);
            }
        }
    }
}

fn random_inputs(n_inputs: usize, n_samples: usize, seed: u64) -> Signals {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // Held random levels, like the PRBS setpoints the MPC turns into inputs.
    let channels = (0..n_inputs)
        .map(|_| {
            let mut level = 0.0;
            (0..n_samples)
                .map(|_| {
                    if rng.random_bool(0.2) {
                        level = rng.random_range(-1.0..1.0);
                    }
                    level
                })
                .collect()
        })
        .collect();
    Signals::from_channels(channels).expect("equal lengths")
}

fn sum_of_transfer_functions(model: &DiscreteModel, u: &Signals) -> Vec<Vec<f64>> {
    (0..model.n_outputs())
        .map(|i| {
            let mut y = vec![0.0; u.n_samples()];
            for j in 0..model.n_inputs() {
                for (acc, v) in y.iter_mut().zip(model.submodel(i, j).simulate(u.channel(j))) {
                    *acc += v;
                }
            }
            y
        })
        .collect()
}

fn mixed_rational_plant() -> TfMatrix {
    let lead_lag = |delay| Submodel::Rational(Rational { num: vec![5.0, 1.0], den: vec![2.0, 1.0], delay });
    let third_order = Submodel::Rational(Rational { num: vec![1.0, 2.0], den: vec![1.0, 3.0, 3.0, 1.0], delay: 0.3 });
    TfMatrix::new(1.0, vec![vec![lead_lag(0.0), third_order], vec![Submodel::Zero, lead_lag(2.6)]], vec![], vec![])
        .expect("a valid model")
}

#[test]
fn state_space_and_transfer_function_simulations_agree() {
    for (seed, continuous) in [(1, wood_berry()), (2, ogunnaike_ray()), (3, mixed_rational_plant())] {
        let model = continuous.discretise();
        let u = random_inputs(model.n_inputs(), 500, seed);
        let y = model.simulate(&u);
        assert_eq!((y.n_channels(), y.n_samples()), (model.n_outputs(), 500));
        let expected = sum_of_transfer_functions(&model, &u);
        for (i, want) in expected.iter().enumerate() {
            for (k, (got, want)) in y.channel(i).iter().zip(want).enumerate() {
                assert!((got - want).abs() < 1e-10, "seed {seed}, y{} k = {k}: {got} vs {want}", i + 1);
            }
        }
    }
}

#[test]
fn output_reacts_to_an_input_no_earlier_than_the_dead_time_allows() {
    let model = wood_berry().discretise();
    let mut u = Signals::zeros(2, 20);
    u.channel_mut(0)[5] = 1.0;
    let y = model.simulate(&u);
    // G21 has 7 min of dead time plus the lag's one sample: nothing before k = 5 + 8.
    assert!(y.channel(1)[..13].iter().all(|v| *v == 0.0));
    assert!(y.channel(1)[13] > 0.0);
    assert!(y.channel(0)[..7].iter().all(|v| *v == 0.0) && y.channel(0)[7] > 0.0);
}

#[test]
fn step_responses_are_indexed_output_input_sample() {
    let model = ogunnaike_ray().discretise();
    let steps = model.step_responses(60);
    assert_eq!((steps.len(), steps[0].len(), steps[0][0].len()), (3, 3, 60));
    for j in 0..3 {
        let mut u = Signals::zeros(3, 60);
        u.channel_mut(j).fill(1.0);
        let y = model.simulate(&u);
        for (i, row) in steps.iter().enumerate() {
            for (k, (a, b)) in row[j].iter().zip(y.channel(i)).enumerate() {
                assert!((a - b).abs() < 1e-10, "G{}{} k = {k}", i + 1, j + 1);
            }
        }
    }
}

proptest! {
    #[test]
    fn fopdt_step_response_is_the_sampled_continuous_response(
        gain in -50.0f64..50.0,
        tau in 0.01f64..100.0,
        whole in 0usize..10,
        fraction in 0.0f64..1.0,
        ts in 0.2f64..2.0,
    ) {
        let delay = (whole as f64 + fraction) * ts;
        let tf = discretise(&Submodel::fopdt(gain, tau, delay), ts);
        let n = ((delay + 40.0 * tau) / ts).ceil() as usize + 2;
        let step = tf.step_response(n);
        let tol = 1e-9 * gain.abs().max(1.0);
        for (k, y) in step.iter().enumerate() {
            let t = k as f64 * ts;
            if t <= delay {
                prop_assert_eq!(*y, 0.0, "k = {}", k);
            } else {
                let want = gain * (1.0 - (-(t - delay) / tau).exp());
                prop_assert!((y - want).abs() < tol, "k = {}: {} vs {}", k, y, want);
            }
        }
        prop_assert!((step[n - 1] - gain).abs() < tol);
    }
}
