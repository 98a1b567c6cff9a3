//! The scenario parser against the documented ranges: random numeric fields, extremes
//! included (1e308, 1e-308, negative, 0, NaN, infinities), never panic, and are either
//! refused with the key and the range named or accepted inside the range.

use adaptigrip_plants::ranges::{self as r, Range};
use adaptigrip_plants::{Scenario, ScenarioError};
use proptest::prelude::*;

/// A scenario text with one numeric key left open (`{}`), the key and its range.
fn cases() -> Vec<(&'static str, &'static str, Range)> {
    vec![
        ("[conditions]\nperiod_s = {}\n", "period_s", r::PERIOD_S),
        ("[conditions]\nduration_s = {}\n", "duration_s", r::DURATION_S),
        ("[conditions]\nforce_noise_n = {}\n", "force_noise_n", r::FORCE_NOISE_N),
        ("[conditions]\nposition_quantum_mm = {}\n", "position_quantum_mm", r::POSITION_QUANTUM_MM),
        ("[conditions]\nvelocity_lag_s = {}\n", "velocity_lag_s", r::VELOCITY_LAG_S),
        ("[conditions]\nmax_velocity_mm_s = {}\n", "max_velocity_mm_s", r::MAX_VELOCITY_MM_S),
        ("[conditions]\nfingertip_n_per_mm = {}\n", "fingertip_n_per_mm", r::FINGERTIP_N_PER_MM),
        ("[conditions]\ncontact_force_n = {}\n", "contact_force_n", r::FORCE_N),
        ("[conditions]\napproach_velocity_mm_s = {}\n", "approach_velocity_mm_s", r::APPROACH_VELOCITY_MM_S),
        ("[reference]\nlow_n = {}\nhigh_n = 1e4\n", "low_n", r::FORCE_N),
        ("[reference]\nhigh_n = {}\nlow_n = 1e-300\n", "high_n", r::FORCE_N),
        ("[reference]\nrise_s = {}\n", "rise_s", r::REFERENCE_RAMP_S),
        ("[reference]\nhold_high_s = {}\n", "hold_high_s", r::REFERENCE_HOLD_S),
        ("[reference]\nkind = \"step\"\nafter_n = {}\n", "after_n", r::FORCE_N),
        ("[reference]\nkind = \"step\"\nafter_n = 2\nat_s = {}\n", "at_s", r::REFERENCE_HOLD_S),
        ("[reference]\nkind = \"sine\"\nmean_n = {}\nperiod_s = 8\n", "mean_n", r::FORCE_N),
        ("[reference]\nkind = \"sine\"\nmean_n = 1e4\namplitude_n = {}\nperiod_s = 8\n", "amplitude_n", r::FORCE_AMPLITUDE_N),
        ("[reference]\nkind = \"sine\"\nmean_n = 3\nperiod_s = {}\n", "period_s", r::REFERENCE_RAMP_S),
        ("[[object]]\nname = \"o\"\nmodel = \"linear\"\nstiffness_n_per_mm = {}\n", "stiffness_n_per_mm", r::STIFFNESS_N_PER_MM),
        ("[[object]]\nname = \"o\"\nmodel = \"hertz\"\nk_n_per_mm1_5 = {}\n", "k_n_per_mm1_5", r::HERTZ_K_N_PER_MM1_5),
        ("[[object]]\nname = \"o\"\nmodel = \"kelvin_voigt\"\nstiffness_n_per_mm = 1\ndamping_n_s_per_mm = {}\n", "damping_n_s_per_mm", r::DAMPING_N_S_PER_MM),
        ("[[object]]\nname = \"o\"\nmodel = \"standard_linear_solid\"\nk_inf_n_per_mm = 1\nk_maxwell_n_per_mm = {}\ndamping_n_s_per_mm = 1\n", "k_maxwell_n_per_mm", r::STIFFNESS_N_PER_MM),
        ("[[object]]\nname = \"o\"\nmodel = \"burgers\"\nk_maxwell_n_per_mm = 1\nc_maxwell_n_s_per_mm = 1\nk_kelvin_n_per_mm = 1\nc_kelvin_n_s_per_mm = {}\n", "c_kelvin_n_s_per_mm", r::DAMPING_N_S_PER_MM),
        ("[[object]]\nname = \"o\"\nmodel = \"elastoplastic\"\nstiffness_n_per_mm = 1\nyield_force_n = {}\nhardening_n_per_mm = 0\n", "yield_force_n", r::FORCE_N),
        ("[[object]]\nname = \"o\"\nmodel = \"elastoplastic\"\nstiffness_n_per_mm = 1\nyield_force_n = 2\nhardening_n_per_mm = {}\n", "hardening_n_per_mm", r::HARDENING_N_PER_MM),
        ("[[object]]\nname = \"o\"\nmodel = \"piecewise\"\nbreakpoints_mm = [{}]\nstiffness_n_per_mm = [1, 2]\n", "breakpoints_mm", r::BREAKPOINT_MM),
        ("[[object]]\nname = \"o\"\nmodel = \"piecewise\"\nbreakpoints_mm = [1]\nstiffness_n_per_mm = [1, {}]\n", "stiffness_n_per_mm", r::STIFFNESS_N_PER_MM),
        ("[[object]]\nname = \"o\"\nmodel = \"hertz\"\nk_n_per_mm1_5 = 1\nfingertip_n_per_mm = {}\n", "fingertip_n_per_mm", r::FINGERTIP_N_PER_MM),
        ("[[object]]\nname = \"o\"\nmodel = \"hertz\"\nk_n_per_mm1_5 = 1\ndrift_mm = {}\ndrift_period_s = 3\n", "drift_mm", r::DRIFT_MM),
        ("[[object]]\nname = \"o\"\nmodel = \"hertz\"\nk_n_per_mm1_5 = 1\ndrift_mm = 0.1\ndrift_period_s = {}\n", "drift_period_s", r::DRIFT_PERIOD_S),
        ("[[object]]\nname = \"o\"\nmodel = \"hertz\"\nk_n_per_mm1_5 = 1\nbreak_force_n = {}\n", "break_force_n", r::FORCE_N),
        ("[[object]]\nname = \"o\"\nmodel = \"hertz\"\nk_n_per_mm1_5 = 1\nfriction_mu = {}\n", "friction_mu", r::FRICTION_MU),
        ("[[object]]\nname = \"o\"\nmodel = \"hertz\"\nk_n_per_mm1_5 = 1\nmass_kg = {}\n", "mass_kg", r::MASS_KG),
    ]
}

