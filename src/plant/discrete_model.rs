//! The sampled MIMO model: one [`DiscreteTf`] per submodel, the ZOH blocks both are built
//! from, a delay-line simulation and, on request, a state-space realisation.
//!
//! Dead time costs memory linear in its length only in the delay line ([`DelayLine`]): one ring
//! of past inputs per input, as long as the longest dead time read from it, and the few lag
//! states of each submodel. The state-space realisation ([`DiscreteModel::realise`]) turns the
//! same rings into shift-register states, so its square matrices grow with the square of the
//! dead time; only the MPC needs it, for its prediction matrices, and callers bound
//! [`DiscreteModel::n_states`] before asking for it.
//!
//! The realisation keeps one shift register per input, as long as the longest dead time any
//! submodel reads from that input, and one small block of states per non-zero submodel that
//! taps the register where its dead time ends. Sharing the register per input instead of
//! giving each submodel its own delay chain keeps the state small (Wood-Berry: 7 + 3 shift
//! states and 4 lag states = 14, against 18 with a chain per submodel), which the MPC pays for
//! at every step.

use std::ops::Range;

use nalgebra::DMatrix;
use rayon::prelude::*;

use super::discrete_tf::DiscreteTf;
use super::model::TfMatrix;
use super::state_space::StateSpace;
use super::zoh::{ZohBlock, zoh_block};
use crate::signal::Signals;

/// A [`TfMatrix`] sampled with a zero-order hold every `ts`.
#[derive(Debug, Clone)]
pub struct DiscreteModel {
    continuous: TfMatrix,
    submodels: Vec<Vec<DiscreteTf>>,
    /// `[output][input]`, `None` where no input reaches the output.
    blocks: Vec<Vec<Option<ZohBlock>>>,
}

impl TfMatrix {
    /// Samples every submodel with an exact zero-order hold (fractional dead times included).
    /// Infallible: a `TfMatrix` is validated at construction.
    pub fn discretise(&self) -> DiscreteModel {
        DiscreteModel::new(self)
    }
}

impl DiscreteModel {
    fn new(continuous: &TfMatrix) -> Self {
        let ts = continuous.ts();
        let blocks: Vec<Vec<Option<ZohBlock>>> =
            continuous.submodels().iter().map(|row| row.iter().map(|sub| zoh_block(sub, ts)).collect()).collect();
        let submodels = blocks
            .iter()
            .map(|row| {
                row.iter()
                    .map(|block| match block {
                        Some(block) => {
                            let (num, den) = block.transfer_function();
                            DiscreteTf { num, den }
                        }
                        None => DiscreteTf::zero(),
                    })
                    .collect()
            })
            .collect();
        Self { continuous: continuous.clone(), submodels, blocks }
    }

    /// The sample time.
    pub fn ts(&self) -> f64 {
        self.continuous.ts()
    }
    /// Inputs of the model.
    pub fn n_inputs(&self) -> usize {
        self.continuous.n_inputs()
    }
    /// Outputs of the model.
    pub fn n_outputs(&self) -> usize {
        self.continuous.n_outputs()
    }
    /// The inputs' names.
    pub fn inputs(&self) -> &[String] {
        self.continuous.inputs()
    }
    /// The outputs' names.
    pub fn outputs(&self) -> &[String] {
        self.continuous.outputs()
    }
    /// The continuous model this was sampled from.
    pub fn continuous(&self) -> &TfMatrix {
        &self.continuous
    }

    /// `Gij` sampled, with 0-based `output` and `input`.
    ///
    /// # Panics
    /// When an index is out of range, like slice indexing.
    pub fn submodel(&self, output: usize, input: usize) -> &DiscreteTf {
        &self.submodels[output][input]
    }

    /// Every sampled submodel, `[output][input]`.
    pub fn submodels(&self) -> &[Vec<DiscreteTf>] {
        &self.submodels
    }

    /// The input history each input needs: the oldest sample any submodel reads from it.
    fn history_lengths(&self) -> Vec<usize> {
        (0..self.n_inputs())
            .map(|j| self.blocks.iter().filter_map(|row| row[j].as_ref()).map(ZohBlock::max_tap).max().unwrap_or(0))
            .collect()
    }

