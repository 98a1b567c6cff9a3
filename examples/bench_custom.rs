//! Benchmarking your own estimator against the built-in ones, with the same Table I report.
//!
//! `ema` is an estimator written here, outside the library: an exponential moving average
//! of the secant slope dF/dx over the last ten samples, taken only when the force has moved
//! enough for the slope to rise above the sensor noise. It goes into the benchmark as a
//! [`Combination`] (a name and a factory), beside the built-in `lsm+pi` and `lstm+pi`, on the
//! paper's 14 objects under the default conditions.
//!
//! Given a directory, it also writes there what `adaptigrip bench --out DIR` writes: each
//! run's trace as CSV, one comparison plot per object, `summary.svg` and `bench.json`.
//!
//! ```sh
//! cargo run --release --example bench_custom
//! cargo run --release --example bench_custom -- /tmp/bench_custom_out
//! ```

use adaptigrip::controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip::core::{Sample, StiffnessEstimator};
use adaptigrip::plants::library::builtin_scenario;
use adaptigrip::report::write_bench;
use adaptigrip::sim::{bench_table, Bench, BenchOutcome, Combination, CombinationSpec};
use std::path::PathBuf;

/// Exponential moving average of the ten-sample secant slope dF/dx, in N/mm.
struct Ema {
    /// Weight of the newest slope.
    alpha: f64,
    /// Smallest force change that counts as a slope, in N (several times the noise).
    min_force_change_n: f64,
    /// The last ten (F, x) pairs, oldest first once full.
    window: [(f64, f64); 10],
    filled: usize,
    next: usize,
    estimate_n_per_mm: f64,
}

impl Ema {
    const MIN_N_PER_MM: f64 = 0.01;
    const MAX_N_PER_MM: f64 = 20.0;

    fn new() -> Self {
        Self {
            alpha: 0.1,
            min_force_change_n: 0.15,
            window: [(0.0, 0.0); 10],
            filled: 0,
            next: 0,
            estimate_n_per_mm: 1.0,
        }
    }
}

impl StiffnessEstimator for Ema {
    fn update(&mut self, sample: &Sample) -> f64 {
        if !(sample.force_n.is_finite() && sample.position_mm.is_finite()) {
            return self.estimate_n_per_mm;
        }
        if self.filled == self.window.len() {
            // `next` is the oldest pair: the slope over the whole window.
            let (old_force_n, old_position_mm) = self.window[self.next];
            let force_change_n = sample.force_n - old_force_n;
            let position_change_mm = sample.position_mm - old_position_mm;
            let slope = force_change_n / position_change_mm;
            if force_change_n.abs() >= self.min_force_change_n && slope.is_finite() && slope > 0.0 {
                let slope = slope.clamp(Self::MIN_N_PER_MM, Self::MAX_N_PER_MM);
                self.estimate_n_per_mm += self.alpha * (slope - self.estimate_n_per_mm);
            }
        }
        self.window[self.next] = (sample.force_n, sample.position_mm);
        self.next = (self.next + 1) % self.window.len();
        self.filled = (self.filled + 1).min(self.window.len());
        self.estimate_n_per_mm
    }

    fn reset(&mut self) {
        *self = Self::new();
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let ema = Combination::new("ema+pi", |conditions| {
        let pi = StiffnessScaledPi::new(PiSettings {
            max_velocity_mm_s: conditions.max_velocity_mm_s,
            ..PiSettings::for_period(conditions.period_s)
        })?;
        Ok((Ema::new(), pi))
    });
    let mut combinations = vec![ema];
    for name in ["lsm+pi", "lstm+pi"] {
        combinations.push(name.parse::<CombinationSpec>()?.into());
    }
    let out: Option<PathBuf> = std::env::args_os().nth(1).map(PathBuf::from);
    let scenario = builtin_scenario();
    // The first seed's run of every object x combination is kept for the plots.
    let count = combinations.len();
    let BenchOutcome { report, runs } = Bench::new(&scenario, combinations).keep_runs().run()?;
    println!(
        "{} objects x {} combinations, {} s per run, noise {} N",
        scenario.objects.len(),
        count,
        scenario.conditions.duration_s,
        scenario.conditions.force_noise_n
    );
    print!("{}", bench_table(&report));
    if let Some(dir) = &out {
        write_bench(dir, &scenario, &report, &runs)?;
        println!(
            "wrote {} runs' CSVs, OBJECT.svg, summary.svg and bench.json to {}",
            runs.len(),
            dir.display()
        );
    }
    Ok(())
}
