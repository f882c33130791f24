//! Hidden-effect study under what real plant data carry: coloured output noise and unmeasured
//! loads, through the Wood-Berry feed paths or where the reflux enters, at several noise levels,
//! PRBS holds and record lengths, on Wood-Berry and the Ogunnaike-Ray 3×3, and outputs that go
//! unrecorded now and then, with clean draws in every category as false-alarm traps.
//!
//! The master seed comes from `MPMSCOPE_STUDY_SEED` (printed, so that a failure can be
//! replayed); rates are scored over every draw, cause and size over every hidden effect.

mod common;

use common::hidden::{Hidden, Kinds, draw_hidden, master_seed, pct, size_is_right};
use mpmscope::analysis::{Analysis, AnalysisSettings, analyze};
use mpmscope::data::{DataUnits, Dataset, PrepareSettings, prepare};
use mpmscope::detect::Verdict;
use mpmscope::plant::{Submodel, TfMatrix, ogunnaike_ray, wood_berry};
use mpmscope::signal::{NoiseSpec, SetpointSpec};
use mpmscope::sim::{ClosedLoopSpec, DisturbanceSignal, FeedDisturbance, run_closed_loop};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Load {
    None,
    RandomWalk,
    Steps,
}

#[derive(Debug, Clone)]
struct Draw {
    /// The model: Wood-Berry, or the Ogunnaike-Ray 3×3 column.
    three_by_three: bool,
    load: Load,
    /// The load enters where the reflux does (through the plant's own `R` column), not with
    /// the feed.
    through_reflux: bool,
    /// AR(1) pole of the output noise; `None` is white.
    colour: Option<f64>,
    /// Outputs go unrecorded now and then, as in a historian's export (see [`Draw::drop_outputs`]).
    gaps: bool,
    noise_scale: f64,
    hold: usize,
    n_samples: usize,
    hidden: Vec<((usize, usize), Hidden)>,
    seed: u64,
}

impl Draw {
    fn random(rng: &mut ChaCha8Rng, category: &Category, n_hidden: usize) -> Self {
        let (load, coloured, harsh) = (category.load, category.coloured, category.harsh);
        let colour = match (coloured, harsh) {
            (false, _) => None,
            (true, false) => Some(rng.random_range(0.5..=0.95)),
            (true, true) => Some(0.97),
        };
        let noise_scale = if harsh {
            100.0
        } else if rng.random::<bool>() {
            1.0
        } else {
            10.0
        };
        let model = category.model();
        let mut cells: Vec<(usize, usize)> =
            (0..model.n_outputs()).flat_map(|i| (0..model.n_inputs()).map(move |j| (i, j))).collect();
        let hidden = (0..n_hidden)
            .map(|_| {
                let at = cells.remove(rng.random_range(0..cells.len()));
                // A submodel that is already second order (Ogunnaike-Ray's G33) has no
                // second-order counterpart to hide.
                let kinds = if matches!(model.submodel(at.0, at.1), Submodel::Fopdt(_)) {
                    Kinds::WithDynamics
                } else {
                    Kinds::Structural
                };
                (at, draw_hidden(rng, kinds))
            })
            .collect();
        Self {
            three_by_three: category.three_by_three,
            through_reflux: category.through_reflux,
            load,
            colour,
            gaps: category.gaps,
            noise_scale,
            hold: rng.random_range(50..=250),
            n_samples: rng.random_range(2000..=8000),
            hidden,
            seed: rng.random_range(1..1_000_000),
        }
    }