    /// The state dimension of [`Self::realise`], counted without building it: the shift
    /// registers (one state per sample of dead time) and the lag states. It is also the number
    /// of values a [`DelayLine`] keeps, whose memory is linear in it where the realisation's is
    /// quadratic.
    pub fn n_states(&self) -> usize {
        let lags: usize = self.blocks.iter().flatten().flatten().map(ZohBlock::n_states).sum();
        self.history_lengths().iter().sum::<usize>() + lags
    }

    /// The first direct path `(output, input)`, inputs first: a submodel that passes its input
    /// straight through within the sample (biproper without dead time), the `D ≠ 0` of the
    /// realisation.
    pub fn direct_feedthrough(&self) -> Option<(usize, usize)> {
        (0..self.n_inputs()).find_map(|j| {
            (0..self.n_outputs())
                .find(|&i| self.blocks[i][j].as_ref().is_some_and(|b| feeds_through_now(b.feedthrough)))
                .map(|i| (i, j))
        })
    }

    /// The MIMO realisation `x(k+1) = A x + B u`, `y = C x + D u`; `D` is non-zero only where a
    /// submodel passes its input straight through (biproper, no dead time). States: first one
    /// shift register per input (`u_j(k−1), u_j(k−2), …` up to the longest dead time read from
    /// input `j`), then the lag states of each non-zero submodel in row-major order. Its
    /// matrices hold `n_states()²` numbers: bound [`Self::n_states`] first.
    pub fn realise(&self) -> StateSpace {
        realise(&self.blocks, &self.history_lengths(), self.n_inputs(), self.n_outputs())
    }

    /// A simulation stepped sample by sample from rest, with memory linear in the dead time.
    pub fn delay_line(&self) -> DelayLine {
        DelayLine::new(self)
    }

    /// Steady-state gains `[output][input]` of the sampled model (equal to the continuous ones).
    pub fn dc_gain(&self) -> Vec<Vec<f64>> {
        self.submodels.iter().map(|row| row.iter().map(DiscreteTf::dc_gain).collect()).collect()
    }

    /// Outputs for inputs `u` (channels × samples) from a zero state; `y[k]` depends on `u[0..=k]`.
    ///
    /// # Panics
    /// When `u` does not have `n_inputs()` channels: callers check shapes where the signals are
    /// built (the dataset and simulation boundaries).
    pub fn simulate(&self, u: &Signals) -> Signals {
        assert_eq!(
            u.n_channels(),
            self.n_inputs(),
            "simulate needs one input channel per model input (callers check shapes at construction)"
        );
        // Each output sums only its own submodels' states, in the order the whole model sums
        // them, so the outputs are simulated side by side with the same numbers: on a long
        // record the prediction was a stretch of the analysis on one core.
        let y = (0..self.n_outputs()).into_par_iter().map(|output| self.simulate_output(u, output)).collect();
        Signals::from_channels(y).expect("every output channel was allocated with n_samples samples")
    }

    /// Output `output` of [`Self::simulate`].
    fn simulate_output(&self, u: &Signals, output: usize) -> Vec<f64> {
        let n_samples = u.n_samples();
        // The whole input is at hand: the lags read its past in place, with no ring to fill.
        let mut states = LagStates::of_outputs(self, output..output + 1);
        let mut uk = vec![0.0; self.n_inputs()];
        let mut y = vec![0.0; n_samples];
        for (k, out) in y.iter_mut().enumerate() {
            for (j, value) in uk.iter_mut().enumerate() {
                *value = u.channel(j)[k];
            }
            let past = Recorded { u, k };
            *out = states.output_with(&past, &uk)[output];
            states.advance(&past, &uk);
        }
        y
    }

    /// Unit-step responses `[output][input][k]`, `n` samples each, step applied at `k = 0`.
    pub fn step_responses(&self, n: usize) -> Vec<Vec<Vec<f64>>> {
        self.submodels.iter().map(|row| row.iter().map(|tf| tf.step_response(n)).collect()).collect()
    }
}

