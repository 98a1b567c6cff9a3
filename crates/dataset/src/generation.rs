//! Making sequences: open-loop grasps of generated objects, and closed-loop grasps in core's
//! `ClosedLoop` on generated or physical objects.

use crate::*;
use adaptigrip_controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip_core::{
    ApproachSettings, ClosedLoop, LoopError, LoopSettings, Plant, PlantError, Reference, Sample,
    StiffnessEstimator,
};
use adaptigrip_estimators::{FeatureNormalization, Lsm, LsmSettings, LstmFrontEnd};
use adaptigrip_plants::{
    generate_sequence, Family, GeneralizedObject, GeneratorSettings, ModelSpec, ObjectModel,
    ObjectSpec, SensorSettings, SequenceFamilies, SimulatedPlant, SimulationSettings,
};
use anyhow::Context;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal, StandardUniform};
use rayon::prelude::*;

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
///
/// A closed-loop sequence fails only where its loop does (a non-finite sample from a
/// physical model, a plant that refuses to hold still): the error says when and why.
pub fn make_sequence(
    sequence_seed: u64,
    settings: &DatasetSettings,
) -> Result<Sequence, LoopError> {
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
                mode_rng,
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
    Ok(out)
}

/// True contact force below which a physical object's stiffness label holds its last value
/// from firmer contact, in N. Off the object, or barely touching a Hertz contact, the true
/// stiffness falls toward 0 where no estimator can see it (the force is below the sensor
/// noise), and such labels would dominate the loss (3.9 % of the steps of physical sequences,
/// 87 % of a trained network's loss there).
const LABEL_CONTACT_FORCE_N: f64 = 0.05;

/// One closed-loop sequence: the stiffness-scaled PI tracks `profile_n` on the sequence's
/// object, in core's [`ClosedLoop`] (its approach, with a timeout, then its tracking
/// periods), as a benchmark run does. The sequence holds every sample the loop read, the
/// approach included, up to the profile's length; the loop runs the profile's length of
/// tracking after contact, of which the samples past that length are dropped (the approach's
/// length is not known before it ends). An approach that never reaches contact (a timeout
/// as long as the sequence) leaves a sequence of approach alone, as a real one would.
fn closed_loop_sequence(
    sequence_seed: u64,
    settings: &DatasetSettings,
    (profile_n, families): (&[f64], [Family; 4]),
    noise_n: f64,
    mut rng: ChaCha8Rng,
) -> Result<Sequence, LoopError> {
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
    let steps = profile_n.len();
    let plant = RecordingPlant {
        plant: SimulatedPlant::new(object, simulation)
            .expect("default simulation settings are valid"),
        generator: &settings.generator,
        physical,
        held_truth: None,
        capacity: steps,
        recorded: Vec::with_capacity(steps),
    };
    // Half the sequences are controlled with the LSM's own estimate, half with the truth
    // scaled by a slow random walk of η in [0.6, 1.8]: the errors a learned estimator makes.
    let u: f64 = StandardUniform.sample(&mut rng);
    let with_lsm = u < 0.5;
    let u: f64 = StandardUniform.sample(&mut rng);
    let ln_eta = 0.7f64.ln() + u * (1.5f64 / 0.7).ln();
    // The loop estimator's draw has its own stream, so without one every sequence is as it was.
    let mut loop_rng = ChaCha8Rng::seed_from_u64(sequence_seed);
    loop_rng.set_stream(17);
    let u: f64 = StandardUniform.sample(&mut loop_rng);
    let estimator = SequenceEstimator {
        lsm: Lsm::new(settings.lsm).expect("LSM settings validated by the caller"),
        driver: settings
            .loop_estimator
            .as_deref()
            .filter(|l| u < l.fraction())
            .map(LoopEstimator::build),
        with_lsm,
        ln_eta,
        rng,
        capacity: steps,
        lsm_n_per_mm: Vec::with_capacity(steps),
    };
    let controller = StiffnessScaledPi::new(PiSettings::for_period(period_s))
        .expect("the paper's gains are valid");
    let reference = SequenceTarget {
        profile_n,
        contact_step: ContactStep::draw(sequence_seed, settings),
        period_s,
    };
    let sequence_s = steps as f64 * period_s;
    let loop_settings = LoopSettings {
        duration_s: sequence_s,
        approach: Some(ApproachSettings {
            velocity_mm_s: APPROACH_MM_S,
            contact_force_n: CONTACT_FORCE_N,
            timeout_s: sequence_s,
        }),
    };
    let mut closed_loop = ClosedLoop::new(plant, estimator, controller, reference, loop_settings);
    let outcome = closed_loop.run_periods(
        |lp, time_s, period_s, sample| lp.tracking_step(time_s, period_s, sample),
        |lp, record| {
            // Only a non-finite command is refused; hold still instead.
            if lp
                .actuate(record.time_s, record.velocity_command_mm_s)
                .is_err()
            {
                lp.actuate(record.time_s, 0.0)?;
            }
            Ok(())
        },
        |_| {},
    );
    match outcome {
        Ok(_) | Err(LoopError::ContactNotReached { .. }) => {}
        Err(e) => return Err(e),
    }
    let (plant, estimator, _, _) = closed_loop.into_parts();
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
    for (&(force_n, position_mm, label), &k_e) in plant.recorded.iter().zip(&estimator.lsm_n_per_mm)
    {
        out.force_n.push(force_n);
        out.position_mm.push(position_mm);
        out.lsm_n_per_mm.push(k_e);
        out.stiffness_n_per_mm
            .push(label.unwrap_or(f64::from(k_e)) as f32);
    }
    Ok(out)
}

