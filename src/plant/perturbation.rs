//! Mismatch between a plant and the controller's model, applied to one continuous submodel:
//! the plant's `Gij` is the model's with its gain scaled, its dynamics slowed or sped up and its
//! dead time lengthened.

use super::model::{Fopdt, PlantError, Rational, Submodel};

/// How a plant submodel differs from the model's: `gain × gain_factor`, every time constant
/// `× tau_factor`, dead time `+ added_delay` (in the time unit of `ts`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Perturbation {
    /// The factor on the gain.
    pub gain_factor: f64,
    /// The factor on every time constant.
    pub tau_factor: f64,
    /// The dead time added, in the time unit of `ts`.
    pub added_delay: f64,
}

impl Default for Perturbation {
    /// No mismatch.
    fn default() -> Self {
        Self { gain_factor: 1.0, tau_factor: 1.0, added_delay: 0.0 }
    }
}

impl Perturbation {
    /// Checks that the factors can apply to any submodel: finite gain factor and added delay,
    /// positive time-constant factor (zero would erase the dynamics, negative would make the
    /// submodel unstable).
    pub fn validate(&self) -> Result<(), PlantError> {
        let invalid = |field, value, requirement| Err(PlantError::Perturbation { field, value, requirement });
        if !self.gain_factor.is_finite() {
            return invalid("gain", self.gain_factor, "must be a finite factor");
        }
        if !(self.tau_factor.is_finite() && self.tau_factor > 0.0) {
            return invalid("tau", self.tau_factor, "must be a positive finite factor");
        }
        if !self.added_delay.is_finite() {
            return invalid("delay", self.added_delay, "must be a finite dead time");
        }
        Ok(())
    }
}

impl Submodel {
    /// This submodel with `p` applied. A rational submodel is rescaled in time (`s → f·s` in
    /// numerator and denominator, so every pole and zero time constant is `× f` and the
    /// steady-state gain is kept) and then scaled by the gain factor. A zero submodel stays zero.
    ///
    /// Fails when `p` is invalid ([`Perturbation::validate`]), when the dead time would become
    /// negative or when the scaled coefficients overflow.
    pub fn perturbed(&self, p: &Perturbation) -> Result<Submodel, PlantError> {
        p.validate()?;
        let delay = self.delay() + p.added_delay;
        if delay < 0.0 {
            return Err(PlantError::Perturbation {
                field: "delay",
                value: p.added_delay,
                requirement: "must leave a non-negative dead time",
            });
        }
        let perturbed = match self {
            Submodel::Zero => return Ok(Submodel::Zero),
            Submodel::Fopdt(f) => {
                Submodel::Fopdt(Fopdt { gain: f.gain * p.gain_factor, tau: f.tau * p.tau_factor, delay })
            }
            Submodel::Rational(r) => Submodel::Rational(Rational {
                num: time_scaled(&r.num, p.tau_factor).into_iter().map(|c| c * p.gain_factor).collect(),
                den: time_scaled(&r.den, p.tau_factor),
                delay,
            }),
        };
        check_finite(&perturbed)?;
        Ok(perturbed)
    }
}

/// `p(f·s)`: the coefficient of `s^k` times `f^k` (coefficients highest power first).
fn time_scaled(poly: &[f64], f: f64) -> Vec<f64> {
    let degree = poly.len().saturating_sub(1);
    poly.iter().enumerate().map(|(i, c)| c * f.powi((degree - i) as i32)).collect()
}