/// Whether a block's direct term reads the input of the same sample.
fn feeds_through_now((age, d): (usize, f64)) -> bool {
    d != 0.0 && age == 0
}

/// One submodel's lag states in a [`DelayLine`].
#[derive(Debug, Clone)]
struct LagBlock {
    output: usize,
    input: usize,
    /// `Φ`, row-major.
    phi: Vec<f64>,
    /// `(t, Γₜ)` with `t ≥ 1`, newest first, read from the input history.
    past_taps: Vec<(usize, Vec<f64>)>,
    /// `Γ₀`, driven by the input of the same sample (`None` when the dead time is a sample or
    /// more).
    present_tap: Option<Vec<f64>>,
    c: Vec<f64>,
    /// The direct term and the age of the input it reads.
    feedthrough: (usize, f64),
    x: Vec<f64>,
    next: Vec<f64>,
}

/// The inputs of the past, one ring per input: `u_j(k−1) … u_j(k−L_j)`.
#[derive(Debug, Clone)]
struct InputHistory {
    rings: Vec<Vec<f64>>,
    /// Per input, the slot of the oldest value, where `u(k)` goes.
    oldest: Vec<usize>,
}

/// The inputs before the present sample, as the lags read them.
trait PastInputs {
    /// `u_j(k − age)`, `1 ≤ age ≤ L_j`.
    fn past(&self, j: usize, age: usize) -> f64;
}

impl PastInputs for InputHistory {
    fn past(&self, j: usize, age: usize) -> f64 {
        let ring = &self.rings[j];
        let index = self.oldest[j] + ring.len() - age;
        ring[if index >= ring.len() { index - ring.len() } else { index }]
    }
}

/// A whole input record at sample `k`, zero before it starts (the model starts at rest).
struct Recorded<'u> {
    u: &'u Signals,
    k: usize,
}

impl PastInputs for Recorded<'_> {
    fn past(&self, j: usize, age: usize) -> f64 {
        self.k.checked_sub(age).map_or(0.0, |at| self.u.channel(j)[at])
    }
}

impl InputHistory {
    fn push(&mut self, u: &[f64]) {
        for ((ring, oldest), &value) in self.rings.iter_mut().zip(&mut self.oldest).zip(u) {
            if !ring.is_empty() {
                ring[*oldest] = value;
                *oldest = if *oldest + 1 == ring.len() { 0 } else { *oldest + 1 };
            }
        }
    }
}

/// The sampled model stepped in place from rest (`u(k) = 0` for `k < 0`): one ring of past
/// inputs per input and the lag states of each submodel, allocated once. Its sums run in the
/// order of the realisation's rows (older input taps, then lag states, then the present input),
/// so it gives the numbers the state-space simulation gives.
#[derive(Debug, Clone)]
pub struct DelayLine {
    history: InputHistory,
    states: LagStates,
}

impl DelayLine {
    fn new(model: &DiscreteModel) -> Self {
        let rings: Vec<Vec<f64>> = model.history_lengths().into_iter().map(|len| vec![0.0; len]).collect();
        let history = InputHistory { oldest: vec![0; rings.len()], rings };
        Self { history, states: LagStates::new(model) }
    }

    /// `y(k)` from the lag states and the past inputs, without any direct term of `u(k)`
    /// (for a loop that measures before it acts; see [`DiscreteModel::direct_feedthrough`]).
    pub fn output(&mut self) -> &[f64] {
        self.states.output(&self.history)
    }

    /// `y(k)` for the input `u(k)`, direct terms included (the realisation's `D`, added by
    /// input after everything else).
    pub fn output_with(&mut self, u: &[f64]) -> &[f64] {
        self.states.output_with(&self.history, u)
    }

    /// Steps every lag with `u(k)` and pushes `u(k)` into the history.
    pub fn advance(&mut self, u: &[f64]) {
        self.states.advance(&self.history, u);
        self.history.push(u);
    }
}

