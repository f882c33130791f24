//! Measured data as plant historians export them: absolute units, timestamps, other sample
//! times, gaps. Each export is of a simulated case (the paper's: the plant's G11 gain is 0.75 ×
//! the model's) and must give the verdict the clean deviation-variable data give: the same
//! flagged set and causes, gains and time constants within 10 %, dead times within one sample.
//! The historian's record starts with the plant at rest before the first setpoint move, as a
//! record kept continuously does.

mod api_support;

use api_support::TestApp;
use mpmscope::app::{AnalysisOptions, Numerics, analysis_report};
use mpmscope::data::{
    CsvLimits, DataUnits, Dataset, PREDICTION_TOLERANCE, PrepareSettings, check_predictions, prepare, read_csv,
};
use mpmscope::detect::model_predictions;
use mpmscope::document::report::{AnalysisReport, FindingDto};
use mpmscope::plant::{Perturbation, TfMatrix, wood_berry};
use mpmscope::signal::{PAPER_BAND, PAPER_LEVELS, SetpointSpec, Signals, prbs_channels};
use mpmscope::sim::{ClosedLoopSpec, run_closed_loop};
use std::fmt::Write;
use std::ops::Range;
use std::sync::OnceLock;

/// Minutes of the paper's experiment, and of the rest before it.
const DURATION: f64 = 2000.0;
const REST: f64 = 100.0;
const G11_GAIN_FACTOR: f64 = 0.75;

/// The paper's case sampled every `ts` minutes (the model's continuous parameters, the
/// setpoints' holds as long in minutes), with `REST` minutes at rest first; with the
/// controller's `ym`, which an export may carry.
fn simulate(ts: f64) -> (TfMatrix, Dataset) {
    let model = wood_berry().with_ts(ts).unwrap();
    let g11 = model.submodel(0, 0).perturbed(&Perturbation { gain_factor: G11_GAIN_FACTOR, ..Default::default() });
    let plant = model.with_submodel(0, 0, g11.unwrap()).unwrap();
    let (rest, n) = ((REST / ts) as usize, ((REST + DURATION) / ts) as usize);
    let prbs = prbs_channels(n - rest, PAPER_BAND * ts, &PAPER_LEVELS, 11).unwrap();
    let setpoints = prbs.channels().iter().map(|ch| [vec![0.0; rest], ch.clone()].concat()).collect();
    let spec = ClosedLoopSpec {
        plant,
        setpoints: SetpointSpec::Series(Signals::from_channels(setpoints).unwrap()),
        n_samples: n,
        seed: 5,
        ..ClosedLoopSpec::for_model(model.clone())
    };
    (model, run_closed_loop(&spec).expect("the paper's loop runs").dataset)
}

fn one_minute_case() -> &'static (TfMatrix, Dataset) {
    static CASE: OnceLock<(TfMatrix, Dataset)> = OnceLock::new();
    CASE.get_or_init(|| simulate(1.0))
}

fn report(data: &Dataset, model: &TfMatrix, preparation: PrepareSettings) -> AnalysisReport {
    let options = AnalysisOptions { preparation, ..AnalysisOptions::default() };
    analysis_report(data.clone(), model, &options, None, &|_, _| {})
        .unwrap_or_else(|e| panic!("{}: {}", e.code, e.message))
}

fn clean_report() -> &'static AnalysisReport {
    static REPORT: OnceLock<AnalysisReport> = OnceLock::new();
    REPORT.get_or_init(|| {
        let (model, data) = one_minute_case();
        let report = report(data, model, PrepareSettings::default());
        assert_eq!(report.flagged, ["G11"], "the clean data find the hidden mismatch");
        assert_eq!(report.findings[0].causes.first().map(String::as_str), Some("gain"));
        report
    })
}

