//! Continuous transfer-function matrices as the user states them, validated at construction.

use thiserror::Error;

/// First-order lag with dead time: `gain · e^(−delay·s) / (tau·s + 1)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fopdt {
    /// Steady-state gain.
    pub gain: f64,
    /// Time constant in the time unit of `ts`; 0 means a pure gain with dead time.
    pub tau: f64,
    /// Dead time in the time unit of `ts`; need not be a whole number of samples.
    pub delay: f64,
}

/// Rational transfer function with dead time, continuous coefficients, highest power of s first.
#[derive(Debug, Clone, PartialEq)]
pub struct Rational {
    /// Numerator coefficients, highest power of s first.
    pub num: Vec<f64>,
    /// Denominator coefficients, highest power of s first.
    pub den: Vec<f64>,
    /// Dead time in the time unit of `ts`.
    pub delay: f64,
}

/// One submodel `Gij` of a transfer-function matrix.
#[derive(Debug, Clone, PartialEq)]
pub enum Submodel {
    /// No path from the input to the output.
    Zero,
    /// A first-order lag with dead time.
    Fopdt(Fopdt),
    /// A rational transfer function with dead time.
    Rational(Rational),
}

impl Submodel {
    /// `gain · e^(−delay·s) / (tau·s + 1)`.
    pub fn fopdt(gain: f64, tau: f64, delay: f64) -> Self {
        Submodel::Fopdt(Fopdt { gain, tau, delay })
    }

    /// Steady-state gain (value of the transfer function at s = 0).
    pub fn steady_state_gain(&self) -> f64 {
        match self {
            Submodel::Zero => 0.0,
            Submodel::Fopdt(f) => f.gain,
            Submodel::Rational(r) => r.num.last().copied().unwrap_or(0.0) / r.den.last().copied().unwrap_or(1.0),
        }
    }

    /// The time constants of the dynamics, in the unit of the dead time: `tau` of a lag with
    /// `tau > 0` (none for a pure gain), `1/|λ|` for each pole `λ` of a rational submodel.
    pub fn time_constants(&self) -> Vec<f64> {
        match self {
            Submodel::Zero => Vec::new(),
            Submodel::Fopdt(f) if f.tau > 0.0 => vec![f.tau],
            Submodel::Fopdt(_) => Vec::new(),
            Submodel::Rational(r) => {
                super::zoh::roots(trim_leading_zeros(&r.den)).iter().map(|pole| 1.0 / pole.norm()).collect()
            }
        }
    }

    /// The dead time; 0 without a path.
    pub fn delay(&self) -> f64 {
        match self {
            Submodel::Zero => 0.0,
            Submodel::Fopdt(f) => f.delay,
            Submodel::Rational(r) => r.delay,
        }
    }
}

/// Which field of which submodel an error is about: `G12` and `tau`, say.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SubmodelField {
    /// 1-based output (row).
    pub output: usize,
    /// 1-based input (column).
    pub input: usize,
    /// The field's name (`gain`, `tau`, `delay`, `num`, `den`).
    pub field: &'static str,
}

impl std::fmt::Display for SubmodelField {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "G{}{}.{}", self.output, self.input, self.field)
    }
}

/// Why a transfer-function matrix, its metadata or a mismatch is not valid.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum PlantError {
    /// No submodel at all.
    #[error("the submodel matrix is empty: give at least one output row with one input")]
    Empty,
    /// Rows of different lengths.
    #[error("output row {row} has {found} submodels, expected {expected} like row 1")]
    Ragged {
        /// The row, 1-based.
        row: usize,
        /// Submodels in row 1.
        expected: usize,
        /// Submodels in this row.
        found: usize,
    },
    /// A sample time that is not a positive finite number.
    #[error("ts must be a positive finite number, got {0}")]
    SampleTime(f64),
    /// A NaN or infinite number.
    #[error("{at} must be finite, got {value}")]
    NotFinite {
        /// Where.
        at: SubmodelField,
        /// The number.
        value: f64,
    },
    /// A negative time constant or dead time.
    #[error("{at} must not be negative, got {value}")]
    Negative {
        /// Where.
        at: SubmodelField,
        /// The number.
        value: f64,
    },
    /// Rational coefficients that make no proper, causal transfer function.
    #[error("{at}: {reason}")]
    Rational {
        /// Where.
        at: SubmodelField,
        /// What is wrong with them.
        reason: String,
    },
    /// A name list of the wrong length.
    #[error("{field} has {found} names, expected {expected}")]
    Names {
        /// The list (`inputs` or `outputs`).
        field: &'static str,
        /// Names the model's channels ask for.
        expected: usize,
        /// Names given.
        found: usize,
    },
    /// An operating point or unit list that does not fit the model; `field` is its wire name
    /// (`operating_point.inputs`, `units.outputs`, …).
    #[error("{field}: {reason}")]
    Metadata {
        /// The wire name.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A mismatch that cannot be applied; `field` is its wire name (`gain`, `tau`, `delay`).
    #[error("mismatch {field} {requirement}, got {value}")]
    Perturbation {
        /// The wire name.
        field: &'static str,
        /// The value given.
        value: f64,
        /// What the value must be.
        requirement: &'static str,
    },
}

