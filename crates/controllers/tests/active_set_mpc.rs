//! The active-set MPC (the device's, in `f32`) against clarabel's (the host's) on the same
//! QPs, and under hostile inputs.
#![cfg(feature = "mpc")]

use adaptigrip_controllers::{ActiveSetMpc, Mpc, MpcSettings, ACTIVE_SET_MAX_HORIZON_STEPS};
use adaptigrip_core::{Controller, Sample, Target};
use proptest::prelude::*;

fn settings(horizon_steps: usize) -> MpcSettings {
    MpcSettings {
        horizon_steps,
        solver_time_limit_s: f64::INFINITY,
        ..MpcSettings::default()
    }
}

/// The QP's cost of a plan `v` (the slack its least value), as `Mpc` documents it, and the
/// plan's worst velocity-bound violation in mm/s.
fn cost_and_violation(
    s: &MpcSettings,
    v: &[f64],
    force_n: f64,
    target: &Target<'_>,
    k: f64,
    v_prev: f64,
) -> (f64, f64) {
    let a = k.clamp(s.min_stiffness_n_per_mm, s.max_stiffness_n_per_mm) * s.period_s;
    let (mut f, mut previous, mut cost, mut violation) = (force_n, v_prev, 0.0, 0.0_f64);
    let mut slack = 0.0_f64;
    for (i, &vi) in v.iter().enumerate() {
        f += a * vi;
        // The force bound holds to the solver's tolerance (1e-6 F_max) and f32's rounding of
        // forces near F_max (2 µN each, accumulated over the horizon): its penalty counts
        // only beyond that.
        slack = slack.max(f - s.max_force_n - 5e-5);
        let wanted = target.force_at_step_n(i + 1).clamp(0.0, s.max_force_n);
        cost += s.force_weight_per_n2 * (f - wanted).powi(2)
            + s.velocity_weight_s2_per_mm2 * vi * vi
            + s.velocity_change_weight_s2_per_mm2 * (vi - previous).powi(2);
        violation = violation
            .max(vi.abs() - s.max_velocity_mm_s)
            .max((vi - previous).abs() - s.max_velocity_change_mm_s);
        previous = vi;
    }
    (
        cost + s.force_weight_per_n2 * slack * slack + s.force_limit_penalty_per_n * slack,
        violation,
    )
}

/// What the two solvers made of one period: commands, plan costs and the active-set
/// plan's violation.
#[derive(Debug)]
struct Compared {
    active_set_mm_s: f64,
    clarabel_mm_s: f64,
    active_set_cost: f64,
    clarabel_cost: f64,
    violation_mm_s: f64,
}

/// One period of both controllers from their own previous commands.
fn compare(
    active: &mut ActiveSetMpc,
    clarabel: &mut Mpc,
    force_n: f64,
    target: &Target<'_>,
    k: f64,
) -> Compared {
    let s = *clarabel.settings();
    let v_prev_a = active.previous_command_mm_s();
    let v_prev_c = clarabel.previous_command_mm_s();
    let sample = Sample::new(0.0, force_n, 0.0);
    let active_set_mm_s = active.update(&sample, target, k);
    let clarabel_mm_s = clarabel.update(&sample, target, k);
    let plan_a: Vec<f64> = active
        .planned_velocities_mm_s()
        .iter()
        .map(|&v| f64::from(v))
        .collect();
    let plan_c = clarabel.planned_velocities_mm_s().to_vec();
    let (active_set_cost, violation_mm_s) =
        cost_and_violation(&s, &plan_a, force_n, target, k, v_prev_a);
    let (clarabel_cost, _) = cost_and_violation(&s, &plan_c, force_n, target, k, v_prev_c);
    Compared {
        active_set_mm_s,
        clarabel_mm_s,
        active_set_cost,
        clarabel_cost,
        violation_mm_s,
    }
}

