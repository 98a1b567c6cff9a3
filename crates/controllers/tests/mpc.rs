//! The model-predictive controller on an ideal linear object (F = k x, x += v T) with an exact
//! stiffness estimate, and under hostile inputs.
#![cfg(feature = "mpc")]

use adaptigrip_controllers::{Mpc, MpcSettings};
use adaptigrip_core::{Controller, Sample, Target};
use proptest::prelude::*;

const T_S: f64 = 0.01;

/// An ideal spring pressed by an ideal finger: F = k x, x += v T.
struct Spring {
    stiffness_n_per_mm: f64,
    position_mm: f64,
}

impl Spring {
    fn at_force(stiffness_n_per_mm: f64, force_n: f64) -> Self {
        Self {
            stiffness_n_per_mm,
            position_mm: force_n / stiffness_n_per_mm,
        }
    }

    fn force_n(&self) -> f64 {
        self.stiffness_n_per_mm * self.position_mm
    }
}

/// What one closed-loop run recorded, per step.
struct Run {
    forces_n: Vec<f64>,
    targets_n: Vec<f64>,
    commands_mm_s: Vec<f64>,
    max_predicted_force_n: f64,
}

/// Runs `steps` periods tracking `reference(t)` with the reference's own preview and k̂ = k.
fn run(mpc: &mut Mpc, spring: &mut Spring, steps: usize, reference: impl Fn(f64) -> f64) -> Run {
    let horizon = mpc.preview_steps();
    let mut out = Run {
        forces_n: Vec::new(),
        targets_n: Vec::new(),
        commands_mm_s: Vec::new(),
        max_predicted_force_n: f64::NEG_INFINITY,
    };
    let mut preview = vec![0.0; horizon];
    for step in 0..steps {
        let t = step as f64 * T_S;
        for (i, p) in preview.iter_mut().enumerate() {
            *p = reference(t + (i + 1) as f64 * T_S);
        }
        let target = Target {
            force_n: reference(t),
            preview_n: &preview,
        };
        let force = spring.force_n();
        let sample = Sample::new(t, force, spring.position_mm);
        let v = mpc.update(&sample, &target, spring.stiffness_n_per_mm);
        for f in mpc.predicted_forces_n() {
            out.max_predicted_force_n = out.max_predicted_force_n.max(*f);
        }
        out.forces_n.push(force);
        out.targets_n.push(target.force_n);
        out.commands_mm_s.push(v);
        spring.position_mm += v * T_S;
    }
    out
}

fn assert_velocity_limits(commands: &[f64], s: &MpcSettings) {
    let mut previous = 0.0;
    for (i, &v) in commands.iter().enumerate() {
        assert!(v.is_finite(), "step {i}: command {v}");
        assert!(
            v.abs() <= s.max_velocity_mm_s,
            "step {i}: |v| = {} > v_max",
            v.abs()
        );
        assert!(
            (v - previous).abs() <= s.max_velocity_change_mm_s + 1e-12,
            "step {i}: |dv| = {} > dv_max",
            (v - previous).abs()
        );
        previous = v;
    }
}

/// The default settings without the solver's wall-clock limit: the machine running the tests
/// may be loaded, and a solve cut short by time falls back (tested on its own below).
fn settings() -> MpcSettings {
    MpcSettings {
        solver_time_limit_s: f64::INFINITY,
        ..Default::default()
    }
}

fn mpc() -> Mpc {
    Mpc::new(settings()).unwrap()
}

#[test]
fn step_converges_within_a_millinewton() {
    for k in [0.1, 1.0, 8.0] {
        let mut c = mpc();
        let mut spring = Spring::at_force(k, 1.0);
        let r = run(&mut c, &mut spring, 300, |_| 6.0);
        let settled = &r.forces_n[250..];
        let worst = settled.iter().map(|f| (f - 6.0).abs()).fold(0.0, f64::max);
        assert!(worst < 1e-3, "k = {k}: |F - F_d| = {worst} after 2.5 s");
        assert!(
            (spring.force_n() - 6.0).abs() < 1e-3,
            "k = {k}: final force {}",
            spring.force_n()
        );
        assert_velocity_limits(&r.commands_mm_s, c.settings());
        assert_eq!(c.fallbacks(), 0, "k = {k}");
        let overshoot = r.forces_n.iter().fold(0.0_f64, |m, f| m.max(f - 6.0));
        assert!(overshoot < 0.05, "k = {k}: overshoot {overshoot} N");
    }
}

#[test]
fn step_down_converges() {
    for k in [0.1, 1.0, 8.0] {
        let mut c = mpc();
        let mut spring = Spring::at_force(k, 6.0);
        let r = run(&mut c, &mut spring, 300, |_| 1.0);
        assert!(
            (spring.force_n() - 1.0).abs() < 1e-3,
            "k = {k}: final force {}",
            spring.force_n()
        );
        assert_velocity_limits(&r.commands_mm_s, c.settings());
    }
}

