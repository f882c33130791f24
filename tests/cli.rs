//! The command line as outside tools use it: `simulate` writes CSV, `analyze` prints the
//! report JSON, bad arguments give one line naming the argument and exit code 2.

mod common;

use common::csv_residual;
use std::process::{Command, Output};

fn mpmscope(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mpmscope")).args(args).output().expect("the binary runs")
}

fn temp_path(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("mpmscope-cli-{}-{name}", std::process::id()))
}

#[test]
fn simulate_then_analyze_finds_the_paper_case_from_the_command_line() {
    let sim = mpmscope(&["simulate", "--mismatch", "G11:gain=0.7692", "--seed", "3"]);
    assert!(sim.status.success(), "{}", String::from_utf8_lossy(&sim.stderr));
    let csv = String::from_utf8(sim.stdout).unwrap();
    assert!(csv.starts_with("k,r1,r2,u1,u2,y1,y2,ym1,ym2\n"));
    assert_eq!(csv.lines().count(), 2001);
    let path = temp_path("paper.csv");
    std::fs::write(&path, &csv).unwrap();
    let out = mpmscope(&["analyze", "--data", path.to_str().unwrap(), "--model", "wood-berry"]);
    std::fs::remove_file(&path).ok();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["flagged"], serde_json::json!(["G11"]));
    assert_eq!(report["findings"][0]["causes"][0], "gain");
    let gain = report["findings"][0]["estimate"]["gain"].as_f64().unwrap();
    assert!((gain / (12.8 * 0.7692) - 1.0).abs() < 0.05, "gain {gain}");
    assert!(report["improvement"]["outputs"][0]["reduction_pct"].as_f64().unwrap() > 80.0);
    assert!(report["extended_model"]["submodels"].is_array());
    // The simulated controller ran the model analysed, so its predictions are the model's own.
    let predictions = &report["controller_predictions"];
    assert_eq!(predictions["agree"], true, "{predictions}");
    assert!(predictions["outputs"].as_array().unwrap().iter().all(|o| o["share"].as_f64().unwrap() < 1e-9));
    assert!(out.stderr.is_empty(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// The paper case's controller runs the nominal Wood-Berry model; the model analysed here has
/// G11's gain at the plant's value, so the file's predictions of XD are not its own.
#[test]
fn a_file_whose_predictions_come_from_another_model_says_so_per_output_and_keeps_its_verdict() {
    let sim = mpmscope(&["simulate", "--mismatch", "G11:gain=0.7692", "--seed", "3"]);
    assert!(sim.status.success(), "{}", String::from_utf8_lossy(&sim.stderr));
    let with_ym = String::from_utf8(sim.stdout).unwrap();
    // k, r1, r2, u1, u2, y1, y2 of each line: the last two columns are ym1, ym2.
    let without_ym: String =
        with_ym.lines().map(|line| line.splitn(8, ',').take(7).collect::<Vec<_>>().join(",") + "\n").collect();
    let model = r#"{"ts":1.0,"outputs":["XD","XB"],"submodels":[
        [{"gain":9.846,"tau":16.7,"delay":1.0},{"gain":-18.9,"tau":21.0,"delay":3.0}],
        [{"gain":6.6,"tau":10.9,"delay":7.0},{"gain":-19.4,"tau":14.4,"delay":3.0}]]}"#;
    let model_path = temp_path("g11-at-the-plant.json");
    std::fs::write(&model_path, model).unwrap();
    let mut reports = Vec::new();
    for (name, csv) in [("with-ym.csv", &with_ym), ("without-ym.csv", &without_ym)] {
        let path = temp_path(name);
        std::fs::write(&path, csv).unwrap();
        let out = mpmscope(&["analyze", "--data", path.to_str().unwrap(), "--model", model_path.to_str().unwrap()]);
        std::fs::remove_file(&path).ok();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        reports.push((report, String::from_utf8(out.stderr).unwrap()));
    }
    std::fs::remove_file(&model_path).ok();
    let ((with, notes), (without, silence)) = (&reports[0], &reports[1]);
    assert_eq!(with["flagged"], without["flagged"], "the file's ym never enters the analysis");
    assert!(without.get("controller_predictions").is_none() && silence.is_empty(), "{silence}");

    let predictions = &with["controller_predictions"];
    assert_eq!(predictions["agree"], false, "{predictions}");
    assert!(predictions["message"].as_str().unwrap().contains("XD"), "{predictions}");
    let (xd, xb) = (&predictions["outputs"][0], &predictions["outputs"][1]);
    assert_eq!((xd["name"].as_str(), xd["agrees"].as_bool()), (Some("XD"), Some(false)), "{xd}");
    assert!(xd["share"].as_f64().unwrap() > 0.05, "a 23 % gain on XD's main path: {xd}");
    assert!(
        xd["message"]
            .as_str()
            .unwrap()
            .starts_with("the controller's predictions in the file do not come from this model")
    );
    assert_eq!(xb["agrees"], true, "G11 does not reach XB: {xb}");
    assert_eq!(notes.lines().count(), 1, "{notes}");
    assert!(
        notes.starts_with("note: the controller's predictions in the file do not come from this model: ym1 (XD)"),
        "{notes}"
    );
}

