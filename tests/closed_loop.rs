//! (b), (c) and the paper's ablation: the closed loop on simulated objects.

use adaptigrip::controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip::core::{
    ClosedLoop, LoopError, LoopSettings, Plant, PlantError, Sample, Step, StiffnessEstimator,
};
use adaptigrip::estimators::{Lsm, LsmSettings, Oracle};
use adaptigrip::plants::scenario::{Conditions, ModelSpec, ObjectSpec, ReferenceSpec};
use adaptigrip::plants::LinearObject;
use adaptigrip::sim::simulate;
use adaptigrip::sim::{Combination, CombinationSpec};
use adaptigrip::stability::PiGains;
use adaptigrip_testing::{
    check_convergence, disturbance, eta_sequence, generalized_object, interval_with_margin,
    stiffness_n_per_mm, ConvergenceCheck, ScheduledOracle,
};
use proptest::prelude::*;

fn pi() -> StiffnessScaledPi {
    StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap()
}

/// Long enough for the slowest contraction inside [0.64, 2.36] (||A|| <= 0.9986 per step)
/// to bring a 2.5 N error below 1e-6 N even if η sat at the edge the whole time.
const LONG: ConvergenceCheck = ConvergenceCheck {
    target_n: 3.0,
    duration_s: 120.0,
    tail_s: 1.0,
    simulation: adaptigrip::plants::SimulationSettings {
        period_s: 0.01,
        actuator: adaptigrip::plants::ActuatorSettings {
            lag_s: 0.0,
            inner_rate_hz: 1000.0,
            max_velocity_mm_s: f64::INFINITY,
            gain_error: 0.0,
            velocity_noise_mm_s: 0.0,
            backlash_mm: 0.0,
            velocity_loop: adaptigrip::plants::VelocityLoopModel::FirstOrder,
        },
        sensor: adaptigrip::plants::SensorSettings {
            force_noise_n: 0.0,
            position_quantum_mm: 0.0,
            force_delay_s: 0.0,
            force_bandwidth_hz: 0.0,
            force_bias_drift_n_per_sqrt_s: 0.0,
        },
        fingertip_n_per_mm: None,
        zero_force_drift: None,
        initial_gap_mm: 0.0,
        period_jitter_s: 0.0,
        seed: 0,
    },
};

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// (b) Linear objects of any stiffness, ideal actuator and sensor, an oracle whose ratio
    /// η(t) varies anywhere inside the interval: the step error goes below 1e-6 N.
    #[test]
    fn linear_objects_converge_for_any_eta_inside_interval(
        k in stiffness_n_per_mm(),
        etas in eta_sequence(13_000, 0.64, 2.36),
    ) {
        let report = check_convergence(
            LinearObject::new(k).unwrap(),
            ScheduledOracle::new(etas),
            pi(),
            &LONG,
        ).unwrap();
        prop_assert!(report.converged(1e-6), "k = {k}: final error {} N", report.final_error_n);
    }

    /// (b) Generalized objects (no drift, no noise, ideal actuator). The oracle gives η times
    /// the *tangent* stiffness k(F(t)), but the plant answers a step with its *secant*
    /// stiffness over [F(t), F(t+T)], so the ratio that enters A is
    /// η_eff = η k_tangent / k_secant, not η. With ln k piecewise linear in F of largest
    /// slope β (1/N), k_secant / k_tangent lies in [e^(-β|ΔF|), e^(β|ΔF|)]. While ||A|| < 1 the
    /// state a = [s, e] never grows, and a step changes the force by
    /// |ΔF| = |P e + I s| <= sqrt(1.25) / 0.634 ||a|| <= 1.77 sqrt 2 e0 < 2.5 e0. So if η(t)
    /// stays inside the interval shrunk by a factor ρ on both ends and the step e0 satisfies
    /// e^(2.5 β e0) <= ρ, η_eff stays inside the full interval at every step and the error
    /// contracts (by induction). The test uses ρ = 1.1 (η in [0.70, 2.15]) and the largest such
    /// step, capped at 2 N. Without the step bound the property is false: a 2.5 N step with
    /// η = 1 falls into a limit cycle (overshoot into a much stiffer region, loss of contact)
    /// on about 1 % of the generated objects, whose stiffness changes by up to 160x in 2.5 N.
    #[test]
    fn generalized_objects_converge_with_the_secant_margin(
        object in generalized_object(false),
        etas in eta_sequence(13_000, interval_with_margin(0.1, 0, PiGains::PAPER).0, interval_with_margin(0.1, 0, PiGains::PAPER).1),
    ) {
        let forces = object.characteristic_forces_n();
        let beta = forces
            .windows(2)
            .map(|w| (object.base_stiffness_at(w[1]).ln() - object.base_stiffness_at(w[0]).ln()).abs() / (w[1] - w[0]))
            .fold(0.0, f64::max);
        let step_n = (1.1f64.ln() / (2.5 * beta)).min(2.0);
        let report = converge_from_contact(Box::new(object), ScheduledOracle::new(etas), step_n);
        prop_assert!(report.abs() < 1e-6, "step {step_n} N, beta {beta}: final error {report} N");
    }

    /// (b) With noise and drift the error does not vanish but stays within a bound that
    /// scales with the disturbance: the tail RMSE is at most a few times the noise plus the
    /// force the drift moves per period.
    #[test]
    fn disturbed_error_is_bounded_by_the_disturbance(
        k in stiffness_n_per_mm(),
        d in disturbance(),
        eta in 0.8..1.25f64,
    ) {
        let check = ConvergenceCheck { duration_s: 40.0, tail_s: 10.0, ..LONG }.disturbed(&d);
        let report = check_convergence(LinearObject::new(k).unwrap(), Oracle::new(eta).unwrap(), pi(), &check).unwrap();
        let drift_per_period_n = k * d.drift_amplitude_mm * 2.0 * std::f64::consts::PI / d.drift_period_s * 0.01;
        let bound = 3.0 * d.force_noise_n + 20.0 * drift_per_period_n + 1e-6;
        prop_assert!(report.tail_rmse_n <= bound, "tail RMSE {} N > bound {} N", report.tail_rmse_n, bound);
    }

    /// (c) The tests can fail: a constant η = 0.6 (outside the interval and below the
    /// constant-η bound 0.625) does not converge on any linear object. The error grows by
    /// about 10 % per period until the 100 mm/s velocity limit or loss of contact bounds it in
    /// a limit cycle, so the same checker that passes above fails by orders of magnitude.
    #[test]
    fn constant_eta_0_6_does_not_converge(k in stiffness_n_per_mm()) {
        // Growth is about 10 % per period until contact is lost and regained, so the error
        // passes near zero now and then: look at the last 10 s, not the last instant.
        let check = ConvergenceCheck { duration_s: 30.0, tail_s: 10.0, ..LONG };
        let report = check_convergence(LinearObject::new(k).unwrap(), Oracle::new(0.6).unwrap(), pi(), &check).unwrap();
        prop_assert!(!report.converged(1e-3), "k = {k}: tail error only {} N", report.max_tail_error_n);
    }
}

