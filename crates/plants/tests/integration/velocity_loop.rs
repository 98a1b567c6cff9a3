//! The firmware's velocity loop inside the simulated plant: the same motion as the loop
//! closed outside a plant stepped at the tick, as the hardware-in-the-loop bench closes it.

use adaptigrip_core::velocity_loop::{VelocityLoop, VelocityLoopSettings};
use adaptigrip_core::Plant;
use adaptigrip_plants::{
    ActuatorSettings, KelvinVoigtObject, Scenario, SimulatedPlant, SimulationSettings,
    VelocityLoopModel,
};
use proptest::prelude::*;

fn settings(
    period_s: f64,
    velocity_loop: VelocityLoopModel,
    backlash_mm: f64,
) -> SimulationSettings {
    SimulationSettings {
        period_s,
        actuator: ActuatorSettings {
            backlash_mm,
            velocity_loop,
            ..ActuatorSettings::default()
        },
        ..SimulationSettings::default()
    }
}

fn damped() -> Box<KelvinVoigtObject> {
    Box::new(KelvinVoigtObject::new(1.0, 0.02).unwrap())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// On any sequence of velocity commands, the plant with the firmware's loop at a 10 ms
    /// period moves the finger and the force exactly as a plant stepped each 1 ms tick on the
    /// motor alone, with the loop (the same `VelocityLoop`) closed outside it on each tick's
    /// reading: what `bench --hil` runs with the firmware in the loop.
    #[test]
    fn the_plants_loop_is_the_loop_closed_at_the_tick(
        commands in proptest::collection::vec(-60.0f64..60.0, 1..40),
        backlash in prop_oneof![Just(0.0), 0.0f64..0.05],
    ) {
        let mut inside = SimulatedPlant::new(damped(), settings(0.01, VelocityLoopModel::Firmware, backlash)).unwrap();
        let mut ticked = SimulatedPlant::new(damped(), settings(0.001, VelocityLoopModel::FirstOrder, backlash)).unwrap();
        let mut outside = VelocityLoop::new(VelocityLoopSettings::default());
        let speed = f64::from(outside.settings().motor_speed_mm_s());
        for (period, &v) in commands.iter().enumerate() {
            inside.actuate(v).unwrap();
            for _ in 0..10 {
                let position_mm = ticked.read().unwrap().position_mm;
                outside.observe(position_mm as f32, 0.001);
                let duty = outside.duty(v as f32, 0.001).clamp(-1.0, 1.0);
                ticked.actuate(f64::from(duty) * speed).unwrap();
            }
            let (a, b) = (inside.finger_position_mm(), ticked.finger_position_mm());
            prop_assert!((a - b).abs() < 1e-9, "period {period}: {a} against {b}");
            let (fa, fb) = (inside.true_force_n(), ticked.true_force_n());
            prop_assert!((fa - fb).abs() < 1e-9, "period {period}: {fa} N against {fb} N");
        }
    }
}

#[test]
fn the_truth_stays_the_one_period_stiffness() {
    // Kelvin-Voigt over one 10 ms period: k + c / T = 1 + 0.02 / 0.01 = 3 N/mm, in series
    // with the 8 N/mm fingertip; not the tick's k + c / 1 ms.
    let mut plant =
        SimulatedPlant::new(damped(), settings(0.01, VelocityLoopModel::Firmware, 0.0)).unwrap();
    for _ in 0..20 {
        plant.actuate(5.0).unwrap();
    }
    let k = plant.true_stiffness_n_per_mm();
    assert!((k - 1.0 / (1.0 / 3.0 + 1.0 / 8.0)).abs() < 1e-6, "{k}");
}

#[test]
fn the_velocity_loop_is_named_in_a_scenario_or_refused_by_name() {
    let s =
        Scenario::from_toml("[conditions]\nvelocity_loop = \"first-order\"\n", "v.toml").unwrap();
    assert_eq!(s.conditions.velocity_loop, VelocityLoopModel::FirstOrder);
    let e = Scenario::from_toml("[conditions]\nvelocity_loop = \"servo\"\n", "v.toml")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("velocity_loop") && e.contains("first-order, firmware"),
        "{e}"
    );
}