#[test]
fn the_same_seed_gives_the_same_bytes_and_another_seed_other_noise() {
    let a = mpmscope(&["simulate", "--samples", "300", "--seed", "5"]).stdout;
    let b = mpmscope(&["simulate", "--samples", "300", "--seed", "5"]).stdout;
    let c = mpmscope(&["simulate", "--samples", "300", "--seed", "6"]).stdout;
    assert_eq!(a, b);
    assert_ne!(a, c);
}

#[test]
fn a_model_file_and_noise_list_are_accepted() {
    let path = temp_path("model.json");
    let model = r#"{"ts":1.0,"submodels":[[{"gain":2.0,"tau":5.0,"delay":1.0}]]}"#;
    std::fs::write(&path, model).unwrap();
    let out = mpmscope(&["simulate", "--plant", path.to_str().unwrap(), "--samples", "50", "--noise", "0.01"]);
    std::fs::remove_file(&path).ok();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8(out.stdout).unwrap().starts_with("k,r1,u1,y1,ym1\n"));
}

#[test]
fn a_disturbance_and_a_noise_colour_can_be_set_from_the_command_line() {
    let quiet = ["simulate", "--samples", "300", "--noise", "0,0"];
    let stepped = mpmscope(&[&quiet[..], &["--disturbance", "steps:100=0.5,200=-0.5"]].concat());
    assert!(stepped.status.success(), "{}", String::from_utf8_lossy(&stepped.stderr));
    let e1 = csv_residual(&stepped.stdout, 0);
    assert!(e1[..100].iter().all(|e| e.abs() < 1e-9));
    assert!(e1[120..200].iter().all(|e| e.abs() > 1e-2), "the step reaches y1 after F → XD's 8.1 min");
    for spec in ["random-walk:0.001", "prbs:0.02:0.1"] {
        let out = mpmscope(&[&quiet[..], &["--disturbance", spec]].concat());
        assert!(out.status.success(), "{spec}: {}", String::from_utf8_lossy(&out.stderr));
        assert!(csv_residual(&out.stdout, 0).iter().any(|e| e.abs() > 1e-4), "{spec}");
    }
    // Without mismatch e1 is the noise itself, so its lag-one correlation is the colour pole
    // (300 samples: one standard error ≈ 0.06).
    let lag_one = |e: &[f64]| e.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / e.iter().map(|x| x * x).sum::<f64>();
    let white = csv_residual(&mpmscope(&["simulate", "--samples", "300"]).stdout, 0);
    let coloured = mpmscope(&["simulate", "--samples", "300", "--colour", "0.9"]);
    assert!(coloured.status.success(), "{}", String::from_utf8_lossy(&coloured.stderr));
    assert!(lag_one(&white).abs() < 0.25, "white: {}", lag_one(&white));
    let coloured = csv_residual(&coloured.stdout, 0);
    assert!((lag_one(&coloured) - 0.9).abs() < 0.15, "coloured: {}", lag_one(&coloured));
}

