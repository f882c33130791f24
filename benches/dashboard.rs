//! What an operator waits for in the dashboard with a real-sized record:
//! `cargo bench --bench dashboard`.
//!
//! Simulates a 10^6-row CSV of the paper's case with the release binary (not timed), starts
//! `mpmscope serve` on a free port with a fresh data directory, and runs
//! `tests/browser/bench-upload.mjs`, which drives Debian's headless Chromium through the page:
//! the file chosen in the upload tab, uploaded, the analysis started against the nominal
//! Wood-Berry model of step 1, the clock stopped once the verdict grid is painted. Each of the
//! 3 runs starts from a freshly loaded page; each run's whole time is printed with where the
//! page spent it, then the median.
//!
//! Chromium, the page and the service share the machine's cores, as they would on an
//! operator's own machine running the service. Needs what `scripts/install-browser-deps.sh`
//! installs; `MPMSCOPE_CHROMIUM` names another Chromium.

#[path = "../tests/browser/service.rs"]
mod service;

use serde_json::Value;
use service::{browser_dir, start_service};
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const BINARY: &str = env!("CARGO_BIN_EXE_mpmscope");
const RUNS: usize = 3;
const SAMPLES: &str = "1000000";
/// The paper's case: the controller's model overestimates G11's gain by 30 %.
const PAPER_MISMATCH: &str = "G11:gain=0.7692";
/// What the figure is read against; printed beside it, never asserted.
const TARGET: Duration = Duration::from_secs(5);
const INSTALL: &str = "run `bash scripts/install-browser-deps.sh`";

fn missing(what: &str) -> ! {
    eprintln!("dashboard bench: {what}: {INSTALL}");
    std::process::exit(1);
}

/// Checked before the CSV is simulated, so that a machine without them fails at once.
fn check_browser_deps() {
    let chromium =
        std::env::var_os("MPMSCOPE_CHROMIUM").map_or_else(|| PathBuf::from("/usr/bin/chromium"), PathBuf::from);
    if !chromium.exists() {
        missing(&format!("no Chromium at {}", chromium.display()));
    }
    if !Command::new("node").arg("--version").stdout(Stdio::null()).status().is_ok_and(|s| s.success()) {
        missing("node is not on the PATH");
    }
    let playwright = browser_dir().join("node_modules/playwright-core");
    if !playwright.is_dir() {
        missing(&format!("{} is missing", playwright.display()));
    }
}

/// Simulates the paper's case for 10^6 samples into `path`, as `benches/cli.rs` does.
fn simulate_csv(path: &Path) {
    let stdout = File::create(path).expect("the temporary directory is writable");
    let status = Command::new(BINARY)
        .args(["simulate", "--mismatch", PAPER_MISMATCH, "--seed", "7", "--samples", SAMPLES])
        .stdout(stdout)
        .status()
        .expect("the release binary starts");
    assert!(status.success(), "mpmscope simulate failed ({status})");
}

fn seconds(ms: Option<f64>) -> String {
    ms.map_or_else(|| "?".to_string(), |ms| format!("{:.1} s", ms / 1e3))
}

/// One run's line: its whole time, then the gaps between the moments the page reached.
fn describe(run: &Value) -> (Duration, String) {
    let total = Duration::from_millis(run["total_ms"].as_u64().expect("each run has its total"));
    let mark = |name: &str| run["marks"][name].as_f64();
    let gap = |from: &str, to: &str| Some(mark(to)? - mark(from)?);
    let busy: f64 = run["long_tasks"].as_array().into_iter().flatten().filter_map(|t| t[1].as_f64()).sum();
    let series: Vec<&Value> = run["api"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|r| r["request"].as_str().is_some_and(|p| p.ends_with("/json") || p.ends_with("/plot")))
        .collect();
    let series_mb = series.iter().filter_map(|r| r["bytes"].as_f64()).fold(0.0, |sum, b| sum + b) / 1e6;
    let flagged: Vec<&str> = run["flagged"].as_array().into_iter().flatten().filter_map(Value::as_str).collect();
    let line = format!(
        "upload {} · to Analyse {} · analysis seen by the page {} (the service's job {}) · report fetched and drawn {} · \
         main thread in long tasks {} · {} series requests, {series_mb:.1} MB · flagged {flagged:?}",
        seconds(gap("chosen", "stored")),
        seconds(gap("stored", "analyse_clicked")),
        seconds(gap("analyse_clicked", "job_finished")),
        seconds(run["service"]["job_ms"].as_f64()),
        seconds(gap("job_finished", "painted")),
        seconds(Some(busy)),
        series.len(),
    );
    (total, line)
}

fn main() {
    check_browser_deps();
    let dir = tempfile::tempdir().expect("a temporary directory");
    let csv = dir.path().join("paper-case-1m.csv");
    simulate_csv(&csv);
    let megabytes = std::fs::metadata(&csv).expect("the CSV was written").len() as f64 / 1e6;
    let service = start_service();

    println!(
        "dashboard in headless Chromium, a 10^6-row CSV ({megabytes:.0} MB), from choosing the file to the verdict grid drawn:"
    );
    let script = browser_dir().join("bench-upload.mjs");
    let mut node = Command::new("node")
        .arg(&script)
        .arg(&service.base)
        .arg(&csv)
        .arg(RUNS.to_string())
        .current_dir(browser_dir())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| missing(&format!("node cannot run {} ({e})", script.display())));
    let mut totals = Vec::new();
    // Read as the runs finish: one takes tens of seconds, and a slow one is worth seeing at once.
    for line in BufReader::new(node.stdout.take().expect("stdout is piped")).lines() {
        let line = line.expect("node's output is UTF-8");
        let Some(json) = line.strip_prefix("bench-run ") else {
            println!("  {line}");
            continue;
        };
        let run: Value = serde_json::from_str(json).expect("bench-upload.mjs prints a run as JSON");
        let (total, detail) = describe(&run);
        println!("  run {}: {:>7.3} s   {detail}", totals.len() + 1, total.as_secs_f64());
        totals.push(total);
    }
    let status = node.wait().expect("node ends");
    assert!(
        status.success() && totals.len() == RUNS,
        "bench-upload.mjs failed ({status}); the service's log:\n{}",
        service.log_text()
    );
    totals.sort();
    println!("  median of {RUNS}: {:>7.3} s   (target ≤ {} s)", totals[RUNS / 2].as_secs_f64(), TARGET.as_secs());
}
