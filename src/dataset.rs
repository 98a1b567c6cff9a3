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
//! `{train,val}_stiffness_n_per_mm.npy` — the LSTM's raw input features of every step
//! (`{train,val}_features.npy`, float32 [sequences, steps, 13], the feature set
//! [`DATASET_FEATURES`] computed by the estimators' own front end, so the training side never
//! reimplements them), and `manifest.json`, the generator settings, seed and feature
//! version. The stored F and x are the float32 values the LSM was run on (they are rounded
//! to float32 first), so feeding them back through the Rust LSM reproduces k̂_E bit for bit.
//!
//! Every sequence's seed is derived from the dataset seed, the split and the index, so a
//! dataset is the same bytes for the same seed whatever the thread count.

use adaptigrip::controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip::core::{Controller, Plant, Sample, StiffnessEstimator, Target};
use adaptigrip::estimators::{FeatureNormalization, FeatureSet, Lsm, LsmSettings, LstmFrontEnd};
use adaptigrip::plants::scenario::Conditions;
use adaptigrip::plants::{
    generate_sequence, Axis, Family, GeneralizedObject, GeneratorSettings, ModelSpec, ObjectModel,
    ObjectSpec, SensorSettings, SequenceFamilies, SimulatedPlant, SimulationSettings,
};
use adaptigrip::sim::{Combination, Combo, EstimatorKind};
use anyhow::{ensure, Context};
use ndarray::{Array2, Array3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal, StandardUniform};
use rayon::prelude::*;
use serde_json::json;
use std::path::Path;

/// The dataset format written into `manifest.json`.
pub const DATASET_FORMAT: &str = "adaptigrip-dataset-v3";
/// The formats [`read_split`] reads: v1 lacks the features file (which it does not read),
/// v1 and v2 the families file (their sequences are all of the paper families).
pub const READABLE_DATASET_FORMATS: [&str; 3] = [
    "adaptigrip-dataset-v1",
    "adaptigrip-dataset-v2",
    DATASET_FORMAT,
];
/// The code a families file stores for an axis that does not apply to a sequence (the law
/// and drift of a sequence on a physical object).
pub const NO_FAMILY: u8 = u8::MAX;
/// The feature set a dataset's features file holds.
pub const DATASET_FEATURES: FeatureSet = FeatureSet::V2;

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
    /// Fraction of sequences (0 to 1) recorded with no force noise at all, whatever
    /// `noise_n` and `noise_n_max` say: a noise-free sensor is a condition of its own (the
    /// noise-level feature sits at its floor), which a noise level drawn from a range reaches
    /// almost never. The draw has its own random stream, so 0 leaves every sequence as it was.
    pub noise_free_fraction: f64,
    /// Fraction of sequences recorded in closed loop (0 to 1): the stiffness-scaled PI tracks
    /// the sequence's force profile on the sequence's object through the simulated actuator and
    /// sensor, after a 2 mm/s approach, with k̂ from the LSM or from the truth scaled by a
    /// random-walk η(t). These are the signals an estimator sees when it is deployed (force
    /// steps the controller makes, position dithering under noise, the approach), which
    /// open-loop sequences never show.
    pub closed_loop_fraction: f64,
    /// Fraction of the closed-loop sequences (0 to 1) whose object is a random physical model
    /// behind the 8 N/mm fingertip ([`random_physical_object`]: linear, Hertz, Kelvin-Voigt,
    /// standard linear solid, Burgers, elasto-plastic or piecewise stiffening) instead of the
    /// sequence's generalized-stiffness object. These are the mechanics of the built-in object
    /// library (creep, plastic set, stiffness kinks, damping that reads as stiffness while the
    /// finger moves), which the generalized model describes only through its k(F, t); an
    /// estimator trained on the generalized objects alone meets them first when deployed. The
    /// draw has its own random stream, so 0 leaves every sequence as it was.
    pub physical_fraction: f64,
    /// An estimator whose own k̂ drives the PI of a fraction of the closed-loop sequences
    /// (`gen-data --loop-estimator`), instead of the LSM or the scaled truth: the states that
    /// estimator's errors lead the loop into (an overshoot after an underestimate at contact,
    /// a limit cycle at a stiffness kink), which it never meets in sequences driven by another
    /// estimate. Training a network on sequences driven by its previous version is one round
    /// of imitation learning on its own state distribution (DAgger); the labels stay the
    /// plant's truth.
    pub loop_estimator: Option<&'static LoopEstimator>,
    /// Fraction of the closed-loop sequences (0 to 1) whose target starts at a first target
    /// drawn from [[`CONTACT_FORCE_N`], [`MAX_FIRST_TARGET_N`]] and blends linearly into the
    /// profile ([`ContactStep`]). The generator's profiles start near 0.1 N, below the 0.5 N
    /// that ends the approach, so without it the first step after contact always retracts;
    /// a grasp's first target is usually above the contact force (the bench's is 1 N), and
    /// the step up to it is a state the network never saw. The draw has its own random
    /// stream, so 0 leaves every sequence as it was.
    pub contact_step_fraction: f64,
    /// The object and force-profile generator (its defaults are the paper's protocol).
    pub generator: GeneratorSettings,
    /// The LSM whose estimate is the network's physical heuristic.
    pub lsm: LsmSettings,
}

/// The most sequences a split may have (the whole split is held in memory, 32 kB a
/// sequence at the paper's 2000 steps).
pub const MAX_SEQUENCES: usize = 100_000;
/// The largest force-noise standard deviation a dataset may be made with, in N (the forces
/// are at most 10 N; the bench's sensor noise is 0.02 N).
pub const MAX_NOISE_N: f64 = 1.0;

impl DatasetSettings {
    /// Checks every setting (the messages name the `gen-data` flags): at least one training
    /// and one validation sequence, at most [`MAX_SEQUENCES`] each, noise levels in
    /// [0, [`MAX_NOISE_N`]], a closed-loop fraction in [0, 1], valid generator and LSM.
    pub fn validate(&self) -> anyhow::Result<()> {
        for (flag, count) in [("--train", self.train), ("--val", self.val)] {
            ensure!(
                (1..=MAX_SEQUENCES).contains(&count),
                "{flag} must be 1 to {MAX_SEQUENCES} sequences, got {count} (a dataset needs both splits)"
            );
        }
        ensure!(
            self.noise_n.is_finite() && (0.0..=MAX_NOISE_N).contains(&self.noise_n),
            "--noise-n must be a number in [0, {MAX_NOISE_N}] N, got {:e}",
            self.noise_n
        );
        if let Some(max) = self.noise_n_max {
            ensure!(
                max.is_finite() && max >= self.noise_n && max <= MAX_NOISE_N,
                "--noise-n-max must be a number in [--noise-n ({}), {MAX_NOISE_N}] N, got {max:e}",
                self.noise_n
            );
        }
        for (flag, fraction) in [
            ("--noise-free-fraction", self.noise_free_fraction),
            ("--closed-loop-fraction", self.closed_loop_fraction),
            ("--physical-fraction", self.physical_fraction),
            ("--contact-step-fraction", self.contact_step_fraction),
        ] {
            ensure!(
                (0.0..=1.0).contains(&fraction),
                "{flag} must be in [0, 1], got {fraction:e}"
            );
        }
        ensure!(
            self.loop_estimator.is_none() || self.closed_loop_fraction > 0.0,
            "--loop-estimator drives closed-loop sequences, and --closed-loop-fraction is 0"
        );
        self.generator.validate()?;
        self.lsm.validate()?;
        Ok(())
    }
}

impl Default for DatasetSettings {
    fn default() -> Self {
        Self {
            train: 8000,
            val: 2000,
            seed: 1,
            noise_n: 0.0,
            noise_n_max: None,
            noise_free_fraction: 0.0,
            closed_loop_fraction: 0.0,
            physical_fraction: 0.0,
            loop_estimator: None,
            contact_step_fraction: 0.0,
            generator: GeneratorSettings::default(),
            lsm: LsmSettings::default(),
        }
    }
}

