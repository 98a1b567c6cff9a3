//! Physical object models: closed forms, validation, robustness, monotonicity, in the plant.

use adaptigrip_core::Plant;
use adaptigrip_plants::{
    BreakableObject, BurgersObject, ElastoplasticObject, HertzObject, KelvinVoigtObject,
    LinearObject, ObjectModel, PiecewiseObject, PlantsError, SimulatedPlant, SimulationSettings,
    StandardLinearSolid, BROKEN_FORCE_FRACTION, MAX_COMPRESSION_MM,
};
use approx::assert_relative_eq;
use proptest::prelude::*;

use crate::relative;

const DT: f64 = 0.01;

/// One of every physical model (and the breakable wrapper), with everyday parameters.
fn every_model() -> Vec<(&'static str, Box<dyn ObjectModel>)> {
    vec![
        ("hertz", Box::new(HertzObject::new(1.5).unwrap())),
        (
            "kelvin_voigt",
            Box::new(KelvinVoigtObject::new(2.0, 0.05).unwrap()),
        ),
        (
            "standard_linear_solid",
            Box::new(StandardLinearSolid::new(1.0, 3.0, 0.3).unwrap()),
        ),
        (
            "burgers",
            Box::new(BurgersObject::new(4.0, 2.0, 1.0, 0.5).unwrap()),
        ),
        (
            "elastoplastic",
            Box::new(ElastoplasticObject::new(2.0, 1.0, 0.5).unwrap()),
        ),
        (
            "piecewise",
            Box::new(PiecewiseObject::new(vec![0.3, 0.8], vec![0.5, 2.0, 6.0]).unwrap()),
        ),
        (
            "breakable",
            Box::new(
                BreakableObject::new(
                    Box::new(StandardLinearSolid::new(2.0, 2.0, 0.1).unwrap()),
                    1.5,
                )
                .unwrap(),
            ),
        ),
    ]
}