    fn disturbance(&self) -> Option<FeedDisturbance> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ 0x5eed_fee0);
        let n = self.n_samples;
        let signal = match self.load {
            Load::None => return None,
            Load::RandomWalk => {
                let step = 0.0005 * self.noise_scale.sqrt();
                let mut level = 0.0;
                DisturbanceSignal::Series(
                    (0..n)
                        .map(|_| {
                            let x: f64 = StandardNormal.sample(&mut rng);
                            level += step * x;
                            level
                        })
                        .collect(),
                )
            }
            Load::Steps => {
                let mut series = vec![0.0; n];
                for _ in 0..rng.random_range(3..=6) {
                    let at = rng.random_range(100..n);
                    let size = rng.random_range(0.01..=0.05) * if rng.random::<bool>() { 1.0 } else { -1.0 };
                    series[at..].iter_mut().for_each(|v| *v += size);
                }
                DisturbanceSignal::Series(series)
            }
        };
        if self.through_reflux {
            let column = |i: usize| vec![wood_berry().submodel(i, 0).clone()];
            let path = TfMatrix::new(1.0, vec![column(0), column(1)], vec!["R load".into()], vec![])
                .expect("a column of the preset is a valid model");
            return Some(FeedDisturbance { path, signals: vec![signal] });
        }
        Some(FeedDisturbance::wood_berry(signal))
    }

    fn simulate(&self) -> (TfMatrix, Dataset) {
        let model = if self.three_by_three { ogunnaike_ray() } else { wood_berry() };
        let mut plant = model.clone();
        for ((i, j), hidden) in &self.hidden {
            plant = plant.with_submodel(*i, *j, hidden.apply(model.submodel(*i, *j))).expect("valid plant");
        }
        let defaults = ClosedLoopSpec::for_model(model.clone());
        let levels = match defaults.setpoints.clone() {
            SetpointSpec::Prbs { levels, .. } => levels,
            SetpointSpec::Series(_) => unreachable!("the default setpoints are a PRBS"),
        };
        let spec = ClosedLoopSpec {
            plant,
            noise: NoiseSpec {
                sigma: defaults.noise.sigma.iter().map(|s| s * self.noise_scale).collect(),
                colour: self.colour,
            },
            setpoints: SetpointSpec::Prbs { band: 1.0 / self.hold as f64, levels },
            feed_disturbance: self.disturbance(),
            n_samples: self.n_samples,
            seed: self.seed,
            ..defaults
        };
        let run = run_closed_loop(&spec).expect("the study's runs are valid");
        if !self.gaps {
            return (model, run.dataset);
        }
        let settings = PrepareSettings { units: DataUnits::Deviation, ..PrepareSettings::default() };
        let prepared = prepare(self.drop_outputs(run.dataset), &model, &settings).expect("gappy records prepare");
        (model, prepared.dataset)
    }

    /// The record with 3 % of its output samples missing (NaN, as a reader leaves a
    /// bad-quality cell), in runs of 1 to 40 samples of one output at random places.
    fn drop_outputs(&self, mut data: Dataset) -> Dataset {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ 0x6a95);
        let (n, m) = (data.n_samples(), data.n_outputs());
        let mut missing = vec![false; n];
        while missing.iter().filter(|&&x| x).count() < n * 3 / 100 {
            let (length, output) = (rng.random_range(1..=40), rng.random_range(0..m));
            let at = rng.random_range(0..n - length);
            data.y.channel_mut(output)[at..at + length].fill(f64::NAN);
            missing[at..at + length].fill(true);
        }
        data
    }
}

/// What one draw's analysis got right.
#[derive(Debug, Default, Clone, Copy)]
struct Score {
    exact: bool,
    /// Flagged a submodel that is right.
    wrong_flag: bool,
    effects: usize,
    cause_right: usize,
    size_right: usize,
    /// "Cannot tell" on a hidden effect: no wrong answer, no right one.
    undecided: usize,
    claimed_improvement_pct: f64,
    extended_is_model: bool,
    /// Per kind of hidden change ([`KINDS`]): effects, located, first cause right, size right.
    by_kind: [[usize; 4]; 4],
}

/// The kinds of hidden change, as [`Hidden::cause`] names them, in the order rates are printed.
const KINDS: [&str; 4] = ["gain", "time_constant", "delay", "dynamics"];

fn kind_index(hidden: &Hidden) -> usize {
    KINDS.iter().position(|k| *k == hidden.cause()).expect("every hidden change is of a listed kind")
}

