use super::*;
use crate::mpc::prediction::tests::test_model;
use crate::mpc::qp::MethodComparison;
use nalgebra::dmatrix;

/// A first-order lag with one sample of dead time, unit gain.
fn siso() -> StateSpace {
    StateSpace { a: dmatrix![0.9, 0.1; 0.0, 0.0], b: dmatrix![0.0; 1.0], c: dmatrix![1.0, 0.0], d: dmatrix![0.0] }
}

fn siso_settings() -> MpcSettings {
    MpcSettings { prediction_horizon: 15, control_horizon: 5, ..MpcSettings::for_size(1, 1) }
}

struct Trace {
    y: Vec<Vec<f64>>,
    moves: Vec<MpcMove>,
}

/// Plant = model, measured output = model output + `disturbance`.
fn run(model: &StateSpace, settings: MpcSettings, r: &[f64], disturbance: &[f64], n: usize) -> Trace {
    run_on_plant(model, model, settings, r, disturbance, n, |_, _| {})
}

/// [`run`] with a plant other than the model; `inspect` sees the controller after each step.
fn run_on_plant(
    plant: &StateSpace,
    model: &StateSpace,
    settings: MpcSettings,
    r: &[f64],
    disturbance: &[f64],
    n: usize,
    mut inspect: impl FnMut(&mut MpcController, &MpcMove),
) -> Trace {
    let mut mpc = MpcController::new(model, settings).unwrap();
    let mut x_plant = DVector::zeros(plant.n_states());
    let mut x_model = DVector::zeros(model.n_states());
    let mut u = DVector::zeros(model.n_inputs());
    let mut trace = Trace { y: Vec::new(), moves: Vec::new() };
    for _ in 0..n {
        let zero_u = DVector::zeros(model.n_inputs());
        let y: Vec<f64> = plant.output(&x_plant, &zero_u).iter().zip(disturbance).map(|(y, d)| y + d).collect();
        let ym = model.output(&x_model, &zero_u);
        let e: Vec<f64> = y.iter().zip(ym.iter()).map(|(a, b)| a - b).collect();
        let mv = mpc.step(&x_model, u.as_slice(), &e, r).unwrap();
        inspect(&mut mpc, &mv);
        u = DVector::from_vec(mv.u.clone());
        plant.advance(&mut x_plant, &u);
        model.advance(&mut x_model, &u);
        trace.y.push(y);
        trace.moves.push(mv);
    }
    trace
}

/// The MPC cost by direct simulation, independent of the prediction matrices.
fn cost(
    model: &StateSpace,
    s: &MpcSettings,
    x: &DVector<f64>,
    u_prev: &[f64],
    e: &[f64],
    r: &[f64],
    du: &[f64],
) -> f64 {
    let (m, p) = (model.n_inputs(), model.n_outputs());
    let mut x = x.clone();
    let mut u = DVector::from_column_slice(u_prev);
    let mut j = 0.0;
    let u_at = |i: usize, u: &mut DVector<f64>| {
        if i < s.control_horizon {
            *u += DVector::from_column_slice(&du[i * m..(i + 1) * m]);
        }
    };
    u_at(0, &mut u);
    for i in 0..s.prediction_horizon {
        for q in 0..m {
            j += (s.input_weights[q] * u[q]).powi(2);
            if i < s.control_horizon {
                j += (s.input_rate_weights[q] * du[i * m + q]).powi(2);
            }
        }
        model.advance(&mut x, &u);
        u_at(i + 1, &mut u);
        let y = model.output(&x, &u);
        for o in 0..p {
            j += (s.output_weights[o] * (y[o] + e[o] - r[o])).powi(2);
        }
    }
    j
}

#[test]
fn unconstrained_plan_is_the_minimiser_of_the_simulated_cost() {
    let model = test_model();
    let settings = MpcSettings {
        prediction_horizon: 8,
        control_horizon: 4,
        input_weights: vec![0.2, 0.05],
        output_weights: vec![1.5, 1.0],
        output_bounds: vec![Bounds::UNBOUNDED; 2],
        ..MpcSettings::for_size(2, 2)
    };
    let mpc = MpcController::new(&model, settings.clone()).unwrap();
    let x = DVector::from_vec(vec![0.4, -0.1, 0.2]);
    let (u_prev, e, r) = ([0.3, -0.2], [0.05, -0.02], [1.0, -0.5]);
    let z = DVector::from_iterator(9, x.iter().chain(&u_prev).chain(&e).chain(&r).copied());
    let du_star: Vec<f64> = (mpc.unconstrained_gain() * &z).iter().copied().collect();
    let j_star = cost(&model, &settings, &x, &u_prev, &e, &r, &du_star);
    let delta = 1e-4;
    for i in 0..du_star.len() {
        let mut plus = du_star.clone();
        let mut minus = du_star.clone();
        plus[i] += delta;
        minus[i] -= delta;
        let j_plus = cost(&model, &settings, &x, &u_prev, &e, &r, &plus);
        let j_minus = cost(&model, &settings, &x, &u_prev, &e, &r, &minus);
        // A quadratic's central difference is exact: only rounding of J remains.
        assert!(((j_plus - j_minus) / (2.0 * delta)).abs() < 1e-7, "gradient at move {i}");
        assert!(j_plus > j_star && j_minus > j_star);
    }
}

