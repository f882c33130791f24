//! An analysis tells its caller where it has got: each stage as it begins, and each output row
//! as the structured localisation finishes testing it, with a share that only grows. The job
//! shows these as its `progress` and `stage`; the dashboard shows the words.

use mpmscope::app::{ANALYSIS_STAGES, AnalysisOptions, analysis_report};
use mpmscope::data::{CsvLimits, read_csv};
use mpmscope::plant::wood_berry;
use std::sync::Mutex;

const G11_GAIN_CSV: &str = include_str!("fixtures/paper_case_g11_gain.csv");

#[test]
fn an_analysis_reports_each_stage_and_each_tested_output_row_in_order() {
    let dataset = read_csv(G11_GAIN_CSV.as_bytes(), None, &CsvLimits::default()).unwrap();
    let heard = Mutex::new(Vec::<(f64, String)>::new());
    let report = analysis_report(dataset, &wood_berry(), &AnalysisOptions::default(), None, &|share, stage| {
        heard.lock().unwrap().push((share, stage.to_string()))
    })
    .unwrap();
    assert_eq!(report.flagged, ["G11"], "the analysis itself is the usual one");
    let heard = heard.into_inner().unwrap();
    let words: Vec<&str> = heard.iter().map(|(_, stage)| stage.as_str()).collect();
    let [prepare, testing, diagnosing, closed_loop, writing] = ANALYSIS_STAGES.map(|(_, words)| words);
    // The two rows are tested side by side: which reports first is not fixed, so the counts
    // are compared as a set, after the stage's own start.
    let mut rows_done: Vec<&str> = words[2..4].to_vec();
    rows_done.sort();
    assert_eq!(
        (words[0], words[1], rows_done, words[4], words[5], words[6]),
        (
            prepare,
            "testing every submodel (0 of 2 output rows done)",
            vec![
                "testing every submodel (1 of 2 output rows done)",
                "testing every submodel (2 of 2 output rows done)"
            ],
            diagnosing,
            closed_loop,
            writing
        ),
        "{words:#?}"
    );
    assert!(words[1].starts_with(testing));
    assert_eq!(heard.len(), 7, "data not simulated here have their closed loop on the estimate: {words:#?}");
    let shares: Vec<f64> = heard.iter().map(|(share, _)| *share).collect();
    let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
    let mut row_shares = [shares[2], shares[3]];
    row_shares.sort_by(f64::total_cmp);
    let expected =
        [0.0, ANALYSIS_STAGES[1].0, 0.35, 0.65, ANALYSIS_STAGES[2].0, ANALYSIS_STAGES[3].0, ANALYSIS_STAGES[4].0];
    let got = [shares[0], shares[1], row_shares[0], row_shares[1], shares[4], shares[5], shares[6]];
    assert!(
        got.iter().zip(expected).all(|(&a, b)| close(a, b)),
        "{got:?}: the testing stage's share moves on with each row"
    );
}