fn check_finite(sub: &Submodel) -> Result<(), PlantError> {
    let overflow = |field, value| PlantError::Perturbation { field, value, requirement: "overflows the submodel" };
    match sub {
        Submodel::Zero => Ok(()),
        Submodel::Fopdt(f) if !f.gain.is_finite() => Err(overflow("gain", f.gain)),
        Submodel::Fopdt(f) if !f.tau.is_finite() => Err(overflow("tau", f.tau)),
        Submodel::Fopdt(f) if !f.delay.is_finite() => Err(overflow("delay", f.delay)),
        Submodel::Fopdt(_) => Ok(()),
        Submodel::Rational(r) => {
            if let Some(&c) = r.num.iter().find(|c| !c.is_finite()) {
                return Err(overflow("gain", c));
            }
            if let Some(&c) = r.den.iter().find(|c| !c.is_finite()) {
                return Err(overflow("tau", c));
            }
            if !r.delay.is_finite() { Err(overflow("delay", r.delay)) } else { Ok(()) }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fopdt_perturbation_scales_gain_and_tau_and_adds_delay() {
        let p = Perturbation { gain_factor: 0.7692, tau_factor: 1.5, added_delay: 2.0 };
        let got = Submodel::fopdt(12.8, 16.7, 1.0).perturbed(&p).expect("valid perturbation");
        assert_eq!(got, Submodel::fopdt(12.8 * 0.7692, 16.7 * 1.5, 3.0));
    }

    #[test]
    fn default_perturbation_changes_nothing() {
        let sub = Submodel::Rational(Rational { num: vec![10.1007, 0.87], den: vec![73.132, 22.69, 1.0], delay: 1.0 });
        assert_eq!(sub.perturbed(&Perturbation::default()), Ok(sub));
    }

    #[test]
    fn rational_perturbation_scales_every_time_constant_and_keeps_the_shape() {
        // 0.87(11.61s+1)/((3.89s+1)(18.8s+1)) with f = 2 is 0.87·g(23.22s+1)/((7.78s+1)(37.6s+1)).
        let sub = Submodel::Rational(Rational {
            num: vec![0.87 * 11.61, 0.87],
            den: vec![3.89 * 18.8, 3.89 + 18.8, 1.0],
            delay: 1.0,
        });
        let p = Perturbation { gain_factor: 1.25, tau_factor: 2.0, added_delay: 0.5 };
        let Ok(Submodel::Rational(r)) = sub.perturbed(&p) else { panic!("a rational submodel stays rational") };
        let expected_num = [1.25 * 0.87 * 23.22, 1.25 * 0.87];
        let expected_den = [7.78 * 37.6, 7.78 + 37.6, 1.0];
        for (got, want) in r.num.iter().zip(&expected_num).chain(r.den.iter().zip(&expected_den)) {
            assert!((got - want).abs() < 1e-12 * want.abs(), "{got} vs {want}");
        }
        assert_eq!(r.delay, 1.5);
        let gain = Submodel::Rational(r).steady_state_gain();
        assert!((gain - 0.87 * 1.25).abs() < 1e-15);
    }

    #[test]
    fn zero_submodel_stays_zero() {
        let p = Perturbation { gain_factor: 3.0, tau_factor: 0.5, added_delay: 4.0 };
        assert_eq!(Submodel::Zero.perturbed(&p), Ok(Submodel::Zero));
    }

    #[test]
    fn invalid_perturbations_name_the_field_at_fault() {
        let sub = Submodel::fopdt(1.0, 5.0, 1.0);
        let with = |gain_factor, tau_factor, added_delay| {
            sub.perturbed(&Perturbation { gain_factor, tau_factor, added_delay }).map_err(|e| e.field())
        };
        assert_eq!(with(f64::NAN, 1.0, 0.0), Err("gain".to_string()));
        assert_eq!(with(1.0, 0.0, 0.0), Err("tau".to_string()));
        assert_eq!(with(1.0, -1.0, 0.0), Err("tau".to_string()));
        assert_eq!(with(1.0, 1.0, f64::INFINITY), Err("delay".to_string()));
        assert_eq!(with(1.0, 1.0, -1.5), Err("delay".to_string()));
        assert_eq!(with(1e308, 1.0, 0.0).map(|_| ()), Ok(()));
        let big = Submodel::fopdt(1e308, 5.0, 1.0);
        assert!(big.perturbed(&Perturbation { gain_factor: 10.0, ..Perturbation::default() }).is_err());
    }
}
