//! Naming the cause of a flagged submodel from its structured re-identification.
//!
//! Each parameter of the structure (gain factor, time-constant factor, added dead time) is
//! tested against its nominal value with a Wald statistic `((θ̂ − θ₀)/se)²`; a response the
//! model's structure cannot express at all was found by detection's structure test
//! ([`crate::detect::structure_test`]). When that test fired, `dynamics` comes first: the
//! model's parameters could only approximate a shape they cannot take, and their shifts are
//! symptoms, not causes.

use statrs::distribution::{ChiSquared, ContinuousCDF};

use crate::plant::Perturbation;

/// Why a flagged submodel is wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Cause {
    /// The gain factor differs from 1.
    Gain,
    /// The time-constant factor differs from 1.
    TimeConstant,
    /// The added dead time differs from 0.
    Delay,
    /// The response has a shape the model's submodel cannot take (detection's structure test).
    Dynamics,
}

impl Cause {
    /// The cause's name in the report: `gain`, `time_constant`, `delay` or `dynamics`.
    pub fn as_str(self) -> &'static str {
        match self {
            Cause::Gain => "gain",
            Cause::TimeConstant => "time_constant",
            Cause::Delay => "delay",
            Cause::Dynamics => "dynamics",
        }
    }
}

/// The evidence for one cause: its statistic and p-value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CauseEvidence {
    /// The cause tested.
    pub cause: Cause,
    /// Its statistic: a Wald `χ²(1)` for a parameter, the structure test's F for `dynamics`.
    pub statistic: f64,
    /// The statistic's p-value.
    pub p_value: f64,
    /// Whether the p-value is below the per-test level.
    pub significant: bool,
}

/// Wald tests of the three structural parameters, in the order gain, time constant, delay.
pub fn parameter_evidence(estimate: &Perturbation, std_error: &Perturbation, alpha: f64) -> Vec<CauseEvidence> {
    // One degree of freedom by construction.
    let chi2 = ChiSquared::new(1.0).expect("one degree of freedom is valid");
    [
        (Cause::Gain, estimate.gain_factor - 1.0, std_error.gain_factor),
        (Cause::TimeConstant, estimate.tau_factor - 1.0, std_error.tau_factor),
        (Cause::Delay, estimate.added_delay, std_error.added_delay),
    ]
    .into_iter()
    // A parameter the fit held (a pure gain has no time constant) has no standard error.
    .filter(|(_, _, se)| *se > 0.0 && se.is_finite())
    .map(|(cause, deviation, se)| {
        let statistic = (deviation / se).powi(2);
        let p_value = chi2.sf(statistic);
        CauseEvidence { cause, statistic, p_value, significant: p_value < alpha }
    })
    .collect()
}

/// The significant causes, strongest first, with `dynamics` ahead of the parameter shifts it
/// explains.
pub fn ranked_causes(parameters: &[CauseEvidence], dynamics: Option<&CauseEvidence>) -> Vec<Cause> {
    let mut significant: Vec<&CauseEvidence> = parameters.iter().filter(|e| e.significant).collect();
    significant.sort_by(|a, b| b.statistic.total_cmp(&a.statistic));
    let head = dynamics.filter(|d| d.significant).map(|d| d.cause);
    head.into_iter().chain(significant.into_iter().map(|e| e.cause)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_large_gain_shift_ranks_before_a_small_significant_delay() {
        let estimate = Perturbation { gain_factor: 0.7, tau_factor: 1.001, added_delay: 0.05 };
        let se = Perturbation { gain_factor: 0.001, tau_factor: 0.01, added_delay: 0.01 };
        let evidence = parameter_evidence(&estimate, &se, 1e-3);
        assert_eq!(ranked_causes(&evidence, None), vec![Cause::Gain, Cause::Delay]);
    }

    #[test]
    fn significant_dynamics_comes_first() {
        let estimate = Perturbation { gain_factor: 1.0, tau_factor: 1.3, added_delay: 1.0 };
        let se = Perturbation { gain_factor: 0.01, tau_factor: 0.01, added_delay: 0.01 };
        let evidence = parameter_evidence(&estimate, &se, 1e-3);
        let dynamics = CauseEvidence { cause: Cause::Dynamics, statistic: 50.0, p_value: 1e-9, significant: true };
        assert_eq!(ranked_causes(&evidence, Some(&dynamics))[0], Cause::Dynamics);
    }
}
