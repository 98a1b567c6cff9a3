//! Training and validation data for the LSTM estimator (the paper's section 3 protocol).
//!
//! Each sequence is one open-loop grasp of a random generalized-stiffness object
//! ([`adaptigrip_plants::generate_sequence`]): the force F(t), the position x(t), the true
//! stiffness k(t), and the estimate k̂_E(t) of the very LSM the runtime estimator uses, so the
//! network learns to correct exactly the heuristic it will be given. Optional force noise is
//! added to the measured F before the LSM sees it.
//!
//! On disk a dataset is a directory of `.npy` files (float32, C order, shape
//! [sequences, steps]) that numpy reads directly — `{train,val}_force_n.npy`,
//! `{train,val}_position_mm.npy`, `{train,val}_lsm_n_per_mm.npy`,
//! `{train,val}_stiffness_n_per_mm.npy` — and `manifest.json`, the generator settings and
//! seed. The stored F and x are the float32 values the LSM was run on (they are rounded to
//! float32 first), so feeding them back through the Rust LSM reproduces k̂_E bit for bit.
//!
//! Every sequence's seed is derived from the dataset seed, the split and the index, so a
//! dataset is the same bytes for the same seed whatever the thread count.

use adaptigrip::controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip::core::{Controller, Plant, Sample, StiffnessEstimator, Target};
use adaptigrip::estimators::{Lsm, LsmSettings};
use adaptigrip::plants::{
    generate_sequence, GeneralizedObject, GeneratorSettings, SensorSettings, SimulatedPlant,
    SimulationSettings,
};
use anyhow::{ensure, Context};
use ndarray::Array2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal, StandardUniform};
use rayon::prelude::*;
use serde_json::json;
use std::path::Path;

/// The dataset format written into `manifest.json`.
pub const DATASET_FORMAT: &str = "adaptigrip-dataset-v1";

/// Which part of a dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Split {
    /// Training sequences.
    Train,
    /// Validation sequences (drawn independently from the same distribution).
    Val,
}

impl Split {
    /// The file-name prefix.
    pub fn prefix(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
        }
    }
}

/// What to generate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DatasetSettings {
    /// Training sequences (the paper: 8000).
    pub train: usize,
    /// Validation sequences (the paper: 2000).
    pub val: usize,
    /// Dataset seed.
    pub seed: u64,
    /// Standard deviation of the noise added to the measured force, in newtons.
    pub noise_n: f64,
    /// When set, each sequence draws its own noise level uniformly from
    /// `[noise_n, noise_n_max]`, in newtons, so one dataset teaches the network every sensor
    /// quality between a clean and a noisy one.
    pub noise_n_max: Option<f64>,
    /// Fraction of sequences recorded in closed loop (0 to 1): the stiffness-scaled PI tracks
    /// the sequence's force profile on the sequence's object through the simulated actuator and
    /// sensor, after a 2 mm/s approach, with k̂ from the LSM or from the truth scaled by a
    /// random-walk η(t). These are the signals an estimator sees when it is deployed (force
    /// steps the controller makes, position dithering under noise, the approach), which
    /// open-loop sequences never show.
    pub closed_loop_fraction: f64,
    /// The object and force-profile generator (its defaults are the paper's protocol).
    pub generator: GeneratorSettings,
    /// The LSM whose estimate is the network's physical heuristic.
    pub lsm: LsmSettings,
}

impl Default for DatasetSettings {
    fn default() -> Self {
        Self {
            train: 8000,
            val: 2000,
            seed: 1,
            noise_n: 0.0,
            noise_n_max: None,
            closed_loop_fraction: 0.0,
            generator: GeneratorSettings::default(),
            lsm: LsmSettings::default(),
        }
    }
}