/// The lag states of every submodel and the outputs they make, stepped against a record of
/// the past inputs: the [`DelayLine`]'s own ring in a loop, the whole input in a simulation.
#[derive(Debug, Clone)]
struct LagStates {
    blocks: Vec<LagBlock>,
    y: Vec<f64>,
}

impl LagStates {
    fn new(model: &DiscreteModel) -> Self {
        Self::of_outputs(model, 0..model.n_outputs())
    }

    /// The states of the submodels of `outputs` alone; the other outputs stay zero.
    fn of_outputs(model: &DiscreteModel, outputs: Range<usize>) -> Self {
        let column = |gamma: &nalgebra::DVector<f64>| gamma.iter().copied().collect::<Vec<_>>();
        let mut blocks = Vec::new();
        for (output, row) in model.blocks.iter().enumerate().filter(|(output, _)| outputs.contains(output)) {
            for (input, block) in row.iter().enumerate() {
                let Some(block) = block else { continue };
                let mut past_taps: Vec<(usize, Vec<f64>)> =
                    block.taps.iter().filter(|(t, _)| *t > 0).map(|(t, g)| (*t, column(g))).collect();
                past_taps.sort_by_key(|(t, _)| *t);
                let n = block.n_states();
                blocks.push(LagBlock {
                    output,
                    input,
                    phi: (0..n * n).map(|at| block.phi[(at / n, at % n)]).collect(),
                    past_taps,
                    present_tap: block.taps.iter().find(|(t, _)| *t == 0).map(|(_, g)| column(g)),
                    c: block.c.iter().copied().collect(),
                    feedthrough: block.feedthrough,
                    x: vec![0.0; n],
                    next: vec![0.0; n],
                });
            }
        }
        Self { blocks, y: vec![0.0; model.n_outputs()] }
    }

    fn output(&mut self, history: &impl PastInputs) -> &[f64] {
        self.y.fill(0.0);
        // The realisation's C has the delayed direct terms (register columns) before every lag
        // state.
        for block in &self.blocks {
            let (age, d) = block.feedthrough;
            if d != 0.0 && age > 0 {
                self.y[block.output] += d * history.past(block.input, age);
            }
        }
        // Term by term into the output, as the realisation's row of C sums them.
        for block in &self.blocks {
            for (c, x) in block.c.iter().zip(&block.x) {
                self.y[block.output] += c * x;
            }
        }
        &self.y
    }

    fn output_with(&mut self, history: &impl PastInputs, u: &[f64]) -> &[f64] {
        self.output(history);
        for (j, &value) in u.iter().enumerate() {
            for block in &self.blocks {
                if block.input == j && feeds_through_now(block.feedthrough) {
                    self.y[block.output] += block.feedthrough.1 * value;
                }
            }
        }
        &self.y
    }

    fn advance(&mut self, history: &impl PastInputs, u: &[f64]) {
        for block in &mut self.blocks {
            let n = block.x.len();
            for r in 0..n {
                let from_history =
                    block.past_taps.iter().map(|(age, gamma)| gamma[r] * history.past(block.input, *age));
                let from_lags = block.phi[r * n..(r + 1) * n].iter().zip(&block.x).map(|(a, x)| a * x);
                let sum: f64 = from_history.chain(from_lags).sum();
                block.next[r] = match &block.present_tap {
                    Some(gamma) => sum + gamma[r] * u[block.input],
                    None => sum,
                };
            }
            std::mem::swap(&mut block.x, &mut block.next);
        }
    }
}

