//! The sampled MIMO model: one [`DiscreteTf`] per submodel and one state-space realisation,
//! both built once from the same ZOH blocks.
//!
//! The realisation keeps one shift register per input, as long as the longest dead time any
//! submodel reads from that input, and one small block of states per non-zero submodel that
//! taps the register where its dead time ends. Sharing the register per input instead of
//! giving each submodel its own delay chain keeps the state small (Wood-Berry: 7 + 3 shift
//! states and 4 lag states = 14, against 18 with a chain per submodel), which the MPC pays for
//! at every step.

use nalgebra::DVector;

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
    state_space: StateSpace,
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
        let state_space = realise(&blocks, continuous.n_inputs(), continuous.n_outputs());
        Self { continuous: continuous.clone(), submodels, state_space }
    }

    pub fn ts(&self) -> f64 {
        self.continuous.ts()
    }
    pub fn n_inputs(&self) -> usize {
        self.continuous.n_inputs()
    }
    pub fn n_outputs(&self) -> usize {
        self.continuous.n_outputs()
    }
    pub fn inputs(&self) -> &[String] {
        self.continuous.inputs()
    }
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

    /// The MIMO realisation `x(k+1) = A x + B u`, `y = C x + D u`; `D` is non-zero only where a
    /// submodel passes its input straight through (biproper, no dead time). States: first one
    /// shift register per input (`u_j(k−1), u_j(k−2), …` up to the longest dead time read from
    /// input `j`), then the lag states of each non-zero submodel in row-major order.
    pub fn state_space(&self) -> &StateSpace {
        &self.state_space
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
        let ss = &self.state_space;
        let n_samples = u.n_samples();
        let mut x = DVector::zeros(ss.n_states());
        let mut next = DVector::zeros(ss.n_states());
        let mut uk = DVector::zeros(ss.n_inputs());
        let mut yk = DVector::zeros(ss.n_outputs());
        let mut y = vec![vec![0.0; n_samples]; ss.n_outputs()];
        for k in 0..n_samples {
            for (j, value) in uk.iter_mut().enumerate() {
                *value = u.channel(j)[k];
            }
            yk.gemv(1.0, &ss.c, &x, 0.0);
            yk.gemv(1.0, &ss.d, &uk, 1.0);
            for (channel, value) in y.iter_mut().zip(yk.iter()) {
                channel[k] = *value;
            }
            next.gemv(1.0, &ss.a, &x, 0.0);
            next.gemv(1.0, &ss.b, &uk, 1.0);
            std::mem::swap(&mut x, &mut next);
        }
        Signals::from_channels(y).expect("every output channel was allocated with n_samples samples")
    }

    /// Unit-step responses `[output][input][k]`, `n` samples each, step applied at `k = 0`.
    pub fn step_responses(&self, n: usize) -> Vec<Vec<Vec<f64>>> {
        self.submodels.iter().map(|row| row.iter().map(|tf| tf.step_response(n)).collect()).collect()
    }
}

/// Builds the MIMO realisation. State layout: the shift registers of inputs 1..m
/// (`s_j,t(k) = u_j(k − t)`, `t = 1..L_j`), then the states of each non-zero block in
/// row-major order. A block reading tap 0 enters through `B` (state) or `D` (output); any
/// older tap enters through the register state in `A` or `C`.
fn realise(blocks: &[Vec<Option<ZohBlock>>], n_inputs: usize, n_outputs: usize) -> StateSpace {
    let column = |j: usize| blocks.iter().filter_map(move |row| row[j].as_ref());
    let register_len: Vec<usize> = (0..n_inputs).map(|j| column(j).map(ZohBlock::max_tap).max().unwrap_or(0)).collect();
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
        a: nalgebra::DMatrix::zeros(n_states, n_states),
        b: nalgebra::DMatrix::zeros(n_states, n_inputs),
        c: nalgebra::DMatrix::zeros(n_outputs, n_states),
        d: nalgebra::DMatrix::zeros(n_outputs, n_inputs),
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
        let d = &model.state_space().d;
        assert!((d[(0, 1)] - 2.0).abs() < 1e-14, "(3s+1)/(1.5s+1) starts at 2");
        let others = d.iter().enumerate().filter(|(index, _)| *index != 2).all(|(_, v)| *v == 0.0);
        assert!(others, "D = {d}");
    }

    #[test]
    fn state_space_steady_state_gain_equals_the_continuous_gains() {
        let model = mixed_model().discretise();
        let ss = model.state_space();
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
        assert_eq!(model.state_space().n_states(), 2 + 1 + 4 + 5);
    }
}