/// One sequence as stored: float32 values.
#[derive(Debug, Clone, PartialEq)]
pub struct Sequence {
    /// Measured force, in N.
    pub force_n: Vec<f32>,
    /// Finger position, in mm.
    pub position_mm: Vec<f32>,
    /// The LSM estimate k̂_E, in N/mm.
    pub lsm_n_per_mm: Vec<f32>,
    /// True generalized stiffness k, in N/mm.
    pub stiffness_n_per_mm: Vec<f32>,
}

impl Sequence {
    /// The samples an estimator sees, at the stored (float32) precision.
    pub fn samples(&self, period_s: f64) -> impl Iterator<Item = Sample> + '_ {
        self.force_n
            .iter()
            .zip(&self.position_mm)
            .enumerate()
            .map(move |(i, (&f, &x))| Sample::new(i as f64 * period_s, f as f64, x as f64))
    }
}

/// The seed of sequence `index` of `split`: a SplitMix64 hash of the dataset seed, the
/// split and the index, so train and validation never share an object.
pub fn sequence_seed(seed: u64, split: Split, index: usize) -> u64 {
    let salt = match split {
        Split::Train => 0x7472_6169_6e00_0000,
        Split::Val => 0x7661_6c00_0000_0000,
    };
    let mut z = seed ^ salt ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The sequence's force-noise level: `noise_n`, or drawn from `[noise_n, noise_n_max]`.
fn noise_level(settings: &DatasetSettings, rng: &mut ChaCha8Rng) -> f64 {
    match settings.noise_n_max {
        Some(max) => {
            let u: f64 = StandardUniform.sample(rng);
            settings.noise_n + u * (max - settings.noise_n)
        }
        None => settings.noise_n,
    }
}

/// Generates one sequence from its seed.
pub fn make_sequence(sequence_seed: u64, settings: &DatasetSettings) -> Sequence {
    let open_loop = generate_sequence(sequence_seed, &settings.generator);
    let mut noise_rng = ChaCha8Rng::seed_from_u64(sequence_seed);
    noise_rng.set_stream(7);
    if settings.closed_loop_fraction > 0.0 {
        let mut mode_rng = ChaCha8Rng::seed_from_u64(sequence_seed);
        mode_rng.set_stream(9);
        let u: f64 = StandardUniform.sample(&mut mode_rng);
        if u < settings.closed_loop_fraction {
            let noise_n = noise_level(settings, &mut noise_rng);
            return closed_loop_sequence(
                sequence_seed,
                settings,
                &open_loop.force_n,
                noise_n,
                &mut mode_rng,
            );
        }
    }
    let steps = open_loop.len();
    let mut out = Sequence {
        force_n: Vec::with_capacity(steps),
        position_mm: Vec::with_capacity(steps),
        lsm_n_per_mm: Vec::with_capacity(steps),
        stiffness_n_per_mm: Vec::with_capacity(steps),
    };
    let mut lsm = Lsm::new(settings.lsm).expect("LSM settings validated by the caller");
    let noise_n = noise_level(settings, &mut noise_rng);
    for i in 0..steps {
        let noise: f64 = if noise_n > 0.0 {
            let z: f64 = StandardNormal.sample(&mut noise_rng);
            noise_n * z
        } else {
            0.0
        };
        let force = (open_loop.force_n[i] + noise) as f32;
        let position = open_loop.position_mm[i] as f32;
        let sample = Sample::new(open_loop.time_s(i), force as f64, position as f64);
        out.force_n.push(force);
        out.position_mm.push(position);
        out.lsm_n_per_mm.push(lsm.update(&sample) as f32);
        out.stiffness_n_per_mm
            .push(open_loop.stiffness_n_per_mm[i] as f32);
    }
    out
}

/// Contact force that ends the approach of a closed-loop sequence, in N (the bench's).
const CONTACT_FORCE_N: f64 = 0.5;
/// Approach speed of a closed-loop sequence, in mm/s (the bench's).
const APPROACH_MM_S: f64 = 2.0;

/// One closed-loop sequence: the PI tracks `profile_n` on the sequence's object.
fn closed_loop_sequence(
    sequence_seed: u64,
    settings: &DatasetSettings,
    profile_n: &[f64],
    noise_n: f64,
    rng: &mut ChaCha8Rng,
) -> Sequence {
    let period_s = settings.generator.period_s;
    let object = GeneralizedObject::random(sequence_seed, &settings.generator);
    let simulation = SimulationSettings {
        period_s,
        sensor: SensorSettings {
            force_noise_n: noise_n,
            ..SensorSettings::default()
        },
        // The generated object is already the equivalent object (fingertip included).
        fingertip_n_per_mm: None,
        seed: sequence_seed,
        ..SimulationSettings::default()
    };
    let mut plant = SimulatedPlant::new(Box::new(object), simulation)
        .expect("default simulation settings are valid");
    let mut lsm = Lsm::new(settings.lsm).expect("LSM settings validated by the caller");
    let mut pi = StiffnessScaledPi::new(PiSettings::for_period(period_s))
        .expect("the paper's gains are valid");
    // Half the sequences are controlled with the LSM's own estimate, half with the truth
    // scaled by a slow random walk of η in [0.6, 1.8]: the errors a learned estimator makes.
    let u: f64 = StandardUniform.sample(&mut *rng);
    let with_lsm = u < 0.5;
    let u: f64 = StandardUniform.sample(&mut *rng);
    let mut ln_eta = 0.7f64.ln() + u * (1.5f64 / 0.7).ln();
    let steps = profile_n.len();
    let mut out = Sequence {
        force_n: Vec::with_capacity(steps),
        position_mm: Vec::with_capacity(steps),
        lsm_n_per_mm: Vec::with_capacity(steps),
        stiffness_n_per_mm: Vec::with_capacity(steps),
    };
    let mut contact_step = None;
    for i in 0..steps {
        let sample = plant.read().expect("a simulated plant reads");
        // Stored at float32, as the network and the runtime see it.
        let force = sample.force_n as f32;
        let position = sample.position_mm as f32;
        let stored = Sample::new(sample.time_s, force as f64, position as f64);
        let k_e = lsm.update(&stored);
        let truth = sample.true_stiffness_n_per_mm.unwrap_or(k_e);
        out.force_n.push(force);
        out.position_mm.push(position);
        out.lsm_n_per_mm.push(k_e as f32);
        out.stiffness_n_per_mm.push(truth as f32);
        if contact_step.is_none() && stored.force_n >= CONTACT_FORCE_N {
            contact_step = Some(i);
        }
        let z: f64 = StandardNormal.sample(&mut *rng);
        ln_eta = (ln_eta + 0.02 * z).clamp((0.6f64).ln(), (1.8f64).ln());
        let velocity = match contact_step {
            None => APPROACH_MM_S,
            Some(c) => {
                let k_hat = if with_lsm { k_e } else { ln_eta.exp() * truth };
                let target = profile_n[(i - c).min(steps - 1)];
                pi.update(&stored, &Target::now(target), k_hat)
            }
        };
        if plant.actuate(velocity).is_err() {
            // Only a non-finite command is refused; hold still instead.
            let _ = plant.actuate(0.0);
        }
    }
    out
}

/// Generates `count` sequences of `split` in parallel, in index order.
pub fn make_split(
    settings: &DatasetSettings,
    split: Split,
    count: usize,
    on_done: &(dyn Fn() + Sync),
) -> Vec<Sequence> {
    (0..count)
        .into_par_iter()
        .map(|i| {
            let s = make_sequence(sequence_seed(settings.seed, split, i), settings);
            on_done();
            s
        })
        .collect()
}

fn stack(sequences: &[Sequence], field: Field) -> anyhow::Result<Array2<f32>> {
    let steps = sequences.first().map(|s| field(s).len()).unwrap_or(0);
    let mut flat = Vec::with_capacity(sequences.len() * steps);
    for s in sequences {
        ensure!(field(s).len() == steps, "sequences of unequal length");
        flat.extend_from_slice(field(s));
    }
    Ok(Array2::from_shape_vec((sequences.len(), steps), flat)?)
}

/// Picks one array of a sequence.
type Field = fn(&Sequence) -> &Vec<f32>;

/// The four arrays of a split, by file stem.
const FIELDS: [(&str, Field); 4] = [
    ("force_n", |s| &s.force_n),
    ("position_mm", |s| &s.position_mm),
    ("lsm_n_per_mm", |s| &s.lsm_n_per_mm),
    ("stiffness_n_per_mm", |s| &s.stiffness_n_per_mm),
];

fn lsm_json(lsm: &LsmSettings) -> serde_json::Value {
    json!({
        "window": lsm.window,
        "hold_threshold_n": lsm.hold_threshold_n,
        "min_force_span_n": lsm.min_force_span_n,
        "min_stiffness_n_per_mm": lsm.min_stiffness_n_per_mm,
        "max_stiffness_n_per_mm": lsm.max_stiffness_n_per_mm,
        "initial_stiffness_n_per_mm": lsm.initial_stiffness_n_per_mm,
    })
}

/// Writes a whole dataset into `dir` and returns its manifest.
pub fn write_dataset(
    dir: &Path,
    settings: &DatasetSettings,
    on_done: &(dyn Fn() + Sync),
) -> anyhow::Result<serde_json::Value> {
    settings.generator.validate()?;
    settings.lsm.validate()?;
    ensure!(
        settings.noise_n.is_finite() && settings.noise_n >= 0.0,
        "--noise-n must be a finite number >= 0, got {}",
        settings.noise_n
    );
    ensure!(
        (0.0..=1.0).contains(&settings.closed_loop_fraction),
        "--closed-loop-fraction must be in [0, 1], got {}",
        settings.closed_loop_fraction
    );
    if let Some(max) = settings.noise_n_max {
        ensure!(
            max.is_finite() && max >= settings.noise_n,
            "--noise-n-max must be a finite number >= --noise-n ({}), got {max}",
            settings.noise_n
        );
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    for (split, count) in [(Split::Train, settings.train), (Split::Val, settings.val)] {
        let sequences = make_split(settings, split, count, on_done);
        for (stem, field) in FIELDS {
            let path = dir.join(format!("{}_{stem}.npy", split.prefix()));
            let array = stack(&sequences, field)?;
            ndarray_npy::write_npy(&path, &array)
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
    }
    let manifest = json!({
        "format": DATASET_FORMAT,
        "seed": settings.seed,
        "train": settings.train,
        "val": settings.val,
        "steps": settings.generator.steps(),
        "period_s": settings.generator.period_s,
        "noise_n": settings.noise_n,
        "noise_n_max": settings.noise_n_max,
        "closed_loop_fraction": settings.closed_loop_fraction,
        "generator": settings.generator,
        "lsm": lsm_json(&settings.lsm),
        "sequence_seed": "splitmix64(seed ^ split_salt ^ index * 0x9E3779B97F4A7C15)",
        "dtype": "float32",
    });
    let path = dir.join("manifest.json");
    std::fs::write(&path, serde_json::to_string_pretty(&manifest)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(manifest)
}

/// Reads one split of a dataset written by [`write_dataset`], checking shapes.
pub fn read_split(dir: &Path, split: Split) -> anyhow::Result<(serde_json::Value, Vec<Sequence>)> {
    let manifest_path = dir.join("manifest.json");
    let manifest: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&manifest_path)
            .with_context(|| format!("cannot read {}", manifest_path.display()))?,
    )
    .with_context(|| format!("{} is not JSON", manifest_path.display()))?;
    ensure!(
        manifest["format"] == DATASET_FORMAT,
        "{}: format is {}, expected {DATASET_FORMAT}",
        manifest_path.display(),
        manifest["format"]
    );
    let mut arrays = Vec::new();
    for (stem, _) in FIELDS {
        let path = dir.join(format!("{}_{stem}.npy", split.prefix()));
        let a: Array2<f32> = ndarray_npy::read_npy(&path)
            .with_context(|| format!("cannot read {} as a float32 2-D array", path.display()))?;
        arrays.push(a);
    }
    let shape = arrays[0].dim();
    for (a, (stem, _)) in arrays.iter().zip(FIELDS) {
        ensure!(
            a.dim() == shape,
            "{}_{stem}.npy has shape {:?}, expected {:?}",
            split.prefix(),
            a.dim(),
            shape
        );
    }
    let row = |a: &Array2<f32>, i: usize| a.row(i).to_vec();
    let sequences = (0..shape.0)
        .map(|i| Sequence {
            force_n: row(&arrays[0], i),
            position_mm: row(&arrays[1], i),
            lsm_n_per_mm: row(&arrays[2], i),
            stiffness_n_per_mm: row(&arrays[3], i),
        })
        .collect();
    Ok((manifest, sequences))
}

/// The paper's estimator loss of one sequence: mean over steps of η² + 1/η² − 2,
/// η = k̂ / k.
///
/// ```
/// let l = adaptigrip::dataset::sequence_loss(&[2.0, 1.0], &[1.0, 1.0]);
/// assert!((l - 1.125).abs() < 1e-12); // (4 + 0.25 - 2 + 0) / 2
/// ```
pub fn sequence_loss(estimates_n_per_mm: &[f64], truth_n_per_mm: &[f64]) -> f64 {
    let n = estimates_n_per_mm.len().min(truth_n_per_mm.len()).max(1) as f64;
    estimates_n_per_mm
        .iter()
        .zip(truth_n_per_mm)
        .map(|(k_hat, k)| {
            let eta = k_hat / k;
            eta * eta + 1.0 / (eta * eta) - 2.0
        })
        .sum::<f64>()
        / n
}

#[cfg(test)]
mod tests {
    use super::*;

    fn closed(seed: u64) -> Sequence {
        let settings = DatasetSettings {
            closed_loop_fraction: 1.0,
            noise_n: 0.01,
            ..DatasetSettings::default()
        };
        make_sequence(seed, &settings)
    }

    /// A closed-loop sequence is reproducible, finite, and its force follows the profile the
    /// PI tracked (after the approach), unlike the open-loop sequence's exact profile.
    #[test]
    fn closed_loop_sequences_track_their_profile() {
        let settings = DatasetSettings::default();
        for seed in [3u64, 11, 29] {
            let a = closed(seed);
            assert_eq!(a, closed(seed));
            assert!(a
                .force_n
                .iter()
                .chain(&a.position_mm)
                .all(|v| v.is_finite()));
            assert!(a.stiffness_n_per_mm.iter().all(|&k| k > 0.0));
            let open = make_sequence(seed, &settings);
            assert_ne!(a.force_n, open.force_n);
            // The last half: the PI has long caught up with the profile.
            let half = a.force_n.len() / 2;
            let profile = generate_sequence(seed, &settings.generator).force_n;
            let contact = a
                .force_n
                .iter()
                .position(|&f| f as f64 >= CONTACT_FORCE_N)
                .unwrap();
            let err: f64 = (half..a.force_n.len())
                .map(|i| {
                    (a.force_n[i] as f64 - profile[(i - contact).min(profile.len() - 1)]).abs()
                })
                .sum::<f64>()
                / half as f64;
            assert!(err < 0.3, "seed {seed}: mean tracking error {err} N");
        }
    }

    #[test]
    fn the_fraction_must_be_a_probability() {
        let settings = DatasetSettings {
            closed_loop_fraction: 1.5,
            train: 1,
            val: 1,
            ..DatasetSettings::default()
        };
        let dir = tempfile::tempdir().unwrap();
        let e = write_dataset(dir.path(), &settings, &|| {}).unwrap_err();
        assert!(e.to_string().contains("--closed-loop-fraction"), "{e}");
    }
}