#[test]
fn bad_arguments_give_one_line_naming_the_argument_and_exit_code_2() {
    let cases: &[(&[&str], &str)] = &[
        (&["simulate", "--samples", "abc"], "--samples"),
        (&["simulate", "--mismatch", "G31:gain=2"], "--mismatch"),
        (&["simulate", "--mismatch", "G11:size=2"], "--mismatch"),
        (&["simulate", "--plant", "/no/such/plant.json"], "--plant"),
        (&["simulate", "--noise", "0.1,0.1,0.1"], "--noise"),
        (&["analyze", "--data", "/no/such.csv", "--model", "wood-berry"], "--data"),
        (&["analyze", "--model", "wood-berry"], "--data"),
        (&["simulate", "--frobnicate"], "--frobnicate"),
        (&["simulate", "--colour", "1.5"], "--colour"),
        (&["simulate", "--colour", "red"], "--colour"),
        (&["simulate", "--disturbance", "ramp:1"], "--disturbance"),
        (&["simulate", "--disturbance", "steps:300"], "--disturbance"),
        (&["simulate", "--samples", "100", "--disturbance", "steps:100=0.1"], "--disturbance"),
        (&["simulate", "--disturbance", "random-walk:-0.001"], "--disturbance"),
        (&["simulate", "--disturbance", "prbs:0.004"], "--disturbance"),
        (&["simulate", "--plant", "ogunnaike-ray", "--disturbance", "random-walk:0.001"], "--disturbance"),
        (&["analyze", "--data", "x.csv", "--model", "wood-berry", "--arx-orders", "2"], "--arx-orders"),
        (&["analyze", "--data", "x.csv", "--model", "wood-berry", "--max-lag", "abc"], "--max-lag"),
        (&["serve", "--max-head-bytes", "4096"], "--max-head-bytes"),
        (&["serve", "--max-head-bytes", "2000000"], "--max-head-bytes"),
    ];
    for (args, argument) in cases {
        let out = mpmscope(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let stderr = String::from_utf8(out.stderr).unwrap();
        assert_eq!(stderr.trim_end().lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains(argument), "{args:?}: {stderr}");
    }
}

/// A model or a file beyond what the arithmetic holds ends in one line naming the argument at
/// fault: a dead time of 10^300 samples once counted the samples it needs one by one, and
/// outputs of 1e196 made a statistic NaN that panicked the F distribution.
#[test]
fn a_model_or_data_beyond_floating_point_is_refused_naming_the_argument() {
    let sim = mpmscope(&["simulate", "--seed", "1"]);
    assert!(sim.status.success());
    let csv = String::from_utf8(sim.stdout).unwrap();
    let data = temp_path("edge.csv");
    std::fs::write(&data, &csv).unwrap();
    let huge: String = csv
        .lines()
        .enumerate()
        .map(|(row, line)| {
            let cells: Vec<String> = line.split(',').map(str::to_string).collect();
            let scale = |(column, cell): (usize, String)| match (row, column) {
                (0, _) | (_, 0..=4) => cell,
                _ => format!("{:e}", cell.parse::<f64>().unwrap() * 1e200),
            };
            cells.into_iter().enumerate().map(scale).collect::<Vec<_>>().join(",") + "\n"
        })
        .collect();
    let huge_data = temp_path("huge.csv");
    std::fs::write(&huge_data, huge).unwrap();
    let model = temp_path("edge-model.json");
    let wood_berry = |ts: f64, gain: f64| {
        serde_json::json!({"ts": ts, "submodels": [
            [{"gain": gain, "tau": 16.7, "delay": 1.0}, {"gain": -18.9, "tau": 21.0, "delay": 3.0}],
            [{"gain": 6.6, "tau": 10.9, "delay": 7.0}, {"gain": -19.4, "tau": 14.4, "delay": 3.0}]]})
    };
    let cases = [
        (&data, wood_berry(1e-300, 12.8), "--model", "dead time"),
        (&data, wood_berry(1.0, 1e308), "--model", "prediction of y1"),
        (&huge_data, wood_berry(1.0, 12.8), "--data", "y1 is"),
    ];
    for (data, document, argument, words) in cases {
        std::fs::write(&model, document.to_string()).unwrap();
        let out = mpmscope(&["analyze", "--data", data.to_str().unwrap(), "--model", model.to_str().unwrap()]);
        let stderr = String::from_utf8(out.stderr).unwrap();
        assert_eq!(out.status.code(), Some(2), "{document}: {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
        assert!(stderr.starts_with(&format!("error: {argument}:")) && stderr.contains(words), "{stderr}");
    }
    for path in [data, huge_data, model] {
        std::fs::remove_file(path).ok();
    }
}

#[test]
fn the_paper_method_can_produce_the_verdict_and_is_always_reported_beside_the_default() {
    let data = format!("{}/tests/fixtures/paper_case_g11_gain.csv", env!("CARGO_MANIFEST_DIR"));
    let out = mpmscope(&["analyze", "--data", &data, "--model", "wood-berry", "--method", "paper-arx"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["method"]["name"], "paper_arx");
    let flagged: Vec<&str> = report["flagged"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    assert!(flagged.contains(&"G11"), "{flagged:?}");
    let fir = &report["paper"]["fir"]["result"];
    assert_eq!(fir["correlations"].as_array().unwrap().len(), 4);
    assert_eq!(fir["correlations"][0]["lags"].as_array().unwrap().len(), 41);
    assert!(fir["models"].as_array().unwrap().iter().all(|m| m["table"].as_array().unwrap().len() == 30));
    let default = mpmscope(&["analyze", "--data", &data, "--model", "wood-berry"]);
    let report: serde_json::Value = serde_json::from_slice(&default.stdout).unwrap();
    assert_eq!(report["flagged"], serde_json::json!(["G11"]));
    assert!(!report["paper"]["arx"]["result"]["flagged"].as_array().unwrap().is_empty());
}

/// The paper's options from the command line are the API's `paper`: the same bounds, refused
/// in the same words, and a report whose method description states the limit applied.
#[test]
fn the_paper_methods_orders_lag_and_limit_can_be_set_and_are_checked_as_the_api_checks_them() {
    let data = format!("{}/tests/fixtures/paper_case_g11_gain.csv", env!("CARGO_MANIFEST_DIR"));
    let analyze = |extra: &[&str]| mpmscope(&[&["analyze", "--data", &data, "--model", "wood-berry"], extra].concat());
    let out = analyze(&[
        "--method",
        "paper-arx",
        "--arx-orders",
        "2,3",
        "--fir-orders",
        "4,6",
        "--max-lag",
        "15",
        "--limit-sigmas",
        "2.5",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // Each sweep's rows, by the order of their first B(q) (an ARX model's na equals it).
    let orders = |kind: &str| -> Vec<Vec<u64>> {
        let models = report["paper"][kind]["result"]["models"].as_array().unwrap();
        models
            .iter()
            .map(|m| m["table"].as_array().unwrap().iter().map(|r| r["nb"][0].as_u64().unwrap()).collect())
            .collect()
    };
    assert!(orders("arx").iter().all(|tried| tried == &[2, 3]), "{:?}", orders("arx"));
    assert!(orders("fir").iter().all(|tried| tried == &[4, 5, 6]), "{:?}", orders("fir"));
    let correlation = &report["paper"]["arx"]["result"]["correlations"][0];
    assert_eq!(correlation["lags"].as_array().unwrap().len(), 31, "lags −15 to 15");
    // 2.5/√N on the 2000 samples: 0.0559, where the paper's 3σ limit is 0.0671.
    let limit = correlation["limit"].as_f64().unwrap();
    assert!((limit - 2.5 / 2000f64.sqrt()).abs() < 1e-12, "{limit}");
    let description = report["method"]["description"].as_str().unwrap();
    assert!(description.contains("±2.5/√N = ±0.0559"), "{description}");
    assert!(!description.contains("3/√N"), "{description}");

    let refused = analyze(&["--arx-orders", "5,2"]);
    assert_eq!(refused.status.code(), Some(2));
    let stderr = String::from_utf8(refused.stderr).unwrap();
    assert_eq!(
        stderr.trim_end(),
        "error: --arx-orders: must be a range [from, to] with 1 ≤ from ≤ to ≤ 30, got [5, 2]",
        "the API's words for paper.arx_orders"
    );
    for (args, argument, words) in [
        (["--fir-orders", "1,61"], "--fir-orders", "≤ 60, got [1, 61]"),
        (["--max-lag", "201"], "--max-lag", "must lie between 1 and 200, got 201"),
        (["--limit-sigmas", "0.5"], "--limit-sigmas", "must lie between 1 and 10, got 0.5"),
    ] {
        let out = analyze(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let stderr = String::from_utf8(out.stderr).unwrap();
        assert!(stderr.starts_with(&format!("error: {argument}: ")) && stderr.contains(words), "{args:?}: {stderr}");
    }
}