/// How a historian writes the record.
#[derive(Default)]
struct Export {
    /// Added to u and to y and r.
    operating_point: Option<(Vec<f64>, Vec<f64>)>,
    /// `t` as ISO timestamps from 2026-12-01T00:00, with this zone suffix.
    timestamps: Option<&'static str>,
    /// `t` as minutes (sample index × this sample time) instead of `k`.
    minutes: Option<f64>,
    /// `(column, samples)` whose cells are bad-quality markers.
    missing: Vec<(&'static str, Range<usize>)>,
    /// Write the controller's predictions `ym` too (most historians do not record them).
    predictions: bool,
    /// Round every value to this many significant digits.
    significant_digits: Option<usize>,
}

impl Export {
    fn csv(&self, data: &Dataset) -> String {
        let (u_level, y_level) = self.operating_point.clone().unwrap_or((vec![0.0; 2], vec![0.0; 2]));
        let time = if self.timestamps.is_some() || self.minutes.is_some() { "t" } else { "k" };
        let predictions = if self.predictions { ",ym1,ym2" } else { "" };
        let mut text = format!("{time},r1,r2,u1,u2,y1,y2{predictions}\n");
        let markers = ["", "Bad Input", "NaN", "I/O Timeout"];
        for k in 0..data.n_samples() {
            match (self.timestamps, self.minutes) {
                (Some(zone), _) => {
                    let minutes = k as i64;
                    let (day, hour, minute) = (1 + minutes / 1440, minutes / 60 % 24, minutes % 60);
                    write!(text, "2026-12-{day:02}T{hour:02}:{minute:02}:00{zone}").unwrap();
                }
                (None, Some(ts)) => write!(text, "{}", k as f64 * ts).unwrap(),
                (None, None) => write!(text, "{k}").unwrap(),
            }
            let mut columns = vec![
                ("r1", data.r.channel(0)[k] + y_level[0]),
                ("r2", data.r.channel(1)[k] + y_level[1]),
                ("u1", data.u.channel(0)[k] + u_level[0]),
                ("u2", data.u.channel(1)[k] + u_level[1]),
                ("y1", data.y.channel(0)[k] + y_level[0]),
                ("y2", data.y.channel(1)[k] + y_level[1]),
            ];
            if self.predictions {
                let ym = data.ym.as_ref().expect("the simulation recorded the controller's predictions");
                columns.extend([("ym1", ym.channel(0)[k] + y_level[0]), ("ym2", ym.channel(1)[k] + y_level[1])]);
            }
            for (index, (name, value)) in columns.into_iter().enumerate() {
                if self.missing.iter().any(|(column, samples)| *column == name && samples.contains(&k)) {
                    write!(text, ",{}", markers[(k + index) % markers.len()]).unwrap();
                } else if let Some(digits) = self.significant_digits {
                    write!(text, ",{value:.*e}", digits - 1).unwrap();
                } else {
                    write!(text, ",{value}").unwrap();
                }
            }
            text.push('\n');
        }
        text
    }

    fn read(&self, data: &Dataset) -> Dataset {
        read_csv(self.csv(data).as_bytes(), None, &CsvLimits::default()).expect("the export reads back")
    }
}

fn wood_berry_levels() -> (Vec<f64>, Vec<f64>) {
    let point = wood_berry().operating_point().cloned().expect("the preset carries its steady state");
    (point.inputs, point.outputs)
}

fn finding<'a>(report: &'a AnalysisReport, submodel: &str) -> &'a FindingDto {
    report
        .findings
        .iter()
        .find(|f| f.submodel == submodel)
        .unwrap_or_else(|| panic!("{submodel} in {:?}", report.flagged))
}

/// The same flagged set and causes; gains and time constants within 10 %, dead times within one
/// sample (`ts`, minutes).
fn assert_same_verdict(clean: &AnalysisReport, measured: &AnalysisReport, ts: f64) {
    assert_eq!(measured.flagged, clean.flagged, "{:?}", measured.preparation);
    for expected in &clean.findings {
        let found = finding(measured, &expected.submodel);
        assert_eq!(found.causes, expected.causes, "{}", expected.submodel);
        let (a, b) = (&found.estimate, &expected.estimate);
        let ratio = |x: Option<f64>, y: Option<f64>| x.unwrap() / y.unwrap();
        assert!((ratio(a.gain, b.gain) - 1.0).abs() < 0.1, "{}: gain {a:?} vs {b:?}", expected.submodel);
        assert!((ratio(a.tau, b.tau) - 1.0).abs() < 0.1, "{}: tau {a:?} vs {b:?}", expected.submodel);
        assert!((a.delay.unwrap() - b.delay.unwrap()).abs() <= ts, "{}: delay {a:?} vs {b:?}", expected.submodel);
    }
}