#[test]
fn matched_model_tracks_a_setpoint_step_without_offset() {
    let trace = run(&siso(), siso_settings(), &[1.0], &[0.0], 200);
    assert!((trace.y.last().unwrap()[0] - 1.0).abs() < 1e-9);
    assert!(trace.moves.iter().all(|mv| mv.status == SolveStatus::Unconstrained));
}

#[test]
fn residual_feedback_removes_a_constant_output_disturbance() {
    let model = test_model();
    let mut model = model;
    model.d = DMatrix::zeros(2, 2);
    let settings = MpcSettings { output_bounds: vec![Bounds::UNBOUNDED; 2], ..MpcSettings::default() };
    let trace = run(&model, settings, &[0.5, -0.25], &[0.3, -0.1], 300);
    let y = trace.y.last().unwrap();
    assert!((y[0] - 0.5).abs() < 1e-8 && (y[1] + 0.25).abs() < 1e-8, "{y:?}");
}

#[test]
fn tight_rate_bounds_hold_at_every_step_and_use_the_qp() {
    let bound = 0.05;
    let settings = MpcSettings { input_rate_bounds: vec![Bounds::symmetric(bound)], ..siso_settings() };
    let trace = run(&siso(), settings, &[1.0], &[0.0], 150);
    assert!(trace.moves.iter().all(|mv| mv.du[0].abs() <= bound));
    assert_eq!(trace.moves[0].status, SolveStatus::Constrained);
    // Far from the setpoint the best a rate-limited move can do is the full rate.
    assert!((trace.moves[0].du[0] - bound).abs() < 1e-6);
    assert!(!trace.moves.iter().any(|mv| matches!(mv.status, SolveStatus::Fallback(_))));
    assert!((trace.y.last().unwrap()[0] - 1.0).abs() < 1e-6);
}

#[test]
fn input_bounds_hold_and_the_input_rests_on_the_active_bound() {
    let settings = MpcSettings { input_bounds: Some(vec![Bounds::new(-0.3, 0.3)]), ..siso_settings() };
    let trace = run(&siso(), settings, &[1.0], &[0.0], 150);
    assert!(trace.moves.iter().all(|mv| mv.u[0].abs() <= 0.3));
    assert!((trace.moves.last().unwrap().u[0] - 0.3).abs() < 1e-6);
}

#[test]
fn soft_output_bounds_stay_feasible_with_a_setpoint_beyond_them() {
    let settings = MpcSettings { output_bounds: vec![Bounds::new(-1.0, 0.5)], ..siso_settings() };
    let trace = run(&siso(), settings, &[1.0], &[0.0], 200);
    assert!(trace.moves.iter().any(|mv| mv.status == SolveStatus::Constrained));
    assert!(!trace.moves.iter().any(|mv| matches!(mv.status, SolveStatus::Fallback(_))));
    let y = trace.y.last().unwrap()[0];
    // The slack's penalty dwarfs the tracking error: the output rests at its bound.
    assert!((y - 0.5).abs() < 0.01, "{y}");
}

