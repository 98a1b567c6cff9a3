//! Latency of one `Mpc::update` (default settings, N = 20) along a realistic closed-loop
//! trajectory: the benchmark's trapezoid 1 N -> 6 N (2 s rise, hold, fall, hold) with its
//! preview, on a linear object of 0.5 N/mm with 0.02 N force noise, and a stiffness estimate
//! that is 10 % high and wanders by ±20 %.
//!
//! A period costs one of two very different amounts: the closed-form plan (no bound active,
//! microseconds) or a clarabel solve (a bound active, a fraction of a millisecond). So each
//! path is benched on its own, on a fixed input that takes it every time, beside the mixed
//! trajectory. Criterion reports the medians; after it, a plain timing loop prints the median
//! and p99 of single updates along the trajectory, split by the path each took, which
//! criterion's batched iterations cannot show.

use adaptigrip_controllers::{Mpc, MpcSettings};
use adaptigrip_core::{Controller, Sample, Target};
use criterion::{criterion_group, Criterion};
use std::hint::black_box;
use std::time::Instant;

const T_S: f64 = 0.01;
const STIFFNESS_N_PER_MM: f64 = 0.5;
const NOISE_N: f64 = 0.02;

fn trapezoid(t: f64) -> f64 {
    let t = t % 8.0;
    match t {
        t if t < 2.0 => 1.0 + 2.5 * t,
        t if t < 4.0 => 6.0,
        t if t < 6.0 => 6.0 - 2.5 * (t - 4.0),
        _ => 1.0,
    }
}

/// The closed loop around the controller: an ideal finger on a noisy linear object.
struct Loop {
    mpc: Mpc,
    position_mm: f64,
    step: usize,
    rng: u64,
    preview_n: Vec<f64>,
}

impl Loop {
    fn new() -> Self {
        let mpc = Mpc::new(MpcSettings::default()).unwrap();
        let preview_n = vec![0.0; mpc.preview_steps()];
        Self {
            mpc,
            position_mm: 1.0 / STIFFNESS_N_PER_MM,
            step: 0,
            rng: 0x9E37_79B9_7F4A_7C15,
            preview_n,
        }
    }

    /// Roughly normal noise of unit deviation (a sum of 12 uniforms, xorshift64).
    fn noise(&mut self) -> f64 {
        let mut sum = 0.0;
        for _ in 0..12 {
            self.rng ^= self.rng << 13;
            self.rng ^= self.rng >> 7;
            self.rng ^= self.rng << 17;
            sum += (self.rng >> 11) as f64 / (1u64 << 53) as f64;
        }
        sum - 6.0
    }

    /// This period's sample, stiffness estimate and target (filling the preview).
    fn inputs(&mut self) -> (Sample, f64, f64) {
        let t = self.step as f64 * T_S;
        for (i, p) in self.preview_n.iter_mut().enumerate() {
            *p = trapezoid(t + (i + 1) as f64 * T_S);
        }
        let force = STIFFNESS_N_PER_MM * self.position_mm + NOISE_N * self.noise();
        let estimate = STIFFNESS_N_PER_MM * (1.1 + 0.2 * (0.7 * t).sin());
        (
            Sample::new(t, force, self.position_mm),
            estimate,
            trapezoid(t),
        )
    }

    fn actuate(&mut self, velocity_mm_s: f64) {
        self.position_mm += velocity_mm_s * T_S;
        self.step += 1;
    }

    fn control_step(&mut self) -> f64 {
        let (sample, k, force_n) = self.inputs();
        let target = Target {
            force_n,
            preview_n: &self.preview_n,
        };
        let v = self.mpc.update(black_box(&sample), &target, black_box(k));
        self.actuate(v);
        v
    }
}

fn mpc_update(c: &mut Criterion) {
    let mut l = Loop::new();
    c.bench_function("mpc update (N = 20, trapezoid, k = 0.5 N/mm)", |b| {
        b.iter(|| black_box(l.control_step()))
    });
    // From rest, each period: 0.1 N short needs 20 mm/s (no bound active, the closed form);
    // 4 N short needs more than dv_max = 50 mm/s at once (clarabel).
    for (path, force_n, expected_qp_solves) in [("closed-form", 1.9, 0), ("clarabel", 2.0, 1)] {
        let mut mpc = Mpc::new(MpcSettings::default()).unwrap();
        let preview = vec![if path == "clarabel" { 6.0 } else { 2.0 }; mpc.preview_steps()];
        let target = Target {
            force_n: preview[0],
            preview_n: &preview,
        };
        let sample = Sample::new(0.0, force_n, 2.0);
        mpc.update(&sample, &target, 1.0);
        assert_eq!(mpc.qp_solves(), expected_qp_solves, "{path} bench input");
        c.bench_function(
            &format!("mpc update, {path} path (N = 20, from rest)"),
            |b| {
                b.iter(|| {
                    mpc.reset();
                    black_box(mpc.update(black_box(&sample), &target, black_box(1.0)))
                })
            },
        );
    }
}

/// Median and p99 of single updates, timed one by one (plant and preview outside the timing).
fn single_call_percentiles() {
    const CALLS: usize = 20_000;
    let mut l = Loop::new();
    for _ in 0..1000 {
        l.control_step();
    }
    // (latency in µs, whether clarabel solved) of each call.
    let timed: Vec<(f64, bool)> = (0..CALLS)
        .map(|_| {
            let (sample, k, force_n) = l.inputs();
            let target = Target {
                force_n,
                preview_n: &l.preview_n,
            };
            let solves_before = l.mpc.qp_solves();
            let start = Instant::now();
            let v = l.mpc.update(black_box(&sample), &target, black_box(k));
            let elapsed = start.elapsed();
            l.actuate(black_box(v));
            (
                elapsed.as_secs_f64() * 1e6,
                l.mpc.qp_solves() > solves_before,
            )
        })
        .collect();
    println!(
        "\nsingle-call latency along the trajectory ({CALLS} calls, {} fallbacks)",
        l.mpc.fallbacks()
    );
    for (path, clarabel) in [
        ("all periods", None),
        ("closed-form", Some(false)),
        ("clarabel", Some(true)),
    ] {
        let mut times_us: Vec<f64> = timed
            .iter()
            .filter(|(_, c)| clarabel.is_none_or(|want| *c == want))
            .map(|(t, _)| *t)
            .collect();
        if times_us.is_empty() {
            println!("{path:<12} no calls");
            continue;
        }
        times_us.sort_by(f64::total_cmp);
        let n = times_us.len();
        println!(
            "{path:<12} median {:>8.2} us   p99 {:>8.2} us   ({n} calls)",
            times_us[n / 2],
            times_us[n * 99 / 100],
        );
    }
}

criterion_group!(benches, mpc_update);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    if !std::env::args().any(|a| a == "--list") {
        single_call_percentiles();
    }
}
