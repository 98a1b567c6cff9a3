//! Latency of one estimator update (lsm, kalman, lstm on ONNX Runtime, lstm-native on the
//! blob `models/lstm.bin`) and of one full lstm+pi control step (plant read, LSTM update, PI
//! update, plant actuate).
//!
//! Criterion reports the median; after it, a plain timing loop prints the median and p99 of
//! single updates, which criterion's batched iterations cannot show.

use adaptigrip::controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip::core::{Controller, Plant, Sample, StiffnessEstimator, Target};
use adaptigrip::estimators::{
    Kalman, KalmanSettings, Lsm, LsmSettings, LstmEstimator, NativeLstmEstimator,
};
use adaptigrip::plants::{
    generate_sequence, GeneralizedObject, GeneratorSettings, SimulatedPlant, SimulationSettings,
};
use adaptigrip::sim::combination_spec::default_model_path;
use criterion::{criterion_group, Criterion};
use std::hint::black_box;
use std::time::Instant;

/// A realistic input stream: one open-loop sequence of the training protocol, repeated.
fn samples() -> Vec<Sample> {
    let s = generate_sequence(11, &GeneratorSettings::default());
    (0..s.len())
        .map(|i| Sample::new(s.time_s(i), s.force_n[i], s.position_mm[i]))
        .collect()
}

/// The shipped model's native blob (beside the ONNX model).
fn native_blob() -> Vec<u8> {
    std::fs::read(default_model_path().with_extension("bin")).unwrap()
}

fn estimator_updates(c: &mut Criterion) {
    let samples = samples();
    let blob = native_blob();
    let mut group = c.benchmark_group("estimator update");
    let mut bench = |name: &str, e: &mut dyn StiffnessEstimator| {
        let mut i = 0;
        group.bench_function(name, |b| {
            b.iter(|| {
                i = (i + 1) % samples.len();
                if i == 0 {
                    e.reset();
                }
                black_box(e.update(black_box(&samples[i])))
            })
        });
    };
    bench("lsm", &mut Lsm::new(LsmSettings::default()).unwrap());
    bench(
        "kalman",
        &mut Kalman::new(KalmanSettings::default()).unwrap(),
    );
    bench(
        "lstm",
        &mut LstmEstimator::load(&default_model_path()).unwrap(),
    );
    let mut native: NativeLstmEstimator = NativeLstmEstimator::from_blob(&blob).unwrap();
    bench("lstm-native", &mut native);
    group.finish();
}

fn lstm_pi_control_step(c: &mut Criterion) {
    let object = GeneralizedObject::random(5, &GeneratorSettings::default());
    let mut plant = SimulatedPlant::new(Box::new(object), SimulationSettings::default()).unwrap();
    let mut estimator = LstmEstimator::load(&default_model_path()).unwrap();
    let mut controller = StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap();
    c.bench_function("control step lstm+pi", |b| {
        b.iter(|| {
            let s = plant.read().unwrap();
            let k = estimator.update(&s);
            let v = controller.update(&s, &Target::now(3.0), k);
            plant.actuate(v).unwrap();
            black_box(v)
        })
    });
}

/// Median and p99 of single calls, timed one by one.
fn percentiles(name: &str, mut call: impl FnMut(usize)) {
    const CALLS: usize = 20_000;
    for i in 0..1000 {
        call(i);
    }
    let mut times_us: Vec<f64> = (0..CALLS)
        .map(|i| {
            let start = Instant::now();
            call(i);
            start.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    times_us.sort_by(f64::total_cmp);
    println!(
        "{name:<24} median {:>8.2} us   p99 {:>8.2} us   ({CALLS} single calls)",
        times_us[CALLS / 2],
        times_us[CALLS * 99 / 100]
    );
}

fn single_call_percentiles() {
    let samples = samples();
    println!("\nsingle-call latency");
    let mut lsm = Lsm::new(LsmSettings::default()).unwrap();
    percentiles("lsm update", |i| {
        black_box(lsm.update(&samples[i % samples.len()]));
    });
    let mut kalman = Kalman::new(KalmanSettings::default()).unwrap();
    percentiles("kalman update", |i| {
        black_box(kalman.update(&samples[i % samples.len()]));
    });
    let mut lstm = LstmEstimator::load(&default_model_path()).unwrap();
    percentiles("lstm update", |i| {
        black_box(lstm.update(&samples[i % samples.len()]));
    });
    let blob = native_blob();
    let mut native: NativeLstmEstimator = NativeLstmEstimator::from_blob(&blob).unwrap();
    percentiles("lstm-native update", |i| {
        black_box(native.update(&samples[i % samples.len()]));
    });
}

criterion_group!(benches, estimator_updates, lstm_pi_control_step);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    if !std::env::args().any(|a| a == "--list") {
        single_call_percentiles();
    }
}