/// The compression at which `object` would push back with `force_n` in a step of `dt_s`
/// from its current state (bisection on the probe, which is nondecreasing).
fn holding_compression(object: &dyn ObjectModel, dt_s: f64, force_n: f64) -> f64 {
    let f = |x: f64| object.probe(0.0, dt_s, x);
    let (mut lo, mut hi) = (-1.0, 1.0);
    while f(hi) < force_n {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if f(mid) < force_n {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[test]
fn hertz_slope_is_one_and_a_half_k_sqrt_x() {
    let k = 2.5;
    let o = HertzObject::new(k).unwrap();
    let d = 1e-6;
    for x in [0.01, 0.1, 0.5, 1.0, 3.0] {
        assert_relative_eq!(o.probe(0.0, DT, x), k * x.powf(1.5), max_relative = 1e-14);
        let slope = (o.probe(0.0, DT, x + d) - o.probe(0.0, DT, x - d)) / (2.0 * d);
        let formula = 1.5 * k * x.sqrt();
        assert!(
            relative(slope, formula) < 1e-6,
            "x {x}: {slope} vs {formula}"
        );
        assert_relative_eq!(o.tangent_stiffness_at(x), formula, max_relative = 1e-14);
    }
    assert_eq!(o.probe(0.0, DT, 0.0), 0.0);
    assert_eq!(o.tangent_stiffness_at(0.0), 0.0);
}

#[test]
fn hertz_ground_truth_is_never_zero_at_the_contact_point() {
    let k = 2.0;
    let plant = SimulatedPlant::new(
        Box::new(HertzObject::new(k).unwrap()),
        SimulationSettings::ideal(DT),
    )
    .unwrap();
    // Untouched: the incremental stiffness just past contact, K sqrt(d).
    let kt = plant.true_stiffness_n_per_mm();
    assert!(relative(kt, k * 1e-3) < 1e-2, "{kt}");
    // Pressed in: the plant's probe follows 1.5 K sqrt(x).
    let mut plant = plant;
    for _ in 0..50 {
        plant.actuate(2.0).unwrap(); // to 1 mm
    }
    let x = plant.object_compression_mm();
    assert!(relative(plant.true_stiffness_n_per_mm(), 1.5 * k * x.sqrt()) < 1e-5);
}

#[test]
fn kelvin_voigt_at_constant_velocity_is_k_x_plus_c_v() {
    let (k, c, v) = (2.0, 0.05, 7.0);
    let mut o = KelvinVoigtObject::new(k, c).unwrap();
    for n in 1..=100 {
        let x = v * DT * n as f64;
        let f = o.advance(n as f64 * DT, DT, x);
        assert_relative_eq!(f, k * x + c * v, max_relative = 1e-12);
    }
    // Fast retraction: no pull, the surface lags and recovers as u c / (c + k dt).
    let u = o.surface_deformation_mm();
    assert_eq!(o.advance(1.01, DT, 0.0), 0.0);
    assert_relative_eq!(
        o.surface_deformation_mm(),
        u * c / (c + k * DT),
        max_relative = 1e-12
    );
    // Touching the recovering surface again: F is continuous there.
    let u = o.surface_deformation_mm();
    let free = u * c / (c + k * DT);
    assert_eq!(o.probe(1.02, DT, free * (1.0 - 1e-9)), 0.0);
    assert!(o.probe(1.02, DT, free * (1.0 + 1e-9)) < 1e-6);
}

#[test]
fn kelvin_voigt_ground_truth_is_k_plus_c_over_dt() {
    let (k, c) = (2.0, 0.05);
    let mut plant = SimulatedPlant::new(
        Box::new(KelvinVoigtObject::new(k, c).unwrap()),
        SimulationSettings::ideal(DT),
    )
    .unwrap();
    for _ in 0..20 {
        plant.actuate(5.0).unwrap();
        assert!(relative(plant.true_stiffness_n_per_mm(), k + c / DT) < 1e-6);
    }
}

#[test]
fn standard_linear_solid_relaxes_exactly_for_any_dt() {
    let (k_inf, k_m, c) = (1.0, 3.0, 0.3);
    let tau = c / k_m;
    let x0 = 0.7;
    for dt in [0.01f64, 0.001, 0.037] {
        let mut o = StandardLinearSolid::new(k_inf, k_m, c).unwrap();
        assert_relative_eq!(
            o.advance(0.0, 0.0, x0),
            (k_inf + k_m) * x0,
            max_relative = 1e-15
        );
        let steps = (1.0 / dt) as usize;
        for n in 1..=steps {
            let t = n as f64 * dt;
            let f = o.advance(t, dt, x0);
            let expected = (k_inf + k_m * (-t / tau).exp()) * x0;
            assert!(
                relative(f, expected) < 1e-9,
                "dt {dt} t {t}: {f} vs {expected}"
            );
        }
    }
}

#[test]
fn standard_linear_solid_at_constant_rate_matches_closed_form() {
    let (k_inf, k_m, c) = (1.0, 3.0, 0.3);
    let tau = c / k_m;
    let rate = 2.0;
    for dt in [0.01f64, 0.0025] {
        let mut o = StandardLinearSolid::new(k_inf, k_m, c).unwrap();
        let steps = (0.5 / dt).round() as usize;
        for n in 1..=steps {
            let t = n as f64 * dt;
            let f = o.advance(t, dt, rate * t);
            let expected = k_inf * rate * t + c * rate * (1.0 - (-t / tau).exp());
            assert!(
                relative(f, expected) < 1e-9,
                "dt {dt} t {t}: {f} vs {expected}"
            );
        }
    }
}

#[test]
fn standard_linear_solid_creeps_under_constant_force() {
    let (k_inf, k_m, c) = (1.0, 3.0, 0.3);
    let mut o = StandardLinearSolid::new(k_inf, k_m, c).unwrap();
    let f0 = 2.0;
    let tau_creep = o.creep_time_s();
    assert_relative_eq!(tau_creep, c * (k_inf + k_m) / (k_inf * k_m));
    // Instantaneous loading to F0, then F0 held.
    let x = holding_compression(&o, 0.0, f0);
    assert_relative_eq!(x, f0 / (k_inf + k_m), max_relative = 1e-12);
    assert_relative_eq!(o.advance(0.0, 0.0, x), f0, max_relative = 1e-12);
    let dt = 0.001;
    for n in 1..=1000 {
        let t = n as f64 * dt;
        let x = holding_compression(&o, dt, f0);
        assert_relative_eq!(o.advance(t, dt, x), f0, max_relative = 1e-9);
        let expected = f0 / k_inf - f0 * k_m / (k_inf * (k_inf + k_m)) * (-t / tau_creep).exp();
        // Linear interpolation of x within the step: second order in dt.
        assert!(relative(x, expected) < 1e-6, "t {t}: {x} vs {expected}");
    }
}

#[test]
fn standard_linear_solid_separates_and_recovers() {
    let (k_inf, k_m, c) = (1.0, 3.0, 0.3);
    let mut o = StandardLinearSolid::new(k_inf, k_m, c).unwrap();
    for n in 1..=50 {
        o.advance(n as f64 * DT, DT, 0.02 * n as f64); // load to 1 mm at 2 mm/s
    }
    // Fast release: no pull; the dashpot holds the surface in, then it creeps back.
    assert_eq!(o.advance(0.51, DT, 0.0), 0.0);
    let u0 = o.surface_deformation_mm();
    assert!(u0 > 0.0 && u0 < 1.0);
    assert_relative_eq!(o.maxwell_force_n() + k_inf * u0, 0.0, epsilon = 1e-12);
    for n in 0..100 {
        o.advance(0.52 + n as f64 * DT, DT, -1.0);
    }
    let expected = u0 * (-1.0 / o.creep_time_s()).exp();
    assert_relative_eq!(o.surface_deformation_mm(), expected, max_relative = 1e-9);
}

#[test]
fn burgers_creeps_as_the_closed_form() {
    let (k_m, c_m, k_k, c_k) = (4.0, 2.0, 1.0, 0.5);
    let mut o = BurgersObject::new(k_m, c_m, k_k, c_k).unwrap();
    let f0 = 1.5;
    let x = holding_compression(&o, 0.0, f0);
    assert_relative_eq!(x, f0 / k_m, max_relative = 1e-12);
    assert_relative_eq!(o.advance(0.0, 0.0, x), f0, max_relative = 1e-12);
    for dt in [0.01f64, 0.003] {
        let mut o = o;
        let steps = (2.0 / dt).round() as usize;
        for n in 1..=steps {
            let t = n as f64 * dt;
            let x = holding_compression(&o, dt, f0);
            let expected = f0 / k_m + f0 * t / c_m + f0 / k_k * (1.0 - (-t * k_k / c_k).exp());
            assert!(
                relative(x, expected) < 1e-9,
                "dt {dt} t {t}: {x} vs {expected}"
            );
            assert_relative_eq!(o.advance(t, dt, x), f0, max_relative = 1e-9);
        }
        let t = steps as f64 * dt;
        assert_relative_eq!(o.dashpot_flow_mm(), f0 * t / c_m, max_relative = 1e-9);
        assert_relative_eq!(
            o.surface_deformation_mm(),
            f0 / k_m + f0 * t / c_m + f0 / k_k * (1.0 - (-t * k_k / c_k).exp()),
            max_relative = 1e-9
        );
    }
}

#[test]
fn burgers_flow_is_permanent_and_ground_truth_is_its_step_compliance() {
    let (k_m, c_m, k_k, c_k) = (4.0, 2.0, 1.0, 0.5);
    let object = BurgersObject::new(k_m, c_m, k_k, c_k).unwrap();
    let mut plant = SimulatedPlant::new(Box::new(object), SimulationSettings::ideal(DT)).unwrap();
    let y: f64 = DT * k_k / c_k;
    let p = (1.0 - (-y).exp()) / y;
    let compliance = 1.0 / k_m + DT / (2.0 * c_m) + (1.0 - p) / k_k;
    for _ in 0..100 {
        plant.actuate(3.0).unwrap();
        assert!(relative(plant.true_stiffness_n_per_mm(), 1.0 / compliance) < 1e-6);
    }
    // The same loading on a bare object, then released: the dashpot's flow is permanent
    // (it only gains the release step's share dt F / (2 c_M)), the Kelvin part recovers.
    let mut free = BurgersObject::new(k_m, c_m, k_k, c_k).unwrap();
    for n in 1..=100 {
        free.advance(0.0, DT, 0.03 * n as f64);
    }
    let force = free.probe(0.0, 0.0, 3.0);
    let surface = free.surface_deformation_mm();
    assert!(force > 0.0 && surface > 0.0);
    let flow = free.dashpot_flow_mm() + DT * force / (2.0 * c_m);
    assert_eq!(free.advance(0.0, DT, -1.0), 0.0);
    assert_relative_eq!(free.dashpot_flow_mm(), flow, max_relative = 1e-12);
    let kelvin = free.kelvin_deformation_mm();
    for _ in 0..299 {
        assert_eq!(free.advance(0.0, DT, -1.0), 0.0);
    }
    assert_relative_eq!(free.dashpot_flow_mm(), flow, max_relative = 1e-12);
    let decay = (-299.0 * DT * k_k / c_k).exp();
    assert_relative_eq!(
        free.kelvin_deformation_mm(),
        kelvin * decay,
        max_relative = 1e-9
    );
    assert_relative_eq!(
        free.surface_deformation_mm(),
        flow + kelvin * decay,
        max_relative = 1e-9
    );
}

#[test]
fn elastoplastic_leaves_the_closed_form_set_and_hardens() {
    let (k, f_y, h) = (2.0, 1.0, 0.5);
    let tangent = k * h / (k + h);
    let mut o = ElastoplasticObject::new(k, f_y, h).unwrap();
    assert_relative_eq!(o.plastic_tangent_n_per_mm(), tangent);
    let x_max = 1.5;
    let x_yield = f_y / k;
    // Loading in small steps: elastic, then the hardening tangent.
    for n in 1..=150 {
        let x = n as f64 * 0.01;
        let f = o.advance(0.0, DT, x);
        let expected = if x <= x_yield {
            k * x
        } else {
            f_y + tangent * (x - x_yield)
        };
        assert!((f - expected).abs() < 1e-12, "x {x}: {f} vs {expected}");
    }
    let set = (k * x_max - f_y) / (k + h);
    let hardened = f_y + h * set;
    assert_relative_eq!(o.plastic_set_mm(), set, max_relative = 1e-12);
    assert_relative_eq!(o.current_yield_force_n(), hardened, max_relative = 1e-12);
    assert_relative_eq!(o.probe(0.0, DT, x_max), hardened, max_relative = 1e-12);
    // Unloading: elastic slope k down to zero force at the set, which remains.
    for n in 1..=150 {
        let x = x_max - n as f64 * 0.01;
        let f = o.advance(0.0, DT, x);
        assert!((f - (k * (x - set)).max(0.0)).abs() < 1e-12, "x {x}: {f}");
    }
    assert!(set > 0.0);
    assert_relative_eq!(holding_compression(&o, DT, 1e-12), set, epsilon = 1e-9);
    assert_relative_eq!(o.plastic_set_mm(), set, max_relative = 1e-12);
    // Reloading: elastic up to the old maximum (the hardened yield), then the tangent.
    for n in 1..=200 {
        let x = set + n as f64 * 0.01;
        let f = o.advance(0.0, DT, x);
        let expected = if x <= x_max + 1e-12 {
            k * (x - set)
        } else {
            hardened + tangent * (x - x_max)
        };
        assert!((f - expected).abs() < 1e-9, "x {x}: {f} vs {expected}");
    }
}

#[test]
fn elastoplastic_ground_truth_tells_loading_from_unloading() {
    let (k, f_y, h) = (2.0, 1.0, 0.5);
    let object = ElastoplasticObject::new(k, f_y, h).unwrap();
    let mut plant = SimulatedPlant::new(Box::new(object), SimulationSettings::ideal(DT)).unwrap();
    for _ in 0..100 {
        plant.actuate(2.0).unwrap(); // to 2 mm, yielding beyond 0.5 mm
    }
    assert!(relative(plant.true_stiffness_n_per_mm(), k * h / (k + h)) < 1e-6);
    plant.actuate(-2.0).unwrap();
    assert!(relative(plant.true_stiffness_n_per_mm(), k) < 1e-6);
    plant.actuate(1.0).unwrap(); // reloading below the hardened yield: elastic
    assert!(relative(plant.true_stiffness_n_per_mm(), k) < 1e-6);
}

#[test]
fn piecewise_force_inside_each_segment() {
    let breakpoints = vec![0.5, 1.0, 2.0];
    let stiffness = vec![0.2, 1.0, 3.0, 8.0];
    let o = PiecewiseObject::new(breakpoints, stiffness).unwrap();
    let f_at_breaks = [0.0, 0.1, 0.6, 3.6];
    let cases = [
        (0.25, 0.2 * 0.25),
        (0.75, f_at_breaks[1] + 1.0 * 0.25),
        (1.5, f_at_breaks[2] + 3.0 * 0.5),
        (2.5, f_at_breaks[3] + 8.0 * 0.5),
        (0.5, 0.1),
        (2.0, 3.6),
    ];
    for (x, expected) in cases {
        assert_relative_eq!(o.force_at(x), expected, max_relative = 1e-14);
        assert_eq!(o.probe(0.0, DT, x), o.force_at(x));
    }
    for (x, k) in [(0.25, 0.2), (0.75, 1.0), (1.5, 3.0), (2.5, 8.0), (1.0, 3.0)] {
        assert_eq!(o.stiffness_at(x), k);
    }
    assert_eq!(o.force_at(-1.0), 0.0);
    // No breakpoints: a linear spring.
    let linear = PiecewiseObject::new(vec![], vec![2.0]).unwrap();
    assert_eq!(linear.force_at(1.5), 3.0);
}

#[test]
fn breakable_object_breaks_in_the_plant_and_reports_damage() {
    let object = BreakableObject::new(Box::new(LinearObject::new(2.0).unwrap()), 3.0).unwrap();
    let mut plant = SimulatedPlant::new(Box::new(object), SimulationSettings::ideal(DT)).unwrap();
    assert!(!plant.object_damaged());
    for _ in 0..10 {
        plant.actuate(10.0).unwrap(); // to 1 mm: 2 N
    }
    assert!(!plant.object_damaged());
    assert_relative_eq!(plant.true_stiffness_n_per_mm(), 2.0);
    for _ in 0..10 {
        plant.actuate(10.0).unwrap(); // to 2 mm: exceeds 3 N on the way
    }
    assert!(plant.object_damaged());
    assert_relative_eq!(
        plant.true_force_n(),
        2.0 * 2.0 * BROKEN_FORCE_FRACTION,
        max_relative = 1e-12
    );
    assert_relative_eq!(
        plant.true_stiffness_n_per_mm(),
        2.0 * BROKEN_FORCE_FRACTION,
        max_relative = 1e-12
    );
    plant.reset();
    assert!(!plant.object_damaged());
    // Objects that cannot break never report damage.
    assert!(!LinearObject::new(1.0).unwrap().damaged());
}

fn assert_names<T: std::fmt::Debug>(result: Result<T, PlantsError>, setting: &str, rule: &str) {
    let err = result.expect_err(setting);
    let PlantsError { setting: named, .. } = &err;
    assert_eq!(*named, setting);
    let message = err.to_string();
    assert!(
        message.contains(setting) && message.contains(rule),
        "{message}"
    );
}

#[test]
fn validation_names_the_bad_parameter() {
    for bad in [
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        0.0,
        -1.0,
        1e10,
        1e-12,
    ] {
        assert_names(HertzObject::new(bad), "k_n_per_mm1_5", "finite");
        assert_names(
            KelvinVoigtObject::new(bad, 1.0),
            "stiffness_n_per_mm",
            "finite",
        );
        assert_names(
            KelvinVoigtObject::new(1.0, bad),
            "damping_n_s_per_mm",
            "finite",
        );
        assert_names(
            StandardLinearSolid::new(bad, 1.0, 1.0),
            "k_inf_n_per_mm",
            "finite",
        );
        assert_names(
            StandardLinearSolid::new(1.0, bad, 1.0),
            "k_maxwell_n_per_mm",
            "finite",
        );
        assert_names(
            StandardLinearSolid::new(1.0, 1.0, bad),
            "damping_n_s_per_mm",
            "finite",
        );
        assert_names(
            BurgersObject::new(bad, 1.0, 1.0, 1.0),
            "k_maxwell_n_per_mm",
            "finite",
        );
        assert_names(
            BurgersObject::new(1.0, bad, 1.0, 1.0),
            "c_maxwell_n_s_per_mm",
            "finite",
        );
        assert_names(
            BurgersObject::new(1.0, 1.0, bad, 1.0),
            "k_kelvin_n_per_mm",
            "finite",
        );
        assert_names(
            BurgersObject::new(1.0, 1.0, 1.0, bad),
            "c_kelvin_n_s_per_mm",
            "finite",
        );
        assert_names(
            ElastoplasticObject::new(bad, 1.0, 1.0),
            "stiffness_n_per_mm",
            "finite",
        );
        assert_names(
            PiecewiseObject::new(vec![1.0], vec![1.0, bad]),
            "stiffness_n_per_mm",
            "finite",
        );
    }
    for bad in [f64::NAN, f64::INFINITY, 0.0, -1.0, 1e10] {
        assert_names(
            ElastoplasticObject::new(1.0, bad, 1.0),
            "yield_force_n",
            "> 0",
        );
        let inner = Box::new(LinearObject::new(1.0).unwrap());
        assert_names(BreakableObject::new(inner, bad), "break_force_n", "> 0");
    }
    for bad in [f64::NAN, f64::INFINITY, -1.0, 1e10] {
        assert_names(
            ElastoplasticObject::new(1.0, 1.0, bad),
            "hardening_n_per_mm",
            "[0, 1e9]",
        );
    }
    assert!(ElastoplasticObject::new(1.0, 1.0, 0.0).is_ok()); // perfectly plastic
                                                              // Piecewise: each rule named.
    assert_names(
        PiecewiseObject::new(vec![1.0, 2.0], vec![1.0, 2.0]),
        "stiffness_n_per_mm",
        "exactly one more entry",
    );
    assert_names(
        PiecewiseObject::new(vec![1.0], vec![1.0, 2.0, 3.0]),
        "stiffness_n_per_mm",
        "exactly one more entry",
    );
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e7] {
        assert_names(
            PiecewiseObject::new(vec![bad], vec![1.0, 2.0]),
            "breakpoints_mm",
            "> 0",
        );
    }
    assert_names(
        PiecewiseObject::new(vec![1.0, 1.0], vec![1.0; 3]),
        "breakpoints_mm",
        "strictly ascending",
    );
    assert_names(
        PiecewiseObject::new(vec![1.0, 3.0, 2.0], vec![1.0; 4]),
        "breakpoints_mm",
        "strictly ascending",
    );
}

#[test]
fn clone_copies_the_state_and_reset_forgets_it() {
    let inputs: Vec<(f64, f64)> = (1..=300)
        .map(|n| {
            let t = n as f64 * DT;
            (t, 1.2 * (2.0 * t).sin() + 0.3)
        })
        .collect();
    for (name, mut object) in every_model() {
        let fresh: Vec<f64> = {
            let mut o = object.boxed_clone();
            inputs.iter().map(|&(t, x)| o.advance(t, DT, x)).collect()
        };
        let (head, tail) = inputs.split_at(150);
        for &(t, x) in head {
            object.advance(t, DT, x);
        }
        let mut copy = object.boxed_clone();
        for &(t, x) in tail {
            assert_eq!(object.advance(t, DT, x), copy.advance(t, DT, x), "{name}");
        }
        object.reset();
        let again: Vec<f64> = inputs
            .iter()
            .map(|&(t, x)| object.advance(t, DT, x))
            .collect();
        assert_eq!(again, fresh, "{name}");
    }
}

#[test]
fn every_model_in_the_default_plant_runs_a_sinusoid() {
    for (name, object) in every_model() {
        let mut plant = SimulatedPlant::new(object, SimulationSettings::default()).unwrap();
        let mut max_force: f64 = 0.0;
        let mut out_of_contact = 0;
        for n in 0..2000 {
            let t = n as f64 * DT;
            // x(t) = 4 / pi sin(pi t): in and out of contact every second.
            plant
                .actuate(4.0 * (std::f64::consts::PI * t).cos())
                .unwrap();
            let sample = plant.read().unwrap();
            assert!(sample.force_n.is_finite() && sample.position_mm.is_finite());
            let f = plant.true_force_n();
            assert!(f.is_finite() && f >= 0.0, "{name} step {n}: F = {f}");
            let k = plant.true_stiffness_n_per_mm();
            assert!(
                k.is_finite() && k > 0.0 && k < 8.0,
                "{name} step {n}: k = {k}"
            );
            assert_eq!(sample.true_stiffness_n_per_mm, Some(k));
            max_force = max_force.max(f);
            out_of_contact += usize::from(f == 0.0);
        }
        assert!(max_force > 0.1, "{name}: {max_force}");
        assert!(out_of_contact > 100, "{name}: {out_of_contact}");
        if name == "breakable" {
            assert!(plant.object_damaged());
        } else {
            assert!(!plant.object_damaged(), "{name}");
        }
    }
}

/// A model built from a kind and raw parameter draws (log-uniform in the valid range).
#[derive(Clone, Debug)]
struct ModelSpec {
    kind: usize,
    params: Vec<f64>,
    increments_mm: Vec<f64>,
}

const KINDS: usize = 7;

impl ModelSpec {
    fn build(&self) -> Box<dyn ObjectModel> {
        let p = |i: usize| self.params[i];
        match self.kind {
            0 => Box::new(HertzObject::new(p(0)).unwrap()),
            1 => Box::new(KelvinVoigtObject::new(p(0), p(1)).unwrap()),
            2 => Box::new(StandardLinearSolid::new(p(0), p(1), p(2)).unwrap()),
            3 => Box::new(BurgersObject::new(p(0), p(1), p(2), p(3)).unwrap()),
            4 => Box::new(ElastoplasticObject::new(p(0), p(1), p(2)).unwrap()),
            5 => {
                let mut b = 0.0;
                let breakpoints: Vec<f64> = self
                    .increments_mm
                    .iter()
                    .map(|d| {
                        b += d;
                        b
                    })
                    .collect();
                let stiffness = self.params[..=breakpoints.len()].to_vec();
                Box::new(PiecewiseObject::new(breakpoints, stiffness).unwrap())
            }
            _ => {
                let inner = Box::new(BurgersObject::new(p(0), p(1), p(2), p(3)).unwrap());
                Box::new(BreakableObject::new(inner, p(4)).unwrap())
            }
        }
    }
}

fn parameter() -> impl Strategy<Value = f64> {
    (-9.0f64..=9.0).prop_map(|e| 10f64.powf(e).clamp(1e-9, 1e9))
}

fn model_spec() -> impl Strategy<Value = ModelSpec> {
    (
        0..KINDS,
        prop::collection::vec(parameter(), 6),
        prop::collection::vec(1e-3f64..2.0, 0..5),
    )
        .prop_map(|(kind, params, increments_mm)| ModelSpec {
            kind,
            params,
            increments_mm,
        })
}

fn compression() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -1.0f64..5.0,
        1 => -1e-6f64..1e-6,
        1 => prop::num::f64::ANY,
        1 => prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(0.0),
            Just(-0.0),
            Just(1e300),
            Just(-1e300),
            Just(MAX_COMPRESSION_MM),
        ],
    ]
}