/// The estimator of [`DatasetSettings::loop_estimator`]: a built-in estimator by name (as
/// in a combination: `lstm:PATH`, `lsm`, `kalman`, `fixed:K`, `oracle:ETA`; an LSTM runs on
/// the native network), a fresh one for every sequence it drives.
#[derive(Clone)]
pub struct LoopEstimator {
    name: String,
    fraction: f64,
    combination: Combination,
    conditions: Conditions,
}

impl LoopEstimator {
    /// The estimator `name` for a fraction `fraction` (0 to 1) of the closed-loop sequences at
    /// control period `period_s`; it is built once here, so a bad name or model file is
    /// refused before any sequence is made (the messages name the `gen-data` flags).
    pub fn new(name: &str, fraction: f64, period_s: f64) -> anyhow::Result<Self> {
        ensure!(
            (0.0..=1.0).contains(&fraction),
            "--loop-estimator-fraction must be in [0, 1], got {fraction:e}"
        );
        let combo: Combo = format!("{name}+pi")
            .parse()
            .map_err(|e| anyhow::anyhow!("--loop-estimator {name}: {e}"))?;
        ensure!(
            combo.estimator != EstimatorKind::None,
            "--loop-estimator {name}: a sequence needs a stiffness estimate to scale the PI"
        );
        let combination = Combination::with_native_lstm(combo)
            .map_err(|e| anyhow::anyhow!("--loop-estimator {name}: {e}"))?;
        let conditions = Conditions {
            period_s,
            ..Conditions::default()
        };
        combination
            .build(&conditions)
            .map_err(|e| anyhow::anyhow!("--loop-estimator {name}: {e}"))?;
        Ok(Self {
            name: name.to_owned(),
            fraction,
            combination,
            conditions,
        })
    }

    /// The estimator's name, as given.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The fraction of the closed-loop sequences it drives.
    pub fn fraction(&self) -> f64 {
        self.fraction
    }

    /// A fresh estimator.
    fn build(&self) -> Box<dyn StiffnessEstimator + Send> {
        let (estimator, _) = self
            .combination
            .build(&self.conditions)
            // The same factory on the same (leaked, shared) model bytes built one in `new`.
            .expect("the loop estimator was built once when it was made");
        estimator
    }
}

impl std::fmt::Debug for LoopEstimator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoopEstimator")
            .field("name", &self.name)
            .field("fraction", &self.fraction)
            .finish()
    }
}

