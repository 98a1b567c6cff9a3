//! [`Bench`]: a benchmark built step by step, whose outcome keeps the runs asked for.

use crate::{bench, BenchReport, Combination, SimError, SimulationResult};
use adaptigrip_plants::Scenario;
use std::sync::Mutex;

/// A benchmark of `combinations` on every object of a scenario, set up step by step: the
/// seeds, whether to keep each cell's run (for plots or your own analysis), and a progress
/// callback. [`run`](Self::run) is [`bench`](fn@crate::bench), with the kept runs collected for you (in the
/// scenario's object order, combinations in the order given).
///
/// ```
/// use adaptigrip_plants::library::builtin_scenario;
/// use adaptigrip_sim::{Bench, Combination};
///
/// let mut scenario = builtin_scenario();
/// scenario.objects.truncate(2);
/// scenario.conditions.duration_s = 8.0;
/// let combinations = Combination::parse_list("lsm+pi,fixed:5+pi").unwrap();
/// let outcome = Bench::new(&scenario, combinations).seeds(2).keep_runs().run().unwrap();
/// assert_eq!(outcome.report.rows.len(), 2 * 2);
/// assert_eq!(outcome.runs.len(), 2 * 2);
/// assert_eq!(outcome.runs[1].combo, "fixed:5+pi");
/// ```
pub struct Bench<'a> {
    scenario: &'a Scenario,
    combinations: Vec<Combination>,
    seeds: u64,
    keep_runs: bool,
    on_done: Option<&'a (dyn Fn() + Sync)>,
}

/// What a [`Bench`] gave: the report and, with [`Bench::keep_runs`], the first seed's run of
/// every cell (else empty).
#[derive(Debug, Clone)]
pub struct BenchOutcome {
    /// The table's figures.
    pub report: BenchReport,
    /// The kept runs, objects in scenario order, combinations in the order given.
    pub runs: Vec<SimulationResult>,
}

impl<'a> Bench<'a> {
    /// A benchmark of `combinations` on `scenario`, one seed, no runs kept.
    pub fn new(
        scenario: &'a Scenario,
        combinations: impl IntoIterator<Item = Combination>,
    ) -> Self {
        Self {
            scenario,
            combinations: combinations.into_iter().collect(),
            seeds: 1,
            keep_runs: false,
            on_done: None,
        }
    }

    /// Noise seeds per cell (the intervals need at least 2; compare closed-loop figures with
    /// enough seeds that they separate).
    pub fn seeds(mut self, seeds: u64) -> Self {
        self.seeds = seeds;
        self
    }

    /// Keep the first seed's run of every cell ([`BenchOutcome::runs`]).
    pub fn keep_runs(mut self) -> Self {
        self.keep_runs = true;
        self
    }

    /// Called after every run (from the worker threads), e.g. for a progress bar.
    pub fn on_progress(mut self, on_done: &'a (dyn Fn() + Sync)) -> Self {
        self.on_done = Some(on_done);
        self
    }

    /// Runs every object × combination × seed ([`bench`](fn@crate::bench)'s statistics and checks).
    pub fn run(self) -> Result<BenchOutcome, SimError> {
        let kept = Mutex::new(Vec::new());
        let keep = |run: &SimulationResult| {
            if self.keep_runs {
                // A poisoned lock only means another thread panicked; its runs are lost
                // with it, and the panic is reported by the pool.
                if let Ok(mut runs) = kept.lock() {
                    runs.push(run.clone());
                }
            }
        };
        let report = bench(
            self.scenario,
            &self.combinations,
            self.seeds,
            self.on_done.unwrap_or(&|| {}),
            &keep,
        )?;
        let mut runs = kept.into_inner().unwrap_or_default();
        let object_at = |name: &str| self.scenario.objects.iter().position(|o| o.name == name);
        let combination_at = |name: &str| self.combinations.iter().position(|c| c.name() == name);
        runs.sort_by_key(|r| (object_at(&r.object), combination_at(&r.combo)));
        Ok(BenchOutcome { report, runs })
    }
}