fn log_stiffness() -> impl Strategy<Value = f64> {
    (-3.0..3.0_f64).prop_map(|e| 10f64.powf(e))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// From rest, on any object and target (the loops below cover a moving start): the device's plan costs
    /// what clarabel's does (to 1e-4 relative, f32 against f64), meets the bounds to
    /// 5e-3 mm/s (its tolerance, 1e-5 v_max, and f32 rounding of the active bounds as more join),
    /// and its command is clarabel's to
    /// 0.05 mm/s or its plan is the better one.
    #[test]
    fn the_active_set_plan_is_clarabels(
        horizon in 1..=ACTIVE_SET_MAX_HORIZON_STEPS,
        force in -5.0..30.0_f64,
        k in log_stiffness(),
        start in 0.0..25.0_f64,
        slope in -0.5..0.5_f64,
    ) {
        let s = settings(horizon);
        let mut active = ActiveSetMpc::new(s).unwrap();
        let mut clarabel = Mpc::new(s).unwrap();
        let preview: Vec<f64> = (1..=horizon).map(|i| start + slope * i as f64).collect();
        let target = Target { force_n: start, preview_n: &preview };
        let c = compare(&mut active, &mut clarabel, force, &target, k);
        prop_assert_eq!((active.fallbacks(), clarabel.fallbacks()), (0, 0));
        prop_assert!(c.violation_mm_s <= 5e-3, "{:?}", c);
        // f32 forces near F_max round to a few µN each: 1e-7 of cost over a horizon.
        prop_assert!(
            c.active_set_cost <= c.clarabel_cost * (1.0 + 1e-4) + 1e-7,
            "{:?}", c
        );
        // Where the cost is flat in v_0 (a soft object, k̂ T ≪ 1), clarabel stops within
        // its tolerance but short of the optimum, and its command may differ by more; the
        // active-set plan then costs less.
        prop_assert!(
            (c.active_set_mm_s - c.clarabel_mm_s).abs() <= 0.05
                || c.active_set_cost <= c.clarabel_cost,
            "{:?}", c
        );
    }

    /// Any inputs a sensor, an estimator or a plan can produce: no panic, and the command
    /// within ±v_max and dv_max of the previous one.
    #[test]
    fn hostile_inputs_give_bounded_commands(
        inputs in proptest::collection::vec(
            (
                prop_oneof![-1e30..1e30_f64, Just(f64::NAN), Just(f64::INFINITY), -50.0..50.0_f64],
                prop_oneof![Just(f64::NAN), Just(0.0), Just(-1.0), Just(f64::INFINITY), 1e-9..1e9_f64],
                prop_oneof![Just(f64::NAN), -1e6..1e6_f64, 0.0..20.0_f64],
            ),
            1..40,
        ),
    ) {
        let s = settings(20);
        let mut mpc = ActiveSetMpc::new(s).unwrap();
        let mut previous = 0.0;
        for (force, k, target) in inputs {
            let preview = [target; 20];
            let v = mpc.update(&Sample::new(0.0, force, 0.0), &Target { force_n: target, preview_n: &preview }, k);
            prop_assert!(v.abs() <= s.max_velocity_mm_s);
            prop_assert!((v - previous).abs() <= s.max_velocity_change_mm_s + 1e-12);
            previous = v;
        }
    }
}

/// An ideal spring closed by each controller with k̂ = k: the two loops' commands agree
/// period by period over a grasp that meets every bound (contact from afar at the velocity
/// limit, a step at the velocity-change limit, a target above the force limit).
#[test]
fn closed_loops_agree_period_by_period() {
    let s = settings(20);
    for k in [0.05, 0.8, 6.0, 120.0] {
        let mut active = ActiveSetMpc::new(s).unwrap();
        let mut clarabel = Mpc::new(s).unwrap();
        let (mut x_a, mut x_c) = (-2.0_f64, -2.0_f64);
        let force = |x: f64| k * x.max(0.0);
        let reference = |t: f64| match t {
            t if t < 0.5 => 4.0,
            t if t < 1.0 => 8.0,
            _ => 25.0,
        };
        let mut worst = 0.0_f64;
        for step in 0..150 {
            let t = step as f64 * s.period_s;
            let preview: Vec<f64> = (1..=20)
                .map(|i| reference(t + i as f64 * s.period_s))
                .collect();
            let target = Target {
                force_n: reference(t),
                preview_n: &preview,
            };
            let v_a = active.update(&Sample::new(t, force(x_a), x_a), &target, k);
            let v_c = clarabel.update(&Sample::new(t, force(x_c), x_c), &target, k);
            worst = worst.max((v_a - v_c).abs());
            x_a += v_a * s.period_s;
            x_c += v_c * s.period_s;
        }
        // A stiff object reaches every target within the bounds.
        assert!(
            k > 100.0 || active.qp_solves() > 0,
            "{k}: no period met a bound"
        );
        assert_eq!((active.fallbacks(), clarabel.fallbacks()), (0, 0));
        assert!(
            worst <= 0.05,
            "k = {k}: commands differ by up to {worst} mm/s"
        );
        println!(
            "k = {k}: worst |Δv| {worst:.2e} mm/s, {} constrained periods",
            active.qp_solves()
        );
    }
}

#[test]
fn a_horizon_over_the_capacity_is_refused_by_name() {
    let error = ActiveSetMpc::new(settings(ACTIVE_SET_MAX_HORIZON_STEPS + 1)).unwrap_err();
    assert!(error.to_string().contains("horizon_steps"), "{error}");
    assert!(ActiveSetMpc::new(settings(0)).is_err());
}
