//! Hidden-effect study of detection: random mismatches hidden in simulated closed loops; the
//! analysis sees only the data and the nominal model and must flag exactly the hidden set.
//! Rates are asserted over the whole draw and printed (`cargo test -- --nocapture`).

mod common;

use common::hidden::{Kinds, draws, pct};
use mpmscope::detect::{LocaliseSettings, PaperSettings, localise, paper_method};

const MASTER_SEED: u64 = 20_261_212;

struct Rates {
    exact: usize,
    /// The paper's method (ARX decorrelation) on the same draws, printed beside the default.
    paper_exact: usize,
    total: usize,
}

fn exact_localisation_rate(n_hidden: usize, count: usize, noise_scale: f64) -> Rates {
    let seed = MASTER_SEED + 1000 * n_hidden as u64 + noise_scale as u64;
    let mut exact = 0;
    let mut paper_exact = 0;
    for draw in draws(seed, count, n_hidden, noise_scale, Kinds::Structural) {
        let (model, data) = draw.simulate();
        let found = localise(&data, &model, &LocaliseSettings::default()).expect("simulated data analyse");
        if found.flagged() == draw.locations() {
            exact += 1;
        } else {
            println!(
                "missed: hidden {:?} (noise ×{noise_scale}, seed {}) flagged {:?}",
                draw.hidden,
                draw.seed,
                found.flagged()
            );
        }
        let paper = paper_method(&data, &model, &PaperSettings::arx()).expect("simulated data analyse");
        if paper.flagged == draw.locations() {
            paper_exact += 1;
        }
    }
    Rates { exact, paper_exact, total: count }
}

/// One line of rates: `(hits, total)` for exact single, exact double and false alarms.
fn print_rates(label: &str, single: (usize, usize), double: (usize, usize), false_alarms: (usize, usize)) {
    let rate = |(hits, total): (usize, usize)| format!("{:.0} % ({hits}/{total})", pct(hits, total));
    println!(
        "{label}: exact single {}, exact double {}, false alarms {}",
        rate(single),
        rate(double),
        rate(false_alarms)
    );
}

#[test]
fn default_method_localises_single_and_double_mismatches_and_rarely_raises_false_alarms() {
    println!("hidden-effect study, master seed {MASTER_SEED}");
    for noise_scale in [1.0, 10.0, 100.0] {
        let single = exact_localisation_rate(1, 80, noise_scale);
        let double = exact_localisation_rate(2, 40, noise_scale);
        let none = exact_localisation_rate(0, 40, noise_scale);
        let false_alarms = none.total - none.exact;
        print_rates(
            &format!("noise ×{noise_scale}"),
            (single.exact, single.total),
            (double.exact, double.total),
            (false_alarms, none.total),
        );
        let paper_false_alarms = none.total - none.paper_exact;
        print_rates(
            &format!("noise ×{noise_scale}, paper's method (ARX)"),
            (single.paper_exact, single.total),
            (double.paper_exact, double.total),
            (paper_false_alarms, none.total),
        );
        assert!(pct(single.exact, single.total) >= 95.0, "single mismatches at noise ×{noise_scale}");
        assert!(pct(double.exact, double.total) >= 90.0, "double mismatches at noise ×{noise_scale}");
        assert!(pct(false_alarms, none.total) <= 5.0, "false alarms at noise ×{noise_scale}");
    }
}