impl PartialEq for LoopEstimator {
    fn eq(&self, other: &Self) -> bool {
        self.name == other.name && self.fraction == other.fraction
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
    /// The generator families the sequence was drawn from, one per axis that applies (a
    /// physical object has no law or drift family), in axis order.
    pub families: Vec<Family>,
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

/// The sequence's force-noise level: 0 for the `noise_free_fraction` of sequences (drawn
/// from stream 11 of the sequence seed), else `noise_n` or a level drawn from
/// `[noise_n, noise_n_max]`. `rng` is drawn from in both cases, so the noisy sequences are
/// the same whatever the fraction.
fn noise_level(settings: &DatasetSettings, sequence_seed: u64, rng: &mut ChaCha8Rng) -> f64 {
    let level = match settings.noise_n_max {
        Some(max) => {
            let u: f64 = StandardUniform.sample(rng);
            settings.noise_n + u * (max - settings.noise_n)
        }
        None => settings.noise_n,
    };
    if settings.noise_free_fraction > 0.0 {
        let mut free_rng = ChaCha8Rng::seed_from_u64(sequence_seed);
        free_rng.set_stream(11);
        let u: f64 = StandardUniform.sample(&mut free_rng);
        if u < settings.noise_free_fraction {
            return 0.0;
        }
    }
    level
}

/// Generates one sequence from its seed.
pub fn make_sequence(sequence_seed: u64, settings: &DatasetSettings) -> Sequence {
    let open_loop = generate_sequence(sequence_seed, &settings.generator);
    let families =
        SequenceFamilies::draw(sequence_seed, settings.generator.sanitized().families).as_array();
    let mut noise_rng = ChaCha8Rng::seed_from_u64(sequence_seed);
    noise_rng.set_stream(7);
    if settings.closed_loop_fraction > 0.0 {
        let mut mode_rng = ChaCha8Rng::seed_from_u64(sequence_seed);
        mode_rng.set_stream(9);
        let u: f64 = StandardUniform.sample(&mut mode_rng);
        if u < settings.closed_loop_fraction {
            let noise_n = noise_level(settings, sequence_seed, &mut noise_rng);
            return closed_loop_sequence(
                sequence_seed,
                settings,
                (&open_loop.force_n, families),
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
        families: families.to_vec(),
    };
    let mut lsm = Lsm::new(settings.lsm).expect("LSM settings validated by the caller");
    let noise_n = noise_level(settings, sequence_seed, &mut noise_rng);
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
pub const CONTACT_FORCE_N: f64 = 0.5;
/// Approach speed of a closed-loop sequence, in mm/s (the bench's).
const APPROACH_MM_S: f64 = 2.0;

/// Highest first target of a [`ContactStep`], in N.
pub const MAX_FIRST_TARGET_N: f64 = 3.0;

/// The start of a closed-loop sequence's target ([`DatasetSettings::contact_step_fraction`]):
/// `first_target_n` at contact, blending linearly into the profile over `blend_steps`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactStep {
    /// The target at contact, in N.
    pub first_target_n: f64,
    /// Steps over which the offset to the profile falls to 0.
    pub blend_steps: usize,
}

impl ContactStep {
    /// The contact step of the sequence `sequence_seed`, if it has one (its own random stream,
    /// 19): a first target uniform in [[`CONTACT_FORCE_N`], [`MAX_FIRST_TARGET_N`]] and a blend
    /// over 20 to 400 steps.
    pub fn draw(sequence_seed: u64, settings: &DatasetSettings) -> Option<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(sequence_seed);
        rng.set_stream(19);
        let u: f64 = StandardUniform.sample(&mut rng);
        if u >= settings.contact_step_fraction {
            return None;
        }
        let u: f64 = StandardUniform.sample(&mut rng);
        let v: f64 = StandardUniform.sample(&mut rng);
        Some(Self {
            first_target_n: CONTACT_FORCE_N + u * (MAX_FIRST_TARGET_N - CONTACT_FORCE_N),
            blend_steps: 20 + (v * 380.0) as usize,
        })
    }

    /// The target `steps_since_contact` steps after contact, for `profile_n`.
    pub fn target_n(&self, profile_n: &[f64], steps_since_contact: usize) -> f64 {
        let profile = profile_n[steps_since_contact.min(profile_n.len() - 1)];
        let left = 1.0 - steps_since_contact as f64 / self.blend_steps as f64;
        profile + (self.first_target_n - profile_n[0]) * left.max(0.0)
    }
}

/// True contact force below which a physical object's stiffness label holds its last value
/// from firmer contact, in N. Off the object, or barely touching a Hertz contact, the true
/// stiffness falls toward 0 where no estimator can see it (the force is below the sensor
/// noise), and such labels would dominate the loss (3.9 % of the steps of physical sequences,
/// 87 % of a trained network's loss there).
const LABEL_CONTACT_FORCE_N: f64 = 0.05;

/// One closed-loop sequence: the PI tracks `profile_n` on the sequence's object.
fn closed_loop_sequence(
    sequence_seed: u64,
    settings: &DatasetSettings,
    (profile_n, families): (&[f64], [Family; 4]),
    noise_n: f64,
    rng: &mut ChaCha8Rng,
) -> Sequence {
    let period_s = settings.generator.period_s;
    let mut physical_rng = ChaCha8Rng::seed_from_u64(sequence_seed);
    physical_rng.set_stream(13);
    let u: f64 = StandardUniform.sample(&mut physical_rng);
    let physical = u < settings.physical_fraction;
    let (object, fingertip_n_per_mm): (Box<dyn ObjectModel>, _) = if physical {
        let spec = random_physical_object(&mut physical_rng);
        let model = spec
            .build()
            .expect("random_physical_object draws inside the documented ranges");
        (model, SimulationSettings::default().fingertip_n_per_mm)
    } else {
        // The generated object is already the equivalent object (fingertip included).
        let object = GeneralizedObject::random(sequence_seed, &settings.generator);
        (Box::new(object), None)
    };
    let simulation = SimulationSettings {
        period_s,
        sensor: SensorSettings {
            force_noise_n: noise_n,
            ..SensorSettings::default()
        },
        fingertip_n_per_mm,
        seed: sequence_seed,
        ..SimulationSettings::default()
    };
    let mut plant =
        SimulatedPlant::new(object, simulation).expect("default simulation settings are valid");
    let mut lsm = Lsm::new(settings.lsm).expect("LSM settings validated by the caller");
    let mut pi = StiffnessScaledPi::new(PiSettings::for_period(period_s))
        .expect("the paper's gains are valid");
    // Half the sequences are controlled with the LSM's own estimate, half with the truth
    // scaled by a slow random walk of η in [0.6, 1.8]: the errors a learned estimator makes.
    let u: f64 = StandardUniform.sample(&mut *rng);
    let with_lsm = u < 0.5;
    let u: f64 = StandardUniform.sample(&mut *rng);
    let mut ln_eta = 0.7f64.ln() + u * (1.5f64 / 0.7).ln();
    // The loop estimator's draw has its own stream, so without one every sequence is as it was.
    let mut loop_rng = ChaCha8Rng::seed_from_u64(sequence_seed);
    loop_rng.set_stream(17);
    let u: f64 = StandardUniform.sample(&mut loop_rng);
    let mut driver = settings
        .loop_estimator
        .filter(|l| u < l.fraction)
        .map(LoopEstimator::build);
    let first_target = ContactStep::draw(sequence_seed, settings);
    let steps = profile_n.len();
    let mut out = Sequence {
        force_n: Vec::with_capacity(steps),
        position_mm: Vec::with_capacity(steps),
        lsm_n_per_mm: Vec::with_capacity(steps),
        stiffness_n_per_mm: Vec::with_capacity(steps),
        // A physical object is drawn from no law and no drift family.
        families: families
            .into_iter()
            .filter(|f| !physical || describes_physical(*f))
            .collect(),
    };
    let mut contact_step = None;
    let mut held_truth = None;
    for i in 0..steps {
        let sample = plant.read().expect("a simulated plant reads");
        // Stored at float32, as the network and the runtime see it.
        let force = sample.force_n as f32;
        let position = sample.position_mm as f32;
        let stored = Sample::new(sample.time_s, force as f64, position as f64);
        let k_e = lsm.update(&stored);
        // The driver sees every sample from the approach on, as in a benchmark run.
        let driven_k_hat = driver.as_mut().map(|d| d.update(&sample));
        let mut truth = sample.true_stiffness_n_per_mm.unwrap_or(k_e);
        if physical {
            truth = physical_label(
                truth,
                plant.true_force_n(),
                &settings.generator,
                &mut held_truth,
            );
        }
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
                let k_hat = match driven_k_hat {
                    Some(k) => k,
                    None if with_lsm => k_e,
                    None => ln_eta.exp() * truth,
                };
                let target = match &first_target {
                    Some(step) => step.target_n(profile_n, i - c),
                    None => profile_n[(i - c).min(steps - 1)],
                };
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

/// The stiffness label of a physical sequence's step: the plant's truth held to the
/// generator's stiffness range, the range the network's output spans (a generalized object's
/// stiffness is drawn inside it; a physical model's falls below it at a Hertz contact's first
/// touch or in plastic flow, a loss the network could not reduce), and while the true force
/// is below [`LABEL_CONTACT_FORCE_N`] the last label from firmer contact (`held`).
fn physical_label(
    truth_n_per_mm: f64,
    true_force_n: f64,
    generator: &GeneratorSettings,
    held: &mut Option<f64>,
) -> f64 {
    let clamped = truth_n_per_mm.clamp(
        generator.min_stiffness_n_per_mm,
        generator.max_stiffness_n_per_mm,
    );
    if true_force_n >= LABEL_CONTACT_FORCE_N {
        *held = Some(clamped);
        clamped
    } else {
        held.unwrap_or(clamped)
    }
}

/// `lo * (hi / lo)^u`, u uniform in [0, 1): a scale parameter drawn evenly over its decades.
fn log_uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    let u: f64 = StandardUniform.sample(rng);
    lo * (hi / lo).powf(u)
}

/// A random object of one of the physical families of the built-in library, each family
/// equally likely, its parameters drawn log-uniformly over ranges that span the library's
/// objects by a factor of several on either side (so a built-in object is one point of a
/// family, never the family itself). Dashpots are drawn through their time constants, so a
/// soft spring never meets a dashpot that would dominate it (the sampled period sees a
/// Kelvin-Voigt object as k + c/T). The Maxwell dashpot of the Burgers model stays above
/// 15 N s/mm: below it the object flows at millimetres a second under a few newtons, tens of
/// millimetres over a sequence, beyond a gripper's stroke.
///
/// | family | parameters |
/// |---|---|
/// | linear | k 0.05 to 60 N/mm |
/// | Hertz | K 0.2 to 30 N/mm^1.5 |
/// | Kelvin-Voigt | k 0.05 to 10 N/mm, time constant c/k 0.002 to 0.05 s |
/// | standard linear solid | k_inf, k_maxwell 0.05 to 3 N/mm, relaxation time c/k_maxwell 0.1 to 5 s |
/// | Burgers | k_maxwell 0.1 to 3 N/mm, c_maxwell 15 to 150 N s/mm, k_kelvin 0.1 to 2 N/mm, c_kelvin 0.2 to 5 N s/mm |
/// | elasto-plastic | k 0.2 to 5 N/mm, yield 0.5 to 3 N, hardening 0.05 to 0.8 k |
/// | piecewise | 1 or 2 breakpoints in 1 to 12 mm, first slope 0.05 to 1 N/mm, each next 1.5 to 20 times steeper (at most 60 N/mm) |
pub fn random_physical_object(rng: &mut ChaCha8Rng) -> ObjectSpec {
    let family: f64 = StandardUniform.sample(&mut *rng);
    let model = match (family * 7.0) as u32 {
        0 => ModelSpec::Linear {
            stiffness_n_per_mm: log_uniform(rng, 0.05, 60.0),
        },
        1 => ModelSpec::Hertz {
            k_n_per_mm1_5: log_uniform(rng, 0.2, 30.0),
        },
        2 => {
            let stiffness_n_per_mm = log_uniform(rng, 0.05, 10.0);
            ModelSpec::KelvinVoigt {
                stiffness_n_per_mm,
                damping_n_s_per_mm: stiffness_n_per_mm * log_uniform(rng, 0.002, 0.05),
            }
        }
        3 => {
            let k_maxwell_n_per_mm = log_uniform(rng, 0.05, 3.0);
            ModelSpec::StandardLinearSolid {
                k_inf_n_per_mm: log_uniform(rng, 0.05, 3.0),
                k_maxwell_n_per_mm,
                damping_n_s_per_mm: k_maxwell_n_per_mm * log_uniform(rng, 0.1, 5.0),
            }
        }
        4 => ModelSpec::Burgers {
            k_maxwell_n_per_mm: log_uniform(rng, 0.1, 3.0),
            c_maxwell_n_s_per_mm: log_uniform(rng, 15.0, 150.0),
            k_kelvin_n_per_mm: log_uniform(rng, 0.1, 2.0),
            c_kelvin_n_s_per_mm: log_uniform(rng, 0.2, 5.0),
        },
        5 => {
            let stiffness_n_per_mm = log_uniform(rng, 0.2, 5.0);
            ModelSpec::Elastoplastic {
                stiffness_n_per_mm,
                yield_force_n: log_uniform(rng, 0.5, 3.0),
                hardening_n_per_mm: stiffness_n_per_mm * log_uniform(rng, 0.05, 0.8),
            }
        }
        _ => {
            let two: f64 = StandardUniform.sample(&mut *rng);
            let count = if two < 0.5 { 1 } else { 2 };
            let mut breakpoints_mm: Vec<f64> = (0..count)
                .map(|_| {
                    let u: f64 = StandardUniform.sample(&mut *rng);
                    1.0 + 11.0 * u
                })
                .collect();
            breakpoints_mm.sort_by(f64::total_cmp);
            if count == 2 && breakpoints_mm[1] - breakpoints_mm[0] < 0.5 {
                breakpoints_mm[1] = breakpoints_mm[0] + 0.5;
            }
            let mut stiffness_n_per_mm = vec![log_uniform(rng, 0.05, 1.0)];
            for _ in 0..count {
                let last = stiffness_n_per_mm[stiffness_n_per_mm.len() - 1];
                stiffness_n_per_mm.push((last * log_uniform(rng, 1.5, 20.0)).min(60.0));
            }
            ModelSpec::Piecewise {
                breakpoints_mm,
                stiffness_n_per_mm,
            }
        }
    };
    ObjectSpec::new(model.kind(), model)
}

/// The LSTM's raw input features of `sequence` ([`DATASET_FEATURES`], unstandardized),
/// steps × features row-major, as the estimators' front end computes them online from the
/// stored samples with the LSM `lsm`.
pub fn sequence_features(
    sequence: &Sequence,
    lsm: LsmSettings,
    period_s: f64,
) -> anyhow::Result<Vec<f32>> {
    let set = DATASET_FEATURES;
    let mut front = LstmFrontEnd::new(lsm, FeatureNormalization::identity(set))?;
    let mut out = Vec::with_capacity(sequence.force_n.len() * set.len());
    for (t, sample) in sequence.samples(period_s).enumerate() {
        let inputs = front
            .step(&sample)
            .with_context(|| format!("step {t}: the sample is not finite"))?;
        out.extend_from_slice(inputs.features());
    }
    Ok(out)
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

/// The files a dataset directory holds.
fn dataset_files() -> Vec<String> {
    let mut files = vec!["manifest.json".to_string()];
    for split in [Split::Train, Split::Val] {
        for (stem, _) in FIELDS {
            files.push(format!("{}_{stem}.npy", split.prefix()));
        }
        files.push(format!("{}_features.npy", split.prefix()));
        files.push(format!("{}_families.npy", split.prefix()));
    }
    files
}

/// Whether a sequence on a physical object has a family of `family`'s axis: a profile and a
/// start, but no law and no drift.
fn describes_physical(family: Family) -> bool {
    matches!(family.axis(), Axis::Profile | Axis::Start)
}

/// The families of `sequences` as a families file stores them: one row per sequence, one
/// code per axis ([`Family::code`], [`NO_FAMILY`] where the axis does not apply).
fn family_codes(sequences: &[Sequence]) -> anyhow::Result<Array2<u8>> {
    let mut flat = Vec::with_capacity(sequences.len() * Axis::ALL.len());
    for s in sequences {
        for axis in Axis::ALL {
            let code = s.families.iter().find(|f| f.axis() == axis);
            flat.push(code.map_or(NO_FAMILY, |f| f.code()));
        }
    }
    Ok(Array2::from_shape_vec(
        (sequences.len(), Axis::ALL.len()),
        flat,
    )?)
}

/// Refuses a `dir` that must not be replaced: anything but a directory, a non-empty
/// directory unless `replace`, and (even with `replace`) a directory holding anything but a
/// dataset's files.
fn check_target(dir: &Path, replace: bool) -> anyhow::Result<bool> {
    let metadata = match std::fs::symlink_metadata(dir) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
        Err(e) => anyhow::bail!("cannot inspect {}: {e}", dir.display()),
    };
    ensure!(
        metadata.is_dir(),
        "{} exists and is not a directory; refusing to replace it",
        dir.display()
    );
    let known = dataset_files();
    let mut entries = Vec::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))? {
        let entry = entry.with_context(|| format!("cannot read {}", dir.display()))?;
        entries.push(entry.file_name().to_string_lossy().into_owned());
    }
    if entries.is_empty() {
        return Ok(true);
    }
    ensure!(
        replace,
        "{} already exists and is not empty; refusing to overwrite it (pass --force to replace a dataset)",
        dir.display()
    );
    entries.sort();
    if let Some(other) = entries.iter().find(|e| !known.contains(e)) {
        anyhow::bail!(
            "{} holds {other}, which is not a dataset file; refusing to replace it even with --force",
            dir.display()
        );
    }
    Ok(true)
}

/// Removes the temporary directories beside `dir` that an interrupted run left behind
/// (a SIGINT or a kill skips the clean-up on drop): those named like [`sibling_dir`]'s
/// whose process is gone. Returns what it removed, for the caller to say so.
pub fn remove_stale_partials(dir: &Path) -> Vec<std::path::PathBuf> {
    let (parent, name) = parent_and_name(dir);
    let Some(name) = name else {
        return Vec::new();
    };
    let Ok(entries) = std::fs::read_dir(&parent) else {
        return Vec::new();
    };
    let mut removed = Vec::new();
    for entry in entries.flatten() {
        let file_name = entry.file_name().to_string_lossy().into_owned();
        let Some(rest) = ["partial", "old"]
            .iter()
            .find_map(|tag| file_name.strip_prefix(&format!(".{name}.{tag}-")))
        else {
            continue;
        };
        let Some(pid) = rest.split('-').next().and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        // Another run still writing is left alone; without /proc, nothing is removed.
        let gone = Path::new("/proc/self").exists() && !Path::new(&format!("/proc/{pid}")).exists();
        if pid != std::process::id() && gone && std::fs::remove_dir_all(entry.path()).is_ok() {
            removed.push(entry.path());
        }
    }
    removed
}

/// The directory `dir` sits in (`.` for a bare name) and its own name, where it has one.
fn parent_and_name(dir: &Path) -> (std::path::PathBuf, Option<String>) {
    let parent = match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned());
    (parent, name)
}

/// A fresh directory beside `dir` (same parent, hidden name), for writing or moving aside.
fn sibling_dir(dir: &Path, tag: &str) -> anyhow::Result<std::path::PathBuf> {
    let (parent, name) = parent_and_name(dir);
    std::fs::create_dir_all(&parent)
        .with_context(|| format!("cannot create {}", parent.display()))?;
    let name = name.with_context(|| format!("{} has no directory name", dir.display()))?;
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    for attempt in 0..100u32 {
        let path = parent.join(format!(
            ".{name}.{tag}-{}-{nanos}-{attempt}",
            std::process::id()
        ));
        match std::fs::create_dir(&path) {
            Ok(()) => return Ok(path),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => anyhow::bail!("cannot create {}: {e}", path.display()),
        }
    }
    anyhow::bail!(
        "cannot create a temporary directory beside {}",
        dir.display()
    )
}

/// Writes a whole dataset into `dir` and returns its manifest.
///
/// The settings are checked first ([`DatasetSettings::validate`]). An existing non-empty
/// `dir` is refused unless `replace` (and even then it must hold only a dataset's files).
/// The dataset is written into a temporary directory beside `dir` and renamed into place
/// once complete, so a failed or interrupted run leaves `dir` as it was.
pub fn write_dataset(
    dir: &Path,
    settings: &DatasetSettings,
    replace: bool,
    on_done: &(dyn Fn() + Sync),
) -> anyhow::Result<serde_json::Value> {
    settings.validate()?;
    let exists = check_target(dir, replace)?;
    // Removed on every way out (an error, a panic) until it has become `dir`.
    let staging = Scratch(sibling_dir(dir, "partial")?);
    let manifest = write_files(&staging.0, settings, on_done)?;
    if exists {
        // Move the old dataset aside (renaming a directory onto a non-empty one fails), put
        // the new one in its place, then delete the old; on failure the old one is put back.
        let old = Scratch(sibling_dir(dir, "old")?);
        let aside = old.0.join("dataset");
        std::fs::rename(dir, &aside)
            .with_context(|| format!("cannot move the old {} aside", dir.display()))?;
        if let Err(e) = std::fs::rename(&staging.0, dir) {
            if std::fs::rename(&aside, dir).is_err() {
                // Keep the old dataset where it is rather than lose it.
                let kept = aside.display().to_string();
                std::mem::forget(old);
                anyhow::bail!(
                    "cannot move the new dataset to {}: {e}; the old one is in {kept}",
                    dir.display()
                );
            }
            anyhow::bail!("cannot move the new dataset to {}: {e}", dir.display());
        }
    } else {
        std::fs::rename(&staging.0, dir)
            .with_context(|| format!("cannot move the new dataset to {}", dir.display()))?;
    }
    Ok(manifest)
}

/// A temporary directory, removed with everything in it when dropped (after a rename it
/// no longer exists, and nothing is removed).
struct Scratch(std::path::PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Writes the dataset's files into the (empty) directory `dir`.
fn write_files(
    dir: &Path,
    settings: &DatasetSettings,
    on_done: &(dyn Fn() + Sync),
) -> anyhow::Result<serde_json::Value> {
    for (split, count) in [(Split::Train, settings.train), (Split::Val, settings.val)] {
        let sequences = make_split(settings, split, count, on_done);
        for (stem, field) in FIELDS {
            let path = dir.join(format!("{}_{stem}.npy", split.prefix()));
            let array = stack(&sequences, field)?;
            ndarray_npy::write_npy(&path, &array)
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
        let features: Vec<Vec<f32>> = sequences
            .par_iter()
            .map(|s| sequence_features(s, settings.lsm, settings.generator.period_s))
            .collect::<anyhow::Result<_>>()?;
        let steps = settings.generator.steps();
        let width = DATASET_FEATURES.len();
        let array = Array3::from_shape_vec((count, steps, width), features.concat())
            .context("features of unequal length")?;
        let path = dir.join(format!("{}_features.npy", split.prefix()));
        ndarray_npy::write_npy(&path, &array)
            .with_context(|| format!("cannot write {}", path.display()))?;
        let path = dir.join(format!("{}_families.npy", split.prefix()));
        ndarray_npy::write_npy(&path, &family_codes(&sequences)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    let mut manifest = json!({
        "format": DATASET_FORMAT,
        "feature_version": DATASET_FEATURES.version(),
        "features": DATASET_FEATURES.names(),
        "seed": settings.seed,
        "train": settings.train,
        "val": settings.val,
        "steps": settings.generator.steps(),
        "period_s": settings.generator.period_s,
        "noise_n": settings.noise_n,
        "noise_n_max": settings.noise_n_max,
        "noise_free_fraction": settings.noise_free_fraction,
        "generator": settings.generator,
        "lsm": lsm_json(&settings.lsm),
        "sequence_seed": "splitmix64(seed ^ split_salt ^ index * 0x9E3779B97F4A7C15)",
        "dtype": "float32",
        "family_codes": Family::ALL.map(Family::name),
    });
    manifest
        .as_object_mut()
        .expect("an object")
        .extend(closed_loop_json(settings));
    let path = dir.join("manifest.json");
    std::fs::write(&path, serde_json::to_string_pretty(&manifest)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(manifest)
}

/// How `settings` makes its closed-loop sequences, as the manifest (and `eval-estimators`'s
/// source of fresh sequences) records it.
pub fn closed_loop_json(settings: &DatasetSettings) -> serde_json::Map<String, serde_json::Value> {
    serde_json::Map::from_iter(
        [
            ("closed_loop_fraction", json!(settings.closed_loop_fraction)),
            ("physical_fraction", json!(settings.physical_fraction)),
            (
                "loop_estimator",
                json!(settings.loop_estimator.map(LoopEstimator::name)),
            ),
            (
                "loop_estimator_fraction",
                json!(settings.loop_estimator.map(LoopEstimator::fraction)),
            ),
            (
                "contact_step_fraction",
                json!(settings.contact_step_fraction),
            ),
        ]
        .map(|(key, value)| (key.to_owned(), value)),
    )
}

/// The manifest's `key`, a whole number.
fn manifest_count(manifest: &serde_json::Value, key: &str, path: &Path) -> anyhow::Result<usize> {
    manifest[key]
        .as_u64()
        .and_then(|v| usize::try_from(v).ok())
        .with_context(|| {
            format!(
                "{}: {key} is {}, expected a whole number",
                path.display(),
                manifest[key]
            )
        })
}

/// What a value of the array `stem` must be: force and position finite, the LSM estimate
/// and the true stiffness finite and > 0.
fn value_rule(stem: &str) -> (fn(f32) -> bool, &'static str) {
    match stem {
        "lsm_n_per_mm" | "stiffness_n_per_mm" => (|v| v.is_finite() && v > 0.0, "finite and > 0"),
        _ => (|v| v.is_finite(), "finite"),
    }
}

/// Reads one split of a dataset written by [`write_dataset`] and checks it: the manifest's
/// format, `period_s` (finite, > 0), `steps` and split count against every array's shape
/// (a file whose shape disagrees is named, or the manifest when all arrays agree with each
/// other), and every value (force and position finite, stiffnesses finite and > 0; the
/// error names the file, the sequence and the step).
pub fn read_split(dir: &Path, split: Split) -> anyhow::Result<(serde_json::Value, Vec<Sequence>)> {
    let manifest_path = dir.join("manifest.json");
    let manifest: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&manifest_path)
            .with_context(|| format!("cannot read {}", manifest_path.display()))?,
    )
    .with_context(|| format!("{} is not JSON", manifest_path.display()))?;
    ensure!(
        READABLE_DATASET_FORMATS
            .iter()
            .any(|f| manifest["format"] == *f),
        "{}: format is {}, expected one of {READABLE_DATASET_FORMATS:?}",
        manifest_path.display(),
        manifest["format"]
    );
    let period_s = manifest["period_s"].as_f64();
    ensure!(
        period_s.is_some_and(|p| p.is_finite() && p > 0.0 && p <= 1.0),
        "{}: period_s is {}, expected a period in (0, 1] s",
        manifest_path.display(),
        manifest["period_s"]
    );
    let steps = manifest_count(&manifest, "steps", &manifest_path)?;
    let count = manifest_count(&manifest, split.prefix(), &manifest_path)?;
    let mut arrays = Vec::new();
    for (stem, _) in FIELDS {
        let path = dir.join(format!("{}_{stem}.npy", split.prefix()));
        let a: Array2<f32> = ndarray_npy::read_npy(&path)
            .with_context(|| format!("cannot read {} as a float32 2-D array", path.display()))?;
        arrays.push(a);
    }
    let expected = (count, steps);
    if let Some(first) = arrays.iter().map(|a| a.dim()).find(|d| *d != expected) {
        // All four arrays agree with each other: the manifest is what is wrong.
        if arrays.iter().all(|a| a.dim() == first) {
            let key = if first.0 != count {
                split.prefix()
            } else {
                "steps"
            };
            anyhow::bail!(
                "{}: {key} = {}, but the {} arrays are {} sequences of {} steps",
                manifest_path.display(),
                manifest[key],
                split.prefix(),
                first.0,
                first.1
            );
        }
        for (a, (stem, _)) in arrays.iter().zip(FIELDS) {
            ensure!(
                a.dim() == expected,
                "{}: shape {:?}, but manifest.json ({} = {count}, steps = {steps}) implies {expected:?}",
                dir.join(format!("{}_{stem}.npy", split.prefix())).display(),
                a.dim(),
                split.prefix(),
            );
        }
    }
    ensure!(
        count > 0 && steps > 0,
        "{}: the {} split is empty",
        manifest_path.display(),
        split.prefix()
    );
    for (a, (stem, _)) in arrays.iter().zip(FIELDS) {
        let (ok, rule) = value_rule(stem);
        if let Some(((i, t), v)) = a.indexed_iter().find(|(_, v)| !ok(**v)) {
            anyhow::bail!(
                "{}: sequence {i}, step {t}: {v} is not {rule}",
                dir.join(format!("{}_{stem}.npy", split.prefix())).display()
            );
        }
    }
    let families = read_families(dir, split, &manifest, count)?;
    let row = |a: &Array2<f32>, i: usize| a.row(i).to_vec();
    let sequences = (0..count)
        .zip(families)
        .map(|(i, families)| Sequence {
            force_n: row(&arrays[0], i),
            position_mm: row(&arrays[1], i),
            lsm_n_per_mm: row(&arrays[2], i),
            stiffness_n_per_mm: row(&arrays[3], i),
            families,
        })
        .collect();
    Ok((manifest, sequences))
}

/// The families of each of the `count` sequences of `split`: from the families file (v3),
/// checked code by code; for a v1 or v2 dataset, which only the paper families made, those
/// (the profile's and the start's alone when some sequences are on physical objects).
fn read_families(
    dir: &Path,
    split: Split,
    manifest: &serde_json::Value,
    count: usize,
) -> anyhow::Result<Vec<Vec<Family>>> {
    if manifest["format"] != DATASET_FORMAT {
        let physical = manifest["physical_fraction"].as_f64().unwrap_or(0.0) > 0.0;
        let families: Vec<Family> = SequenceFamilies::PAPER
            .as_array()
            .into_iter()
            .filter(|f| !physical || describes_physical(*f))
            .collect();
        return Ok(vec![families; count]);
    }
    let path = dir.join(format!("{}_families.npy", split.prefix()));
    let codes: Array2<u8> = ndarray_npy::read_npy(&path)
        .with_context(|| format!("cannot read {} as a uint8 2-D array", path.display()))?;
    ensure!(
        codes.dim() == (count, Axis::ALL.len()),
        "{}: shape {:?}, expected ({count}, {}): one code per sequence and axis",
        path.display(),
        codes.dim(),
        Axis::ALL.len()
    );
    let mut out = Vec::with_capacity(count);
    for (i, row) in codes.rows().into_iter().enumerate() {
        let mut families = Vec::new();
        for (axis, &code) in Axis::ALL.into_iter().zip(row) {
            if code == NO_FAMILY {
                continue;
            }
            match Family::from_code(code) {
                Some(f) if f.axis() == axis => families.push(f),
                _ => anyhow::bail!(
                    "{}: sequence {i}: code {code} is not a family of the {} axis",
                    path.display(),
                    axis.name()
                ),
            }
        }
        out.push(families);
    }
    Ok(out)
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

    /// Mean |F - profile| over the last half of a closed-loop sequence, the profile started at
    /// the sequence's contact (the first force at or above [`CONTACT_FORCE_N`]).
    fn mean_tracking_error_n(sequence: &Sequence, profile_n: &[f64]) -> f64 {
        let contact = sequence
            .force_n
            .iter()
            .position(|&f| f as f64 >= CONTACT_FORCE_N)
            .expect("the approach ends in contact");
        let steps = sequence.force_n.len();
        let half = steps / 2;
        (half..steps)
            .map(|i| {
                (sequence.force_n[i] as f64 - profile_n[(i - contact).min(profile_n.len() - 1)])
                    .abs()
            })
            .sum::<f64>()
            / half as f64
    }

    /// Noisy closed-loop settings, every sequence in closed loop.
    fn closed_only() -> DatasetSettings {
        DatasetSettings {
            closed_loop_fraction: 1.0,
            noise_n: 0.01,
            ..DatasetSettings::default()
        }
    }

    /// Seeds 0..16 split by whether `with` makes another sequence than `without`: each seed
    /// it changes with its sequence under `with`, and the seeds it leaves byte-identical. Both
    /// lists are non-empty (16 draws of a fair coin: fails with probability 2^-15).
    fn split_by_change(
        with: &DatasetSettings,
        without: &DatasetSettings,
    ) -> (Vec<(u64, Sequence)>, Vec<u64>) {
        let (mut changed, mut same) = (Vec::new(), Vec::new());
        for seed in 0..16u64 {
            let sequence = make_sequence(seed, with);
            if sequence == make_sequence(seed, without) {
                same.push(seed);
            } else {
                changed.push((seed, sequence));
            }
        }
        assert!(
            !changed.is_empty() && !same.is_empty(),
            "changed {}, unchanged {same:?}",
            changed.len()
        );
        (changed, same)
    }

    /// A loop estimator drives its fraction of the closed-loop sequences with its own k̂ and
    /// leaves every other sequence exactly as it is without one: the exact stiffness tracks
    /// the profile, and an estimate 4 times too low (η = 0.25, outside the PI's stability
    /// interval) oscillates about it.
    #[test]
    fn a_loop_estimator_drives_its_fraction_and_leaves_the_others_unchanged() {
        let closed_only = closed_only();
        let period_s = closed_only.generator.period_s;
        let leak = |name: &str, fraction: f64| -> &'static LoopEstimator {
            Box::leak(Box::new(
                LoopEstimator::new(name, fraction, period_s).unwrap(),
            ))
        };
        let exact = DatasetSettings {
            loop_estimator: Some(leak("oracle:1", 0.5)),
            ..closed_only
        };
        let unstable = DatasetSettings {
            loop_estimator: Some(leak("oracle:0.25", 0.5)),
            ..closed_only
        };
        let (driven, same) = split_by_change(&exact, &closed_only);
        for (seed, with) in driven {
            let profile = generate_sequence(seed, &closed_only.generator).force_n;
            let exact_n = mean_tracking_error_n(&with, &profile);
            let unstable_n = mean_tracking_error_n(&make_sequence(seed, &unstable), &profile);
            assert!(exact_n < 0.3, "seed {seed}: exact k̂ tracks to {exact_n} N");
            assert!(
                unstable_n > 3.0 * exact_n,
                "seed {seed}: k̂/4 tracks to {unstable_n} N, exact to {exact_n} N"
            );
        }
        // The draw does not depend on the estimator.
        for seed in same {
            assert_eq!(
                make_sequence(seed, &unstable),
                make_sequence(seed, &closed_only),
                "seed {seed}"
            );
        }
    }

    /// The contact-step fraction starts some closed-loop targets at a first target above the
    /// contact force, which the force follows (it rises from contact toward the first target
    /// and then tracks the blended target), and leaves every other sequence as it was.
    #[test]
    fn contact_steps_start_the_target_above_contact_and_leave_the_others_unchanged() {
        let closed_only = closed_only();
        let stepped = DatasetSettings {
            contact_step_fraction: 0.5,
            ..closed_only
        };
        let (changed, same) = split_by_change(&stepped, &closed_only);
        for &seed in &same {
            assert_eq!(ContactStep::draw(seed, &stepped), None);
        }
        for (seed, sequence) in changed {
            let step = ContactStep::draw(seed, &stepped).expect("drawn");
            assert!((CONTACT_FORCE_N..=MAX_FIRST_TARGET_N).contains(&step.first_target_n));
            let profile = generate_sequence(seed, &closed_only.generator).force_n;
            let contact = sequence
                .force_n
                .iter()
                .position(|&f| f as f64 >= CONTACT_FORCE_N)
                .expect("contact");
            // Over the blend, the force tracks the blended target, not the bare profile.
            let blend = contact + 10..contact + step.blend_steps;
            let off = |target: &dyn Fn(usize) -> f64| {
                blend
                    .clone()
                    .map(|i| (sequence.force_n[i] as f64 - target(i - contact)).abs())
                    .sum::<f64>()
                    / blend.len() as f64
            };
            let blended_n = off(&|k| step.target_n(&profile, k));
            let bare_n = off(&|k| profile[k]);
            assert!(
                blended_n < 0.3 && blended_n < bare_n,
                "seed {seed}: {step:?}, {blended_n} N from the blended target, {bare_n} N from the profile"
            );
        }
    }

    /// A loop estimator is refused, naming the flag, for a bad name, an estimator that gives
    /// no stiffness, a fraction outside [0, 1], or a dataset without closed-loop sequences.
    #[test]
    fn bad_loop_estimators_are_refused_naming_the_flag() {
        for (name, fraction, expected) in [
            ("bogus", 0.5, "--loop-estimator bogus"),
            ("none", 0.5, "--loop-estimator none"),
            (
                "lstm:/nonexistent/model.onnx",
                0.5,
                "--loop-estimator lstm:",
            ),
            ("lsm", 1.5, "--loop-estimator-fraction"),
        ] {
            let e = LoopEstimator::new(name, fraction, 0.01)
                .unwrap_err()
                .to_string();
            assert!(e.contains(expected), "{name}: {e}");
        }
        let lsm: &'static LoopEstimator =
            Box::leak(Box::new(LoopEstimator::new("lsm", 0.5, 0.01).unwrap()));
        let open_loop = DatasetSettings {
            loop_estimator: Some(lsm),
            ..DatasetSettings::default()
        };
        let e = open_loop.validate().unwrap_err().to_string();
        assert!(e.contains("--closed-loop-fraction"), "{e}");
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
            let profile = generate_sequence(seed, &settings.generator).force_n;
            let err = mean_tracking_error_n(&a, &profile);
            assert!(err < 0.3, "seed {seed}: mean tracking error {err} N");
        }
    }

    /// The noise-free fraction makes some sequences exactly clean (their measured force is
    /// the profile) and leaves the others exactly as they are without it.
    #[test]
    fn noise_free_sequences_are_clean_and_the_others_unchanged() {
        let noisy = DatasetSettings {
            noise_n: 0.01,
            noise_n_max: Some(0.04),
            ..DatasetSettings::default()
        };
        let mixed = DatasetSettings {
            noise_free_fraction: 0.5,
            ..noisy
        };
        let (mut clean, mut same) = (0, 0);
        for seed in 0..24u64 {
            let profile = generate_sequence(seed, &noisy.generator).force_n;
            let with = make_sequence(seed, &mixed);
            let without = make_sequence(seed, &noisy);
            let exact = with
                .force_n
                .iter()
                .zip(&profile)
                .all(|(&f, &p)| f == p as f32);
            if exact {
                clean += 1;
            } else {
                assert_eq!(with, without, "seed {seed}: a noisy sequence changed");
                same += 1;
            }
            assert!(
                without
                    .force_n
                    .iter()
                    .zip(&profile)
                    .any(|(&f, &p)| f != p as f32),
                "seed {seed}: noise level at least 0.01 N but the force is exact"
            );
        }
        // 24 draws of a fair coin: both kinds occur (fails with probability 2^-23).
        assert!(clean > 0 && same > 0, "clean {clean}, noisy {same}");
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]
        /// Every draw is a valid object: inside the documented ranges, and it builds.
        #[test]
        fn random_physical_objects_are_valid(seed in 0u64..u64::MAX) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let spec = random_physical_object(&mut rng);
            proptest::prop_assert!(spec.validate().is_ok(), "{spec}: {:?}", spec.validate());
            proptest::prop_assert!(spec.build().is_ok(), "{spec}");
        }
    }