/// Builds the MIMO realisation. State layout: the shift registers of inputs 1..m
/// (`s_j,t(k) = u_j(k − t)`, `t = 1..L_j`), then the states of each non-zero block in
/// row-major order. A block reading tap 0 enters through `B` (state) or `D` (output); any
/// older tap enters through the register state in `A` or `C`.
fn realise(blocks: &[Vec<Option<ZohBlock>>], register_len: &[usize], n_inputs: usize, n_outputs: usize) -> StateSpace {
    let register_start: Vec<usize> = register_len
        .iter()
        .scan(0, |start, len| {
            let this = *start;
            *start += len;
            Some(this)
        })
        .collect();
    let n_register: usize = register_len.iter().sum();
    let n_states = n_register + blocks.iter().flatten().flatten().map(ZohBlock::n_states).sum::<usize>();

    let mut ss = StateSpace {
        a: DMatrix::zeros(n_states, n_states),
        b: DMatrix::zeros(n_states, n_inputs),
        c: DMatrix::zeros(n_outputs, n_states),
        d: DMatrix::zeros(n_outputs, n_inputs),
    };
    for j in 0..n_inputs {
        for t in 0..register_len[j] {
            let state = register_start[j] + t;
            if t == 0 {
                ss.b[(state, j)] = 1.0;
            } else {
                ss.a[(state, state - 1)] = 1.0;
            }
        }
    }
    // The register state holding u_j(k − tap), tap ≥ 1.
    let register = |j: usize, tap: usize| register_start[j] + tap - 1;
    let mut offset = n_register;
    for (i, row) in blocks.iter().enumerate() {
        for (j, block) in row.iter().enumerate() {
            let Some(block) = block else { continue };
            let n = block.n_states();
            ss.a.view_mut((offset, offset), (n, n)).copy_from(&block.phi);
            for (tap, gamma) in &block.taps {
                let mut target = if *tap == 0 {
                    ss.b.view_mut((offset, j), (n, 1))
                } else {
                    ss.a.view_mut((offset, register(j, *tap)), (n, 1))
                };
                target += gamma;
            }
            let mut c_row = ss.c.view_mut((i, offset), (1, n));
            c_row += &block.c;
            let (tap, d) = block.feedthrough;
            if d != 0.0 {
                if tap == 0 {
                    ss.d[(i, j)] += d;
                } else {
                    ss.c[(i, register(j, tap))] += d;
                }
            }
            offset += n;
        }
    }
    ss
}

#[cfg(test)]
mod tests {
    use super::super::model::{Rational, Submodel};
    use super::*;
    use nalgebra::DMatrix;

    fn mixed_model() -> TfMatrix {
        // Every kind of block: fractional lag, biproper without and with fractional dead time,
        // a pure gain with dead time, a second-order lag and no path at all.
        let lead_lag = |delay| Submodel::Rational(Rational { num: vec![3.0, 1.0], den: vec![1.5, 1.0], delay });
        let second_order = Submodel::Rational(Rational { num: vec![2.0], den: vec![4.0, 2.0, 1.0], delay: 1.7 });
        TfMatrix::new(
            0.5,
            vec![
                vec![Submodel::fopdt(1.2, 3.0, 0.8), lead_lag(0.0), Submodel::Zero],
                vec![Submodel::fopdt(-0.7, 0.0, 1.0), lead_lag(0.2), second_order],
            ],
            vec![],
            vec![],
        )
        .expect("a valid model")
    }

    fn test_input(n_inputs: usize, n_samples: usize) -> Signals {
        // Deterministic, rich in steps of different lengths per channel.
        let channels = (0..n_inputs)
            .map(|j| (0..n_samples).map(|k| ((k * (j + 3) / 7 + j) % 5) as f64 - 2.0 + 0.1 * k as f64).collect())
            .collect();
        Signals::from_channels(channels).expect("equal lengths")
    }

    #[test]
    fn state_space_and_transfer_functions_give_the_same_outputs() {
        let model = mixed_model().discretise();
        let u = test_input(3, 120);
        let y = model.simulate(&u);
        for i in 0..model.n_outputs() {
            let mut expected = vec![0.0; u.n_samples()];
            for j in 0..model.n_inputs() {
                for (e, v) in expected.iter_mut().zip(model.submodel(i, j).simulate(u.channel(j))) {
                    *e += v;
                }
            }
            for (k, (got, want)) in y.channel(i).iter().zip(&expected).enumerate() {
                assert!((got - want).abs() < 1e-10 * (1.0 + want.abs()), "y{} k={k}: {got} vs {want}", i + 1);
            }
        }
    }

