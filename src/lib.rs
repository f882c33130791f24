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
//! `ident` fits ARX/FIR models, `detect` locates mismatched submodels, `diagnose` names the
//! cause, builds the extended model and measures the improvement. Every numerical stage is a
//! pure function of its inputs and an explicit seed. `document` (the JSON documents: models, the
//! simulation request, the report), `app` (use cases, jobs, store), `api` (HTTP, wire types) and
//! `cli` (the command line, through the same documents) sit on top; the numerical rooms never
//! import them, nor axum, tokio or the store.
//!
//! ## Methods
//!
//! The default localisation (`structured`, [`detect::localise`]) re-identifies each output row
//! in the model's own structure and tests each submodel with an F test, Bonferroni over all
//! submodels. The paper's partial-correlation method ([`detect::paper_method`], ARX or FIR
//! decorrelation) is reproduced beside it; [`diagnose::analyze`] runs all three and diagnoses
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

/// `$vis fn $name(…)` that runs `$body` (an `#[inline(always)]` function of the same signature,
/// or the block given) compiled for AVX2 when the processor has it, and as portable code
/// otherwise. Both are the same source, so they give the same bits: Rust never fuses a multiply
/// and an add, and wider registers do not change the order of any sum. This is the crate's only
/// `unsafe`: the AVX2 build is called right after the feature check.
macro_rules! with_avx2 {
    ($(#[$attr:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$attr])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn portable($($arg: $ty),*) $(-> $ret)? $body
            with_avx2!(@dispatch portable($($arg: $ty),*) $(-> $ret)?)
        }
    };
    ($(#[$attr:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? => $body:ident) => {
        $(#[$attr])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            with_avx2!(@dispatch $body($($arg: $ty),*) $(-> $ret)?)
        }
    };
    (@dispatch $body:ident($($arg:ident: $ty:ty),*) $(-> $ret:ty)?) => {{
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx2")]
            fn avx2($($arg: $ty),*) $(-> $ret)? {
                $body($($arg),*)
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the processor was just found to support AVX2, the only requirement
                // of `avx2`.
                return unsafe { avx2($($arg),*) };
            }
        }
        $body($($arg),*)
    }};
}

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
pub mod signal;
pub mod sim;
