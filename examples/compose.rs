//! Composing estimator/controller combinations in code.
//!
//! 1. Statically: concrete types, everything monomorphised (what firmware does).
//! 2. Dynamically: the combination chosen at run time by name, as boxed trait objects
//!    (what the CLI does). Pass a name as the first argument, e.g.
//!    `cargo run --example compose -- fixed:0.8+pi`.

use adaptigrip::controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip::core::metrics::{evaluate, MetricsSettings};
use adaptigrip::core::{ClosedLoop, LoopSettings, Trapezoid};
use adaptigrip::estimators::{Lsm, LsmSettings};
use adaptigrip::plants::scenario::Conditions;
use adaptigrip::plants::{
    GeneralizedObject, GeneratorSettings, LinearObject, SimulatedPlant, SimulationSettings,
};
use adaptigrip::sim::CombinationSpec;

fn main() -> anyhow::Result<()> {
    let settings = LoopSettings {
        duration_s: 40.0,
        ..Default::default()
    };

    // 1. Static composition: LSM + stiffness-scaled PI on a random generalized object.
    let object = GeneralizedObject::random(42, &GeneratorSettings::default());
    let plant = SimulatedPlant::new(Box::new(object), SimulationSettings::default())?;
    let estimator = Lsm::new(LsmSettings::default())?;
    let controller = StiffnessScaledPi::new(PiSettings::for_period(0.01))?;
    let mut static_loop =
        ClosedLoop::new(plant, estimator, controller, Trapezoid::default(), settings);
    let trace = static_loop.run()?;
    let m = evaluate(&trace.records, trace.period_s, &MetricsSettings::default());
    println!(
        "static  lsm+pi on generalized seed 42: asymptotic error {:.3} N, probing time {:.2} s",
        m.asymptotic_error_n, m.probing_time_s
    );

    // 2. Dynamic composition: any combination name, boxed.
    let name = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "fixed:5+pi".to_string());
    let combo: CombinationSpec = name.parse()?;
    let conditions = Conditions::default();
    let plant = SimulatedPlant::new(
        Box::new(LinearObject::new(0.3)?),
        SimulationSettings::default(),
    )?;
    let mut dynamic_loop = ClosedLoop::new(
        Box::new(plant) as Box<dyn adaptigrip::core::Plant>,
        combo.build_estimator(&conditions)?,
        combo.build_controller(&conditions)?,
        Box::new(Trapezoid::default()) as Box<dyn adaptigrip::core::Reference>,
        settings,
    );
    let trace = dynamic_loop.run()?;
    let m = evaluate(&trace.records, trace.period_s, &MetricsSettings::default());
    println!(
        "dynamic {combo} on linear 0.3 N/mm: asymptotic error {:.3} N, probing time {:.2} s",
        m.asymptotic_error_n, m.probing_time_s
    );
    Ok(())
}