impl PlantError {
    /// The JSON path-like name of the field at fault, for error bodies.
    pub fn field(&self) -> String {
        match self {
            PlantError::Empty | PlantError::Ragged { .. } => "submodels".into(),
            PlantError::SampleTime(_) => "ts".into(),
            PlantError::NotFinite { at, .. } | PlantError::Negative { at, .. } | PlantError::Rational { at, .. } => {
                format!("submodels[{}][{}].{}", at.output - 1, at.input - 1, at.field)
            }
            PlantError::Names { field, .. }
            | PlantError::Perturbation { field, .. }
            | PlantError::Metadata { field, .. } => (*field).into(),
        }
    }
}

/// The steady state around which a model's deviation variables are taken, in the absolute
/// units a plant records: data in those units are analysed as deviations from it.
#[derive(Debug, Clone, PartialEq)]
pub struct OperatingPoint {
    /// One value per input.
    pub inputs: Vec<f64>,
    /// One value per output (the setpoints are taken around the same values).
    pub outputs: Vec<f64>,
}

/// The unit of the model's time (of `ts`, `tau` and `delay`), needed to read timestamps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeUnit {
    /// Seconds (`s`).
    Second,
    /// Minutes (`min`).
    Minute,
    /// Hours (`h`).
    Hour,
}

impl TimeUnit {
    /// The unit in seconds.
    pub fn seconds(self) -> f64 {
        match self {
            TimeUnit::Second => 1.0,
            TimeUnit::Minute => 60.0,
            TimeUnit::Hour => 3600.0,
        }
    }

    /// `s`, `min` or `h`.
    pub fn as_str(self) -> &'static str {
        match self {
            TimeUnit::Second => "s",
            TimeUnit::Minute => "min",
            TimeUnit::Hour => "h",
        }
    }

    /// The unit written `text` (`s`, `min` or `h`), if it is one.
    pub fn parse(text: &str) -> Option<Self> {
        [TimeUnit::Second, TimeUnit::Minute, TimeUnit::Hour].into_iter().find(|unit| unit.as_str() == text)
    }
}

/// What the model's signals are measured in, as the plant writes it (`lb/min`, `wt %`); each
/// list is absent when unknown.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Units {
    /// One unit per input.
    pub inputs: Option<Vec<String>>,
    /// One unit per output.
    pub outputs: Option<Vec<String>>,
    /// The unit of `ts`, `tau` and `delay`.
    pub time: Option<TimeUnit>,
}

/// An m×n matrix of continuous submodels sampled every `ts`: row i is output i, column j input j.
/// It may say around which operating point its deviation variables are taken and in which
/// units its signals are measured; neither changes its dynamics.
#[derive(Debug, Clone, PartialEq)]
pub struct TfMatrix {
    ts: f64,
    submodels: Vec<Vec<Submodel>>,
    inputs: Vec<String>,
    outputs: Vec<String>,
    operating_point: Option<OperatingPoint>,
    units: Units,
}

impl TfMatrix {
    /// Checks shape, sample time and every submodel; empty name lists get `u1..`, `y1..`.
    pub fn new(
        ts: f64,
        submodels: Vec<Vec<Submodel>>,
        inputs: Vec<String>,
        outputs: Vec<String>,
    ) -> Result<Self, PlantError> {
        if !(ts.is_finite() && ts > 0.0) {
            return Err(PlantError::SampleTime(ts));
        }
        let n_inputs = submodels.first().map_or(0, Vec::len);
        if submodels.is_empty() || n_inputs == 0 {
            return Err(PlantError::Empty);
        }
        for (row, models) in submodels.iter().enumerate() {
            if models.len() != n_inputs {
                return Err(PlantError::Ragged { row: row + 1, expected: n_inputs, found: models.len() });
            }
            for (col, model) in models.iter().enumerate() {
                validate_submodel(model, row + 1, col + 1)?;
            }
        }
        let inputs = default_names(inputs, n_inputs, "u", "inputs")?;
        let outputs = default_names(outputs, submodels.len(), "y", "outputs")?;
        Ok(Self { ts, submodels, inputs, outputs, operating_point: None, units: Units::default() })
    }