fn step() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => Just(0.01),
        2 => 1e-6f64..2.0,
        1 => prop_oneof![
            Just(0.0),
            Just(-0.01),
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(1e-15),
            Just(1e300),
        ],
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn force_is_finite_and_nonnegative_for_every_input(
        spec in model_spec(),
        inputs in prop::collection::vec((step(), compression()), 1..40),
    ) {
        let mut object = spec.build();
        for (n, &(dt, x)) in inputs.iter().enumerate() {
            let t = n as f64 * 0.01;
            let probed = object.probe(t, dt, x);
            let f = object.advance(t, dt, x);
            prop_assert!(f.is_finite() && f >= 0.0, "step {}: F({}, {}) = {}", n, dt, x, f);
            prop_assert_eq!(probed.to_bits(), f.to_bits());
        }
        let plant = SimulatedPlant::new(spec.build(), SimulationSettings::default()).unwrap();
        let k = plant.true_stiffness_n_per_mm();
        prop_assert!(k.is_finite() && k > 0.0);
    }

    #[test]
    fn force_is_nondecreasing_in_compression(
        spec in model_spec(),
        history in prop::collection::vec((step(), -1.0f64..5.0), 0..30),
        dt in step(),
        grid in prop::collection::vec(-1.0f64..6.0, 2..40),
    ) {
        let mut grid = grid;
        let mut object = spec.build();
        for (n, &(dt, x)) in history.iter().enumerate() {
            object.advance(n as f64 * 0.01, dt, x);
        }
        grid.extend([f64::NEG_INFINITY, -1e-12, 0.0, 1e-12, 1e-6, 1e3, 1e300, f64::INFINITY]);
        grid.sort_by(f64::total_cmp);
        let forces: Vec<f64> = grid.iter().map(|&x| object.probe(0.5, dt, x)).collect();
        for (pair, xs) in forces.windows(2).zip(grid.windows(2)) {
            prop_assert!(
                pair[1] >= pair[0],
                "F({}) = {} > F({}) = {}", xs[0], pair[0], xs[1], pair[1]
            );
        }
        // NaN compression is no contact.
        prop_assert_eq!(object.probe(0.5, dt, f64::NAN), object.probe(0.5, dt, 0.0));
    }
}
