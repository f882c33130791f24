//! The dashboard in a real headless Chromium: starts the service binary on a free port with a
//! fresh data directory and runs `tests/browser/dashboard.test.mjs` (playwright-core driving
//! Debian's `/usr/bin/chromium`) against it. The script does everything through the page:
//! simulates a mismatch drawn at random, previews and analyses it, compares the grid with the
//! API's report (which method rules, every disagreement marked), checks that every plot drew,
//! every table filled and every channel carries its unit, downloads the extended model, re-runs
//! with it, goes through the history of runs (lineage, verdict grids, filter, links, delete)
//! and uploads a good and a malformed CSV.
//!
//! Nothing here is skipped when a tool is missing: `scripts/install-browser-deps.sh` (run by
//! `scripts/test.sh`) installs Chromium, Node and the npm packages; without them this fails.

#[path = "browser/service.rs"]
mod service;

use service::{browser_dir, start_service};
use std::process::{Command, Stdio};

#[test]
fn the_dashboard_carries_the_whole_workflow_in_headless_chromium() {
    let service = start_service();
    let script = browser_dir().join("dashboard.test.mjs");
    let run = Command::new("node")
        .arg(&script)
        .arg(&service.base)
        .current_dir(browser_dir())
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| panic!("node cannot run {} ({e}): run scripts/install-browser-deps.sh", script.display()));
    let stdout = String::from_utf8_lossy(&run.stdout);
    let stderr = String::from_utf8_lossy(&run.stderr);
    println!("{stdout}");
    eprintln!("{stderr}");
    assert!(
        run.status.success(),
        "the browser test failed ({}); the service's log:\n{}",
        run.status,
        service.log_text()
    );
    assert!(stdout.contains(" passed, 0 failed"), "the browser test did not report its checks:\n{stdout}");
}
