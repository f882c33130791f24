//! The paper's method in the report: its ARX and FIR runs, each with its correlation
//! functions, decorrelation models and their order sweeps (the paper's Tables 1 to 4).

use super::{finite, significant, submodel_name};
use crate::detect::{
    CorrelationStatus, DecorrelationFamily, DecorrelationModel, DetectError, PaperLimits, PaperReport,
    SubmodelCorrelation,
};
use crate::ident::SweepRow;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// The paper's method with ARX and with FIR decorrelation models.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PaperSectionDto {
    /// With ARX decorrelation models.
    pub arx: PaperOutcomeDto,
    /// With FIR decorrelation models.
    pub fir: PaperOutcomeDto,
}

/// One run of the paper's method, or why it could not run on these data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PaperOutcomeDto {
    /// `arx` or `fir`.
    pub structure: String,
    /// What it found, when it ran.
    pub result: Option<PaperDto>,
    /// Why it could not run.
    pub error: Option<String>,
}

/// What the paper's method found: the correlation of every submodel and the models behind it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PaperDto {
    /// Submodels whose correlation leaves the limit band at some lag.
    pub flagged: Vec<String>,
    /// `max |corr|` of every submodel (the paper's Eq. 11), rows = outputs.
    pub max_abs_corr: Vec<Vec<Option<f64>>>,
    /// The lag where it occurs.
    pub lag_of_max: Vec<Vec<i32>>,
    /// One correlation function per submodel, row by row.
    pub correlations: Vec<CorrelationDto>,
    /// Every decorrelation model: its order sweep (the paper's Tables 1 and 3) and the chosen
    /// model's parameters (Tables 2 and 4).
    pub models: Vec<DecorrelationDto>,
    /// Identification samples `[start, end)`; the rest validate.
    pub id_rows: [usize; 2],
}

/// One submodel's correlation function against its limit band.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CorrelationDto {
    /// `Gij`.
    pub submodel: String,
    /// The lags, negative to positive.
    pub lags: Vec<i32>,
    /// The correlation at each lag.
    pub values: Vec<Option<f64>>,
    /// The limit band is `±limit` at every lag.
    pub limit: f64,
    /// The largest `|corr|` over the lags.
    pub max_abs: Option<f64>,
    /// The lag where it occurs.
    pub lag_of_max: i32,
    /// Some lag leaves the band.
    pub flagged: bool,
    /// `computed`, `zero_residual` (the model explains the output exactly) or
    /// `input_not_excited`.
    pub status: String,
}

/// One decorrelation model of the paper's method: what it explains, its order sweep and the chosen orders.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DecorrelationDto {
    /// `u1_r`, `eps_u1`, `eps_e1|u2`, … (the names of the reference analysis).
    pub name: String,
    /// The signal explained and what explains it.
    pub target: String,
    /// The signals that explain it.
    pub regressors: Vec<String>,
    /// Index of the chosen row in `table`.
    pub chosen: usize,
    /// The chosen model: `A(q)` (monic) and one `B(q)` per regressor, with `nk` leading zeros.
    pub a: Vec<f64>,
    /// One `B(q)` per regressor.
    pub b: Vec<Vec<f64>>,
    /// The order sweep, one row per candidate.
    pub table: Vec<SweepRowDto>,
}

/// One candidate of an order sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SweepRowDto {
    /// Order of `A(q)`; 0 for FIR.
    pub na: usize,
    /// Order of each `B(q)`.
    pub nb: Vec<usize>,
    /// Dead time of each regressor, in samples.
    pub nk: Vec<usize>,
    /// Parameters estimated.
    pub n_params: usize,
    /// PPE (Eq. 19) on the validation samples, one-step-ahead and simulated prediction.
    pub ppe_one_step: Option<f64>,
    /// PPE of the simulated prediction.
    pub ppe_simulation: Option<f64>,
    /// Akaike's criterion.
    pub aic: Option<f64>,
    /// The Bayesian information criterion.
    pub bic: Option<f64>,
    /// Akaike's final prediction error.
    pub fpe: Option<f64>,
    /// The estimated `A(q)` is stable.
    pub stable: bool,
}