#[test]
fn constrained_move_matches_an_independent_box_constrained_minimisation() {
    let model = siso();
    // Moves down are nearly forbidden: the optimum must start gentler than the unconstrained
    // plan, which overshoots and then backs off, so the first move lies strictly inside.
    let bound = Bounds::new(-0.05, 10.0);
    let settings = MpcSettings { input_rate_bounds: vec![bound], ..siso_settings() };
    let mut mpc = MpcController::new(&model, settings.clone()).unwrap();
    let x = DVector::from_vec(vec![0.2, 0.1]);
    let (u_prev, e, r) = ([0.1], [0.05], [1.0]);
    let mv = mpc.step(&x, &u_prev, &e, &r).unwrap();
    assert_eq!(mv.status, SolveStatus::Constrained);

    // Exact coordinate minimisation of the simulated cost, each coordinate clipped to the
    // box: converges to the box-constrained optimum of a strictly convex quadratic.
    let j = |du: &[f64]| cost(&model, &settings, &x, &u_prev, &e, &r, du);
    let mut du = vec![0.0; settings.control_horizon];
    for _ in 0..2000 {
        for i in 0..du.len() {
            let at = |t: f64| {
                let mut trial = du.clone();
                trial[i] = t;
                j(&trial)
            };
            let t0 = du[i];
            let (minus, centre, plus) = (at(t0 - 1.0), at(t0), at(t0 + 1.0));
            let curvature = (plus + minus - 2.0 * centre) / 2.0;
            let slope = (plus - minus) / 2.0;
            du[i] = (t0 - slope / (2.0 * curvature)).clamp(bound.lo, bound.hi);
        }
    }
    let z = DVector::from_vec(vec![0.2, 0.1, u_prev[0], e[0], r[0]]);
    let unconstrained = (mpc.unconstrained_gain().row(0) * z)[0];
    assert!(du[0] > bound.lo + 0.1 && du[0] < unconstrained - 0.1, "{du:?}, unconstrained {unconstrained}");
    assert!((mv.du[0] - du[0]).abs() < 1e-5, "QP {} vs {}", mv.du[0], du[0]);
}

/// Runs the loop and, at every step that needed the QP, solves it by both methods.
fn compare_methods_along(
    plant: &StateSpace,
    model: &StateSpace,
    settings: MpcSettings,
    r: &[f64],
    n: usize,
    reference_tolerance: f64,
) -> Vec<MethodComparison> {
    let mut comparisons = Vec::new();
    let no_disturbance = vec![0.0; model.n_outputs()];
    run_on_plant(plant, model, settings, r, &no_disturbance, n, |mpc, mv| {
        if mv.status == SolveStatus::Constrained {
            let z = mpc.z.clone();
            comparisons.push(mpc.qp.compare_methods(&z, reference_tolerance));
        }
    });
    comparisons
}

/// The active-set solution is the QP's optimum and the interior-point one lies within its
/// own tolerance of it: both feasible, the active-set objective no higher, the objective
/// gap within `tolerance` (relative), and the distance between the two solutions no more
/// than that gap allows for an objective of curvature ≥ λ_min: ‖Δv‖² ≤ 2·ΔJ / λ_min.
fn assert_same_optimum(c: &MethodComparison, tolerance: f64) {
    let (fast, reference) = c.objectives;
    let scale = 1.0 + fast.abs();
    assert!(c.violations.0 < 1e-9, "active set infeasible: {c:?}");
    assert!(c.violations.1 < 1e-6, "interior point infeasible: {c:?}");
    // Rounding of the objectives themselves, which are sums of terms up to |J|.
    let rounding = 1e-13 * scale;
    assert!(fast <= reference + rounding, "active set not optimal: {c:?}");
    let gap = reference - fast;
    assert!(gap <= tolerance * scale, "objective gap {gap}: {c:?}");
    let distance2: f64 = c.active_set.iter().zip(&c.interior_point).map(|(a, b)| (a - b).powi(2)).sum();
    assert!(
        distance2 <= 2.0 * (gap + rounding) / c.min_curvature,
        "solutions {:.3e} apart for an objective gap {gap:.3e}: {c:?}",
        distance2.sqrt()
    );
}

#[test]
fn active_set_moves_equal_the_interior_point_moves_on_a_rate_and_output_limited_loop() {
    // The plant's gain is 1.6 × the model's: the loop overshoots into the output bound
    // while the rate bound holds the moves back, so both kinds of row become active.
    let model = siso();
    let mut plant = siso();
    plant.b *= 1.6;
    let settings = MpcSettings {
        input_rate_bounds: vec![Bounds::symmetric(0.2)],
        output_bounds: vec![Bounds::new(-0.2, 1.1)],
        ..siso_settings()
    };
    // Tolerances far below Clarabel's default: with a slack active, ρ·ε²/2 dominates the
    // objective and a relative gap of 1e-8 leaves the moves uncertain in their 5th digit.
    let comparisons = compare_methods_along(&plant, &model, settings, &[1.0], 150, 1e-12);
    assert!(comparisons.len() >= 10, "{}", comparisons.len());
    // Moves on their rate bound, the output bound's row and its slack at once.
    assert!(comparisons.iter().any(|c| c.n_active >= 3));
    assert!(comparisons.iter().any(|c| c.active_set[5] > 1e-3));
    for c in &comparisons {
        assert_same_optimum(c, 1e-11);
        let applied = (c.active_set[0] - c.interior_point[0]).abs();
        assert!(applied < 1e-6, "{c:?}");
    }
}