    #[test]
    fn direct_feedthrough_appears_in_d_only_for_the_undelayed_biproper_submodel() {
        let model = mixed_model().discretise();
        let d = &model.realise().d;
        assert!((d[(0, 1)] - 2.0).abs() < 1e-14, "(3s+1)/(1.5s+1) starts at 2");
        let others = d.iter().enumerate().filter(|(index, _)| *index != 2).all(|(_, v)| *v == 0.0);
        assert!(others, "D = {d}");
    }

    #[test]
    fn state_space_steady_state_gain_equals_the_continuous_gains() {
        let model = mixed_model().discretise();
        let ss = model.realise();
        let n = ss.n_states();
        let identity_minus_a = DMatrix::identity(n, n) - &ss.a;
        let inverse = identity_minus_a.try_inverse().expect("a stable realisation has no pole at z = 1");
        let gain = &ss.c * inverse * &ss.b + &ss.d;
        for i in 0..model.n_outputs() {
            for j in 0..model.n_inputs() {
                let want = model.continuous().submodel(i, j).steady_state_gain();
                assert!((gain[(i, j)] - want).abs() < 1e-10, "G{}{}: {} vs {want}", i + 1, j + 1, gain[(i, j)]);
                assert!((model.dc_gain()[i][j] - want).abs() < 1e-10);
            }
        }
    }

    #[test]
    fn shared_shift_registers_keep_the_realisation_small() {
        let model = mixed_model().discretise();
        // Registers: input 1 reads taps 2 (FOPDT 0.8 → d=1, θ>0: taps 1, 2) and 2 (pure gain,
        // 1.0 = 2 samples); input 2 reads tap 1 (biproper, 0.2 → feed on tap 1); input 3 reads
        // taps 3, 4 (1.7 = 3.4 samples). Blocks: 1 + 1 + 0 + 1 + 2 states.
        assert_eq!(model.realise().n_states(), 2 + 1 + 4 + 5);
    }

    #[test]
    fn delay_line_gives_the_numbers_of_the_realisation_stepped_densely() {
        let model = mixed_model().discretise();
        let ss = model.realise();
        let u = test_input(3, 200);
        let y = model.simulate(&u);
        let mut x = nalgebra::DVector::zeros(ss.n_states());
        for k in 0..u.n_samples() {
            let uk = nalgebra::DVector::from_iterator(3, (0..3).map(|j| u.channel(j)[k]));
            let want = ss.output(&x, &uk);
            for i in 0..model.n_outputs() {
                assert!((y.channel(i)[k] - want[i]).abs() <= 1e-12 * (1.0 + want[i].abs()), "y{} k={k}", i + 1);
            }
            ss.advance(&mut x, &uk);
        }
    }

    #[test]
    fn a_whole_record_simulated_gives_the_bits_of_the_line_stepped_sample_by_sample() {
        let model = mixed_model().discretise();
        let u = test_input(3, 300);
        let y = model.simulate(&u);
        let mut line = model.delay_line();
        for k in 0..u.n_samples() {
            let uk: Vec<f64> = (0..3).map(|j| u.channel(j)[k]).collect();
            let stepped: Vec<u64> = line.output_with(&uk).iter().map(|v| v.to_bits()).collect();
            let whole: Vec<u64> = (0..model.n_outputs()).map(|i| y.channel(i)[k].to_bits()).collect();
            assert_eq!(whole, stepped, "k = {k}");
            line.advance(&uk);
        }
    }

    #[test]
    fn a_dead_time_of_a_million_samples_costs_a_million_values_not_their_square() {
        let model = TfMatrix::new(1.0, vec![vec![Submodel::fopdt(2.0, 3.0, 1e6)]], vec![], vec![])
            .expect("a valid model")
            .discretise();
        assert_eq!(model.n_states(), 1_000_000 + 1);
        let mut line = model.delay_line();
        for _ in 0..1000 {
            assert_eq!(line.output(), &[0.0]);
            line.advance(&[1.0]);
        }
    }
}
