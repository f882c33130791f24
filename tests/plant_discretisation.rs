//! The plant room against an outside reference (python-control's ZOH sampling, in
//! tests/fixtures/discretisation.json) and against truths that hold for any exact ZOH model.

use mpmscope::plant::{DiscreteTf, Rational, Submodel, discretise};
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
