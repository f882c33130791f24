//! The dashboard's ES modules (static/js) type-check: `tsc --noEmit` over their `// @ts-check`
//! JSDoc, with the TypeScript that tests/browser/package-lock.json pins (installed with the
//! browser test's packages by `scripts/install-browser-deps.sh`). And no file of static/ is
//! longer than a reader can hold: 600 lines.
//!
//! Nothing here is skipped when a tool is missing: without Node or the npm packages this fails.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// The longest file static/ may hold, in lines (the vendored library aside).
const MAX_LINES: usize = 600;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn files_under(dir: &Path, found: &mut Vec<PathBuf>) {
    for entry in fs::read_dir(dir).unwrap_or_else(|e| panic!("{} cannot be listed: {e}", dir.display())) {
        let path = entry.expect("a directory entry can be read").path();
        if path.is_dir() {
            files_under(&path, found);
        } else {
            found.push(path);
        }
    }
}

fn modules() -> Vec<PathBuf> {
    let mut found = Vec::new();
    files_under(&root().join("static/js"), &mut found);
    found.retain(|path| path.extension().is_some_and(|ext| ext == "js"));
    found.sort();
    found
}

#[test]
fn every_dashboard_module_asks_to_be_type_checked() {
    let modules = modules();
    assert!(modules.len() >= 10, "static/js holds only {} modules", modules.len());
    let unchecked: Vec<String> = modules
        .iter()
        .filter(|path| {
            let text = fs::read_to_string(path).expect("a module is text");
            text.lines().next().map(str::trim) != Some("// @ts-check")
        })
        .map(|path| path.display().to_string())
        .collect();
    assert!(unchecked.is_empty(), "these modules do not open with `// @ts-check`: {unchecked:?}");
}

#[test]
fn the_dashboard_modules_type_check_with_tsc() {
    let browser = root().join("tests/browser");
    let tsc = browser.join("node_modules/typescript/bin/tsc");
    assert!(tsc.exists(), "{} is missing: run scripts/install-browser-deps.sh", tsc.display());
    let run = Command::new("node")
        .arg(&tsc)
        .args(["--noEmit", "-p", "tsconfig.dashboard.json"])
        .current_dir(&browser)
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| panic!("node cannot run tsc ({e}): run scripts/install-browser-deps.sh"));
    assert!(
        run.status.success(),
        "tsc found type errors in static/js ({}):\n{}{}",
        run.status,
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr)
    );
}

#[test]
fn no_file_of_the_dashboard_is_longer_than_600_lines() {
    let mut files = Vec::new();
    files_under(&root().join("static"), &mut files);
    let vendored = root().join("static/vendor");
    let long: Vec<(String, usize)> = files
        .iter()
        .filter(|path| !path.starts_with(&vendored))
        .filter_map(|path| fs::read_to_string(path).ok().map(|text| (path.display().to_string(), text.lines().count())))
        .filter(|(_, lines)| *lines > MAX_LINES)
        .collect();
    assert!(long.is_empty(), "longer than {MAX_LINES} lines: {long:?}");
}
