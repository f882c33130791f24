//! The start grid: every free submodel's response at a grid of added dead times and
//! time-constant factors, and the search that picks a start point from it one submodel at a
//! time and then two at a time, each candidate ranked by a one-column update of the others'
//! solved regression.

use std::ops::Range;

use nalgebra::DMatrix;

use super::kernels::{dot_on, sum, sum_on};
use super::linearise::{equilibrated_factor, solve_into};
use super::lm::FitState;
use super::responses::{Dynamics, simulate_response};
use super::{Freedom, RowFitSettings, RowProblem, has_dynamics};
use crate::linalg::cholesky::Cholesky;
use crate::linalg::{dispatched_dot, dot};
use crate::plant::Submodel;
use crate::signal::Samples;

/// The start grid of one input: one response per time-constant factor, at the smallest added
/// dead time on the grid; every other dead time on the grid is that response shifted by whole
/// samples (sampling commutes with a whole-sample delay).
pub(super) struct InputGrid {
    bases: Vec<Vec<f64>>,
    pub(super) points: Vec<GridPoint>,
}

/// One point of an input's start grid: its dynamics, and its response as a base shifted by
/// whole samples.
pub(super) struct GridPoint {
    pub(super) dynamics: Dynamics,
    base: usize,
    shift: usize,
    /// `Σ x²` and `Σ x` of the point's response over the fit's rows: they do not depend on the
    /// rest of the row, so each grid search reuses them.
    pub(super) square: f64,
    sum: f64,
}

impl InputGrid {
    /// The response of `point`.
    pub(super) fn shifted(&self, point: &GridPoint) -> Shifted<'_> {
        Shifted { base: &self.bases[point.base], shift: point.shift }
    }
}

/// `x[k] = base[k − shift]`, zero before `shift`.
#[derive(Clone, Copy)]
pub(super) struct Shifted<'s> {
    base: &'s [f64],
    shift: usize,
}

impl Shifted<'_> {
    /// The part of `base` under the run `rows` (empty where the shift passes them), and those rows.
    fn window(&self, rows: &Range<usize>) -> (&[f64], Range<usize>) {
        let start = rows.start.max(self.shift);
        if start >= rows.end {
            return (&[], rows.end..rows.end);
        }
        (&self.base[start - self.shift..rows.end - self.shift], start..rows.end)
    }

    /// `Σ_{k ∈ rows} x[k] z[k]`.
    fn dot(&self, z: &[f64], rows: &Samples) -> f64 {
        rows.runs()
            .iter()
            .map(|run| {
                let (x, under) = self.window(run);
                dispatched_dot(x, &z[under])
            })
            .sum()
    }

    /// `Σ_{k ∈ rows} x[k]²`.
    fn dot_self(&self, rows: &Samples) -> f64 {
        rows.runs()
            .iter()
            .map(|run| {
                let (x, _) = self.window(run);
                dispatched_dot(x, x)
            })
            .sum()
    }

    /// `Σ_{k ∈ rows} x[k]`.
    fn sum(&self, rows: &Samples) -> f64 {
        rows.runs().iter().map(|run| sum(self.window(run).0)).sum()
    }

    /// `x` over `x.len()` samples.
    pub(super) fn write_into(&self, x: &mut [f64]) {
        let n = x.len();
        let shift = self.shift.min(n);
        x[..shift].fill(0.0);
        x[shift..].copy_from_slice(&self.base[..n - shift]);
    }
}

impl RowProblem<'_> {
    /// The start grid of every input, computed on first use.
    pub(super) fn start_grid(&self, settings: &RowFitSettings) -> &[InputGrid] {
        self.start_grid.get_or_init(|| {
            let ts = self.model.ts();
            let rows = self.iteration_rows(settings);
            (0..self.model.n_inputs())
                .map(|j| {
                    let sub = self.structure_submodel(j);
                    let mut grid = InputGrid { bases: Vec::new(), points: Vec::new() };
                    if matches!(sub, Submodel::Zero) {
                        return grid;
                    }
                    let lowest = -sub.delay();
                    let taus: &[f64] = if has_dynamics(sub) { &settings.tau_grid } else { &[1.0] };
                    let added: Vec<i32> =
                        settings.delay_grid_samples.clone().filter(|&a| f64::from(a) * ts >= lowest).collect();
                    let Some(&first) = added.first() else { return grid };
                    for &tau in taus {
                        let d = Dynamics { ln_tau: tau.ln(), delay: f64::from(first) * ts };
                        let mut base = vec![0.0; rows.end()];
                        simulate_response(self, j, d, &mut base);
                        grid.bases.push(base);
                    }
                    for &a in &added {
                        for (index, &tau) in taus.iter().enumerate() {
                            let dynamics = Dynamics { ln_tau: tau.ln(), delay: f64::from(a) * ts };
                            // `a ≥ first` because `added` keeps the grid's increasing order.
                            let shift = (a - first) as usize;
                            let x = Shifted { base: &grid.bases[index], shift };
                            let square = x.dot_self(&rows);
                            let sum = x.sum(&rows);
                            grid.points.push(GridPoint { dynamics, base: index, shift, square, sum });
                        }
                    }
                    grid
                })
                .collect()
        })
    }
}