/// The benchmark's trapezoid: 1 N -> 6 N in 2 s, hold 2 s, back in 2 s, hold 2 s.
fn trapezoid(t: f64) -> f64 {
    let t = t % 8.0;
    match t {
        t if t < 2.0 => 1.0 + 2.5 * t,
        t if t < 4.0 => 6.0,
        t if t < 6.0 => 6.0 - 2.5 * (t - 4.0),
        _ => 1.0,
    }
}

/// Worst |F - F_d| over the steps in `range`.
fn worst_error(r: &Run, range: core::ops::Range<usize>) -> f64 {
    r.forces_n[range.clone()]
        .iter()
        .zip(&r.targets_n[range])
        .map(|(f, fd)| (f - fd).abs())
        .fold(0.0, f64::max)
}

#[test]
fn ramp_is_tracked_closely_thanks_to_the_preview() {
    for k in [0.1, 1.0, 8.0] {
        let mut c = mpc();
        let mut spring = Spring::at_force(k, 1.0);
        let r = run(&mut c, &mut spring, 800, trapezoid);
        assert_velocity_limits(&r.commands_mm_s, c.settings());
        assert_eq!(c.fallbacks(), 0, "k = {k}");
        // On the ramps, away from the corners: the preview removes the lag.
        let rising = worst_error(&r, 30..180);
        let falling = worst_error(&r, 430..580);
        assert!(rising < 1e-3, "k = {k}: rising ramp error {rising} N");
        assert!(falling < 1e-3, "k = {k}: falling ramp error {falling} N");
        // Everywhere, corners included: below the 0.025 N the target moves in one period,
        // the lag of a controller that sees no preview.
        let overall = worst_error(&r, 1..800);
        assert!(overall < 0.025, "k = {k}: worst error {overall} N");

        // The same controller without preview lags behind the ramp.
        let mut blind = mpc();
        let mut spring = Spring::at_force(k, 1.0);
        let mut forces = Vec::new();
        let mut targets = Vec::new();
        for step in 0..200 {
            let t = step as f64 * T_S;
            let force = spring.force_n();
            let v = blind.update(&Sample::new(t, force, 0.0), &Target::now(trapezoid(t)), k);
            forces.push(force);
            targets.push(trapezoid(t));
            spring.position_mm += v * T_S;
        }
        let lag = forces[100] - targets[100];
        assert!(
            lag < -0.02,
            "k = {k}: without preview the force lags, by {lag} N"
        );
        assert!(
            rising < lag.abs() / 20.0,
            "k = {k}: preview {rising} vs blind {lag}"
        );
    }
}

#[test]
fn force_limit_holds_when_the_target_asks_for_more() {
    for k in [0.1, 1.0, 8.0] {
        let settings = MpcSettings {
            max_force_n: 5.0,
            ..settings()
        };
        let mut c = Mpc::new(settings).unwrap();
        let mut spring = Spring::at_force(k, 0.5);
        let r = run(
            &mut c,
            &mut spring,
            300,
            |t| if t < 1.5 { 1e3 } else { 50.0 },
        );
        let max_force = r.forces_n.iter().fold(f64::NEG_INFINITY, |m, f| m.max(*f));
        assert!(
            max_force <= 5.0 + 1e-6,
            "k = {k}: force reached {max_force} N"
        );
        assert!(
            r.max_predicted_force_n <= 5.0 + 1e-6,
            "k = {k}: predicted force reached {} N",
            r.max_predicted_force_n
        );
        assert!(
            (spring.force_n() - 5.0).abs() < 1e-2,
            "k = {k}: settles at the limit, got {}",
            spring.force_n()
        );
        assert_velocity_limits(&r.commands_mm_s, &settings);
        assert_eq!(c.fallbacks(), 0, "k = {k}");
    }
}

#[test]
fn above_the_force_limit_it_opens() {
    let mut c = Mpc::new(MpcSettings {
        max_force_n: 5.0,
        ..settings()
    })
    .unwrap();
    let mut spring = Spring::at_force(1.0, 9.0);
    let r = run(&mut c, &mut spring, 100, |_| 4.0);
    assert!(r.commands_mm_s[0] < 0.0);
    assert!((spring.force_n() - 4.0).abs() < 1e-3);
    assert_velocity_limits(&r.commands_mm_s, c.settings());
}