fn score(draw: &Draw, model: &TfMatrix, analysis: &Analysis) -> Score {
    let mut expected: Vec<(usize, usize)> = draw.hidden.iter().map(|(at, _)| *at).collect();
    expected.sort();
    let mut flagged = analysis.flagged.clone();
    flagged.sort();
    if flagged != expected {
        let p_values: Vec<String> = flagged
            .iter()
            .map(|&(i, j)| format!("G{}{} p {:.1e}", i + 1, j + 1, analysis.localisation.tests[i][j].p_value))
            .collect();
        let noise: Vec<String> = analysis
            .localisation
            .noise_models
            .iter()
            .map(|m| format!("{}AR({}) c {}", if m.differenced { "D" } else { "" }, m.order, m.moving_average))
            .collect();
        println!(
            "  missed: hidden {:?} flagged {p_values:?} noise {noise:?} (load {:?}, colour {:?}, noise x{}, hold {}, N {}, seed {})",
            draw.hidden, draw.load, draw.colour, draw.noise_scale, draw.hold, draw.n_samples, draw.seed
        );
    }
    let mut s = Score {
        exact: flagged == expected,
        wrong_flag: flagged.iter().any(|at| !expected.contains(at)),
        effects: draw.hidden.len(),
        claimed_improvement_pct: analysis.improvement.outputs.iter().map(|o| o.reduction_pct).fold(0.0, f64::max),
        extended_is_model: analysis.extended_model == *model,
        ..Score::default()
    };
    for ((i, j), hidden) in &draw.hidden {
        if analysis.localisation.tests[*i][*j].verdict == Verdict::CannotTell {
            s.undecided += 1;
        }
        let kind = &mut s.by_kind[kind_index(hidden)];
        kind[0] += 1;
        let Some(finding) = analysis.findings.iter().find(|f| (f.output, f.input) == (*i, *j)) else { continue };
        let cause_right = finding.causes.first().map(|c| c.as_str()) == Some(hidden.cause());
        let size_right = size_is_right(hidden, model.submodel(*i, *j), &finding.estimate);
        for (tally, counts) in kind[1..].iter_mut().zip([true, cause_right, size_right]) {
            *tally += usize::from(counts);
        }
        s.cause_right += usize::from(cause_right);
        s.size_right += usize::from(size_right);
    }
    s
}

struct Category {
    name: String,
    three_by_three: bool,
    load: Load,
    through_reflux: bool,
    gaps: bool,
    coloured: bool,
    harsh: bool,
}

impl Category {
    fn model(&self) -> TfMatrix {
        if self.three_by_three { ogunnaike_ray() } else { wood_berry() }
    }
}

#[derive(Default)]
struct Rates {
    clean: usize,
    false_alarms: usize,
    singles: usize,
    singles_exact: usize,
    doubles: usize,
    doubles_exact: usize,
    effects: usize,
    cause_right: usize,
    size_right: usize,
    undecided: usize,
    clean_improvements: Vec<f64>,
    clean_extended_is_model: usize,
    by_kind: [[usize; 4]; 4],
}

/// The least rates a set of draws must reach (percentages; false alarms as a share).
struct Limits {
    false_alarms: f64,
    single: f64,
    double: f64,
    cause: f64,
    size: f64,
}

impl Rates {
    fn median_claimed_improvement(&self) -> f64 {
        median(&mut self.clean_improvements.clone())
    }

    fn summary(&self) -> String {
        format!(
            "clean {:>3}: false alarms {:>5.1} %, median claimed improvement {:>5.1} %, extended = model {}/{} | \
             single {:>5.1} % of {}, double {:>5.1} % of {} exact | cause {:>5.1} %, size {:>5.1} % of {} effects, \
             cannot tell {}",
            self.clean,
            pct(self.false_alarms, self.clean),
            self.median_claimed_improvement(),
            self.clean_extended_is_model,
            self.clean,
            pct(self.singles_exact, self.singles),
            self.singles,
            pct(self.doubles_exact, self.doubles),
            self.doubles,
            pct(self.cause_right, self.effects),
            pct(self.size_right, self.effects),
            self.effects,
            self.undecided,
        )
    }

    fn check(&self, scope: &str, failures: &mut Vec<String>, limits: Limits) {
        let mut check = |ok: bool, what: &str| {
            if !ok {
                failures.push(format!("{scope}: {what}"));
            }
        };
        check(self.false_alarms as f64 <= limits.false_alarms * self.clean as f64, "false alarms on clean draws");
        check(self.median_claimed_improvement() <= 5.0, "median claimed improvement on clean draws");
        check(pct(self.singles_exact, self.singles) >= limits.single, "single mismatches located exactly");
        check(pct(self.doubles_exact, self.doubles) >= limits.double, "double mismatches located exactly");
        check(pct(self.cause_right, self.effects) >= limits.cause, "first cause right over every hidden effect");
        check(pct(self.size_right, self.effects) >= limits.size, "size right over every hidden effect");
    }

    fn add(&mut self, other: &Rates) {
        self.clean += other.clean;
        self.false_alarms += other.false_alarms;
        self.singles += other.singles;
        self.singles_exact += other.singles_exact;
        self.doubles += other.doubles;
        self.doubles_exact += other.doubles_exact;
        self.effects += other.effects;
        self.cause_right += other.cause_right;
        self.size_right += other.size_right;
        self.undecided += other.undecided;
        self.clean_improvements.extend_from_slice(&other.clean_improvements);
        self.clean_extended_is_model += other.clean_extended_is_model;
        self.add_kinds(&other.by_kind);
    }

