//! Triangular solves in place on the leading `n × n` block of a factor stored with `stride`.

use super::dot;

/// Solves `L x = b` in place for the leading `n × n` block of a lower factor with `stride`.
pub(crate) fn solve_lower(l: &[f64], stride: usize, n: usize, b: &mut [f64]) {
    for i in 0..n {
        let row = &l[i * stride..i * stride + i];
        b[i] = (b[i] - dot(row, &b[..i])) / l[i * stride + i];
    }
}

/// Solves `Lᵀ x = b` in place for the leading `n × n` block of a lower factor with `stride`.
pub(crate) fn solve_lower_transposed(l: &[f64], stride: usize, n: usize, b: &mut [f64]) {
    for i in (0..n).rev() {
        b[i] /= l[i * stride + i];
        let xi = b[i];
        for (k, bk) in b[..i].iter_mut().enumerate() {
            *bk -= l[i * stride + k] * xi;
        }
    }
}

/// Solves `R x = b` in place for the leading `n × n` block of an upper factor with `stride`.
pub(crate) fn solve_upper(r: &[f64], stride: usize, n: usize, b: &mut [f64]) {
    for i in (0..n).rev() {
        let row = &r[i * stride + i + 1..i * stride + n];
        b[i] = (b[i] - dot(row, &b[i + 1..n])) / r[i * stride + i];
    }
}

/// Solves `Rᵀ x = b` in place for the leading `n × n` block of an upper factor with `stride`.
pub(crate) fn solve_upper_transposed(r: &[f64], stride: usize, n: usize, b: &mut [f64]) {
    for i in 0..n {
        b[i] /= r[i * stride + i];
        let xi = b[i];
        for (k, bk) in b[i + 1..n].iter_mut().enumerate() {
            *bk -= r[i * stride + i + 1 + k] * xi;
        }
    }
}