#[test]
fn velocity_limits_hold_on_a_soft_object() {
    let settings = MpcSettings {
        max_velocity_mm_s: 30.0,
        max_velocity_change_mm_s: 5.0,
        ..settings()
    };
    let mut c = Mpc::new(settings).unwrap();
    let mut spring = Spring::at_force(0.05, 0.0);
    let r = run(
        &mut c,
        &mut spring,
        400,
        |t| if t < 2.0 { 6.0 } else { 0.5 },
    );
    assert_velocity_limits(&r.commands_mm_s, &settings);
    assert!(r.commands_mm_s.iter().any(|v| *v > 29.99), "saturates");
    assert!(r.commands_mm_s.iter().any(|v| *v < -25.0), "opens fast too");
    assert_eq!(c.fallbacks(), 0);
}

#[test]
fn fallbacks_are_counted_and_safe() {
    let mut c = mpc();
    let s = *c.settings();
    let preview = [3.0; 20];
    let target = Target {
        force_n: 3.0,
        preview_n: &preview,
    };
    // Get moving: closing at some speed.
    let v0 = c.update(&Sample::new(0.0, 1.0, 0.0), &target, 1.0);
    assert!(v0 > 0.0);
    assert_eq!(c.fallbacks(), 0);

    // NaN force: decelerate toward 0 by at most dv_max.
    let v1 = c.update(&Sample::new(0.01, f64::NAN, 0.0), &target, 1.0);
    assert_eq!(c.fallbacks(), 1);
    assert_eq!(v1, (v0 - s.max_velocity_change_mm_s).max(0.0));
    assert!(c.predicted_forces_n().is_empty());

    // Non-positive and non-finite k̂.
    for k in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let v = c.update(&Sample::new(0.02, 1.0, 0.0), &target, k);
        assert_eq!(v, 0.0);
    }
    assert_eq!(c.fallbacks(), 5);

    // A non-finite target.
    let bad = [3.0, f64::NAN];
    let v = c.update(
        &Sample::new(0.03, 1.0, 0.0),
        &Target {
            force_n: 3.0,
            preview_n: &bad,
        },
        1.0,
    );
    assert_eq!(v, 0.0);
    assert_eq!(c.fallbacks(), 6);

    // Above F_max with an unusable estimate: open, ramping toward -v_max.
    let v = c.update(&Sample::new(0.04, 25.0, 0.0), &target, f64::NAN);
    assert_eq!(v, -s.max_velocity_change_mm_s);
    assert_eq!(c.fallbacks(), 7);

    // A good input again: the QP is back.
    let v = c.update(&Sample::new(0.05, 1.0, 0.0), &target, 1.0);
    assert!(v > -s.max_velocity_change_mm_s);
    assert_eq!(c.fallbacks(), 7);
    assert_eq!(c.predicted_forces_n().len(), 20);
}

#[test]
fn an_iteration_limit_too_small_to_converge_falls_back() {
    let mut c = Mpc::new(MpcSettings {
        max_solver_iterations: 1,
        ..settings()
    })
    .unwrap();
    let v = c.update(&Sample::new(0.0, 1.0, 0.0), &Target::now(3.0), 1.0);
    assert_eq!(v, 0.0);
    assert_eq!(c.fallbacks(), 1);
}

#[test]
fn a_time_limit_too_short_to_converge_falls_back() {
    let mut c = Mpc::new(MpcSettings {
        solver_time_limit_s: 1e-9,
        ..settings()
    })
    .unwrap();
    let v = c.update(&Sample::new(0.0, 30.0, 0.0), &Target::now(3.0), 1.0);
    // Above F_max = 20 N: the safe command starts opening.
    assert_eq!(v, -c.settings().max_velocity_change_mm_s);
    assert_eq!(c.fallbacks(), 1);
}

#[test]
fn settings_are_validated_and_named() {
    let d = MpcSettings::default();
    let cases: [(&str, MpcSettings); 13] = [
        ("period_s", MpcSettings { period_s: 0.0, ..d }),
        (
            "horizon_steps",
            MpcSettings {
                horizon_steps: 0,
                ..d
            },
        ),
        (
            "force_weight_per_n2",
            MpcSettings {
                force_weight_per_n2: 0.0,
                ..d
            },
        ),
        (
            "velocity_weight_s2_per_mm2",
            MpcSettings {
                velocity_weight_s2_per_mm2: -1.0,
                ..d
            },
        ),
        (
            "velocity_change_weight_s2_per_mm2",
            MpcSettings {
                velocity_change_weight_s2_per_mm2: f64::NAN,
                ..d
            },
        ),
        (
            "max_velocity_mm_s",
            MpcSettings {
                max_velocity_mm_s: f64::INFINITY,
                ..d
            },
        ),
        (
            "max_velocity_change_mm_s",
            MpcSettings {
                max_velocity_change_mm_s: 0.0,
                ..d
            },
        ),
        (
            "max_force_n",
            MpcSettings {
                max_force_n: -1.0,
                ..d
            },
        ),
        (
            "force_limit_penalty_per_n",
            MpcSettings {
                force_limit_penalty_per_n: 0.0,
                ..d
            },
        ),
        (
            "min_stiffness_n_per_mm",
            MpcSettings {
                min_stiffness_n_per_mm: 0.0,
                ..d
            },
        ),
        (
            "max_stiffness_n_per_mm",
            MpcSettings {
                max_stiffness_n_per_mm: 1e-4,
                ..d
            },
        ),
        (
            "max_solver_iterations",
            MpcSettings {
                max_solver_iterations: 0,
                ..d
            },
        ),
        (
            "solver_time_limit_s",
            MpcSettings {
                solver_time_limit_s: f64::NAN,
                ..d
            },
        ),
    ];
    for (name, settings) in cases {
        let message = Mpc::new(settings).unwrap_err().to_string();
        assert!(message.contains(name), "{name}: {message}");
    }
    assert!(Mpc::new(MpcSettings {
        solver_time_limit_s: f64::INFINITY,
        horizon_steps: 1,
        velocity_weight_s2_per_mm2: 0.0,
        velocity_change_weight_s2_per_mm2: 0.0,
        ..d
    })
    .is_ok());
}