#[test]
fn absolute_units_around_the_models_operating_point_give_the_clean_verdict() {
    let (model, data) = one_minute_case();
    let export = Export { operating_point: Some(wood_berry_levels()), ..Export::default() };
    let measured = report(&export.read(data), model, PrepareSettings::default());
    assert_same_verdict(clean_report(), &measured, 1.0);
    let preparation = measured.preparation.expect("the report says how the data were read");
    let point = &preparation.operating_point;
    assert_eq!((point.units.as_str(), point.source.as_str()), ("absolute", "model"), "{}", point.reason);
    assert_eq!(point.outputs.as_deref(), Some([96.0, 0.5].as_slice()));
    assert!(
        preparation.summary.iter().any(|line| line.contains("model's operating point")),
        "{:?}",
        preparation.summary
    );
    assert_eq!(preparation.channels.outputs[0].unit.as_deref(), Some("wt %"));
}

#[test]
fn absolute_units_with_an_estimated_operating_point_give_the_clean_verdict() {
    let (model, data) = one_minute_case();
    // The model as a user might give it: the Wood-Berry submodels and nothing else.
    let bare = TfMatrix::new(1.0, model.submodels().to_vec(), vec![], vec![]).unwrap();
    let export = Export { operating_point: Some(wood_berry_levels()), ..Export::default() };
    let measured = report(&export.read(data), &bare, PrepareSettings::default());
    assert_same_verdict(clean_report(), &measured, 1.0);
    let point = measured.preparation.expect("a preparation section").operating_point;
    assert_eq!((point.units.as_str(), point.source.as_str()), ("absolute", "estimated"), "{}", point.reason);
    assert_eq!(point.estimate_window, Some([0, REST as usize]), "the rest before the first setpoint move");
    let outputs = point.outputs.unwrap();
    assert!((outputs[0] - 96.0).abs() < 0.01 && (outputs[1] - 0.5).abs() < 0.01, "{outputs:?}");
}

#[test]
fn iso_timestamps_with_and_without_a_zone_give_the_clean_verdict() {
    let (model, data) = one_minute_case();
    for zone in ["", "Z", "+01:00"] {
        let export = Export { timestamps: Some(zone), ..Export::default() };
        let measured = report(&export.read(data), model, PrepareSettings::default());
        assert_same_verdict(clean_report(), &measured, 1.0);
        let sampling = measured.preparation.unwrap().sample_time;
        assert_eq!((sampling.time_column.as_str(), sampling.data, sampling.model_resampled), ("timestamp", 1.0, false));
    }
}

#[test]
fn one_percent_of_the_samples_missing_in_runs_of_1_to_20_gives_the_clean_verdict() {
    let (model, data) = one_minute_case();
    // 21 of 2100 samples, spread over every kind of channel.
    let missing = vec![("y1", 400..401), ("u2", 812..817), ("r1", 1300..1303), ("y2", 1650..1670)];
    let n_missing: usize = missing.iter().map(|(_, run)| run.len()).sum();
    let export = Export { missing, ..Export::default() };
    let measured = report(&export.read(data), model, PrepareSettings::default());
    let gaps = &measured.preparation.as_ref().unwrap().gaps;
    assert_eq!((gaps.n_excluded, gaps.runs.len()), (n_missing, 4), "{gaps:?}");
    assert!((gaps.share - n_missing as f64 / data.n_samples() as f64).abs() < 1e-12);
    assert_same_verdict(clean_report(), &measured, 1.0);
}

/// Runs of 20 to 50 samples of one output or the other, one every 150 samples after the rest:
/// about a fifth of the record.
fn long_output_gaps(n: usize) -> Vec<(&'static str, Range<usize>)> {
    (0..)
        .map(|g| (g, REST as usize + 50 + 150 * g))
        .take_while(|&(_, at)| at + 50 < n)
        .map(|(g, at)| (if g % 2 == 0 { "y1" } else { "y2" }, at..at + 20 + (g * 7) % 31))
        .collect()
}

