//! The default localisation on the reference closed-loop data sets (computed by the Python
//! reference, not by mpmscope).

mod common;

use common::fixture;
use mpmscope::detect::{LocaliseSettings, localise};
use mpmscope::plant::wood_berry;

#[test]
fn paper_case_flags_g11_alone_and_estimates_its_gain() {
    let data = fixture("paper_case_g11_gain.csv");
    let found = localise(&data, &wood_berry(), &LocaliseSettings::default()).unwrap();
    assert_eq!(found.flagged(), vec![(0, 0)], "{:#?}", found.tests);
    let estimate = found.tests[0][0].estimate;
    // The plant's gain is 12.8/1.3: a factor of 1/1.3 on the model's.
    assert!((estimate.gain_factor * 1.3 - 1.0).abs() < 0.01, "{estimate:?}");
    assert!((estimate.tau_factor - 1.0).abs() < 0.05, "{estimate:?}");
    assert!(estimate.added_delay.abs() < 0.2, "{estimate:?}");
}

#[test]
fn baseline_without_mismatch_flags_nothing() {
    let data = fixture("baseline_no_mismatch.csv");
    let found = localise(&data, &wood_berry(), &LocaliseSettings::default()).unwrap();
    assert!(found.flagged().is_empty(), "{:#?}", found.tests);
    for test in found.tests.iter().flatten() {
        assert!(test.detectable_gain_change > 0.0 && test.detectable_gain_change < 0.05, "{test:?}");
    }
}
