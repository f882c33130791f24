//! The nested reduction against direct sums and QR of the same rows.

use super::*;
use crate::ident::lsq::solve_qr;
use crate::ident::orders::{Column, fill_row};

/// Columns `signal ≥ 1` at lag 0 against `series[0]`.
fn columns(n: usize) -> Vec<Column> {
    (1..=n).map(|signal| Column { signal, lag: 0, sign: 1.0 }).collect()
}

/// The Gram, `Φᵀy` and `yᵀy` of `columns` over `rows`, summed directly.
fn statistics(cols: &[Column], series: &[&[f64]], rows: std::ops::Range<usize>) -> (Vec<f64>, Vec<f64>, f64) {
    let p = cols.len();
    let (mut gram, mut rhs, mut yy) = (vec![0.0; p * p], vec![0.0; p], 0.0);
    let mut phi = vec![0.0; p];
    for k in rows {
        fill_row(cols, series, k, &mut phi);
        for i in 0..p {
            rhs[i] += phi[i] * series[0][k];
            for j in 0..p {
                gram[i * p + j] += phi[i] * phi[j];
            }
        }
        yy += series[0][k] * series[0][k];
    }
    (gram, rhs, yy)
}

fn assert_same_fit(got: &LsSolution, want: &LsSolution, tol: f64) {
    assert_eq!(got.status, want.status);
    for (a, b) in got.theta.iter().zip(&want.theta) {
        assert!((a - b).abs() <= tol * (1.0 + b.abs()), "{:?} vs {:?}", got.theta, want.theta);
    }
    let (gi, wi) = (got.factor.inverse_gram(got.theta.len()), want.factor.inverse_gram(want.theta.len()));
    assert!((gi - &wi).abs().max() <= tol * (1.0 + wi.abs().max()), "pseudo-inverses differ");
}

/// A varying input, a constant one, the same constant scaled by −1/10 (the paper's r2 on its
/// identification half) and a copy of the first: two exactly dependent columns and one
/// proportional one.
fn dependent_data(n: usize) -> Vec<Vec<f64>> {
    let x: Vec<f64> = (0..n).map(|k| (k as f64 * 0.37).sin() + 0.2 * (k as f64 * 1.3).cos()).collect();
    let c = vec![3.0; n];
    let c2: Vec<f64> = c.iter().map(|v| -v / 10.0).collect();
    let y: Vec<f64> = (0..n).map(|k| 0.8 * x[k] + 0.1 * c[k] + 1e-3 * (k as f64 * 2.1).sin()).collect();
    vec![y, x.clone(), c, c2, x]
}

#[test]
fn exactly_dependent_columns_get_numpys_minimum_norm_solution_without_an_svd() {
    let data = dependent_data(200);
    let series: Vec<&[f64]> = data.iter().map(Vec::as_slice).collect();
    let cols = columns(4);
    let (gram, rhs, yy) = statistics(&cols, &series, 0..200);
    let reduction = NestedReduction::from_gram(&gram, &rhs, yy, 200).expect("dependence is exact");
    let fit = reduction.solve().expect("the kept columns are well conditioned");
    let reference = solve_qr(&cols, &series, 0..200);
    assert_eq!(fit.solution.status, FitStatus::RankDeficient { rank: 2 });
    assert_same_fit(&fit.solution, &reference, 1e-10);
    // A coefficient splits over dependent columns as their sizes: x's 0.8 in halves, and the
    // constant's between 3 and −0.3 so that θ₃ = −θ₂ / 10.
    let t = &fit.solution.theta;
    assert!((t[2] + t[1] / 10.0).abs() < 1e-12 && (t[0] - t[3]).abs() < 1e-12, "{t:?}");
    assert!((t[0] - 0.4).abs() < 1e-3, "{t:?}");
    assert!((fit.rss - reference_rss(&data, t)).abs() < 1e-12);
}

fn reference_rss(data: &[Vec<f64>], theta: &[f64]) -> f64 {
    (0..data[0].len())
        .map(|k| {
            let fit: f64 = theta.iter().enumerate().map(|(j, t)| t * data[j + 1][k]).sum();
            (data[0][k] - fit).powi(2)
        })
        .sum()
}

#[test]
fn leading_blocks_drop_the_same_columns_as_separate_reductions() {
    let data = dependent_data(120);
    let series: Vec<&[f64]> = data.iter().map(Vec::as_slice).collect();
    let cols = columns(4);
    let (gram, rhs, yy) = statistics(&cols, &series, 0..120);
    let mut nested = NestedReduction::from_gram(&gram, &rhs, yy, 120).expect("dependence is exact");
    for q in (1..=4).rev() {
        nested.truncate(q);
        let got = nested.solve().expect("well conditioned kept columns");
        assert_same_fit(&got.solution, &solve_qr(&cols[..q], &series, 0..120), 1e-10);
    }
}