/// The target fitted by every free submodel but one, the levels and a constant.
struct OthersFit {
    others: Vec<usize>,
    factor: Cholesky,
    theta: Vec<f64>,
    rss: f64,
}

impl FitState<'_, '_> {
    /// The least-squares fit of the target by the other free submodels' current responses and a
    /// constant, ready to rank candidate responses for submodel `j`.
    fn others_fit(&self, j: usize) -> Option<OthersFit> {
        let rows = &self.rows;
        let target = &self.free_target;
        let others: Vec<usize> = self.gain_columns.iter().copied().filter(|&k| k != j).collect();
        let columns: Vec<&[f64]> = others.iter().map(|&k| &self.current.x[k][..]).collect();
        let p = columns.len() + 1;
        let mut gram = DMatrix::<f64>::zeros(p, p);
        let mut rhs = vec![0.0; p];
        for (a, x) in columns.iter().enumerate() {
            for (b, z) in columns.iter().enumerate().take(a + 1) {
                gram[(a, b)] = dot_on(x, z, rows);
                gram[(b, a)] = gram[(a, b)];
            }
            gram[(p - 1, a)] = sum_on(x, rows);
            gram[(a, p - 1)] = gram[(p - 1, a)];
            rhs[a] = dot_on(x, target, rows);
        }
        gram[(p - 1, p - 1)] = rows.len() as f64;
        rhs[p - 1] = sum_on(target, rows);
        let factor = equilibrated_factor(&gram)?;
        let mut theta = vec![0.0; p];
        if !solve_into(&factor, &rhs, &mut theta) {
            return None;
        }
        let rss = dot_on(target, target, rows) - dot(&theta, &rhs);
        Some(OthersFit { others, factor, theta, rss })
    }

    /// The RSS when submodel `j`'s response is `candidate` and the others' are as in `base`:
    /// adding one column to a solved regression lowers its RSS by `(β − cᵀθ)² / (xᵀx − cᵀG⁻¹c)`
    /// (`c` the column's products with the others, `β` with the target), so a grid point costs
    /// a dot product per other free submodel and two small triangular solves.
    fn rss_with(&self, base: &OthersFit, candidate: Shifted<'_>, point: &GridPoint, target_dot: f64) -> Option<f64> {
        let p = base.theta.len();
        let mut c: Vec<f64> = base.others.iter().map(|&k| candidate.dot(&self.current.x[k], &self.rows)).collect();
        c.push(point.sum);
        let mut w = vec![0.0; p];
        if !solve_into(&base.factor, &c, &mut w) {
            return None;
        }
        let projected = dot(&c, &w);
        let residual_square = point.square - projected;
        // A response the others already span adds nothing (and would make the full system
        // singular, as before).
        if residual_square.is_nan() || residual_square <= 1e-12 * point.square {
            return None;
        }
        let numerator = target_dot - dot(&c, &base.theta);
        // Exact up to rounding, which at the grid's purpose (ranking start points) is far below
        // any difference that matters.
        Some((base.rss - numerator * numerator / residual_square).max(0.0))
    }