/// A step of `step_n` above the force at which contact was detected.
struct AboveContact {
    step_n: f64,
    contact_n: std::cell::Cell<Option<f64>>,
}

impl adaptigrip::core::Reference for AboveContact {
    fn target_force_n(&self, _time_s: f64, sample: &Sample) -> f64 {
        let contact = self.contact_n.get().unwrap_or(sample.force_n);
        self.contact_n.set(Some(contact));
        contact + self.step_n
    }
}

/// Approaches until contact, steps the target by `step_n` and returns the final true error.
fn converge_from_contact(
    object: Box<dyn adaptigrip::plants::ObjectModel>,
    estimator: impl StiffnessEstimator,
    step_n: f64,
) -> f64 {
    let plant = adaptigrip::plants::SimulatedPlant::new(object, LONG.simulation).unwrap();
    let reference = AboveContact {
        step_n,
        contact_n: Default::default(),
    };
    let settings = LoopSettings {
        duration_s: LONG.duration_s,
        approach: Some(Default::default()),
    };
    let mut closed_loop = ClosedLoop::new(plant, estimator, pi(), &reference, settings);
    closed_loop.run_with(|_| ()).unwrap();
    reference.contact_n.get().unwrap() + step_n - closed_loop.plant().true_force_n()
}

fn linear(name: &str, k: f64) -> ObjectSpec {
    ObjectSpec::new(
        name,
        ModelSpec::Linear {
            stiffness_n_per_mm: k,
        },
    )
}

