//! The device's MPC (the active-set solver in `f32`, as the firmware's own `designed::build`
//! makes it from the design the host sends) against the bench's (clarabel), period by
//! period, on the closed-loop traces of the benchmark objects. The bench's MPC drives; the
//! device's is handed every period's same inputs (the force, the plan and k̂ as `mpc:lag`'s
//! predictor hands them on) and the command the bench sent the period before, so each
//! period compares two solutions of one QP.

use adaptigrip_controllers::{ActiveSetMpc, LagCompensated, Mpc, MpcSettings};
use adaptigrip_core::{Controller, Sample, Target};
use adaptigrip_deploy::device_design;
use adaptigrip_hw_stm32::designed::{build, DesignedController};
use adaptigrip_hw_stm32::protocol::Mode;
use adaptigrip_plants::library::builtin_objects;
use adaptigrip_plants::Conditions;
use adaptigrip_sim::{simulate, Combination, CombinationSpec, ReferenceSpec};
use std::sync::{Arc, Mutex};

/// What the comparison saw over the traces.
#[derive(Debug, Default, Clone)]
struct Agreement {
    periods: usize,
    /// Periods whose plans are bound-limited somewhere (clarabel solved the QP).
    constrained: usize,
    /// The largest command difference where clarabel's plan costs less than the device's.
    worst_mm_s: f64,
    worst_at: String,
    /// Periods the commands differ by more than 0.05 mm/s with the device's plan the
    /// cheaper (clarabel stopped short of the optimum, within its tolerance).
    device_better: usize,
}

/// The QP's cost of the plan `v` from the force `f0` and the previous command `v_prev`.
fn cost(s: &MpcSettings, v: &[f64], f0: f64, target: &Target<'_>, k: f64, v_prev: f64) -> f64 {
    let a = k.clamp(s.min_stiffness_n_per_mm, s.max_stiffness_n_per_mm) * s.period_s;
    let (mut f, mut previous, mut total, mut slack) = (f0, v_prev, 0.0, 0.0_f64);
    for (i, &vi) in v.iter().enumerate() {
        f += a * vi;
        // The force bound to the device solver's tolerance and f32's rounding near F_max.
        slack = slack.max(f - s.max_force_n - 5e-5);
        let wanted = target.force_at_step_n(i + 1).clamp(0.0, s.max_force_n);
        total += s.force_weight_per_n2 * (f - wanted).powi(2)
            + s.velocity_weight_s2_per_mm2 * vi * vi
            + s.velocity_change_weight_s2_per_mm2 * (vi - previous).powi(2);
        previous = vi;
    }
    total + s.force_weight_per_n2 * slack * slack + s.force_limit_penalty_per_n * slack
}

/// The two solvers side by side, inside the (one) predictor.
struct Pair {
    bench: Mpc,
    device: ActiveSetMpc,
    object: String,
    agreement: Arc<Mutex<Agreement>>,
}

impl Controller for Pair {
    fn update(&mut self, sample: &Sample, target: &Target<'_>, stiffness_n_per_mm: f64) -> f64 {
        let previous = self.bench.previous_command_mm_s();
        let solves = self.bench.qp_solves();
        let bench = self.bench.update(sample, target, stiffness_n_per_mm);
        self.device.set_previous_command_mm_s(previous);
        let device = self.device.update(sample, target, stiffness_n_per_mm);
        let s = *self.bench.settings();
        let plan: Vec<f64> = self
            .device
            .planned_velocities_mm_s()
            .iter()
            .map(|&v| f64::from(v))
            .collect();
        let k = stiffness_n_per_mm;
        let f0 = sample.force_n;
        let device_cost = cost(&s, &plan, f0, target, k, previous);
        let bench_cost = cost(
            &s,
            self.bench.planned_velocities_mm_s(),
            f0,
            target,
            k,
            previous,
        );
        let mut a = self.agreement.lock().unwrap();
        a.periods += 1;
        a.constrained += usize::from(self.bench.qp_solves() > solves);
        let difference = (bench - device).abs();
        // f32 against f64: the device's cost within 1e-4 relative (1e-9 absolute).
        let device_as_good = device_cost <= bench_cost * (1.0 + 1e-4) + 1e-9;
        if difference > 0.05 && device_cost < bench_cost {
            a.device_better += 1;
        } else if difference > a.worst_mm_s || !device_as_good {
            a.worst_mm_s = a.worst_mm_s.max(difference);
            if !device_as_good {
                a.worst_mm_s = f64::INFINITY;
            }
            a.worst_at = format!(
                "{} at {:.2} s: bench {bench} (cost {bench_cost}), device {device} (cost {device_cost}) mm/s, k̂ {k}, F {f0}",
                self.object, sample.time_s
            );
        }
        bench
    }
    fn reset(&mut self) {
        self.bench.reset();
        self.device.reset();
    }
    fn period_s(&self) -> Option<f64> {
        self.bench.period_s()
    }
    fn preview_steps(&self) -> usize {
        self.bench.preview_steps()
    }
}