#[test]
fn a_fifth_of_the_outputs_missing_in_runs_of_20_to_50_gives_the_clean_verdict() {
    let (model, data) = one_minute_case();
    let missing = long_output_gaps(data.n_samples());
    let n_missing: usize = missing.iter().map(|(_, run)| run.len()).sum();
    let export = Export { missing, ..Export::default() };
    let measured = report(&export.read(data), model, PrepareSettings::default());
    let gaps = &measured.preparation.as_ref().unwrap().gaps;
    assert_eq!(gaps.n_excluded, n_missing, "{gaps:?}");
    assert!(gaps.share > 0.18, "{gaps:?}");
    assert_same_verdict(clean_report(), &measured, 1.0);
}

#[test]
fn long_gaps_in_data_the_model_explains_flag_nothing() {
    let (model, mut data) = simulate(1.0);
    // The same loop with the plant the model describes.
    let spec = ClosedLoopSpec {
        plant: model.clone(),
        setpoints: SetpointSpec::Series(data.r.clone()),
        n_samples: data.n_samples(),
        seed: 5,
        ..ClosedLoopSpec::for_model(model.clone())
    };
    data = run_closed_loop(&spec).expect("the loop runs").dataset;
    data.ym = None;
    let export = Export { missing: long_output_gaps(data.n_samples()), ..Export::default() };
    let measured = report(&export.read(&data), &model, PrepareSettings::default());
    assert!(measured.flagged.is_empty(), "{:?}", measured.flagged);
}

#[test]
fn data_sampled_at_half_and_two_minutes_against_the_one_minute_model_give_their_clean_verdicts() {
    for ts in [0.5, 2.0] {
        let (model_at_ts, data) = simulate(ts);
        let clean = report(&data, &model_at_ts, PrepareSettings::default());
        assert_eq!(clean.flagged, ["G11"], "at ts {ts}");
        let truth = 12.8 * G11_GAIN_FACTOR;
        let gain = finding(&clean, "G11").estimate.gain.unwrap();
        assert!((gain / truth - 1.0).abs() < 0.1, "ts {ts}: gain {gain} vs {truth}");

        let export = Export { minutes: Some(ts), ..Export::default() };
        let measured = report(&export.read(&data), &wood_berry(), PrepareSettings::default());
        assert_same_verdict(&clean, &measured, ts);
        let preparation = measured.preparation.unwrap();
        let sampling = &preparation.sample_time;
        assert_eq!((sampling.data, sampling.model, sampling.model_resampled), (ts, 1.0, true));
        assert_eq!(measured.extended_model.ts, ts, "the report's models are at the data's sample time");
        assert!(preparation.summary.iter().any(|line| line.contains("discretised")), "{:?}", preparation.summary);
    }
}

#[test]
fn a_pure_offset_flags_no_submodel_and_is_reported_as_an_offset() {
    let (model, data) = one_minute_case();
    let plant = model.clone();
    let spec = ClosedLoopSpec { n_samples: data.n_samples(), seed: 5, ..ClosedLoopSpec::for_model(plant) };
    let mut baseline = run_closed_loop(&spec).unwrap().dataset;
    baseline.ym = None;
    let bias = 0.05;
    let clean = report(&baseline, model, PrepareSettings::default());
    baseline.y.channel_mut(0).iter_mut().for_each(|y| *y += bias);
    let deviation = PrepareSettings { units: DataUnits::Deviation, ..PrepareSettings::default() };
    let measured = report(&baseline, model, deviation);
    assert!(measured.flagged.is_empty(), "{:?}", measured.flagged);
    let offsets = |r: &AnalysisReport| r.preparation.as_ref().unwrap().output_offsets.clone().unwrap();
    let (before, after) = (offsets(&clean), offsets(&measured));
    assert_eq!(after[0].output, "XD");
    let shift = after[0].offset.unwrap() - before[0].offset.unwrap();
    assert!((shift / bias - 1.0).abs() < 0.1, "offset moved by {shift}, the bias is {bias}");
    assert!((after[1].offset.unwrap() - before[1].offset.unwrap()).abs() < 0.1 * bias, "{after:?}");
}