fn run(object: &ObjectSpec, combo: &str) -> adaptigrip::sim::SimulationResult {
    simulate(
        object,
        &combo.parse::<Combination>().unwrap(),
        &Conditions::default(),
        &ReferenceSpec::default(),
    )
    .unwrap()
}

#[test]
fn oracle_tracks_a_linear_object_under_default_conditions() {
    let r = run(&linear("half", 0.5), "oracle:1+pi");
    assert!(r.metrics.asymptotic_error_n < 0.1, "{:?}", r.metrics);
    assert!(r.metrics.settled);
}

#[test]
fn too_small_a_fixed_stiffness_oscillates_on_a_stiff_object() {
    let good = run(&linear("stiff", 8.0), "oracle:1+pi");
    let bad = run(&linear("stiff", 8.0), "fixed:0.8+pi");
    // k = 8 N/mm in series with the 8 N/mm fingertip: k = 4, eta = 0.2, far below 0.634.
    assert!(
        bad.metrics.asymptotic_error_n > 10.0 * good.metrics.asymptotic_error_n,
        "{:?}",
        bad.metrics
    );
    let saturated = bad
        .trace
        .records
        .iter()
        .filter(|r| r.velocity_command_mm_s.abs() >= 99.999)
        .count();
    let sign_changes = bad
        .trace
        .records
        .windows(2)
        .filter(|w| w[0].velocity_command_mm_s.signum() != w[1].velocity_command_mm_s.signum())
        .count();
    assert!(
        saturated > 100 || sign_changes > bad.trace.records.len() / 3,
        "saturated {saturated}, sign changes {sign_changes}"
    );
}

#[test]
fn too_large_a_fixed_stiffness_lags_on_a_soft_object() {
    let good = run(&linear("soft", 0.3), "oracle:1+pi");
    let lagging = run(&linear("soft", 0.3), "fixed:5+pi");
    // eta ~ 17: gains 17 times too small. The error after each corner of the trapezoid dies
    // out slowly, so the sliding RMSE takes much longer to settle.
    assert!(
        lagging.metrics.probing_time_s > 3.0 * good.metrics.probing_time_s,
        "{:?} vs {:?}",
        lagging.metrics,
        good.metrics
    );
}

#[test]
fn lsm_gives_finite_metrics_on_generalized_objects() {
    for seed in 1..=5 {
        let object = ObjectSpec::new(&format!("g{seed}"), ModelSpec::Generalized { seed });
        let m = run(&object, "lsm+pi").metrics;
        assert!(
            m.asymptotic_error_n.is_finite()
                && m.probing_time_s.is_finite()
                && m.max_force_n.is_finite(),
            "{m:?}"
        );
        assert!(m.max_force_n < 20.0, "{m:?}");
    }
}

#[test]
fn same_seed_same_result() {
    let a = run(&linear("a", 0.7), "lsm+pi");
    let b = run(&linear("a", 0.7), "lsm+pi");
    assert_eq!(a.trace, b.trace);
}

/// A plant whose force sensor returns NaN after a few periods, and that records stops.
struct FailingSensor {
    steps: usize,
    stopped: bool,
}

impl Plant for FailingSensor {
    fn period_s(&self) -> f64 {
        0.01
    }
    fn read(&mut self) -> Result<Sample, PlantError> {
        let force = if self.steps > 5 { f64::NAN } else { 1.0 };
        Ok(Sample::new(self.steps as f64 * 0.01, force, 0.0))
    }
    fn actuate(&mut self, _v: f64) -> Result<(), PlantError> {
        self.steps += 1;
        Ok(())
    }
    fn stop(&mut self) -> Result<(), PlantError> {
        self.stopped = true;
        Ok(())
    }
}

#[test]
fn a_nan_reading_stops_the_plant_and_names_the_quantity() {
    let mut plant = FailingSensor {
        steps: 0,
        stopped: false,
    };
    let settings = LoopSettings {
        duration_s: 1.0,
        approach: None,
    };
    let step = Step {
        before_n: 1.0,
        after_n: 1.0,
        at_s: 0.0,
    };
    let estimator: Box<dyn StiffnessEstimator> =
        Box::new(Lsm::new(LsmSettings::default()).unwrap());
    let err = ClosedLoop::new(&mut plant, estimator, pi(), step, settings)
        .run()
        .unwrap_err();
    assert!(
        matches!(
            err,
            LoopError::InvalidSample {
                quantity: "force_n",
                ..
            }
        ),
        "{err}"
    );
    assert!(plant.stopped);
}