    /// A copy that carries `operating_point`, one finite value per input and per output.
    pub fn with_operating_point(&self, operating_point: OperatingPoint) -> Result<Self, PlantError> {
        for (field, values, expected) in [
            ("operating_point.inputs", &operating_point.inputs, self.n_inputs()),
            ("operating_point.outputs", &operating_point.outputs, self.n_outputs()),
        ] {
            if values.len() != expected {
                let reason = format!("has {} values, expected {expected}, one per channel", values.len());
                return Err(PlantError::Metadata { field, reason });
            }
            if let Some(value) = values.iter().find(|v| !v.is_finite()) {
                return Err(PlantError::Metadata { field, reason: format!("{value} is not a finite number") });
            }
        }
        Ok(Self { operating_point: Some(operating_point), ..self.clone() })
    }

    /// A copy whose signals are measured in `units`, one name per input and per output where
    /// given.
    pub fn with_units(&self, units: Units) -> Result<Self, PlantError> {
        for (field, names, expected) in
            [("units.inputs", &units.inputs, self.n_inputs()), ("units.outputs", &units.outputs, self.n_outputs())]
        {
            if let Some(names) = names
                && names.len() != expected
            {
                let reason = format!("has {} names, expected {expected}, one per channel", names.len());
                return Err(PlantError::Metadata { field, reason });
            }
        }
        Ok(Self { units, ..self.clone() })
    }

    /// The same continuous model sampled every `ts`: time constants and dead times stay in time
    /// units, so only their length in samples changes.
    pub fn with_ts(&self, ts: f64) -> Result<Self, PlantError> {
        if !(ts.is_finite() && ts > 0.0) {
            return Err(PlantError::SampleTime(ts));
        }
        Ok(Self { ts, ..self.clone() })
    }

    /// The steady state the deviation variables are taken around, when given.
    pub fn operating_point(&self) -> Option<&OperatingPoint> {
        self.operating_point.as_ref()
    }

    /// What the signals are measured in.
    pub fn units(&self) -> &Units {
        &self.units
    }

    /// The sample time of data and controller, in the model's time unit.
    pub fn ts(&self) -> f64 {
        self.ts
    }
    /// Inputs (columns).
    pub fn n_inputs(&self) -> usize {
        self.submodels[0].len()
    }
    /// Outputs (rows).
    pub fn n_outputs(&self) -> usize {
        self.submodels.len()
    }
    /// The inputs' names (`u1, u2, …` when none were given).
    pub fn inputs(&self) -> &[String] {
        &self.inputs
    }
    /// The outputs' names (`y1, y2, …` when none were given).
    pub fn outputs(&self) -> &[String] {
        &self.outputs
    }
    /// The submodels row by row: `submodels()[i][j]` is output i, input j, 0-based.
    pub fn submodels(&self) -> &[Vec<Submodel>] {
        &self.submodels
    }
    /// `Gij` with 0-based `output` and `input`.
    pub fn submodel(&self, output: usize, input: usize) -> &Submodel {
        &self.submodels[output][input]
    }

    /// A copy with `Gij` (0-based indices) replaced, validated like any submodel.
    pub fn with_submodel(&self, output: usize, input: usize, model: Submodel) -> Result<Self, PlantError> {
        validate_submodel(&model, output + 1, input + 1)?;
        let mut next = self.clone();
        next.submodels[output][input] = model;
        Ok(next)
    }
}

fn default_names(
    names: Vec<String>,
    expected: usize,
    prefix: &str,
    field: &'static str,
) -> Result<Vec<String>, PlantError> {
    match names.len() {
        0 => Ok((1..=expected).map(|i| format!("{prefix}{i}")).collect()),
        n if n == expected => Ok(names),
        found => Err(PlantError::Names { field, expected, found }),
    }
}

fn validate_submodel(model: &Submodel, output: usize, input: usize) -> Result<(), PlantError> {
    let at = |field| SubmodelField { output, input, field };
    let finite = |field, value: f64| {
        if value.is_finite() { Ok(()) } else { Err(PlantError::NotFinite { at: at(field), value }) }
    };
    let non_negative = |field, value: f64| {
        finite(field, value)?;
        if value < 0.0 { Err(PlantError::Negative { at: at(field), value }) } else { Ok(()) }
    };
    match model {
        Submodel::Zero => Ok(()),
        Submodel::Fopdt(f) => {
            finite("gain", f.gain)?;
            non_negative("tau", f.tau)?;
            non_negative("delay", f.delay)
        }
        Submodel::Rational(r) => {
            non_negative("delay", r.delay)?;
            for &c in &r.num {
                finite("num", c)?;
            }
            for &c in &r.den {
                finite("den", c)?;
            }
            let reason = |text: &str| Err(PlantError::Rational { at: at("den"), reason: text.to_string() });
            let num = trim_leading_zeros(&r.num);
            let den = trim_leading_zeros(&r.den);
            if den.is_empty() {
                return reason("the denominator is zero");
            }
            if num.len() > den.len() {
                return Err(PlantError::Rational {
                    at: at("num"),
                    reason: format!(
                        "improper: numerator degree {} exceeds denominator degree {}",
                        num.len() - 1,
                        den.len() - 1
                    ),
                });
            }
            if !hurwitz(den) {
                return reason("unstable: a root of the denominator has a non-negative real part");
            }
            Ok(())
        }
    }
}

