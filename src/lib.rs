//! # mpmscope
//!
//! mpmscope finds where the process model inside a model predictive controller (MPC) is wrong,
//! names the cause, repairs the model and measures how much better the repaired model explains
//! the plant.
//!
//! ## Architecture
//!
//! Data flows one way: `plant` and `signal` describe a process and its excitation, `mpc` and
//! `sim` close the loop around it and produce a [`data::Dataset`] (or an operator uploads one);
//! `ident` fits ARX/FIR models, `reidentify` fits an output row in the model's own structure,
//! `detect` locates mismatched submodels, `diagnose` names the cause, builds the extended model
//! and measures the improvement, and `analysis` runs those stages in that order, top down.
//! Every numerical stage is a pure function of its inputs and an explicit seed. The
//! factorisations and kernels they share (Cholesky, QR, SVD, triangular solves, condition
//! estimates, the dot product and the AVX2 dispatch) live in one room, `linalg`. `document`
//! (the JSON documents: models, the simulation request, the report), `app` (use cases, jobs,
//! store), `api` (HTTP, wire types) and `cli` (the command line, through the same documents)
//! sit on top; the numerical rooms never import them, nor axum, tokio or the store.
//!
//! ## Methods
//!
//! The default localisation (`structured`, [`detect::localise`]) re-identifies each output row
//! in the model's own structure and tests each submodel with an F test, Bonferroni over all
//! submodels. The paper's partial-correlation method ([`detect::paper_method`], ARX or FIR
//! decorrelation) is reproduced beside it; [`analysis::analyze`] runs all three and diagnoses
//! the chosen method's verdict.
//!
//! ## Conventions
//!
//! - Submodel `Gij`: output `i` (row), input `j` (column), 1-based in names and on the wire,
//!   0-based in code.
//! - Signals are channels × samples ([`signal::Signals`]).
//! - Delays are in the time unit of `ts` in continuous models and in samples after
//!   discretisation.
//!
//! ## Glossary
//!
//! | here | operators say |
//! |---|---|
//! | `u` | MV, manipulated variable, input |
//! | `y` | CV, controlled variable, output |
//! | `r` | SP, setpoint |
//! | `ym` | the controller model's prediction of `y` |
//! | `e = y − ym` | model residual |

#![warn(missing_docs)]

// First, so that its `with_avx2!` is in scope in every room after it.
#[macro_use]
pub(crate) mod linalg;

pub mod analysis;
pub mod api;
pub mod app;
pub mod cli;
pub mod data;
pub mod detect;
pub mod diagnose;
pub mod document;
pub mod ident;
pub mod mpc;
pub mod plant;
pub mod reidentify;
pub mod signal;
pub mod sim;