/// Rows added by Givens either keep a dependence (at round-off it stays) or break it (the
/// column gets its own pivot), and the result is that of a QR of all the rows.
#[test]
fn early_rows_keep_or_break_a_dependence_as_a_qr_of_all_rows_would() {
    for break_it in [false, true] {
        let mut data = dependent_data(150);
        if break_it {
            // Before row 20 the "constant" setpoint was elsewhere.
            data[2][..20].fill(-1.0);
        }
        let series: Vec<&[f64]> = data.iter().map(Vec::as_slice).collect();
        let cols = columns(3);
        let (gram, rhs, yy) = statistics(&cols, &series, 20..150);
        let mut reduction = NestedReduction::from_gram(&gram, &rhs, yy, 130).expect("exact on rows 20..");
        let mut row = vec![0.0; 4];
        for k in 0..20 {
            fill_row(&cols, &series, k, &mut row[..3]);
            row[3] = series[0][k];
            assert!(reduction.add_row(&mut row), "row {k} is decided");
        }
        let got = reduction.solve().expect("well conditioned").solution;
        let want = solve_qr(&cols, &series, 0..150);
        let rank = if break_it { 3 } else { 2 };
        assert_eq!(want.status == FitStatus::RankDeficient { rank: 2 }, !break_it);
        assert_eq!(got.status == FitStatus::RankDeficient { rank }, !break_it, "{:?}", got.status);
        assert_same_fit(&got, &want, 1e-9);
    }
}

/// The dependence coefficients are shared down the orders; a row that then breaks a
/// dependence must not leave the next solve with the stale ones.
#[test]
fn a_dependence_broken_after_a_solve_is_not_reused() {
    let mut data = dependent_data(150);
    data[3][..10].fill(0.7);
    let series: Vec<&[f64]> = data.iter().map(Vec::as_slice).collect();
    let cols = columns(4);
    let (gram, rhs, yy) = statistics(&cols, &series, 10..150);
    let mut reduction = NestedReduction::from_gram(&gram, &rhs, yy, 140).expect("exact on rows 10..");
    let before = reduction.solve().expect("well conditioned").solution;
    assert_same_fit(&before, &solve_qr(&cols, &series, 10..150), 1e-10);
    // Rows where c2 is not −c1/10: it becomes independent, the copy of x stays dependent
    // (stale coefficients would put the copy's α on c2).
    let mut row = vec![0.0; 5];
    for k in 0..10 {
        fill_row(&cols, &series, k, &mut row[..4]);
        row[4] = series[0][k];
        assert!(reduction.add_row(&mut row), "row {k} is decided");
    }
    let after = reduction.solve().expect("well conditioned").solution;
    assert_eq!(after.status, FitStatus::RankDeficient { rank: 3 });
    assert_same_fit(&after, &solve_qr(&cols, &series, 0..150), 1e-9);
}

/// `‖Φ v‖` over `rows`, summed directly.
fn residual_of(v: &[f64], cols: &[Column], series: &[&[f64]], rows: std::ops::Range<usize>) -> f64 {
    let mut phi = vec![0.0; cols.len()];
    rows.map(|k| {
        fill_row(cols, series, k, &mut phi);
        dot(&phi, v).powi(2)
    })
    .sum::<f64>()
    .sqrt()
}

/// A copy of x off by a part in 10⁹ looks exactly dependent in the Gram (its pivot is 1e-18)
/// but not on the data, where numpy keeps it: the null-vector check tells them apart.
#[test]
fn the_data_tell_an_exact_dependence_from_one_the_gram_cannot_resolve() {
    for offset in [0.0, 1e-9] {
        let mut data = dependent_data(200);
        for (k, v) in data[4].iter_mut().enumerate() {
            *v += offset * (k as f64 * 0.9).cos();
        }
        let series: Vec<&[f64]> = data.iter().map(Vec::as_slice).collect();
        let cols = columns(4);
        let (gram, rhs, yy) = statistics(&cols, &series, 0..200);
        let reduction = NestedReduction::from_gram(&gram, &rhs, yy, 200).expect("both look exact in the Gram");
        let (v, bound) = reduction.null_combination().expect("dependent columns");
        let holds = residual_of(&v, &cols, &series, 0..200) <= bound;
        assert_eq!(holds, offset == 0.0, "offset {offset}");
    }
}

/// From a QR triangle, exactly dependent columns are dropped and the rest solved as the
/// SVD path solves them; a near dependence (a part in 10⁹) is kept, as numpy keeps it.
#[test]
fn a_qr_triangle_resolves_dependences_at_the_precision_of_the_data() {
    for offset in [0.0, 1e-9] {
        let mut data = dependent_data(200);
        for (k, v) in data[4].iter_mut().enumerate() {
            *v += offset * (k as f64 * 0.9).cos();
        }
        let series: Vec<&[f64]> = data.iter().map(Vec::as_slice).collect();
        let cols = columns(4);
        let triangle = crate::ident::lsq::augmented_qr(&cols, &series, 0..200);
        let reduction = NestedReduction::from_triangle(triangle, 4, 200).expect("decided by QR");
        let got = reduction.solve().expect("well enough conditioned").solution;
        let want = solve_qr(&cols, &series, 0..200);
        let rank = if offset == 0.0 { 2 } else { 3 };
        assert_eq!(got.status, FitStatus::RankDeficient { rank }, "offset {offset}");
        assert_eq!(got.status, want.status, "offset {offset}");
        // A dependence this weak leaves its split to κ ε ≈ 1e-7; the exact one is tight.
        assert_same_fit(&got, &want, if offset == 0.0 { 1e-10 } else { 1e-6 });
    }
}