#[test]
fn active_set_optimum_is_the_interior_point_one_to_its_tolerance_on_a_mismatched_column() {
    // The hidden-mismatch studies' hard case: the plant's G22 is nearly twice as fast as
    // the model's, the loop rings against XB's lower bound and needs the QP at most steps.
    let model_tf = crate::plant::wood_berry();
    let fast_g22 = model_tf
        .submodel(1, 1)
        .perturbed(&crate::plant::Perturbation { tau_factor: 0.52, ..Default::default() })
        .expect("a positive time-constant factor is valid");
    let plant_tf = model_tf.with_submodel(1, 1, fast_g22).expect("valid plant");
    let (plant, model) = (plant_tf.discretise(), model_tf.discretise());
    let settings = MpcSettings::default();
    let n_moves = settings.control_horizon * 2;
    // Clarabel's default tolerance: the comparison is with the solver the loop used before.
    let comparisons = compare_methods_along(&plant.realise(), &model.realise(), settings, &[-3.0, -0.3], 200, 1e-8);
    assert!(comparisons.len() >= 100, "{}", comparisons.len());
    // XB's slack is positive: its lower bound cannot be met over the horizon.
    let violating = comparisons.iter().filter(|c| c.active_set[n_moves + 1] > 1.0).count();
    assert!(violating >= 50, "{violating}");
    assert!(comparisons.iter().any(|c| c.n_active >= 10));
    for c in &comparisons {
        assert_same_optimum(c, 1e-8);
    }
}

#[test]
fn infeasible_hard_bounds_fall_back_to_the_clipped_move() {
    let settings = MpcSettings {
        input_bounds: Some(vec![Bounds::new(-1.0, 1.0)]),
        input_rate_bounds: vec![Bounds::symmetric(0.1)],
        ..siso_settings()
    };
    let mut mpc = MpcController::new(&siso(), settings).unwrap();
    // u(k−1) = 5 cannot come back inside [−1, 1] with moves of at most 0.1. The active-set
    // method finds no answer, and the status is the one Clarabel gives the same problem.
    let mv = mpc.step(&DVector::zeros(2), &[5.0], &[0.0], &[0.0]).unwrap();
    assert_eq!(mv.status, SolveStatus::Fallback(FallbackReason::PrimalInfeasible));
    assert_eq!(mv.u, vec![1.0]);
    // A feasible step afterwards is solved again (neither method is left broken).
    let mv = mpc.step(&DVector::zeros(2), &[0.95], &[0.0], &[0.0]).unwrap();
    assert_eq!(mv.status, SolveStatus::Constrained);
    assert!((mv.du[0] + 0.1).abs() < 1e-9, "{:?}", mv.du);
}

#[test]
fn new_rejects_models_and_settings_that_disagree() {
    let err = MpcController::new(&test_model(), MpcSettings::for_size(1, 1)).unwrap_err();
    assert_eq!(err.field(), "input_rate_weights");
    let mut bad = siso();
    bad.b = dmatrix![1.0; 0.0; 0.0];
    assert_eq!(MpcController::new(&bad, siso_settings()).unwrap_err().field(), "model.b");
    let mut bad = siso();
    bad.a[(0, 0)] = f64::NAN;
    assert_eq!(MpcController::new(&bad, siso_settings()).unwrap_err().field(), "model.a");
    let no_rate_weight = MpcSettings { input_rate_weights: vec![0.0], output_weights: vec![0.0], ..siso_settings() };
    assert_eq!(MpcController::new(&siso(), no_rate_weight).unwrap_err(), MpcError::SingularHessian);
}

#[test]
fn step_rejects_wrong_lengths_and_non_finite_values() {
    let mut mpc = MpcController::new(&siso(), siso_settings()).unwrap();
    let x = DVector::zeros(2);
    let err = mpc.step(&x, &[0.0, 0.0], &[0.0], &[0.0]).unwrap_err();
    assert_eq!(err, MpcError::StepArgument { field: "u_prev", expected: 1, found: 2 });
    let err = mpc.step(&x, &[0.0], &[f64::NAN], &[0.0]).unwrap_err();
    assert_eq!(err.field(), "residual[1]");
    assert!(mpc.step(&DVector::zeros(3), &[0.0], &[0.0], &[0.0]).is_err());
}