#[test]
fn no_contact_is_an_error_not_a_hang() {
    let mut plant = FailingSensor {
        steps: 0,
        stopped: false,
    };
    // Force 1 N is read until step 5, then NaN: with a 2 N contact threshold the approach
    // meets the NaN first and reports it.
    let settings = LoopSettings {
        duration_s: 1.0,
        approach: Some(adaptigrip::core::ApproachSettings {
            contact_force_n: 2.0,
            ..Default::default()
        }),
    };
    let step = Step {
        before_n: 1.0,
        after_n: 1.0,
        at_s: 0.0,
    };
    let err = ClosedLoop::new(&mut plant, Oracle::new(1.0).unwrap(), pi(), step, settings)
        .run()
        .unwrap_err();
    assert!(matches!(err, LoopError::InvalidSample { .. }), "{err}");
    assert!(plant.stopped);
}

#[test]
fn approach_times_out_without_contact() {
    // A linear object that is never touched: the finger opens (negative velocity) instead.
    struct Away(f64);
    impl Plant for Away {
        fn period_s(&self) -> f64 {
            0.01
        }
        fn read(&mut self) -> Result<Sample, PlantError> {
            Ok(Sample::new(self.0, 0.0, -self.0))
        }
        fn actuate(&mut self, _v: f64) -> Result<(), PlantError> {
            self.0 += 0.01;
            Ok(())
        }
    }
    let settings = LoopSettings {
        duration_s: 1.0,
        approach: Some(adaptigrip::core::ApproachSettings {
            timeout_s: 0.5,
            ..Default::default()
        }),
    };
    let step = Step {
        before_n: 1.0,
        after_n: 1.0,
        at_s: 0.0,
    };
    let err = ClosedLoop::new(Away(0.0), Oracle::new(1.0).unwrap(), pi(), step, settings)
        .run()
        .unwrap_err();
    assert!(matches!(err, LoopError::ContactNotReached { .. }), "{err}");
}

#[test]
fn mifren_adapts_on_every_linear_object_with_one_setting() {
    for k in [0.1, 1.0, 8.0] {
        let r = run(&linear("l", k), "none+mifren");
        assert!(
            r.metrics.asymptotic_error_n < 0.3,
            "k = {k}: {:?}",
            r.metrics
        );
        assert!(r.metrics.max_force_n < 12.0, "k = {k}: {:?}", r.metrics);
    }
    assert!("none+pi".parse::<CombinationSpec>().is_err());
}

