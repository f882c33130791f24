//! Speed of the command line as a user runs it: `cargo bench --bench cli`.
//!
//! Runs the release binary as a whole process, output to a file, and prints the median wall
//! time and the peak resident memory of the process (the kernel's own accounting of the
//! finished child) for:
//! - `mpmscope simulate` of the paper's case to CSV, 20 000 and 10^6 samples;
//! - `mpmscope analyze` of such a CSV against the nominal Wood-Berry model, 50 000 and 10^6
//!   rows.
//!
//! `-- small` or `-- large` runs one part.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const BINARY: &str = env!("CARGO_BIN_EXE_mpmscope");

/// The paper's case: the controller's model overestimates G11's gain by 30 %.
const PAPER_MISMATCH: &str = "G11:gain=0.7692";

/// One finished run: its wall time and the peak resident memory of the process.
struct Run {
    wall: Duration,
    peak_mb: f64,
}

/// Runs `args` with stdout to `output`, and waits for it with `wait4`, which reports the
/// child's own peak memory (`getrusage` for all children would give the largest so far).
#[expect(clippy::zombie_processes, reason = "wait4 reaps the child, which `Child::wait` would do without its rusage")]
fn run(args: &[&str], output: &Path) -> Run {
    let stdout = File::create(output).expect("the scratch directory is writable");
    let start = Instant::now();
    let child = Command::new(BINARY)
        .args(args)
        .stdout(stdout)
        .stderr(Stdio::null())
        .spawn()
        .expect("the release binary starts");
    let mut status = 0;
    // SAFETY: `rusage` is plain data that `wait4` fills; the pid is our own unreaped child.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let pid = unsafe { libc::wait4(child.id() as libc::pid_t, &mut status, 0, &mut usage) };
    let wall = start.elapsed();
    assert_eq!(pid, child.id() as libc::pid_t, "wait4 reaps the child");
    assert!(libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0, "mpmscope {args:?} failed");
    // Linux reports ru_maxrss in KiB.
    Run { wall, peak_mb: usage.ru_maxrss as f64 / 1024.0 }
}

/// Median wall time and the largest peak memory of `repetitions` runs.
fn report(label: &str, repetitions: usize, args: &[&str], output: &Path) {
    let mut runs: Vec<Run> = (0..repetitions).map(|_| run(args, output)).collect();
    runs.sort_by_key(|r| r.wall);
    let peak = runs.iter().map(|r| r.peak_mb).fold(0.0, f64::max);
    let ms = runs[runs.len() / 2].wall.as_secs_f64() * 1e3;
    println!("  {label:<36} {ms:>9.1} ms   peak {peak:>6.0} MB   (median of {repetitions})");
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mpmscope-cli-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("the temporary directory is writable");
    dir.join(name)
}

/// Simulates the paper's case for `samples` into `path` (once, not timed).
fn dataset(samples: usize, path: &Path) {
    let samples = samples.to_string();
    run(&["simulate", "--mismatch", PAPER_MISMATCH, "--seed", "7", "--samples", &samples], path);
}

fn main() {
    let part = std::env::args().nth(1).filter(|a| a != "--bench");
    let runs = |name: &str| part.as_deref().is_none_or(|p| p == name);
    let out = scratch("out");
    if runs("small") {
        println!("whole process, small records:");
        let csv = scratch("50k.csv");
        dataset(50_000, &csv);
        let csv = csv.to_str().expect("temporary paths are UTF-8");
        report(
            "simulate 20 000 samples to CSV",
            11,
            &["simulate", "--mismatch", PAPER_MISMATCH, "--seed", "7", "--samples", "20000"],
            &out,
        );
        report("analyze a 50 000-row CSV", 11, &["analyze", "--data", csv, "--model", "wood-berry"], &out);
    }
    if runs("large") {
        println!("whole process, 10^6 samples:");
        let csv = scratch("1m.csv");
        report(
            "simulate 10^6 samples to CSV",
            3,
            &["simulate", "--mismatch", PAPER_MISMATCH, "--seed", "7", "--samples", "1000000"],
            &csv,
        );
        let csv = csv.to_str().expect("temporary paths are UTF-8");
        report("analyze a 10^6-row CSV", 3, &["analyze", "--data", csv, "--model", "wood-berry"], &out);
    }
    let _ = std::fs::remove_dir_all(out.parent().expect("a scratch file has a directory"));
}
