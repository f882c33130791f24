//! The start grid: every free submodel's response at a grid of added dead times and
//! time-constant factors, and the search that picks a start point from it one submodel at a
//! time and then two at a time, each candidate ranked by a one-column update of the others'
//! solved regression.

use std::collections::HashMap;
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

/// `Σ_{k ∈ rows} x[k] z[k]` for the response `x` of each point `xs` names in its grid and `z`
/// of each point `zs` names in its: `products[a][b]` for `xs[a]` and `zs[b]`. The responses are
/// bases shifted by whole samples, so the pairs of two bases whose shifts differ by the same
/// lag take one product of the bases over a run, less the few terms at its ends that one pair's
/// window leaves out: a pair search costs a product per lag, not per pair.
fn grid_products(
    (x_grid, xs): (&InputGrid, &[usize]),
    (z_grid, zs): (&InputGrid, &[usize]),
    rows: &Samples,
) -> Vec<Vec<f64>> {
    let x_points: Vec<&GridPoint> = xs.iter().map(|&i| &x_grid.points[i]).collect();
    let z_points: Vec<&GridPoint> = zs.iter().map(|&i| &z_grid.points[i]).collect();
    let mut groups: HashMap<(usize, usize, isize), Vec<(usize, usize)>> = HashMap::new();
    for (a, x) in x_points.iter().enumerate() {
        for (b, z) in z_points.iter().enumerate() {
            groups.entry((x.base, z.base, x.shift as isize - z.shift as isize)).or_default().push((a, b));
        }
    }
    let mut products = vec![vec![0.0; z_points.len()]; x_points.len()];
    for (&(x_base, z_base, lag), pairs) in &groups {
        let (x_base, z_base) = (&x_grid.bases[x_base][..], &z_grid.bases[z_base][..]);
        // Indices into x's base: z's base is read `lag` further on.
        let z_at = |m: usize| (m as isize + lag) as usize;
        for run in rows.runs() {
            // Where each pair's window lies in x's base: from the first row both responses reach.
            let spans: Vec<Range<usize>> = pairs
                .iter()
                .map(|&(a, b)| {
                    let (x, z) = (x_points[a], z_points[b]);
                    let start = run.start.max(x.shift).max(z.shift).min(run.end);
                    start - x.shift.min(start)..run.end - x.shift.min(run.end)
                })
                .collect();
            let filled = || spans.iter().filter(|span| !span.is_empty());
            let (Some(first), Some(last)) = (filled().map(|s| s.start).min(), filled().map(|s| s.end).max()) else {
                continue;
            };
            let whole = dispatched_dot(&x_base[first..last], &z_base[z_at(first)..z_at(last)]);
            let terms = |span: Range<usize>| span.map(|m| x_base[m] * z_base[z_at(m)]).sum::<f64>();
            for (&(a, b), span) in pairs.iter().zip(spans) {
                if !span.is_empty() {
                    products[a][b] += whole - terms(first..span.start) - terms(span.end..last);
                }
            }
        }
    }
    products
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
    ///
    /// `known` is the candidate's product with one other column, when the caller has it.
    fn rss_with(
        &self,
        base: &OthersFit,
        candidate: Shifted<'_>,
        point: &GridPoint,
        target_dot: f64,
        known: Option<(usize, f64)>,
    ) -> Option<f64> {
        let p = base.theta.len();
        let mut c: Vec<f64> = base
            .others
            .iter()
            .map(|&k| match known {
                Some((column, product)) if column == k => product,
                _ => candidate.dot(&self.current.x[k], &self.rows),
            })
            .collect();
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
            known[j] = Some(self.best_point(grid, &target_dots, j, None));
        }
        let explained = |j: usize| known[j].flatten().map_or(f64::INFINITY, |(_, rss)| rss);
        let first = free.iter().copied().min_by(|&a, &b| explained(a).total_cmp(&explained(b)));
        let sweep: Vec<usize> = first.into_iter().chain(free.iter().copied()).chain(free.iter().copied()).collect();
        for j in sweep {
            let found = match known[j] {
                Some(found) => found,
                None => self.best_point(grid, &target_dots, j, None),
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
    ///
    /// `known`, when given, holds the products of `j`'s grid points with one other submodel's
    /// current response.
    fn best_point(
        &self,
        grid: &[InputGrid],
        target_dots: &[Vec<f64>],
        j: usize,
        known: Option<(usize, &[f64])>,
    ) -> Option<(usize, f64)> {
        let base = self.others_fit(j)?;
        grid[j]
            .points
            .iter()
            .enumerate()
            .filter_map(|(index, point)| {
                let product = known.map(|(column, products)| (column, products[index]));
                self.rss_with(&base, grid[j].shifted(point), point, target_dots[j][index], product)
                    .map(|rss| (index, rss))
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
        let positions: Vec<usize> = (0..grid[moved].points.len())
            .filter(|&index| grid[moved].points[index].dynamics.ln_tau == ln_tau)
            .collect();
        let every_other: Vec<usize> = (0..grid[other].points.len()).collect();
        let products = grid_products((&grid[moved], &positions), (&grid[other], &every_other), &self.rows);
        let mut column = vec![0.0; self.current.x[moved].len()];
        let mut best: Option<(f64, [(usize, usize); 2])> = None;
        for (&index, products) in positions.iter().zip(&products) {
            grid[moved].shifted(&grid[moved].points[index]).write_into(&mut column);
            std::mem::swap(&mut self.current.x[moved], &mut column);
            let found = self.best_point(grid, target_dots, other, Some((moved, products)));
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A grid of `bases` pseudo-random responses of `n` samples, each at the shifts `0..shifts`.
    fn grid(n: usize, bases: usize, shifts: usize, seed: u64) -> InputGrid {
        let value = |k: usize, salt: usize| {
            (((k as u64 * 2654435761 + seed * 97 + salt as u64 * 7919) % 1000) as f64 - 500.0) / 250.0
        };
        let bases: Vec<Vec<f64>> = (0..bases).map(|b| (0..n).map(|k| value(k, b)).collect()).collect();
        let points = (0..shifts)
            .flat_map(|shift| (0..bases.len()).map(move |base| (base, shift)))
            .map(|(base, shift)| GridPoint {
                dynamics: Dynamics { ln_tau: base as f64, delay: shift as f64 },
                base,
                shift,
                square: 0.0,
                sum: 0.0,
            })
            .collect();
        InputGrid { bases, points }
    }

    proptest::proptest! {
        /// The products shared by lag equal each pair's own windowed product, on rows that
        /// start at or before the shifts, and on rows with gaps shorter and longer than them.
        #[test]
        fn products_shared_by_lag_equal_each_pairs_own(
            n in 40usize..600,
            shifts in 1usize..12,
            gaps in proptest::collection::vec((0usize..600, 1usize..30), 0..5),
            seed in 0u64..1000,
        ) {
            let (x_grid, z_grid) = (grid(n, 2, shifts, seed), grid(n, 3, shifts, seed + 1));
            let left_out: Vec<Range<usize>> = gaps.iter().map(|&(at, len)| at.min(n)..(at + len).min(n)).collect();
            let rows = Samples::range(0..n).without(&left_out);
            let xs: Vec<usize> = (0..x_grid.points.len()).filter(|i| i % 2 == 0).collect();
            let zs: Vec<usize> = (0..z_grid.points.len()).collect();
            let products = grid_products((&x_grid, &xs), (&z_grid, &zs), &rows);
            for (a, &x) in xs.iter().enumerate() {
                let mut column = vec![0.0; n];
                x_grid.shifted(&x_grid.points[x]).write_into(&mut column);
                for (b, &z) in zs.iter().enumerate() {
                    let direct = z_grid.shifted(&z_grid.points[z]).dot(&column, &rows);
                    proptest::prop_assert!(
                        (products[a][b] - direct).abs() <= 1e-12 * (1.0 + direct.abs()) * n as f64,
                        "{} vs {}", products[a][b], direct
                    );
                }
            }
        }
    }
}
