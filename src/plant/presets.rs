//! Plants from the literature, in deviation variables, time in minutes, sampled every minute,
//! with the operating points and units their papers give.

use super::model::{OperatingPoint, Submodel, TfMatrix, TimeUnit, Units};

/// Names accepted by [`preset`].
pub const PRESET_NAMES: &[&str] = &["wood-berry", "ogunnaike-ray"];

/// The preset called `name` (one of [`PRESET_NAMES`]), `None` for any other name.
pub fn preset(name: &str) -> Option<TfMatrix> {
    match name {
        "wood-berry" => Some(wood_berry()),
        "ogunnaike-ray" => Some(ogunnaike_ray()),
        _ => None,
    }
}

/// Wood & Berry (1973), methanol–water column: inputs reflux `R` and steam `S` (lb/min),
/// outputs top and bottom compositions `XD`, `XB` (wt %). The classic G21 dead time, 7 min.
/// Its steady state: XD 96, XB 0.5 wt %, R 1.95, S 1.71 lb/min.
pub fn wood_berry() -> TfMatrix {
    let g = Submodel::fopdt;
    let model = build(
        vec![vec![g(12.8, 16.7, 1.0), g(-18.9, 21.0, 3.0)], vec![g(6.6, 10.9, 7.0), g(-19.4, 14.4, 3.0)]],
        &["R", "S"],
        &["XD", "XB"],
    );
    let units = Units {
        inputs: Some(vec!["lb/min".into(), "lb/min".into()]),
        outputs: Some(vec!["wt %".into(), "wt %".into()]),
        time: Some(TimeUnit::Minute),
    };
    let steady_state = OperatingPoint { inputs: vec![1.95, 1.71], outputs: vec![96.0, 0.5] };
    model
        .with_units(units)
        .and_then(|m| m.with_operating_point(steady_state))
        .expect("two names and two values per side of a 2×2")
}

/// The Wood-Berry feed-flow disturbance `F` (lb/min) on `XD` and `XB`, as a 2×1 matrix.
pub fn wood_berry_feed() -> TfMatrix {
    build(vec![vec![Submodel::fopdt(3.8, 14.9, 8.1)], vec![Submodel::fopdt(4.9, 13.2, 3.4)]], &["F"], &["XD", "XB"])
}

/// Ogunnaike, Lemaire, Morari & Ray (1983), "Advanced multivariable control of a pilot-plant
/// distillation column", AIChE J. 29(4) 632–640: ethanol–water column, minutes. Inputs reflux
/// flow `R`, side-stream draw `S`, reboiler steam pressure `P`; outputs overhead ethanol mole
/// fraction `XD`, side-stream ethanol mole fraction `XS`, tray-19 temperature `T19` (°C).
/// The dead times (2.6, 3.5, 1.2, 6.5, 9.2, 9.4 min) are not whole samples at `ts = 1`.
pub fn ogunnaike_ray() -> TfMatrix {
    let units = Units {
        outputs: Some(vec!["mole fraction".into(), "mole fraction".into(), "°C".into()]),
        time: Some(TimeUnit::Minute),
        ..Units::default()
    };
    let g = Submodel::fopdt;
    // 0.87(11.61s + 1)e^-s / ((3.89s + 1)(18.8s + 1)), expanded.
    let g33 = Submodel::Rational(super::model::Rational {
        num: vec![0.87 * 11.61, 0.87],
        den: vec![3.89 * 18.8, 3.89 + 18.8, 1.0],
        delay: 1.0,
    });
    let model = build(
        vec![
            vec![g(0.66, 6.7, 2.6), g(-0.61, 8.64, 3.5), g(-0.0049, 9.06, 1.0)],
            vec![g(1.11, 3.25, 6.5), g(-2.36, 5.0, 3.0), g(-0.01, 7.09, 1.2)],
            vec![g(-34.68, 8.15, 9.2), g(46.2, 10.9, 9.4), g33],
        ],
        &["R", "S", "P"],
        &["XD", "XS", "T19"],
    );
    model.with_units(units).expect("three output units for three outputs")
}

fn build(submodels: Vec<Vec<Submodel>>, inputs: &[&str], outputs: &[&str]) -> TfMatrix {
    let names = |list: &[&str]| list.iter().map(|s| (*s).to_string()).collect();
    TfMatrix::new(1.0, submodels, names(inputs), names(outputs))
        .expect("preset constants are finite, stable and consistently shaped (checked by the preset tests)")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_listed_preset_exists_and_others_do_not() {
        for name in PRESET_NAMES {
            let model = preset(name).expect("listed presets exist");
            assert_eq!(model.ts(), 1.0);
        }
        assert!(preset("wood_berry").is_none());
    }

    #[test]
    fn wood_berry_has_the_design_gains_delays_and_names() {
        let model = wood_berry();
        assert_eq!(model.inputs(), ["R", "S"]);
        assert_eq!(model.outputs(), ["XD", "XB"]);
        let gains: Vec<Vec<f64>> =
            model.submodels().iter().map(|row| row.iter().map(Submodel::steady_state_gain).collect()).collect();
        assert_eq!(gains, vec![vec![12.8, -18.9], vec![6.6, -19.4]]);
        assert_eq!(model.submodel(1, 0).delay(), 7.0);
        let point = model.operating_point().expect("the preset carries its steady state");
        assert_eq!(
            (point.inputs.as_slice(), point.outputs.as_slice()),
            ([1.95, 1.71].as_slice(), [96.0, 0.5].as_slice())
        );
        assert_eq!(model.units().time, Some(TimeUnit::Minute));
    }

    #[test]
    fn wood_berry_realisation_is_small() {
        // Shift registers 7 (R: delays 1 and 7) + 3 (S: delays 3 and 3), one lag state each.
        assert_eq!(wood_berry().discretise().n_states(), 14);
    }

    #[test]
    fn feed_disturbance_is_a_two_by_one_channel() {
        let feed = wood_berry_feed();
        assert_eq!((feed.n_outputs(), feed.n_inputs()), (2, 1));
        assert_eq!(feed.submodel(0, 0), &Submodel::fopdt(3.8, 14.9, 8.1));
        assert_eq!(feed.submodel(1, 0), &Submodel::fopdt(4.9, 13.2, 3.4));
    }

    #[test]
    fn ogunnaike_ray_g33_has_the_published_steady_state_gain_and_delay() {
        let model = ogunnaike_ray();
        assert_eq!((model.n_outputs(), model.n_inputs()), (3, 3));
        assert!((model.submodel(2, 2).steady_state_gain() - 0.87).abs() < 1e-15);
        assert_eq!(model.submodel(2, 1).delay(), 9.4);
        assert!((model.discretise().dc_gain()[2][0] + 34.68).abs() < 1e-10);
    }
}
