use super::*;
use crate::plant::wood_berry;

fn dataset(time: Vec<f64>, base: TimeBase, u: Vec<Vec<f64>>, y: Vec<Vec<f64>>) -> Dataset {
    let n = time.len();
    let s = |c: Vec<Vec<f64>>| Signals::from_channels(c).unwrap();
    Dataset::new(Some(time), Signals::zeros(2, n), s(u), s(y), None).unwrap().with_time_base(base)
}

fn steps(n: usize, level: f64) -> Vec<f64> {
    (0..n).map(|k| level + if k >= n / 2 { 1.0 } else { 0.0 }).collect()
}

#[test]
fn irregular_spacing_names_the_first_rows_where_it_breaks() {
    let mut time: Vec<f64> = (0..50).map(f64::from).collect();
    time[20] = 20.5;
    time[31] = 31.5;
    let data = dataset(time, TimeBase::Number, vec![steps(50, 0.0); 2], vec![steps(50, 0.0); 2]);
    let err = prepare(data.clone(), &wood_berry(), &PrepareSettings::default()).unwrap_err();
    assert_eq!(err.field(), "t");
    assert!(err.to_string().contains("data rows 20 to 21 are 1.5 apart"), "{err}");
    assert!(err.to_string().contains("rows 21 to 22 are 0.5 apart"), "{err}");
    let resampled = prepare(data, &wood_berry(), &PrepareSettings { resample: true, ..Default::default() }).unwrap();
    let record = resampled.preparation.sampling.resampling.expect("resampling is reported");
    assert_eq!((record.n_samples_before, record.n_samples_after), (50, 50));
    assert_eq!(resampled.dataset.time[21], 21.0);
    let backwards = dataset(vec![0.0, 1.0, 1.0], TimeBase::Number, vec![vec![0.0; 3]; 2], vec![vec![0.0; 3]; 2]);
    assert!(matches!(
        prepare(backwards, &wood_berry(), &PrepareSettings::default()),
        Err(PrepareError::TimeNotIncreasing { row: 2, .. })
    ));
}

#[test]
fn timestamps_give_the_sample_time_in_the_models_unit_and_resample_the_model() {
    let time = (0..40).map(|k| 1.8e9 + 30.0 * f64::from(k)).collect();
    let data = dataset(time, TimeBase::Timestamp, vec![steps(40, 0.0); 2], vec![steps(40, 0.0); 2]);
    let prepared = prepare(data, &wood_berry(), &PrepareSettings::default()).unwrap();
    let sampling = &prepared.preparation.sampling;
    assert_eq!((sampling.sample_time, sampling.model_resampled, sampling.time_unit_assumed), (0.5, true, false));
    assert_eq!(prepared.model.ts(), 0.5);
    assert_eq!(prepared.model.submodels(), wood_berry().submodels());
}

#[test]
fn missing_values_are_held_and_their_samples_excluded() {
    let mut y = steps(10, 0.0);
    y[0] = f64::NAN;
    y[4] = f64::NAN;
    y[5] = f64::NAN;
    let mut u = steps(10, 0.0);
    u[8] = f64::NAN;
    let data =
        dataset((0..10).map(f64::from).collect(), TimeBase::Index, vec![u, steps(10, 0.0)], vec![y, steps(10, 0.0)]);
    let prepared = prepare(data, &wood_berry(), &PrepareSettings::default()).unwrap();
    let gaps = &prepared.preparation.gaps;
    assert_eq!(gaps.runs, vec![0..1, 4..6, 8..9]);
    assert_eq!(gaps.missing_per_channel, vec![("u1".to_string(), 1), ("y1".to_string(), 3)]);
    assert_eq!(prepared.dataset.y.channel(0)[..7], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
    assert_eq!(prepared.dataset.u.channel(0)[8], 1.0);
    assert!(prepared.check_clean(6).is_ok());
    let err = prepared.check_clean(7).unwrap_err();
    assert!(err.to_string().contains("6 of 10 samples are clean") && err.to_string().contains("at least 7"), "{err}");
}

#[test]
fn absolute_data_become_deviations_around_the_given_or_estimated_operating_point() {
    let n = 60;
    let deviation = |level: f64| (0..n).map(|k| level + if k >= 20 { 0.3 } else { 0.0 }).collect::<Vec<f64>>();
    let absolute = dataset(
        (0..n).map(f64::from).collect(),
        TimeBase::Index,
        vec![deviation(1.95), deviation(1.71)],
        vec![deviation(96.0), deviation(0.5)],
    );
    let with_model = prepare(absolute.clone(), &wood_berry(), &PrepareSettings::default()).unwrap();
    assert_eq!(with_model.preparation.levels.source, OperatingPointSource::Model);
    assert!((with_model.dataset.y.channel(0)[30] - 0.3).abs() < 1e-12);
    assert!((with_model.dataset.r.channel(0)[0] + 96.0).abs() < 1e-12, "setpoints around the outputs' level");

    let bare = TfMatrix::new(1.0, wood_berry().submodels().to_vec(), vec![], vec![]).unwrap();
    let estimated = prepare(absolute, &bare, &PrepareSettings::default()).unwrap();
    let levels = &estimated.preparation.levels;
    assert_eq!((levels.source, levels.estimate_window.clone()), (OperatingPointSource::Estimated, Some(0..20)));
    assert_eq!(levels.operating_point.as_ref().unwrap().outputs, vec![96.0, 0.5]);

    let deviations = dataset(
        (0..n).map(f64::from).collect(),
        TimeBase::Index,
        vec![deviation(0.0), deviation(0.0)],
        vec![deviation(0.0), deviation(0.0)],
    );
    for model in [wood_berry(), bare] {
        let kept = prepare(deviations.clone(), &model, &PrepareSettings::default()).unwrap();
        assert_eq!(kept.preparation.levels.source, OperatingPointSource::None, "{}", kept.preparation.levels.reason);
        assert_eq!(kept.dataset.y, deviations.y);
    }
}