#[test]
fn a_pi_built_for_another_period_is_refused_naming_both_periods() {
    // The PI's gains are 1/T and 1/(2T): built for 1 ms, on a 10 ms plant they would be ten
    // times too high.
    let plant = adaptigrip::plants::SimulatedPlant::new(
        Box::new(LinearObject::new(0.5).unwrap()),
        adaptigrip::plants::SimulationSettings::default(),
    )
    .unwrap();
    let fast_pi = StiffnessScaledPi::new(PiSettings::for_period(0.001)).unwrap();
    let lsm = Lsm::new(LsmSettings::default()).unwrap();
    let step = Step {
        before_n: 1.0,
        after_n: 2.0,
        at_s: 1.0,
    };
    let mut closed_loop = ClosedLoop::new(plant, lsm, fast_pi, step, LoopSettings::default());
    let error = closed_loop.run().unwrap_err();
    assert_eq!(
        error,
        LoopError::PeriodMismatch {
            part: "controller",
            part_period_s: 0.001,
            plant_period_s: 0.01,
        }
    );
    let text = error.to_string();
    assert!(
        text.contains("0.001 s") && text.contains("0.01 s"),
        "{text}"
    );
    let finger = closed_loop.plant_mut().read().unwrap();
    assert_eq!(finger.position_mm, 0.0, "the finger moved");

    // The same through the simulation runner: a factory that ignores the run's period.
    let careless = Combination::new("careless+pi", |_conditions| {
        Ok((
            Lsm::new(LsmSettings::default())?,
            StiffnessScaledPi::new(PiSettings::for_period(0.001))?,
        ))
    });
    let foam = ObjectSpec::new(
        "foam",
        ModelSpec::Linear {
            stiffness_n_per_mm: 0.4,
        },
    );
    let error = simulate(
        &foam,
        &careless,
        &Conditions::default(),
        &ReferenceSpec::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(
        error.starts_with("careless+pi on \"foam\": the controller was built for a period of 0.001 s, but the plant runs at 0.01 s"),
        "{error}"
    );
}

/// Every runner is bounded: a run of more than 1e7 periods is refused before the plant
/// moves, naming the setting (1e9 s at 100 Hz would otherwise run for days, its trace
/// growing all the while).
#[test]
fn a_run_of_more_than_1e7_periods_is_refused_before_anything_moves() {
    for (settings, field) in [
        (
            LoopSettings {
                duration_s: 1e9,
                approach: None,
            },
            "duration_s",
        ),
        (
            LoopSettings {
                duration_s: 1.0,
                approach: Some(adaptigrip::core::ApproachSettings {
                    timeout_s: 1e9,
                    ..Default::default()
                }),
            },
            "approach.timeout_s",
        ),
    ] {
        let plant = adaptigrip::plants::SimulatedPlant::new(
            Box::new(LinearObject::new(1.0).unwrap()),
            Default::default(),
        )
        .unwrap();
        let step = Step {
            before_n: 1.0,
            after_n: 1.0,
            at_s: 0.0,
        };
        let mut closed_loop = ClosedLoop::new(
            plant,
            Lsm::new(LsmSettings::default()).unwrap(),
            pi(),
            step,
            settings,
        );
        let err = closed_loop.run().unwrap_err();
        assert!(
            matches!(err, LoopError::InvalidSettings(m) if m.contains(field) && m.contains("1e7")),
            "{err}"
        );
        assert_eq!(closed_loop.plant().finger_position_mm(), 0.0);
    }
}

/// A trace holds every sample the estimator saw, the approach's included, on the sample's own
/// clock: fed the recorded samples in order, a fresh estimator of the same kind gives the
/// recorded k̂ again, bit for bit, for any object and seed. Without the approach (the
/// tracking records alone) it does not: the estimator's state at contact is missing.
#[test]
fn a_trace_replays_to_the_recorded_estimate_bit_for_bit() {
    let config = ProptestConfig {
        cases: 24,
        ..ProptestConfig::default()
    };
    proptest!(config, |(k in 0.05f64..8.0, seed in 0u64..1000, kind in 0usize..3)| {
        let combo = ["lsm+pi", "kalman+pi", "fixed:1+pi"][kind];
        let conditions = Conditions { duration_s: 4.0, seed, ..Conditions::default() };
        let result = simulate(
            &linear("replayed", k),
            &combo.parse::<Combination>().unwrap(),
            &conditions,
            &ReferenceSpec::default(),
        )
        .unwrap();
        let trace = &result.trace;
        prop_assert!(!trace.approach.is_empty(), "{combo}: no approach recorded");
        let spec: CombinationSpec = combo.parse().unwrap();
        let replay = |records: &mut dyn Iterator<Item = &adaptigrip::core::StepRecord>| {
            let mut estimator = spec.build_estimator(&conditions).unwrap();
            records
                .map(|r| {
                    let sample = Sample {
                        tangential_force_n: r.tangential_force_n,
                        true_stiffness_n_per_mm: r.true_stiffness_n_per_mm,
                        ..Sample::new(r.sample_time_s, r.force_n, r.position_mm)
                    };
                    (estimator.update(&sample).to_bits(), r.stiffness_estimate_n_per_mm.to_bits())
                })
                .collect::<Vec<_>>()
        };
        let all = replay(&mut trace.approach.iter().chain(&trace.records));
        prop_assert_eq!(all.len(), trace.approach.len() + trace.records.len());
        for (i, (replayed, recorded)) in all.iter().enumerate() {
            prop_assert_eq!(replayed, recorded, "{} row {}", combo, i);
        }
        // The approach's records count time from its start, up to the contact.
        let last = trace.approach.last().unwrap();
        prop_assert!(last.time_s < trace.summary.approach_s + 1e-9);
        prop_assert_eq!(trace.records[0].sample_time_s, trace.summary.contact_time_s);
        if kind < 2 {
            // The estimator carries state across the approach: without it the replay differs.
            let tracking_only = replay(&mut trace.records.iter());
            prop_assert!(tracking_only.iter().any(|(a, b)| a != b), "{combo}: no state from the approach");
        }
    });
}

/// An estimator that uses the sample's clock (a user's may: a time-weighted fit, a rate
/// limit) replays bit for bit only on the recorded `sample_time_s`, not on the loop's time
/// since contact.
#[test]
fn a_clock_reading_estimator_replays_on_the_samples_own_clock() {
    use adaptigrip::core::{ApproachSettings, StepRecord, Trapezoid};
    use adaptigrip::plants::{SimulatedPlant, SimulationSettings};
    /// k̂ drifts with the sample time (in a way that amplifies its last bits).
    #[derive(Default)]
    struct Clocked(f64);
    impl StiffnessEstimator for Clocked {
        fn update(&mut self, s: &Sample) -> f64 {
            self.0 = 0.5 + 0.1 * (1e3 * s.time_s).sin().abs() + 1e-3 * self.0;
            self.0
        }
        fn reset(&mut self) {
            self.0 = 0.0;
        }
    }
    let plant = SimulatedPlant::new(
        Box::new(LinearObject::new(0.5).unwrap()),
        SimulationSettings::default(),
    )
    .unwrap();
    let settings = LoopSettings {
        duration_s: 3.0,
        approach: Some(ApproachSettings::default()),
    };
    let trace = ClosedLoop::new(
        plant,
        Clocked::default(),
        pi(),
        Trapezoid::default(),
        settings,
    )
    .run()
    .unwrap();
    let replay = |time: fn(&StepRecord) -> f64| {
        let mut e = Clocked::default();
        trace.approach.iter().chain(&trace.records).all(|r| {
            let k = e.update(&Sample::new(time(r), r.force_n, r.position_mm));
            k.to_bits() == r.stiffness_estimate_n_per_mm.to_bits()
        })
    };
    assert!(replay(|r| r.sample_time_s));
    assert!(!replay(|r| r.time_s));
}

/// An estimator that answers 1 N/mm until period `at`, then `value` from there on.
struct BreaksAt {
    calls: usize,
    at: usize,
    value: f64,
}
impl StiffnessEstimator for BreaksAt {
    fn update(&mut self, _: &Sample) -> f64 {
        self.calls += 1;
        if self.calls > self.at {
            self.value
        } else {
            1.0
        }
    }
    fn reset(&mut self) {}
}

/// A simulated plant that counts the commands it carried out and whether it was stopped.
struct Watched {
    object: adaptigrip::plants::SimulatedPlant,
    commands: usize,
    stopped: bool,
}
impl Plant for Watched {
    fn period_s(&self) -> f64 {
        self.object.period_s()
    }
    fn read(&mut self) -> Result<Sample, PlantError> {
        self.object.read()
    }
    fn actuate(&mut self, velocity_mm_s: f64) -> Result<(), PlantError> {
        self.commands += 1;
        self.object.actuate(velocity_mm_s)
    }
    fn stop(&mut self) -> Result<(), PlantError> {
        self.stopped = true;
        self.object.stop()
    }
}

fn broken_estimate() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(0.0),
        Just(-0.0),
        -1e6f64..0.0,
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// A k̂ that is not finite and positive, in any period: the run fails in that period
    /// with the value and its time, nothing stands in for it (no record of it, no command
    /// from it), and the plant is stopped.
    #[test]
    fn a_broken_estimate_fails_the_run_in_its_period(at in 0usize..100, value in broken_estimate()) {
        let mut plant = Watched {
            object: adaptigrip::plants::SimulatedPlant::new(
                Box::new(LinearObject::new(1.0).unwrap()),
                Default::default(),
            )
            .unwrap(),
            commands: 0,
            stopped: false,
        };
        let settings = LoopSettings { duration_s: 1.0, approach: None };
        let step = Step { before_n: 1.0, after_n: 1.0, at_s: 0.0 };
        let mut records = Vec::new();
        let result = ClosedLoop::new(
            &mut plant,
            BreaksAt { calls: 0, at, value },
            pi(),
            step,
            settings,
        )
        .run_with(|r| records.push(*r));
        match result {
            Err(LoopError::InvalidEstimate { time_s, value: got }) => {
                prop_assert!((time_s - at as f64 * 0.01).abs() < 1e-9, "at {} s", time_s);
                prop_assert!(got.to_bits() == value.to_bits(), "{} for {}", got, value);
            }
            other => prop_assert!(false, "{:?}", other),
        }
        prop_assert_eq!(records.len(), at);
        prop_assert_eq!(plant.commands, at);
        prop_assert!(plant.stopped);
    }
}