/// A number as TOML writes it (`nan`, `inf`, `-inf`, `1e308`, `-1.5e-3`, `0e0`).
fn toml_number(v: f64) -> String {
    if v.is_nan() {
        "nan".into()
    } else if v.is_infinite() {
        if v > 0.0 { "inf" } else { "-inf" }.into()
    } else {
        format!("{v:e}")
    }
}

/// Extremes, values at and just outside the bounds, and anything in 1e-320..1e308 of
/// either sign.
fn value() -> impl Strategy<Value = f64> {
    let extremes = prop::sample::select(vec![
        1e308,
        -1e308,
        1e-308,
        -1e-308,
        0.0,
        -0.0,
        -1.0,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::MAX,
        f64::MIN_POSITIVE,
        5e-324,
        1e-9,
        1e9,
        1e11,
        1e200,
        1e4,
        3600.0,
        1e-4,
        1.0,
    ]);
    let wide = (any::<bool>(), -320.0..308.0f64).prop_map(|(negative, e)| {
        if negative {
            -(10f64.powf(e))
        } else {
            10f64.powf(e)
        }
    });
    prop_oneof![extremes, wide, -10.0..10.0f64]
}

/// Cross-field rules a value inside its own range may still break (their messages name
/// what they compare).
fn cross_field(e: &ScenarioError) -> bool {
    e.message.contains("control periods")
        || e.message.contains("must be >= low_n")
        || e.message.contains("must be below mean_n")
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn every_numeric_key_is_refused_with_its_range_or_accepted_inside_it(
        case in 0..cases().len(),
        v in value(),
    ) {
        let (template, key, range) = cases()[case];
        let text = template.replace("{}", &toml_number(v));
        match Scenario::from_toml(&text, "p.toml") {
            Err(e) => {
                prop_assert_eq!(&e.file, "p.toml");
                if cross_field(&e) {
                    prop_assert!(range.contains(v), "{}: {} refused by a cross-field rule", text, e);
                } else {
                    prop_assert!(
                        e.place.ends_with(&format!("key `{key}`")),
                        "{}: {}", text, e
                    );
                    prop_assert!(e.message.contains(&range.to_string()), "{}: {}", text, e);
                    prop_assert!(!range.contains(v), "{}: refused inside the range: {}", text, e);
                }
            }
            Ok(s) => {
                prop_assert!(range.contains(v), "{}: accepted outside {}", text, range);
                for o in &s.objects {
                    prop_assert!(o.validate().is_ok(), "{}", text);
                    prop_assert!(o.build().is_ok(), "{}", text);
                }
                prop_assert!(s.conditions.validate().is_ok(), "{}", text);
                prop_assert!(s.reference.validate().is_ok(), "{}", text);
            }
        }
    }

    /// Any text at all (random bytes of TOML-ish characters) never panics the parser.
    #[test]
    fn arbitrary_text_never_panics(text in "[\\[\\]a-z_=\\.0-9\" \n+-]{0,200}") {
        let _ = Scenario::from_toml(&text, "p.toml");
    }
}

#[test]
fn values_inside_every_range_are_accepted_at_both_bounds() {
    for (template, key, range) in cases() {
        let inside = if range.min_exclusive {
            range.min + (range.max - range.min) * 1e-12
        } else {
            range.min
        };
        for v in [inside, range.max] {
            let text = template.replace("{}", &toml_number(v));
            if let Err(e) = Scenario::from_toml(&text, "p.toml") {
                assert!(cross_field(&e), "{key} = {v}: {e}");
            }
        }
    }
}
