//! What a dataset is made of: its size, seed, noise, the share of closed-loop and physical
//! sequences, the loop estimator, the contact step.

use adaptigrip_core::StiffnessEstimator;
use adaptigrip_estimators::LsmSettings;
use adaptigrip_plants::scenario::Conditions;
use adaptigrip_plants::GeneratorSettings;
use adaptigrip_sim::{Combination, CombinationSpec, EstimatorKind};
use anyhow::ensure;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardUniform};
use std::sync::Arc;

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
#[derive(Debug, Clone, PartialEq)]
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
    /// behind the 8 N/mm fingertip ([`random_physical_object`](crate::random_physical_object): linear, Hertz, Kelvin-Voigt,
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
    pub loop_estimator: Option<Arc<LoopEstimator>>,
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
        let combo: CombinationSpec = format!("{name}+pi")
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
    pub(crate) fn build(&self) -> Box<dyn StiffnessEstimator + Send> {
        let (estimator, _) = self
            .combination
            .build(&self.conditions)
            // The same factory on the same (shared) model bytes built one in `new`.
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

/// Contact force that ends the approach of a closed-loop sequence, in N (the bench's).
pub const CONTACT_FORCE_N: f64 = 0.5;
/// Approach speed of a closed-loop sequence, in mm/s (the bench's).
pub(crate) const APPROACH_MM_S: f64 = 2.0;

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