#[test]
fn a_nearly_dependent_column_is_left_to_the_qr_path() {
    let mut data = dependent_data(100);
    // The copy of x differs by a part in 10⁶: neither round-off nor independent enough.
    for (k, v) in data[4].iter_mut().enumerate() {
        *v += 1e-6 * (k as f64 * 0.9).cos();
    }
    let series: Vec<&[f64]> = data.iter().map(Vec::as_slice).collect();
    let cols = vec![Column { signal: 1, lag: 0, sign: 1.0 }, Column { signal: 4, lag: 0, sign: 1.0 }];
    let (gram, rhs, yy) = statistics(&cols, &series, 0..100);
    assert!(NestedReduction::from_gram(&gram, &rhs, yy, 100).is_none());
}

#[test]
fn a_zero_column_is_dependent_and_gets_a_zero_parameter() {
    let data =
        [(0..30).map(|k| 2.0 * k as f64).collect::<Vec<f64>>(), (0..30).map(|k| k as f64).collect(), vec![0.0; 30]];
    let series: Vec<&[f64]> = data.iter().map(Vec::as_slice).collect();
    let cols = columns(2);
    let (gram, rhs, yy) = statistics(&cols, &series, 0..30);
    let fit = NestedReduction::from_gram(&gram, &rhs, yy, 30).expect("a zero column is exact").solve().expect("solved");
    assert_eq!(fit.solution.status, FitStatus::RankDeficient { rank: 1 });
    assert!((fit.solution.theta[0] - 2.0).abs() < 1e-12 && fit.solution.theta[1] == 0.0);
    assert!(fit.rss.abs() < 1e-18 && fit.rss_round_off > 0.0);
}

fn gram_of(x: &[&[f64]], y: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let gram = x.iter().flat_map(|a| x.iter().map(|b| dot(a, b))).collect();
    (gram, x.iter().map(|a| dot(a, y)).collect())
}

#[test]
fn qr_and_normal_equations_agree_on_a_well_posed_problem() {
    let x1: Vec<f64> = (0..50).map(|k| (k as f64 * 0.37).sin()).collect();
    let x2: Vec<f64> = (0..50).map(|k| (k as f64 * 0.11).cos() * 3.0).collect();
    let y: Vec<f64> =
        x1.iter().zip(&x2).enumerate().map(|(k, (a, b))| 2.0 * a - 0.5 * b + 1e-3 * (k as f64).sin()).collect();
    let series = [&y[..], &x1[..], &x2[..]];
    let qr = solve_qr(&columns(2), &series, 0..50);
    assert_eq!(qr.status, FitStatus::Solved);
    let (gram, rhs) = gram_of(&[&x1, &x2], &y);
    let reduction = NestedReduction::from_gram(&gram, &rhs, dot(&y, &y), 50).expect("well conditioned");
    let chol = reduction.solve().expect("well conditioned").solution;
    for (a, b) in qr.theta.iter().zip(&chol.theta) {
        assert!((a - b).abs() < 1e-12, "{a} vs {b}");
    }
    assert!((qr.inverse_gram() - chol.inverse_gram()).abs().max() < 1e-12);
    assert!((qr.condition - chol.condition).abs() < 1e-9 * qr.condition);
}

#[test]
fn collinear_regressors_give_a_rank_deficient_minimum_norm_solution() {
    let x1: Vec<f64> = (0..30).map(|k| (k as f64 * 0.5).sin()).collect();
    let x2 = x1.clone();
    let y: Vec<f64> = x1.iter().map(|v| 2.0 * v).collect();
    let series = [&y[..], &x1[..], &x2[..]];
    let fit = solve_qr(&columns(2), &series, 0..30);
    assert_eq!(fit.status, FitStatus::RankDeficient { rank: 1 });
    // The minimum-norm split of the coefficient 2 between two equal columns is 1 and 1.
    assert!((fit.theta[0] - 1.0).abs() < 1e-10 && (fit.theta[1] - 1.0).abs() < 1e-10, "{:?}", fit.theta);
    let (gram, rhs) = gram_of(&[&x1, &x2], &y);
    let from_gram = NestedReduction::from_gram(&gram, &rhs, dot(&y, &y), 30).expect("exactly dependent");
    let from_gram = from_gram.solve().expect("the kept column is well conditioned").solution;
    assert_eq!(from_gram.status, fit.status);
    for (a, b) in from_gram.theta.iter().zip(&fit.theta) {
        assert!((a - b).abs() < 1e-12, "{:?} vs {:?}", from_gram.theta, fit.theta);
    }
}