/// `combo`'s two MPCs over the benchmark objects under `conditions`.
fn compare(combo: &str, conditions: &Conditions) -> Agreement {
    let spec: CombinationSpec = combo.parse().unwrap();
    let mpc = spec.mpc_design(conditions).unwrap().unwrap();
    // The device builds from the design on the wire what the bench builds from the name.
    let design = device_design(&spec, conditions, Mode::Onboard).unwrap();
    let (_, DesignedController::Mpc(device)) = build(&design, conditions.period_s, None).unwrap()
    else {
        panic!("{combo}: the device's controller is not an MPC")
    };
    let (d, b) = (device.inner().settings(), mpc.settings);
    for (what, device, bench) in [
        ("horizon", d.horizon_steps as f64, b.horizon_steps as f64),
        ("velocity limit", d.max_velocity_mm_s, b.max_velocity_mm_s),
        (
            "change limit",
            d.max_velocity_change_mm_s,
            b.max_velocity_change_mm_s,
        ),
        ("force limit", d.max_force_n, b.max_force_n),
        ("force weight", d.force_weight_per_n2, b.force_weight_per_n2),
        (
            "velocity weight",
            d.velocity_weight_s2_per_mm2,
            b.velocity_weight_s2_per_mm2,
        ),
        (
            "change weight",
            d.velocity_change_weight_s2_per_mm2,
            b.velocity_change_weight_s2_per_mm2,
        ),
    ] {
        assert!(
            (device - bench).abs() <= 1e-6 * bench.abs(),
            "{combo}: {what} {device} vs {bench}"
        );
    }
    let total = Arc::new(Mutex::new(Agreement::default()));
    for object in builtin_objects() {
        let (shared, name, device) = (total.clone(), object.name.clone(), device.inner().clone());
        let spec = spec.clone();
        let compensation = mpc.compensation;
        let settings = mpc.settings;
        let combination = Combination::new(combo, move |c: &Conditions| {
            let (estimator, _) = Combination::from(spec.clone()).build(c)?;
            let pair = Pair {
                bench: Mpc::new(settings)?,
                device: device.clone(),
                object: name.clone(),
                agreement: shared.clone(),
            };
            let lag = compensation.unwrap_or(adaptigrip_controllers::CompensatedLag {
                period_s: c.period_s,
                force_delay_s: 0.0,
                force_bandwidth_hz: 0.0,
                lead_s: 0.0,
            });
            Ok((estimator, LagCompensated::new(pair, lag)?))
        });
        simulate(&object, &combination, conditions, &ReferenceSpec::default()).unwrap();
    }
    let t = total.lock().unwrap().clone();
    t
}

#[test]
fn the_devices_mpc_moves_as_the_benchs_on_every_object() {
    let mut constrained = 0;
    for (combo, conditions) in [
        (
            "lsm+mpc",
            Conditions {
                duration_s: 8.0,
                ..Conditions::default()
            },
        ),
        // A k̂ wrong by up to 10x: contact and oscillations at the velocity-change bound.
        (
            "fixed:1+mpc",
            Conditions {
                duration_s: 8.0,
                ..Conditions::default()
            },
        ),
        (
            "lsm@lag+mpc:lag",
            Conditions {
                duration_s: 8.0,
                ..Conditions::rig()
            },
        ),
    ] {
        let a = compare(combo, &conditions);
        println!(
            "{combo}: {} periods ({} bound-limited), worst |Δv| {:.3e} mm/s ({}); {} periods apart with the device's plan the better",
            a.periods, a.constrained, a.worst_mm_s, a.worst_at, a.device_better
        );
        assert!(a.periods >= 14 * 800, "{combo}: {a:?}");
        assert!(a.worst_mm_s <= 0.05, "{combo}: {a:?}");
        constrained += a.constrained;
    }
    assert!(constrained > 1000, "only {constrained} periods met a bound");
}