    fn add_kinds(&mut self, by_kind: &[[usize; 4]; 4]) {
        for (ours, theirs) in self.by_kind.iter_mut().flatten().zip(by_kind.iter().flatten()) {
            *ours += theirs;
        }
    }

    /// One line per kind of hidden change: located, first cause right and size right.
    fn kinds_summary(&self) -> String {
        KINDS
            .iter()
            .zip(&self.by_kind)
            .map(|(kind, [effects, located, cause, size])| {
                format!(
                    "  {kind:<14} {effects:>3} effects: located {:>5.1} %, cause {:>5.1} %, size {:>5.1} %",
                    pct(*located, *effects),
                    pct(*cause, *effects),
                    pct(*size, *effects)
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}

fn study(category: &Category, master: u64, per_kind: usize) -> Rates {
    let mut rng = ChaCha8Rng::seed_from_u64(master);
    let draws: Vec<Draw> = [0usize, 1, 2]
        .iter()
        .flat_map(|&n_hidden| {
            let count = if n_hidden == 2 { per_kind / 2 } else { per_kind };
            (0..count).map(move |_| n_hidden).collect::<Vec<_>>()
        })
        .map(|n_hidden| Draw::random(&mut rng, category, n_hidden))
        .collect();
    let scores: Vec<(usize, Score)> = draws
        .par_iter()
        .map(|draw| {
            let (model, dataset) = draw.simulate();
            let analysis = analyze(&dataset, &model, &AnalysisSettings::default()).expect("the study's data analyse");
            (draw.hidden.len(), score(draw, &model, &analysis))
        })
        .collect();
    let mut r = Rates::default();
    for (n_hidden, s) in scores {
        match n_hidden {
            0 => {
                r.clean += 1;
                r.false_alarms += usize::from(s.wrong_flag);
                r.clean_improvements.push(s.claimed_improvement_pct);
                r.clean_extended_is_model += usize::from(s.extended_is_model);
            }
            1 => {
                r.singles += 1;
                r.singles_exact += usize::from(s.exact);
            }
            _ => {
                r.doubles += 1;
                r.doubles_exact += usize::from(s.exact);
            }
        }
        r.effects += s.effects;
        r.cause_right += s.cause_right;
        r.size_right += s.size_right;
        r.undecided += s.undecided;
        r.add_kinds(&s.by_kind);
    }
    r
}

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    if values.is_empty() { 0.0 } else { values[values.len() / 2] }
}

/// Clean and single-mismatch draws per category (half as many doubles), unless
/// `MPMSCOPE_STUDY_DRAWS` asks for more to measure a rate closely.
fn draws_per_kind() -> usize {
    std::env::var("MPMSCOPE_STUDY_DRAWS").ok().and_then(|s| s.parse().ok()).unwrap_or(16)
}

/// Categories whose name contains `MPMSCOPE_STUDY_ONLY` (all when unset): to replay one.
fn selected(name: &str) -> bool {
    std::env::var("MPMSCOPE_STUDY_ONLY").map_or(true, |only| name.contains(&only))
}

#[test]
fn verdicts_hold_under_coloured_noise_and_unmeasured_feed_disturbances() {
    let master = master_seed(20261216);
    println!("master seed {master} (MPMSCOPE_STUDY_SEED)");
    // (name, Ogunnaike-Ray 3×3, load, coloured noise, noise ×100 with AR 0.97, whether the
    // guards are asserted). The 3×3 preset has no documented load path, so it carries none.
    let categories = [
        ("white, no load", false, Load::None, false, false, true),
        ("AR noise, no load", false, Load::None, true, false, true),
        ("white, random-walk feed", false, Load::RandomWalk, false, false, true),
        ("AR noise, random-walk feed", false, Load::RandomWalk, true, false, true),
        ("white, feed steps", false, Load::Steps, false, false, true),
        ("AR noise, feed steps", false, Load::Steps, true, false, true),
        ("3x3, AR noise, no load", true, Load::None, true, false, true),
        ("AR noise, random-walk reflux load", false, Load::RandomWalk, true, false, true),
        ("white, reflux load steps", false, Load::Steps, false, false, true),
        ("AR noise, random-walk feed, output gaps", false, Load::RandomWalk, true, false, true),
        // Noise ×100 and AR 0.97: rates reported; "cannot tell" is a right answer here.
        ("x100 noise, AR 0.97, no load", false, Load::None, true, true, false),
    ];
    let mut failures = Vec::new();
    let mut pooled = Rates::default();
    for (index, (name, three_by_three, load, coloured, harsh, asserted)) in categories.into_iter().enumerate() {
        let (through_reflux, gaps) = (name.contains("reflux"), name.contains("gaps"));
        if !selected(name) {
            continue;
        }
        let category = Category { name: name.into(), three_by_three, load, through_reflux, gaps, coloured, harsh };
        let r = study(&category, master.wrapping_add(index as u64), draws_per_kind());
        println!("{:<28} {}", category.name, r.summary());
        if !asserted {
            continue;
        }
        // Per category, 16 draws of a kind: one clean draw in 16 is flagged by chance about
        // one master seed in seven at family_alpha 0.01, so two are allowed here and the
        // issue's targets are asserted on the pooled rates below.
        r.check(
            name,
            &mut failures,
            Limits { false_alarms: 1.0 / 8.0, single: 87.5, double: 75.0, cause: 90.0, size: 90.0 },
        );
        pooled.add(&r);
    }
    println!("{:<28} {}", "pooled (asserted)", pooled.summary());
    println!("{}", pooled.kinds_summary());
    // The targets, on the pooled draws. False alarms: at most 3.1 % of the clean draws
    // (5 of 160); at the design's 1 %, six or more happen on about one master seed in 170.
    pooled.check(
        "pooled",
        &mut failures,
        Limits { false_alarms: 1.0 / 32.0, single: 95.0, double: 90.0, cause: 95.0, size: 95.0 },
    );
    assert!(failures.is_empty(), "{failures:?}");
}

/// A draw of the study (seed 7770001) that the start grid once got wrong: both submodels of
/// row 1 are wrong, the loop swings hard, and a time constant 1.3 times the model's, halfway
/// between grid points a factor of 2 apart, was matched better by two samples of dead time;
/// the iteration from there stopped in another minimum and both sizes came out wrong.
#[test]
fn two_wrong_submodels_of_a_row_in_a_swinging_loop_get_their_causes_and_sizes() {
    let draw = Draw {
        three_by_three: false,
        load: Load::None,
        through_reflux: false,
        colour: Some(0.9162350316203448),
        gaps: false,
        noise_scale: 1.0,
        hold: 177,
        n_samples: 3154,
        hidden: vec![((0, 0), Hidden::Delay(4.0)), ((0, 1), Hidden::TimeConstant(1.305117070669919))],
        seed: 317251,
    };
    assert_exact_with_causes_and_sizes(&draw);
}

/// A draw of the study (seed 8675309, 64 draws of the 3×3 category) whose second-order G12
/// showed in the structure tests of all of row 1, G11's (F 215) above its own (F 106): given a
/// second-order shape each, in the order of those statistics, G13's flagged at p 1e-134.
#[test]
fn a_second_order_submodel_whose_misfit_its_neighbours_echo_is_the_only_one_enriched() {
    let draw = Draw {
        three_by_three: true,
        load: Load::None,
        through_reflux: false,
        colour: Some(0.6320283596934224),
        gaps: false,
        noise_scale: 1.0,
        hold: 116,
        n_samples: 4196,
        hidden: vec![((1, 1), Hidden::Delay(2.0)), ((0, 1), Hidden::SecondOrder { ratio: 0.7531457933811981 })],
        seed: 745318,
    };
    let analysis = assert_exact_with_causes_and_sizes(&draw);
    let row = &analysis.localisation.structure.submodels()[0];
    assert!(matches!((&row[0], &row[2]), (Submodel::Fopdt(_), Submodel::Fopdt(_))), "{row:?}");
}

/// Analyses `draw` and asserts that it flags exactly its hidden effects, each with its cause
/// and size right.
fn assert_exact_with_causes_and_sizes(draw: &Draw) -> Analysis {
    let (model, dataset) = draw.simulate();
    let analysis = analyze(&dataset, &model, &AnalysisSettings::default()).expect("the draw analyses");
    let score = score(draw, &model, &analysis);
    assert!(score.exact, "flagged {:?}", analysis.flagged);
    let effects = draw.hidden.len();
    assert_eq!((score.cause_right, score.size_right), (effects, effects), "{:#?}", analysis.findings);
    analysis
}
