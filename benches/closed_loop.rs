//! Closed-loop throughput: control steps per second of lsm+pi on the generalized plant.

use adaptigrip::controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip::core::{ClosedLoop, LoopSettings, Trapezoid};
use adaptigrip::estimators::{Lsm, LsmSettings};
use adaptigrip::plants::{
    GeneralizedObject, GeneratorSettings, SimulatedPlant, SimulationSettings,
};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use std::hint::black_box;

const STEPS: u64 = 2_000;

fn lsm_pi_generalized(c: &mut Criterion) {
    let object = GeneralizedObject::random(7, &GeneratorSettings::default());
    let mut group = c.benchmark_group("closed_loop");
    group.throughput(Throughput::Elements(STEPS));
    group.bench_function("lsm+pi generalized, 2000 steps", |b| {
        b.iter(|| {
            let plant =
                SimulatedPlant::new(Box::new(object.clone()), SimulationSettings::default())
                    .expect("default settings are valid");
            let estimator = Lsm::new(LsmSettings::default()).expect("default settings are valid");
            let controller = StiffnessScaledPi::new(PiSettings::for_period(0.01)).expect("valid");
            let settings = LoopSettings {
                duration_s: STEPS as f64 * 0.01,
                approach: None,
            };
            let mut closed_loop =
                ClosedLoop::new(plant, estimator, controller, Trapezoid::default(), settings);
            let mut last = 0.0;
            closed_loop
                .run_with(|r| last = r.force_n)
                .expect("simulation runs");
            black_box(last)
        })
    });
    group.finish();
}

criterion_group!(benches, lsm_pi_generalized);
criterion_main!(benches);