    /// The physical fraction swaps some closed-loop objects for physical models, which the PI
    /// tracks as well, and leaves every other sequence exactly as it is without it; the draws
    /// cover all seven families.
    #[test]
    fn physical_sequences_track_their_profile_and_the_others_are_unchanged() {
        let closed_only = closed_only();
        let mixed = DatasetSettings {
            physical_fraction: 0.5,
            ..closed_only
        };
        let (physical, _) = split_by_change(&mixed, &closed_only);
        for (seed, with) in physical {
            assert!(with
                .stiffness_n_per_mm
                .iter()
                .all(|&k| k > 0.0 && k.is_finite()));
            let profile = generate_sequence(seed, &mixed.generator).force_n;
            let err = mean_tracking_error_n(&with, &profile);
            assert!(err < 0.3, "seed {seed}: mean tracking error {err} N");
        }
        let mut families = std::collections::BTreeSet::new();
        for seed in 0..200u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            families.insert(random_physical_object(&mut rng).model.kind());
        }
        assert_eq!(families.len(), 7, "{families:?}");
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
        let e = write_dataset(dir.path(), &settings, false, &|| {}).unwrap_err();
        assert!(e.to_string().contains("--closed-loop-fraction"), "{e}");
    }

    fn small() -> DatasetSettings {
        DatasetSettings {
            train: 1,
            val: 2,
            seed: 4,
            ..DatasetSettings::default()
        }
    }

    /// Every file of a dataset directory, by name.
    fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
        let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| {
                let e = e.unwrap();
                (
                    e.file_name().to_string_lossy().into_owned(),
                    std::fs::read(e.path()).unwrap(),
                )
            })
            .collect();
        out.sort();
        out
    }

    #[test]
    fn an_existing_dataset_is_replaced_only_with_force_and_never_half_written() {
        let parent = tempfile::tempdir().unwrap();
        let dir = parent.path().join("data");
        write_dataset(&dir, &small(), false, &|| {}).unwrap();
        let first = files(&dir);
        assert_eq!(first.len(), 13);
        // Without --force: refused, untouched.
        let other = DatasetSettings { seed: 5, ..small() };
        let e = write_dataset(&dir, &other, false, &|| {}).unwrap_err();
        assert!(e.to_string().contains("--force"), "{e}");
        assert_eq!(files(&dir), first);
        // An empty dataset is refused before anything is touched, with --force too.
        for (train, val, flag) in [(0, 0, "--train"), (0, 3, "--train"), (3, 0, "--val")] {
            let empty = DatasetSettings {
                train,
                val,
                ..small()
            };
            let e = write_dataset(&dir, &empty, true, &|| {}).unwrap_err();
            assert!(e.to_string().contains(flag), "{e}");
            assert_eq!(files(&dir), first);
        }
        // A run that fails half way (here: a panic after the first sequence) leaves the old
        // dataset as it was, and no partial one beside it.
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            write_dataset(&dir, &other, true, &|| panic!("interrupted"))
        }));
        assert!(result.is_err());
        assert_eq!(files(&dir), first);
        // With --force: replaced, and nothing but the dataset is left beside it.
        write_dataset(&dir, &other, true, &|| {}).unwrap();
        let second = files(&dir);
        assert_eq!(second.len(), 13);
        assert_ne!(second, first);
        let beside: Vec<String> = std::fs::read_dir(parent.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(beside, ["data"]);
        // A directory that holds anything else is never replaced, and a file is not a
        // dataset directory.
        std::fs::write(dir.join("notes.txt"), "mine").unwrap();
        let e = write_dataset(&dir, &small(), true, &|| {}).unwrap_err();
        assert!(e.to_string().contains("notes.txt"), "{e}");
        assert_eq!(std::fs::read(dir.join("notes.txt")).unwrap(), b"mine");
        let file = parent.path().join("file");
        std::fs::write(&file, "x").unwrap();
        assert!(write_dataset(&file, &small(), true, &|| {}).is_err());
        assert_eq!(std::fs::read(&file).unwrap(), b"x");
        // An existing empty directory is filled.
        let empty = parent.path().join("empty");
        std::fs::create_dir(&empty).unwrap();
        write_dataset(&empty, &small(), false, &|| {}).unwrap();
        assert_eq!(files(&empty), first);
    }

    #[test]
    fn settings_out_of_range_are_refused_naming_the_flag() {
        let cases = [
            (
                DatasetSettings {
                    noise_n: 1e308,
                    ..small()
                },
                "--noise-n",
            ),
            (
                DatasetSettings {
                    noise_n: f64::NAN,
                    ..small()
                },
                "--noise-n",
            ),
            (
                DatasetSettings {
                    noise_n: -0.1,
                    ..small()
                },
                "--noise-n",
            ),
            (
                DatasetSettings {
                    noise_n: 1.5,
                    ..small()
                },
                "--noise-n",
            ),
            (
                DatasetSettings {
                    noise_n_max: Some(1e308),
                    ..small()
                },
                "--noise-n-max",
            ),
            (
                DatasetSettings {
                    noise_n: 0.1,
                    noise_n_max: Some(0.05),
                    ..small()
                },
                "--noise-n-max",
            ),
            (
                DatasetSettings {
                    noise_free_fraction: 1.5,
                    ..small()
                },
                "--noise-free-fraction",
            ),
            (
                DatasetSettings {
                    closed_loop_fraction: f64::NAN,
                    ..small()
                },
                "--closed-loop-fraction",
            ),
            (
                DatasetSettings {
                    train: MAX_SEQUENCES + 1,
                    ..small()
                },
                "--train",
            ),
        ];
        let parent = tempfile::tempdir().unwrap();
        let dir = parent.path().join("data");
        for (settings, flag) in cases {
            let e = write_dataset(&dir, &settings, false, &|| {}).unwrap_err();
            assert!(e.to_string().contains(flag), "{flag}: {e}");
            assert!(!dir.exists());
        }
        assert_eq!(std::fs::read_dir(parent.path()).unwrap().count(), 0);
    }

    /// A small dataset on disk (its val split: 2 sequences), written once per test.
    fn dataset() -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("d");
        write_dataset(&data, &small(), false, &|| {}).unwrap();
        dir
    }

    fn edit_manifest(dir: &Path, edit: impl Fn(&mut serde_json::Value)) {
        let path = dir.join("manifest.json");
        let mut m: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        edit(&mut m);
        std::fs::write(&path, m.to_string()).unwrap();
    }

    fn read_error(dir: &Path) -> String {
        format!("{:#}", read_split(dir, Split::Val).unwrap_err())
    }

    #[test]
    fn a_manifest_that_disagrees_with_the_arrays_is_refused_naming_the_field() {
        let tmp = dataset();
        let dir = tmp.path().join("d");
        let (_, good) = read_split(&dir, Split::Val).unwrap();
        assert_eq!(good.len(), 2);
        let original = std::fs::read(dir.join("manifest.json")).unwrap();
        let cases: [(&str, serde_json::Value); 9] = [
            ("period_s", serde_json::json!(0.0)),
            ("period_s", serde_json::json!(-0.01)),
            ("period_s", serde_json::json!(1e308)),
            ("period_s", serde_json::json!("0.01")),
            ("period_s", serde_json::Value::Null),
            ("val", serde_json::json!(3)),
            ("val", serde_json::json!(-1)),
            ("steps", serde_json::json!(1999)),
            ("steps", serde_json::Value::Null),
        ];
        for (key, value) in cases {
            std::fs::write(dir.join("manifest.json"), &original).unwrap();
            edit_manifest(&dir, |m| m[key] = value.clone());
            let e = read_error(&dir);
            assert!(
                e.contains("manifest.json") && e.contains(key),
                "{key} = {value}: {e}"
            );
        }
    }

    #[test]
    fn an_array_of_the_wrong_shape_is_named() {
        for stem in [
            "force_n",
            "position_mm",
            "lsm_n_per_mm",
            "stiffness_n_per_mm",
        ] {
            let tmp = dataset();
            let dir = tmp.path().join("d");
            let path = dir.join(format!("val_{stem}.npy"));
            let a: Array2<f32> = ndarray_npy::read_npy(&path).unwrap();
            let cut = a.slice(ndarray::s![.., ..1999]).to_owned();
            ndarray_npy::write_npy(&path, &cut).unwrap();
            let e = read_error(&dir);
            assert!(e.contains(&format!("val_{stem}.npy")), "{stem}: {e}");
            for other in [
                "force_n",
                "position_mm",
                "lsm_n_per_mm",
                "stiffness_n_per_mm",
            ] {
                if other != stem {
                    assert!(!e.contains(&format!("val_{other}.npy")), "{stem}: {e}");
                }
            }
        }
    }

    /// The families file holds each sequence's families as made; a code of the wrong axis or
    /// none at all is refused naming the file and the sequence; a v2 dataset reads as the
    /// paper families.
    #[test]
    fn families_are_stored_read_back_and_checked() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("d");
        let settings = DatasetSettings {
            train: 2,
            val: 6,
            seed: 9,
            closed_loop_fraction: 0.5,
            physical_fraction: 0.5,
            generator: GeneratorSettings {
                families: adaptigrip::plants::FamilySet::ALL,
                ..GeneratorSettings::default()
            },
            ..DatasetSettings::default()
        };
        write_dataset(&dir, &settings, false, &|| {}).unwrap();
        let (manifest, read) = read_split(&dir, Split::Val).unwrap();
        assert_eq!(manifest["family_codes"][8], "law:hysteresis");
        let made = make_split(&settings, Split::Val, 6, &|| {});
        for (r, m) in read.iter().zip(&made) {
            assert_eq!(r.families, m.families);
            assert!(r.families.len() == 4 || r.families.len() == 2);
        }
        assert!(
            made.iter().any(|s| s.families.len() == 2),
            "a physical sequence"
        );
        assert!(made
            .iter()
            .any(|s| s.families.iter().any(|f| !f.is_paper())));

        let path = dir.join("val_families.npy");
        let mut codes: Array2<u8> = ndarray_npy::read_npy(&path).unwrap();
        codes[[3, 1]] = Family::DriftFast.code();
        ndarray_npy::write_npy(&path, &codes).unwrap();
        let e = read_error(&dir);
        assert!(
            e.contains("val_families.npy") && e.contains("sequence 3"),
            "{e}"
        );
        assert!(e.contains("law axis"), "{e}");
        ndarray_npy::write_npy(&path, &codes.slice(ndarray::s![..5, ..]).to_owned()).unwrap();
        assert!(read_error(&dir).contains("val_families.npy"));

        edit_manifest(&dir, |m| m["format"] = json!("adaptigrip-dataset-v2"));
        let (_, read) = read_split(&dir, Split::Val).unwrap();
        // Physical sequences were possible: the law and the drift are not known.
        assert!(read
            .iter()
            .all(|s| s.families == [Family::ProfilePaper, Family::StartPaper]));
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]

        /// Every non-finite value, and every stiffness <= 0, anywhere in any array, is
        /// refused naming the file, the sequence and the step.
        #[test]
        fn every_bad_value_is_refused_naming_file_sequence_and_step(
            field in 0usize..4,
            sequence in 0usize..2,
            step in 0usize..2000,
            bad in proptest::prelude::prop_oneof![
                proptest::prelude::Just(f32::NAN),
                proptest::prelude::Just(f32::INFINITY),
                proptest::prelude::Just(f32::NEG_INFINITY),
                proptest::prelude::Just(0.0f32),
                -1e30f32..0.0,
            ],
        ) {
            let stem = FIELDS[field].0;
            let positive = matches!(stem, "lsm_n_per_mm" | "stiffness_n_per_mm");
            if !positive && bad.is_finite() {
                return Ok(()); // a force or position may be 0 or negative
            }
            let tmp = dataset();
            let dir = tmp.path().join("d");
            let path = dir.join(format!("val_{stem}.npy"));
            let mut a: Array2<f32> = ndarray_npy::read_npy(&path).unwrap();
            a[(sequence, step)] = bad;
            ndarray_npy::write_npy(&path, &a).unwrap();
            let e = read_error(&dir);
            let needle = format!("val_{stem}.npy: sequence {sequence}, step {step}");
            proptest::prop_assert!(e.contains(&needle), "{e} does not name {needle}");
        }
    }

    /// The features file holds, for every step, what the estimators' front end computes
    /// online from the stored samples: the training side reads exactly the deployed inputs.
    #[test]
    fn the_features_file_is_the_front_end_on_the_stored_samples() {
        let parent = tempfile::tempdir().unwrap();
        let dir = parent.path().join("data");
        let settings = small();
        let manifest = write_dataset(&dir, &settings, false, &|| {}).unwrap();
        assert_eq!(manifest["feature_version"], DATASET_FEATURES.version());
        let features: Array3<f32> = ndarray_npy::read_npy(dir.join("val_features.npy")).unwrap();
        let (_, sequences) = read_split(&dir, Split::Val).unwrap();
        let width = DATASET_FEATURES.len();
        assert_eq!(
            features.dim(),
            (sequences.len(), settings.generator.steps(), width)
        );
        let period_s = settings.generator.period_s;
        for (i, s) in sequences.iter().enumerate() {
            let mut front = LstmFrontEnd::new(
                settings.lsm,
                FeatureNormalization::identity(DATASET_FEATURES),
            )
            .unwrap();
            for (t, sample) in s.samples(period_s).enumerate() {
                let online = front.step(&sample).unwrap();
                let stored: Vec<f32> = (0..width).map(|j| features[[i, t, j]]).collect();
                assert_eq!(online.features(), &stored[..], "sequence {i}, step {t}");
                assert_eq!(online.lsm_n_per_mm as f32, s.lsm_n_per_mm[t]);
            }
        }
    }
}