    /// A start point: for each free submodel in turn, the best (dead time, time constant) on a
    /// grid with the gains solved exactly, the others held where they are; then for each pair
    /// of free submodels, the best joint move. The nominal model is on the grid, so the start
    /// is never worse than "no mismatch".
    pub(super) fn search_start(&mut self, settings: &RowFitSettings) {
        if let Some((gains, offset, rss)) = self.solve_linear() {
            (self.gains, self.offset, self.rss) = (gains, offset, rss);
        }
        let grid = self.problem.start_grid(settings);
        let free = self.free.clone();
        // `x·(target − fixed responses)` of every grid point: fixed for the whole search.
        let target_dots: Vec<Vec<f64>> = (0..self.freedom.len())
            .map(|j| {
                if self.freedom[j] == Freedom::Fixed {
                    return Vec::new();
                }
                grid[j].points.iter().map(|point| grid[j].shifted(point).dot(&self.free_target, &self.rows)).collect()
            })
            .collect();
        // Greedy first: the one submodel whose best grid point alone explains the most goes
        // first, so that the usual single mismatch is placed before any other submodel can
        // move to compensate for it. Then two sweeps: the second revisits each submodel once
        // the others have moved, which matters when two submodels of a row are wrong at once.
        let mut known: Vec<Option<Option<(usize, f64)>>> = vec![None; self.freedom.len()];
        for &j in &free {
            known[j] = Some(self.best_point(grid, &target_dots, j));
        }
        let explained = |j: usize| known[j].flatten().map_or(f64::INFINITY, |(_, rss)| rss);
        let first = free.iter().copied().min_by(|&a, &b| explained(a).total_cmp(&explained(b)));
        let sweep: Vec<usize> = first.into_iter().chain(free.iter().copied()).chain(free.iter().copied()).collect();
        for j in sweep {
            let found = match known[j] {
                Some(found) => found,
                None => self.best_point(grid, &target_dots, j),
            };
            known[j] = Some(found);
            let Some((index, _)) = found else { continue };
            if self.move_to(grid, &[(j, index)]) {
                // Every other submodel's best point assumed `j` where it was.
                for &k in free.iter().filter(|&&k| k != j) {
                    known[k] = None;
                }
            }
        }
        // Then pairs. Two wrong submodels of a row in a loop that swings can settle where one's
        // dead time makes up for the other's, and no move of one submodel alone leaves that.
        // Each free submodel in turn runs along its dead times (at its time constant) while
        // another takes its best grid point with it.
        for &moved in &free {
            for &other in free.iter().filter(|&&k| k != moved) {
                if let Some(pair) = self.best_pair(grid, &target_dots, moved, other) {
                    self.move_to(grid, &pair);
                }
            }
        }
        self.linear = None;
    }

    /// The best grid point of submodel `j` with the others where they are, and the RSS there.
    /// It does not depend on `j`'s own response, so it stays valid until another submodel
    /// moves.
    fn best_point(&self, grid: &[InputGrid], target_dots: &[Vec<f64>], j: usize) -> Option<(usize, f64)> {
        let base = self.others_fit(j)?;
        grid[j]
            .points
            .iter()
            .enumerate()
            .filter_map(|(index, point)| {
                self.rss_with(&base, grid[j].shifted(point), point, target_dots[j][index]).map(|rss| (index, rss))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// The grid points of `moved` (among its dead times at its current time constant) and of
    /// `other` (its whole grid) whose responses together, the rest where they are, leave the
    /// least RSS.
    fn best_pair(
        &mut self,
        grid: &[InputGrid],
        target_dots: &[Vec<f64>],
        moved: usize,
        other: usize,
    ) -> Option<[(usize, usize); 2]> {
        let ln_tau = self.dynamics[moved].ln_tau;
        let mut column = vec![0.0; self.current.x[moved].len()];
        let mut best: Option<(f64, [(usize, usize); 2])> = None;
        for (index, point) in grid[moved].points.iter().enumerate().filter(|(_, p)| p.dynamics.ln_tau == ln_tau) {
            grid[moved].shifted(point).write_into(&mut column);
            std::mem::swap(&mut self.current.x[moved], &mut column);
            let found = self.best_point(grid, target_dots, other);
            std::mem::swap(&mut self.current.x[moved], &mut column);
            if let Some((at, rss)) = found.filter(|&(_, rss)| best.is_none_or(|(least, _)| rss < least)) {
                best = Some((rss, [(moved, index), (other, at)]));
            }
        }
        best.map(|(_, pair)| pair)
    }

    /// Moves each `(submodel, grid point)` of `moves` there, and keeps the move when the gains
    /// solved there lower the RSS; whether any submodel's dynamics changed.
    fn move_to(&mut self, grid: &[InputGrid], moves: &[(usize, usize)]) -> bool {
        let previous: Vec<Vec<f64>> = moves
            .iter()
            .map(|&(j, index)| {
                let mut moved = vec![0.0; self.current.x[j].len()];
                grid[j].shifted(&grid[j].points[index]).write_into(&mut moved);
                std::mem::replace(&mut self.current.x[j], moved)
            })
            .collect();
        match self.solve_linear() {
            Some((gains, offset, rss)) if rss < self.rss => {
                (self.gains, self.offset, self.rss) = (gains, offset, rss);
                let mut changed = false;
                for &(j, index) in moves {
                    let dynamics = grid[j].points[index].dynamics;
                    if self.dynamics[j] != dynamics {
                        self.dynamics[j] = dynamics;
                        changed = true;
                    }
                }
                if changed {
                    self.derivatives_current = false;
                    self.linear = None;
                }
                changed
            }
            _ => {
                for (&(j, _), x) in moves.iter().zip(previous) {
                    self.current.x[j] = x;
                }
                false
            }
        }
    }
}
