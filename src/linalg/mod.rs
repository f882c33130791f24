//! The linear algebra every numerical room shares: one dot product, one Cholesky, the QR
//! factorisations, one SVD, triangular solves and a condition estimate, with one set of
//! cut-offs. Matrices are flat and row-major, with an explicit `stride` where the leading
//! `n × n` block of a larger factor is used in place (an order sweep factors the largest model
//! once and solves every smaller nested model on a leading block).
//!
//! ## Why our own and not nalgebra's
//!
//! nalgebra (already a dependency) is used wherever it does the job: the MPC's and the noise
//! model's definite systems are nalgebra's Cholesky. What lives here does something nalgebra's
//! decompositions do not:
//!
//! - [`cholesky`] marks the columns that lie in the span of earlier ones (its pivot is the
//!   squared sine of that angle) and goes on, so one factor serves a whole sweep of nested
//!   models, exact rank deficiency included; nalgebra's stops at the first non-positive pivot.
//! - [`qr`] takes a tall regression a row (or a block of rows) at a time in `O(p²)` memory, and
//!   rotates single rows into an existing triangle: nalgebra factors a matrix it holds whole.
//! - [`svd`] is one-sided Jacobi after a pivoted QR. nalgebra's SVD (0.34.2) returns wrong
//!   singular values on exactly rank-deficient matrices, such as the equal columns of a constant
//!   input's lags (dimforge/nalgebra#1172); a test in [`svd`] shows it.
//! - The pivoted QR before it ([`qr::pivoted_qr`]) could be nalgebra's `ColPivQR`, but that
//!   one rounds differently, and on the paper case's exact fits (residuals near 1e-30) it moved
//!   the FPE of the highest ARX orders tenfold and flipped the stability flag of two of them in
//!   the report. Ours keeps the answers as they were.
//! - [`dot`] is the kernel whose summation layout the Gram round-off model of
//!   `ident::gram` describes. It has sixteen lanes, ident's; detect's had eight. Eight were
//!   faster on 2000 in-cache samples alone (0.21 µs against 0.29 µs with AVX2) but the analysis
//!   and ident benches do not tell them apart, and eight change the sweep's sums: on the paper
//!   case that flipped the stability flag of over-fitted ARX orders whose residuals are
//!   round-off. Sixteen keep the sweep's results bit for bit.
//!
//! ## Cut-offs
//!
//! One set, documented where it is defined:
//!
//! - [`cholesky::COLLINEAR_PIVOT`] (`1e-10`): an equilibrated pivot at most this says the column
//!   is (as far as the normal equations can tell) a combination of the earlier ones: the Gram's
//!   condition would pass `1e10`, the regressors' `1e5`.
//! - [`cholesky::definite`]: a non-positive pivot refuses the factor (systems that must be
//!   definite, such as a damped Gauss–Newton step).
//! - numpy's `lstsq` cut-off `max(N, p) ε σ_max` for singular values, in `ident::lsq`, so that
//!   rank-deficient fits split their parameters as numpy and MATLAB do.
//!
//! ## AVX2
//!
//! `with_avx2!` compiles a kernel twice, portable and for AVX2, and picks at run time.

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

pub(crate) mod cholesky;
pub(crate) mod condition;
mod dot;
pub(crate) mod qr;
pub(crate) mod svd;
pub(crate) mod triangular;

pub(crate) use dot::{DOT_LANES, dispatched_dot, dot};