/// The plant of a closed-loop sequence: the simulated plant seen at the stored (float32)
/// precision, as the network and the runtime see it, with the sequence's stiffness label as
/// each sample's truth ([`physical_label`] on a physical object), recording every sample it
/// reads until the sequence is full.
struct RecordingPlant<'a> {
    plant: SimulatedPlant,
    generator: &'a GeneratorSettings,
    physical: bool,
    held_truth: Option<f64>,
    capacity: usize,
    /// Force and position as stored, and the label.
    recorded: Vec<(f32, f32, Option<f64>)>,
}

impl Plant for RecordingPlant<'_> {
    fn period_s(&self) -> f64 {
        self.plant.period_s()
    }

    fn read(&mut self) -> Result<Sample, PlantError> {
        let sample = self.plant.read()?;
        let force_n = sample.force_n as f32;
        let position_mm = sample.position_mm as f32;
        let label = sample.true_stiffness_n_per_mm.map(|truth| {
            if self.physical {
                physical_label(
                    truth,
                    self.plant.true_force_n(),
                    self.generator,
                    &mut self.held_truth,
                )
            } else {
                truth
            }
        });
        if self.recorded.len() < self.capacity {
            self.recorded.push((force_n, position_mm, label));
        }
        Ok(Sample {
            force_n: f64::from(force_n),
            position_mm: f64::from(position_mm),
            true_stiffness_n_per_mm: label,
            ..sample
        })
    }

    fn actuate(&mut self, velocity_mm_s: f64) -> Result<(), PlantError> {
        self.plant.actuate(velocity_mm_s)
    }

    fn stop(&mut self) -> Result<(), PlantError> {
        self.plant.stop()
    }
}

/// The k̂ that scales a closed-loop sequence's PI: the loop estimator's where the sequence
/// has one, else the LSM's or the label scaled by η(t), a slow random walk drawn every
/// sample. The LSM runs on every sample either way (from the force and position alone, as
/// the network's heuristic input) and its estimates are recorded.
struct SequenceEstimator {
    lsm: Lsm,
    driver: Option<Box<dyn StiffnessEstimator + Send>>,
    with_lsm: bool,
    ln_eta: f64,
    rng: ChaCha8Rng,
    capacity: usize,
    lsm_n_per_mm: Vec<f32>,
}

impl StiffnessEstimator for SequenceEstimator {
    fn update(&mut self, sample: &Sample) -> f64 {
        let stored = Sample::new(sample.time_s, sample.force_n, sample.position_mm);
        let k_e = self.lsm.update(&stored);
        if self.lsm_n_per_mm.len() < self.capacity {
            self.lsm_n_per_mm.push(k_e as f32);
        }
        // The driver sees every sample from the approach on, as in a benchmark run.
        let driven = self.driver.as_mut().map(|d| d.update(sample));
        let z: f64 = StandardNormal.sample(&mut self.rng);
        self.ln_eta = (self.ln_eta + 0.02 * z).clamp((0.6f64).ln(), (1.8f64).ln());
        match driven {
            Some(k) => k,
            None if self.with_lsm => k_e,
            None => self.ln_eta.exp() * sample.true_stiffness_n_per_mm.unwrap_or(k_e),
        }
    }

    fn reset(&mut self) {
        self.lsm.reset();
        if let Some(d) = self.driver.as_mut() {
            d.reset();
        }
    }
}

/// The target of a closed-loop sequence: the profile from contact on, started by its
/// [`ContactStep`] where it has one, holding its last value past its end.
struct SequenceTarget<'a> {
    profile_n: &'a [f64],
    contact_step: Option<ContactStep>,
    period_s: f64,
}

impl Reference for SequenceTarget<'_> {
    fn target_force_n(&self, time_s: f64, _sample: &Sample) -> f64 {
        let step = (time_s / self.period_s).round() as usize;
        match &self.contact_step {
            Some(contact_step) => contact_step.target_n(self.profile_n, step),
            None => self.profile_n[step.min(self.profile_n.len() - 1)],
        }
    }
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

/// Generates `count` sequences of `split` in parallel, in index order; the first sequence
/// that fails ([`make_sequence`]) fails the split, naming its index and seed.
pub fn make_split(
    settings: &DatasetSettings,
    split: Split,
    count: usize,
    on_done: &(dyn Fn() + Sync),
) -> Result<Vec<Sequence>, SequenceError> {
    (0..count)
        .into_par_iter()
        .map(|index| {
            let seed = sequence_seed(settings.seed, split, index);
            let sequence = make_sequence(seed, settings).map_err(|error| SequenceError {
                split,
                index,
                seed,
                error,
            });
            on_done();
            sequence
        })
        .collect()
}

/// A sequence whose closed loop failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{} sequence {index} (seed {seed:#x}): {error}", split.prefix())]
#[non_exhaustive]
pub struct SequenceError {
    /// The split it belongs to.
    pub split: Split,
    /// Its index in the split.
    pub index: usize,
    /// Its seed ([`sequence_seed`]).
    pub seed: u64,
    /// What the loop reported.
    pub error: LoopError,
}

/// The paper's estimator loss of one sequence: mean over steps of η² + 1/η² − 2,
/// η = k̂ / k.
///
/// ```
/// let l = adaptigrip_dataset::sequence_loss(&[2.0, 1.0], &[1.0, 1.0]);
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