pub(crate) fn trim_leading_zeros(coefficients: &[f64]) -> &[f64] {
    let first = coefficients.iter().position(|&c| c != 0.0).unwrap_or(coefficients.len());
    &coefficients[first..]
}

/// Routh–Hurwitz: every root of the polynomial (highest power first) has a negative real part.
fn hurwitz(poly: &[f64]) -> bool {
    let sign = poly[0].signum();
    let p: Vec<f64> = poly.iter().map(|c| c * sign).collect();
    if p.len() == 1 {
        return true;
    }
    if p.iter().any(|&c| c <= 0.0) {
        return false;
    }
    let mut upper: Vec<f64> = p.iter().step_by(2).copied().collect();
    let mut lower: Vec<f64> = p.iter().skip(1).step_by(2).copied().collect();
    for _ in 0..p.len() - 1 {
        let pivot = lower.first().copied().unwrap_or(0.0);
        if pivot <= 0.0 {
            return false;
        }
        let next: Vec<f64> = (0..upper.len().saturating_sub(1))
            .map(|i| upper[i + 1] - upper[0] / pivot * lower.get(i + 1).copied().unwrap_or(0.0))
            .collect();
        upper = std::mem::replace(&mut lower, next);
        if lower.is_empty() {
            break;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hurwitz_accepts_stable_and_rejects_unstable_polynomials() {
        assert!(hurwitz(&[1.0, 3.0, 3.0, 1.0])); // (s+1)^3
        assert!(hurwitz(&[2.0, 1.0]));
        assert!(!hurwitz(&[1.0, -1.0])); // s - 1
        assert!(!hurwitz(&[1.0, 0.0, 1.0])); // s^2 + 1, on the axis
        assert!(!hurwitz(&[1.0, 1.0, 4.0, 30.0])); // positive coefficients, unstable pair
    }

    #[test]
    fn construction_names_the_submodel_and_field_at_fault() {
        let bad = vec![vec![Submodel::fopdt(1.0, 5.0, 0.0), Submodel::fopdt(1.0, -2.0, 1.0)]];
        let err = TfMatrix::new(1.0, bad, vec![], vec![]).unwrap_err();
        assert_eq!(err.field(), "submodels[0][1].tau");
        assert!(err.to_string().contains("G12.tau"));
    }

    #[test]
    fn an_operating_point_and_units_must_fit_the_channels() {
        let model = TfMatrix::new(1.0, vec![vec![Submodel::fopdt(1.0, 5.0, 0.0); 2]], vec![], vec![]).unwrap();
        let point = |inputs: Vec<f64>| OperatingPoint { inputs, outputs: vec![3.0] };
        assert_eq!(
            model.with_operating_point(point(vec![1.0, 2.0])).unwrap().operating_point(),
            Some(&point(vec![1.0, 2.0]))
        );
        assert_eq!(model.with_operating_point(point(vec![1.0])).unwrap_err().field(), "operating_point.inputs");
        assert_eq!(
            model.with_operating_point(point(vec![1.0, f64::NAN])).unwrap_err().field(),
            "operating_point.inputs"
        );
        let units = Units { outputs: Some(vec!["°C".into(), "bar".into()]), ..Units::default() };
        assert_eq!(model.with_units(units).unwrap_err().field(), "units.outputs");
        let resampled = model.with_ts(0.5).unwrap();
        assert_eq!((resampled.ts(), resampled.submodels()), (0.5, model.submodels()));
        assert_eq!(model.with_ts(-1.0), Err(PlantError::SampleTime(-1.0)));
    }

    #[test]
    fn construction_rejects_ragged_empty_and_bad_sample_time() {
        let row = || vec![Submodel::fopdt(1.0, 5.0, 0.0)];
        assert_eq!(TfMatrix::new(1.0, vec![], vec![], vec![]), Err(PlantError::Empty));
        assert!(matches!(
            TfMatrix::new(1.0, vec![row(), vec![Submodel::Zero, Submodel::Zero]], vec![], vec![]),
            Err(PlantError::Ragged { row: 2, .. })
        ));
        assert_eq!(TfMatrix::new(0.0, vec![row()], vec![], vec![]), Err(PlantError::SampleTime(0.0)));
        let improper = Submodel::Rational(Rational { num: vec![1.0, 0.0, 1.0], den: vec![1.0, 1.0], delay: 0.0 });
        assert!(matches!(TfMatrix::new(1.0, vec![vec![improper]], vec![], vec![]), Err(PlantError::Rational { .. })));
    }
}