#[test]
fn preview_reset_and_send() {
    fn send<T: Send>(_: &T) {}
    let mut c = Mpc::new(MpcSettings {
        horizon_steps: 7,
        ..Default::default()
    })
    .unwrap();
    send(&c);
    assert_eq!(c.preview_steps(), 7);
    let v = c.update(&Sample::new(0.0, 0.0, 0.0), &Target::now(2.0), 1.0);
    assert_eq!(c.previous_command_mm_s(), v);
    assert_eq!(c.planned_velocities_mm_s().len(), 7);
    c.reset();
    assert_eq!(c.previous_command_mm_s(), 0.0);
    assert!(c.planned_velocities_mm_s().is_empty());
    let boxed: Box<dyn Controller> = Box::new(c);
    assert_eq!(boxed.preview_steps(), 7);
}

/// Any f64, with the hostile ones much more likely than uniform sampling would make them.
fn hostile() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(0.0),
        Just(f64::MAX),
        Just(-f64::MAX),
        Just(f64::MIN_POSITIVE),
        -1e12..1e12_f64,
        -20.0..20.0_f64,
        any::<f64>(),
    ]
}

fn stiffness() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => (-9.0..9.0_f64).prop_map(|e| 10f64.powf(e)),
        1 => hostile(),
    ]
}

/// Two cases the property below found (1 in about 300 of its runs): plans that sit at the
/// velocity bounds, where a solve to clarabel's 1e-8 stalls (`MaxIterations`,
/// `InsufficientProgress`). The stalled solve is done again to 1e-6, and no run falls back.
#[test]
fn plans_at_the_velocity_bounds_do_not_fall_back() {
    for (log_k, start_n, goal_n) in [
        (-1.2820899163994386, 2.7498606064100737, 1.1233407858869169),
        (-2.4702206008502894, 0.1702558623797292, 3.4843684732238165),
    ] {
        let mut c = mpc();
        let mut spring = Spring::at_force(10f64.powf(log_k), start_n);
        let r = run(&mut c, &mut spring, 50, |_| goal_n);
        assert_velocity_limits(&r.commands_mm_s, c.settings());
        assert_eq!(c.fallbacks(), 0, "log_k {log_k}, {start_n} N to {goal_n} N");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn hostile_inputs_give_bounded_commands(
        steps in prop::collection::vec(
            (hostile(), stiffness(), hostile(), prop::collection::vec(hostile(), 0..25)),
            1..40,
        )
    ) {
        let mut c = mpc();
        let s = *c.settings();
        let mut previous = 0.0_f64;
        for (i, (force, k, target, preview)) in steps.iter().enumerate() {
            let target = Target { force_n: *target, preview_n: preview };
            let v = c.update(&Sample::new(i as f64 * T_S, *force, 0.0), &target, *k);
            prop_assert!(v.is_finite());
            prop_assert!(v.abs() <= s.max_velocity_mm_s);
            prop_assert!((v - previous).abs() <= s.max_velocity_change_mm_s + 1e-12);
            previous = v;
        }
    }

    #[test]
    fn any_positive_stiffness_converges_or_stays_bounded(
        log_k in -9.0..9.0_f64,
        start_n in 0.0..10.0_f64,
        goal_n in 0.0..10.0_f64,
    ) {
        let k = 10f64.powf(log_k);
        let mut c = mpc();
        let mut spring = Spring::at_force(k, start_n);
        let r = run(&mut c, &mut spring, 50, |_| goal_n);
        assert_velocity_limits(&r.commands_mm_s, c.settings());
        // Within the stiffness range the QP is used as is and must not fail.
        if (1e-3..=1e3).contains(&k) {
            prop_assert_eq!(c.fallbacks(), 0);
        }
    }
}
