//! Hidden-effect study of detection: random mismatches hidden in simulated closed loops; the
//! analysis sees only the data and the nominal model and must flag exactly the hidden set.
//!
//! The master seed comes from `MPMSCOPE_STUDY_SEED` (printed, so that a failure can be
//! replayed). Every rate printed is asserted, over every draw, against a binomial limit
//! (`cargo test --test hidden_detection -- --nocapture` shows them).

mod common;

use common::hidden::{Kinds, RateChecks, draw_set_seed, draws, master_seed};
use mpmscope::detect::{LocaliseSettings, PaperSettings, localise, paper_method};
use rayon::prelude::*;

const DEFAULT_MASTER_SEED: u64 = 20_261_212;

// The default method's design: a draw is flagged beyond its hidden set with a chance of at most
// the family-wise α of 1 %, and the study's mismatches (a gain off by 20 % or more, a time
// constant ×1.3 or ×0.77 and beyond, a sample of dead time or more) lie far above what 2000
// samples at these noise levels can see, so that misses add next to nothing. Measured over
// eleven master seeds: 12 of 2480 single, 5 of 1240 double and 11 of 1240 clean draws wrong,
// each time by an extra flag.
const DESIGN_FAILURE_RATE: f64 = 0.01;

/// The paper's method (ARX decorrelation) on the same draws at one noise level. It is not
/// designed to localise: its rates are the ones measured over the same eleven master seeds,
/// held within their binomial band so that the comparison in docs/paper-reproduction.md stays
/// true. It locates single mismatches less often as the noise grows.
struct PaperRates {
    noise_scale: f64,
    exact_single: f64,
    exact_double: f64,
    false_alarms: f64,
}

const PAPER_RATES: [PaperRates; 3] = [
    // 240 of 880 single, 117 of 440 double, 101 of 440 clean draws.
    PaperRates { noise_scale: 1.0, exact_single: 0.273, exact_double: 0.266, false_alarms: 0.230 },
    // 178 of 800, 120 of 400, 93 of 400.
    PaperRates { noise_scale: 10.0, exact_single: 0.223, exact_double: 0.300, false_alarms: 0.233 },
    // 135 of 800, 96 of 400, 100 of 400.
    PaperRates { noise_scale: 100.0, exact_single: 0.169, exact_double: 0.240, false_alarms: 0.250 },
];

// On one draw in 4200 the paper's analysis failed (a decorrelated series that overflowed): held
// to the upper end of that rate's 95 % interval.
const PAPER_FAILURE_RATE: f64 = 0.0013;

#[derive(Default, Clone, Copy)]
struct Counts {
    exact: usize,
    /// The paper's method on the same draws.
    paper_exact: usize,
    paper_failed: usize,
    total: usize,
}

impl Counts {
    fn add(&mut self, other: Counts) {
        self.exact += other.exact;
        self.paper_exact += other.paper_exact;
        self.paper_failed += other.paper_failed;
        self.total += other.total;
    }
}

fn exact_localisations(master: u64, n_hidden: usize, count: usize, noise_scale: f64) -> Counts {
    let seed = draw_set_seed(master, 1000 * n_hidden as u64 + noise_scale as u64);
    let outcomes: Vec<(bool, Option<bool>)> = draws(seed, count, n_hidden, noise_scale, Kinds::Structural)
        .par_iter()
        .map(|draw| {
            let (model, data) = draw.simulate();
            let found = localise(&data, &model, &LocaliseSettings::default()).expect("simulated data analyse");
            let exact = found.flagged() == draw.locations();
            if !exact {
                println!(
                    "missed: hidden {:?} (noise ×{noise_scale}, seed {}) flagged {:?}",
                    draw.hidden,
                    draw.seed,
                    found.flagged()
                );
            }
            let paper = match paper_method(&data, &model, &PaperSettings::arx()) {
                Ok(report) => Some(report.flagged == draw.locations()),
                Err(err) => {
                    println!(
                        "paper's method failed: hidden {:?} (noise ×{noise_scale}, seed {}): {err}",
                        draw.hidden, draw.seed
                    );
                    None
                }
            };
            (exact, paper)
        })
        .collect();
    Counts {
        exact: outcomes.iter().filter(|(exact, _)| *exact).count(),
        paper_exact: outcomes.iter().filter(|(_, paper)| *paper == Some(true)).count(),
        paper_failed: outcomes.iter().filter(|(_, paper)| paper.is_none()).count(),
        total: count,
    }
}

#[test]
fn default_method_localises_single_and_double_mismatches_and_rarely_raises_false_alarms() {
    let master = master_seed(DEFAULT_MASTER_SEED);
    println!("hidden-effect study, master seed {master} (MPMSCOPE_STUDY_SEED)");
    // Every limit below fails by chance on at most one master seed in a thousand when the
    // method fails at the rate given; the 22 of them together on at most one in 45.
    let mut checks = RateChecks::default();
    let (mut singles, mut doubles, mut cleans) = (Counts::default(), Counts::default(), Counts::default());
    for paper_rates in &PAPER_RATES {
        let noise_scale = paper_rates.noise_scale;
        let single = exact_localisations(master, 1, 80, noise_scale);
        let double = exact_localisations(master, 2, 40, noise_scale);
        let clean = exact_localisations(master, 0, 40, noise_scale);
        println!("noise ×{noise_scale}:");
        checks.at_most("exact single", single.total - single.exact, single.total, DESIGN_FAILURE_RATE);
        checks.at_most("exact double", double.total - double.exact, double.total, DESIGN_FAILURE_RATE);
        checks.at_most(
            "clean draws without a false alarm",
            clean.total - clean.exact,
            clean.total,
            DESIGN_FAILURE_RATE,
        );
        // A failed analysis has no flags to count: it is neither exact nor a false alarm.
        checks.near("paper's method (ARX): exact single", single.paper_exact, single.total, paper_rates.exact_single);
        checks.near("paper's method (ARX): exact double", double.paper_exact, double.total, paper_rates.exact_double);
        checks.near(
            "paper's method (ARX): false alarms",
            clean.total - clean.paper_exact - clean.paper_failed,
            clean.total,
            paper_rates.false_alarms,
        );
        singles.add(single);
        doubles.add(double);
        cleans.add(clean);
    }
    println!("every noise level:");
    checks.at_most("exact single", singles.total - singles.exact, singles.total, DESIGN_FAILURE_RATE);
    checks.at_most("exact double", doubles.total - doubles.exact, doubles.total, DESIGN_FAILURE_RATE);
    checks.at_most("clean draws without a false alarm", cleans.total - cleans.exact, cleans.total, DESIGN_FAILURE_RATE);
    let mut every = singles;
    every.add(doubles);
    every.add(cleans);
    checks.at_most("paper's method (ARX) gives an answer", every.paper_failed, every.total, PAPER_FAILURE_RATE);
    checks.assert_all();
}