/// The paper's method in words, with the limit its run applied: `±k/√N` for the `k` it was
/// given, with its value on these data.
pub(super) fn paper_description(family: DecorrelationFamily, outcome: &Result<PaperReport, DetectError>) -> String {
    let kind = match family {
        DecorrelationFamily::Arx => "ARX",
        DecorrelationFamily::Fir => "FIR",
    };
    let limit = match outcome.as_ref().map(|report| (&report.settings.limits, report)) {
        Ok((PaperLimits::Baseline(_), _)) => "its own limit from the baseline data".to_string(),
        Ok((limits, report)) => {
            let sigmas = if let PaperLimits::Sigmas(k) = limits { *k } else { 3.0 };
            let computed = report.submodels.iter().flatten().find(|c| c.status == CorrelationStatus::Computed);
            match computed {
                Some(c) => format!("±{sigmas}/√N = ±{}", significant(c.limit)),
                None => format!("±{sigmas}/√N"),
            }
        }
        Err(_) => "the limit set".to_string(),
    };
    format!(
        "partial correlation (Badwe et al. 2009) with {kind} decorrelation models chosen by validation PPE; \
         flagged where the cross-correlation leaves {limit} at any lag"
    )
}

pub(super) fn paper_outcome(structure: &str, outcome: &Result<PaperReport, DetectError>) -> PaperOutcomeDto {
    match outcome {
        Ok(report) => PaperOutcomeDto { structure: structure.into(), result: Some(paper_dto(report)), error: None },
        Err(e) => PaperOutcomeDto { structure: structure.into(), result: None, error: Some(e.to_string()) },
    }
}

fn paper_dto(report: &PaperReport) -> PaperDto {
    PaperDto {
        flagged: report.flagged.iter().map(|&(i, j)| submodel_name(i, j)).collect(),
        max_abs_corr: report.max_abs_corr().iter().map(|row| row.iter().map(|&v| finite(v)).collect()).collect(),
        lag_of_max: report.lag_of_max(),
        correlations: report.submodels.iter().flatten().map(correlation_dto).collect(),
        models: report.models.iter().map(decorrelation_dto).collect(),
        id_rows: [report.id_rows.start, report.id_rows.end],
    }
}

fn correlation_dto(c: &SubmodelCorrelation) -> CorrelationDto {
    CorrelationDto {
        submodel: submodel_name(c.output, c.input),
        lags: c.correlation.lags.clone(),
        values: c.correlation.values.iter().map(|&v| finite(v)).collect(),
        limit: c.limit,
        max_abs: finite(c.max_abs),
        lag_of_max: c.lag_of_max,
        flagged: c.flagged,
        status: match c.status {
            CorrelationStatus::Computed => "computed",
            CorrelationStatus::ZeroResidual => "zero_residual",
            CorrelationStatus::InputNotExcited => "input_not_excited",
        }
        .into(),
    }
}

fn decorrelation_dto(m: &DecorrelationModel) -> DecorrelationDto {
    let chosen = m.chosen_model();
    DecorrelationDto {
        name: m.name.clone(),
        target: m.target.clone(),
        regressors: m.regressors.clone(),
        chosen: m.sweep.chosen,
        a: chosen.a().to_vec(),
        b: chosen.b().to_vec(),
        table: m.sweep.rows.iter().map(sweep_row_dto).collect(),
    }
}

fn sweep_row_dto(row: &SweepRow) -> SweepRowDto {
    SweepRowDto {
        na: row.orders.na,
        nb: row.orders.nb.clone(),
        nk: row.orders.nk.clone(),
        n_params: row.n_params,
        ppe_one_step: finite(row.ppe_one_step),
        ppe_simulation: finite(row.ppe_simulation),
        aic: finite(row.aic),
        bic: finite(row.bic),
        fpe: finite(row.fpe),
        stable: row.stable,
    }
}