/// The controller's predictions in a historian's export (absolute units, six significant
/// digits, timestamps, gaps in an input, an output and a prediction) stay the model's own
/// through the preparation, around the model's operating point or an estimated one; a model
/// with G21's gain 1 % off is told apart at XB alone. No analysis runs: the check reads the
/// prepared data only.
#[test]
fn the_controllers_own_predictions_survive_the_export_and_the_preparation_and_a_1_percent_gain_does_not() {
    let (model, data) = one_minute_case();
    let export = Export {
        operating_point: Some(wood_berry_levels()),
        timestamps: Some("Z"),
        missing: vec![("u2", 812..817), ("y1", 1650..1670), ("ym2", 300..302)],
        predictions: true,
        significant_digits: Some(6),
        ..Export::default()
    };
    let read = export.read(data);
    let bare = TfMatrix::new(1.0, model.submodels().to_vec(), vec![], vec![]).unwrap();
    let g21 = model.submodel(1, 0).perturbed(&Perturbation { gain_factor: 1.01, ..Default::default() }).unwrap();
    let other = model.with_submodel(1, 0, g21).unwrap();
    let check = |label: &str, model: &TfMatrix| {
        let prepared = prepare(read.clone(), model, &PrepareSettings::default()).unwrap();
        let predicted = model_predictions(&prepared.dataset, &prepared.model);
        let check = check_predictions(&prepared.dataset, &prepared.model, &predicted, PREDICTION_TOLERANCE).unwrap();
        let shares: Vec<f64> = check.outputs.iter().map(|o| o.share).collect();
        println!("{label}: {} samples compared, shares {shares:?}", check.n_compared);
        check
    };
    for (label, model) in [("the model's operating point", model), ("an estimated one", &bare)] {
        let check = check(label, model);
        assert!(check.outputs.iter().all(|o| o.agrees == Some(true)), "{check:?}");
        // The start and three gaps of 150 samples each, and the gaps themselves.
        assert_eq!(check.n_compared, data.n_samples() - 4 * check.memory - 5 - 20 - 2, "{check:?}");
    }
    let off = check("G21 1 % off", &other);
    let agrees: Vec<Option<bool>> = off.outputs.iter().map(|o| o.agrees).collect();
    assert_eq!(agrees, [Some(true), Some(false)], "{off:?}");
}

#[tokio::test]
async fn the_api_and_the_command_line_read_the_same_historian_file_the_same_way() {
    let (_, data) = one_minute_case();
    let export = Export {
        operating_point: Some(wood_berry_levels()),
        timestamps: Some("Z"),
        missing: vec![("y1", 700..705)],
        ..Export::default()
    };
    let csv = export.csv(data);
    let app = TestApp::with_engine(std::sync::Arc::new(Numerics), |_| {});
    let upload = app.upload_csv(&csv).await;
    assert_eq!(upload.status, 201, "{}", upload.text());
    let id = upload.json()["id"].as_str().unwrap().to_string();

    let check =
        app.post_json(&format!("/api/v1/datasets/{id}/preparation"), &serde_json::json!({"model": "wood-berry"})).await;
    assert_eq!(check.status, 200, "{}", check.text());
    let preview = check.json();
    assert_eq!(preview["sample_time"]["time_column"], "timestamp");
    assert_eq!(preview["operating_point"]["source"], "model");
    assert_eq!(preview["gaps"]["n_excluded"], 5);

    let submitted =
        app.post_json("/api/v1/analyses", &serde_json::json!({"dataset_id": id, "model": "wood-berry"})).await;
    let job = app.finished(&submitted.location()).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let report = &job["report"];
    assert_eq!(report["flagged"], serde_json::json!(clean_report().flagged));
    let mut served = report["preparation"].clone();
    served.as_object_mut().unwrap().remove("output_offsets");
    assert_eq!(served, preview, "the dry run shows what the analysis did");

    let path = std::env::temp_dir().join(format!("mpmscope-measured-{}.csv", std::process::id()));
    std::fs::write(&path, &csv).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mpmscope"))
        .args(["analyze", "--data", path.to_str().unwrap(), "--model", "wood-berry"])
        .output()
        .expect("the binary runs");
    std::fs::remove_file(&path).ok();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let printed: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(printed["flagged"], report["flagged"]);
    assert_eq!(printed["preparation"], report["preparation"]);
}
