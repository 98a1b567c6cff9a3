//! The paper's generalized-stiffness object (eq. 19) and its random generator (section 3).
//!
//! An object is x(t, F) = int_0^F dF / k_t(F) + C'(t): the finger displacement since first
//! contact at which the object pushes back with F at time t. Everything the paper leaves open
//! is fixed here, with these defaults (all in [`GeneratorSettings`]); they are the paper
//! family of each axis, and [`families`](crate::families) has the others:
//!
//! - **Base stiffness k_0(F).** `characteristic_points` = 5 points evenly spaced on
//!   0..`max_force_n` (0, 2.5, 5, 7.5, 10 N); at each, ln k_0 is drawn independently from
//!   U(ln 0.05, ln 8). Between points ln k_0 is linear in F (so k_0 is continuous, positive,
//!   and stays between its neighbouring point values); beyond the last point k_0 is constant.
//!   On a segment with ln k_0 = ln k_i + b (F - F_i), the compliance integral is closed-form:
//!   int dF / k_0 = (1 - e^{-b s}) / (b k_i), and so is its inverse, so
//!   [`position_at`](GeneralizedObject::position_at) and
//!   [`force_at`](GeneralizedObject::force_at) cost one `exp_m1` / `ln_1p` each, no iteration.
//! - **Stiffness drift.** k_t(F) = k_0(F) g(t): one time-varying factor for all forces, which
//!   keeps the integral closed-form (int_0^F dF / k_t = X_0(F) / g(t)). g is a smooth random
//!   function: knots every `stiffness_drift_interval_s` = 2.5 s, g = 1 at t = 0, the other
//!   knot values drawn from U(lo, hi) with lo = max(1 - Delta_k, k_min / min k_0) and
//!   hi = min(1 + Delta_k, k_max / max k_0), joined by smoothstep (C^1, never leaves the range
//!   of its two knots). So |k_t - k_0| / k_0 <= Delta_k (default `stiffness_drift` = 0.3) and
//!   k_t stays within [k_min, k_max]; the per-period relative change is at most
//!   1.5 (hi - lo) T / (interval lo) (0.51 % per 10 ms period by default).
//! - **Zero-force drift C'(t).** The same knot construction (every
//!   `zero_force_drift_interval_s` = 2.5 s, C'(0) = 0), knot values drawn from
//!   U(-0.02, 0.04) * X_0(F_max), with X_0(F_max) = int_0^{F_max} dF / k_0(F).
//! - **After the generated duration** both drift functions repeat: the knot sequence is
//!   periodic (its last knot joins back to the first), with a period of at least
//!   `duration_s`, so the object is defined, bounded and smooth for any t >= 0 (a closed-loop
//!   benchmark runs 80 s on objects generated for 20 s).
//! - **The force profile F(t)** of an [`OpenLoopSequence`]: starts at `min_force_n` = 0.1 N
//!   (first contact) and is a chain of segments: the first one a ramp (a grasp starts by
//!   loading), each later one with probability `hold_probability` = 0.25 a hold at the current force for U(0.2, 2) s (constant-force drift shows up there);
//!   otherwise a smoothstep ramp over U(0.2, 3) s to a target drawn on [0.1, 10] N from an
//!   equal mixture of the uniform and the arcsine distribution, the ramp stretched where
//!   needed so its peak rate 1.5 |dF| / duration stays below `max_force_rate_n_per_s` =
//!   20 N/s (at most 0.2 N per 10 ms period). The force is continuous, stays in
//!   [0.1, 10] N, and is close to uniform there: ramps between uniform targets spend more
//!   time in the middle of the range than at its ends, which the arcsine half compensates
//!   (over many sequences each tenth of the range holds 9-10 % of the samples, the lowest
//!   about 13 % because every sequence starts at 0.1 N).
//!
//! Randomness: one `ChaCha8Rng::seed_from_u64(seed)`; the object draws from stream 0, the
//! force profile from stream 1, and the object always draws every drift knot even when a drift
//! is switched off, so [`GeneratorSettings::without_drift`] keeps the same k_0 and the same
//! F(t) for a seed.
//!
//! Inputs outside the model's domain never panic or produce NaN: negative or non-finite time
//! is evaluated as t = 0; NaN or negative force as F = 0; NaN position gives F = 0; forces are
//! capped at [`MAX_MODEL_FORCE_N`] (so +inf position gives that value).

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{check_finite, check_non_negative, check_positive, invalid};
use crate::families::{Family, FamilySet, SequenceFamilies};
use crate::{ObjectModel, PlantsError};

/// The largest force, in N, a [`GeneralizedObject`] ever returns (its answer to absurd or
/// infinite positions), so every output stays finite.
pub const MAX_MODEL_FORCE_N: f64 = 1e9;

/// Most knots a drift function gets; beyond them it repeats (a guard for absurd
/// duration/interval ratios).
const MAX_KNOTS: usize = 100_000;

/// Most steps of one [`OpenLoopSequence`] (a memory guard checked by `validate`).
const MAX_SEQUENCE_STEPS: f64 = 1e8;

/// Shortest and longest hold of the force profile, in seconds.
const HOLD_S: (f64, f64) = (0.2, 2.0);

/// Shortest and longest ramp of the force profile before rate stretching, in seconds.
const RAMP_S: (f64, f64) = (0.2, 3.0);

/// Peak slope of smoothstep s(u) = u^2 (3 - 2u) on [0, 1].
const SMOOTHSTEP_PEAK: f64 = 1.5;

/// How random generalized objects and open-loop sequences are drawn. `Default` is the paper's
/// section-3 distribution with the choices documented in [the module](self).
///
/// ```
/// use adaptigrip_plants::GeneratorSettings;
/// let s = GeneratorSettings::default();
/// assert_eq!((s.min_stiffness_n_per_mm, s.max_stiffness_n_per_mm), (0.05, 8.0));
/// assert!(s.validate().is_ok());
/// let still = s.without_drift();
/// assert_eq!(still.stiffness_drift, 0.0);
/// assert!(!still.zero_force_drift);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeneratorSettings {
    /// Lower bound of the stiffness distribution (ln k ~ U(ln min, ln max)), in N/mm.
    pub min_stiffness_n_per_mm: f64,
    /// Upper bound of the stiffness distribution, the fingertip bound k_m, in N/mm.
    pub max_stiffness_n_per_mm: f64,
    /// Upper end of the characteristic force points and of the force profile, in N.
    pub max_force_n: f64,
    /// Lower end of the force profile (its starting value), in N.
    pub min_force_n: f64,
    /// Number of characteristic force points of k_0(F), evenly spaced on 0..max_force_n (>= 2).
    pub characteristic_points: usize,
    /// Largest relative drift Delta_k of k_t from k_0, in [0, 1) (0 disables the drift).
    pub stiffness_drift: f64,
    /// Spacing of the stiffness-drift knots, in seconds (sets how slow the drift is).
    pub stiffness_drift_interval_s: f64,
    /// Whether the zero-force drift C'(t) is on.
    pub zero_force_drift: bool,
    /// Lower end of C'(t) as a fraction of int_0^{F_max} dF / k_0 (the paper: -0.02).
    pub zero_force_drift_low: f64,
    /// Upper end of C'(t) as a fraction of int_0^{F_max} dF / k_0 (the paper: 0.04).
    pub zero_force_drift_high: f64,
    /// Spacing of the zero-force-drift knots, in seconds.
    pub zero_force_drift_interval_s: f64,
    /// Peak rate of the force profile, in N/s.
    pub max_force_rate_n_per_s: f64,
    /// Probability that a force-profile segment is a hold rather than a ramp, in [0, 1].
    pub hold_probability: f64,
    /// Length of one sequence, in seconds (also the shortest period of the drift functions).
    pub duration_s: f64,
    /// Sampling period of a sequence, in seconds.
    pub period_s: f64,
    /// The generator families each sequence draws from ([`families`](crate::families)); the
    /// default holds only the paper family of each axis, the choices documented above.
    #[serde(default)]
    pub families: FamilySet,
}

impl Default for GeneratorSettings {
    fn default() -> Self {
        Self {
            min_stiffness_n_per_mm: 0.05,
            max_stiffness_n_per_mm: 8.0,
            max_force_n: 10.0,
            min_force_n: 0.1,
            characteristic_points: 5,
            stiffness_drift: 0.3,
            stiffness_drift_interval_s: 2.5,
            zero_force_drift: true,
            zero_force_drift_low: -0.02,
            zero_force_drift_high: 0.04,
            zero_force_drift_interval_s: 2.5,
            max_force_rate_n_per_s: 20.0,
            hold_probability: 0.25,
            duration_s: 20.0,
            period_s: 0.01,
            families: FamilySet::PAPER,
        }
    }
}

impl GeneratorSettings {
    /// The same settings with no stiffness drift and no zero-force drift: time-invariant
    /// objects (k_t = k_0, C' = 0). For a seed, k_0 and the force profile stay the same.
    pub fn without_drift(self) -> Self {
        Self {
            stiffness_drift: 0.0,
            zero_force_drift: false,
            ..self
        }
    }

    /// Number of samples in one sequence: round(duration_s / period_s), at least 1.
    ///
    /// ```
    /// assert_eq!(adaptigrip_plants::GeneratorSettings::default().steps(), 2000);
    /// ```
    pub fn steps(&self) -> usize {
        let n = (self.duration_s / self.period_s).round();
        if n.is_finite() && n >= 1.0 {
            n.min(MAX_SEQUENCE_STEPS) as usize
        } else {
            1
        }
    }

    /// Checks every field; the error names the first one that is wrong. Besides finiteness
    /// and signs it bounds the scales (stiffness in [1e-9, 1e9] N/mm, forces up to
    /// [`MAX_MODEL_FORCE_N`], drift fractions in [-1, 1], at most 1e8 periods) so that every
    /// model output stays finite.
    ///
    /// ```
    /// use adaptigrip_plants::GeneratorSettings;
    /// let bad = GeneratorSettings { stiffness_drift: 1.5, ..Default::default() };
    /// assert!(bad.validate().unwrap_err().to_string().contains("stiffness_drift"));
    /// ```
    pub fn validate(&self) -> Result<(), PlantsError> {
        check_positive("min_stiffness_n_per_mm", self.min_stiffness_n_per_mm)?;
        check_positive("max_stiffness_n_per_mm", self.max_stiffness_n_per_mm)?;
        if self.max_stiffness_n_per_mm <= self.min_stiffness_n_per_mm {
            return Err(invalid(
                "max_stiffness_n_per_mm",
                self.max_stiffness_n_per_mm,
                "must exceed min_stiffness_n_per_mm",
            ));
        }
        if self.min_stiffness_n_per_mm < 1e-9 {
            return Err(invalid(
                "min_stiffness_n_per_mm",
                self.min_stiffness_n_per_mm,
                "must be >= 1e-9",
            ));
        }
        if self.max_stiffness_n_per_mm > 1e9 {
            return Err(invalid(
                "max_stiffness_n_per_mm",
                self.max_stiffness_n_per_mm,
                "must be <= 1e9",
            ));
        }
        check_positive("max_force_n", self.max_force_n)?;
        if self.max_force_n > MAX_MODEL_FORCE_N {
            return Err(invalid(
                "max_force_n",
                self.max_force_n,
                "must be <= MAX_MODEL_FORCE_N (1e9)",
            ));
        }
        check_non_negative("min_force_n", self.min_force_n)?;
        if self.min_force_n >= self.max_force_n {
            return Err(invalid(
                "min_force_n",
                self.min_force_n,
                "must be below max_force_n",
            ));
        }
        if !(2..=10_000).contains(&self.characteristic_points) {
            return Err(invalid(
                "characteristic_points",
                self.characteristic_points as f64,
                "must be in 2..=10000",
            ));
        }
        if !(self.stiffness_drift >= 0.0 && self.stiffness_drift < 1.0) {
            return Err(invalid(
                "stiffness_drift",
                self.stiffness_drift,
                "must be in [0, 1)",
            ));
        }
        check_positive(
            "stiffness_drift_interval_s",
            self.stiffness_drift_interval_s,
        )?;
        check_finite("zero_force_drift_low", self.zero_force_drift_low)?;
        check_finite("zero_force_drift_high", self.zero_force_drift_high)?;
        if self.zero_force_drift_low.abs() > 1.0 {
            return Err(invalid(
                "zero_force_drift_low",
                self.zero_force_drift_low,
                "must be in [-1, 1]",
            ));
        }
        if self.zero_force_drift_high.abs() > 1.0 {
            return Err(invalid(
                "zero_force_drift_high",
                self.zero_force_drift_high,
                "must be in [-1, 1]",
            ));
        }
        if self.zero_force_drift_high < self.zero_force_drift_low {
            return Err(invalid(
                "zero_force_drift_high",
                self.zero_force_drift_high,
                "must be >= zero_force_drift_low",
            ));
        }
        check_positive(
            "zero_force_drift_interval_s",
            self.zero_force_drift_interval_s,
        )?;
        check_positive("max_force_rate_n_per_s", self.max_force_rate_n_per_s)?;
        if !(0.0..=1.0).contains(&self.hold_probability) {
            return Err(invalid(
                "hold_probability",
                self.hold_probability,
                "must be in [0, 1]",
            ));
        }
        check_positive("duration_s", self.duration_s)?;
        check_positive("period_s", self.period_s)?;
        if self.period_s > self.duration_s {
            return Err(invalid(
                "period_s",
                self.period_s,
                "must not exceed duration_s",
            ));
        }
        if self.duration_s / self.period_s > MAX_SEQUENCE_STEPS {
            return Err(invalid(
                "duration_s",
                self.duration_s,
                "more than 1e8 periods per sequence",
            ));
        }
        if self.families.validate().is_err() {
            return Err(invalid(
                "families",
                self.families.bits() as f64,
                "every axis (profile, law, drift, start) needs at least one family",
            ));
        }
        Ok(())
    }

    /// These settings with every invalid field (and both sides of an inconsistent pair) put
    /// back to its default; what the infallible [`GeneralizedObject::random`] and
    /// [`generate_sequence`] use.
    ///
    /// ```
    /// use adaptigrip_plants::GeneratorSettings;
    /// let s = GeneratorSettings { period_s: f64::NAN, max_force_n: 20.0, ..Default::default() };
    /// let fixed = s.sanitized();
    /// assert_eq!((fixed.period_s, fixed.max_force_n), (0.01, 20.0));
    /// ```
    pub fn sanitized(self) -> Self {
        let d = Self::default();
        let mut s = self;
        for _ in 0..32 {
            let Err(PlantsError { setting, .. }) = s.validate() else {
                return s;
            };
            match setting {
                "min_stiffness_n_per_mm" | "max_stiffness_n_per_mm" => {
                    s.min_stiffness_n_per_mm = d.min_stiffness_n_per_mm;
                    s.max_stiffness_n_per_mm = d.max_stiffness_n_per_mm;
                }
                "max_force_n" | "min_force_n" => {
                    s.max_force_n = d.max_force_n;
                    s.min_force_n = d.min_force_n;
                }
                "characteristic_points" => s.characteristic_points = d.characteristic_points,
                "stiffness_drift" => s.stiffness_drift = d.stiffness_drift,
                "stiffness_drift_interval_s" => {
                    s.stiffness_drift_interval_s = d.stiffness_drift_interval_s
                }
                "zero_force_drift_low" | "zero_force_drift_high" => {
                    s.zero_force_drift_low = d.zero_force_drift_low;
                    s.zero_force_drift_high = d.zero_force_drift_high;
                }
                "zero_force_drift_interval_s" => {
                    s.zero_force_drift_interval_s = d.zero_force_drift_interval_s
                }
                "max_force_rate_n_per_s" => s.max_force_rate_n_per_s = d.max_force_rate_n_per_s,
                "hold_probability" => s.hold_probability = d.hold_probability,
                "families" => s.families = d.families,
                _ => {
                    s.duration_s = d.duration_s;
                    s.period_s = d.period_s;
                }
            }
        }
        d
    }
}

/// A smooth, bounded, periodic function of time through random knots: knot j at
/// t = j * interval, joined by smoothstep; the last knot joins back to the first.
#[derive(Clone, Debug, PartialEq)]
struct KnotSeries {
    /// Knots per second (1 / interval).
    rate_per_s: f64,
    values: Vec<f64>,
}

impl KnotSeries {
    fn constant(value: f64) -> Self {
        Self {
            rate_per_s: 1.0,
            values: vec![value],
        }
    }

    /// Value at `time_s` (finite, >= 0).
    #[inline]
    fn at(&self, time_s: f64) -> f64 {
        let n = self.values.len();
        if n < 2 {
            return self.values.first().copied().unwrap_or(0.0);
        }
        let u = time_s * self.rate_per_s;
        let (j, frac) = if u < 1e15 {
            // Integer wrap: much cheaper than a floating-point remainder.
            let whole = u.floor();
            ((whole as u64 % n as u64) as usize, u - whole)
        } else {
            let wrapped = u.rem_euclid(n as f64);
            let whole = wrapped.floor();
            ((whole as usize).min(n - 1), wrapped - whole)
        };
        let frac = frac.clamp(0.0, 1.0);
        let a = self.values[j];
        let b = self.values[if j + 1 == n { 0 } else { j + 1 }];
        a + (b - a) * (frac * frac * (3.0 - 2.0 * frac))
    }
}

/// Knots needed so that the periodic series does not repeat within `duration_s`.
fn knot_count(duration_s: f64, interval_s: f64) -> usize {
    let n = (duration_s / interval_s).ceil();
    if n.is_finite() && n >= 2.0 {
        (n as usize).min(MAX_KNOTS)
    } else {
        2
    }
}

/// Negative or non-finite time is evaluated as t = 0.
#[inline]
fn sanitize_time(time_s: f64) -> f64 {
    if time_s.is_finite() && time_s > 0.0 {
        time_s
    } else {
        0.0
    }
}

/// NaN or negative force is evaluated as F = 0; forces are capped at [`MAX_MODEL_FORCE_N`].
#[inline]
fn sanitize_force(force_n: f64) -> f64 {
    if force_n > 0.0 {
        force_n.min(MAX_MODEL_FORCE_N)
    } else {
        0.0
    }
}

/// The paper's generalized-stiffness object x(t, F) = int_0^F dF / k_t(F) + C'(t) (eq. 19).
///
/// Stateless apart from the last evaluated state (for
/// [`ObjectModel::stiffness_n_per_mm`]): the force depends only on the time and the position.
/// As an [`ObjectModel`] the compression it is given is the x of eq. 19 (finger displacement
/// since first contact, with the fingertip's share and any plant-level drift removed), so the
/// object pushes back as soon as x exceeds C'(t). See [the module](self) for how it is drawn.
///
/// ```
/// use adaptigrip_plants::{GeneralizedObject, GeneratorSettings};
/// let object = GeneralizedObject::random(7, &GeneratorSettings::default());
/// let x = object.position_at(3.0, 4.0);
/// assert!((object.force_at(3.0, x) - 4.0).abs() < 1e-9);
/// let k = object.stiffness_at(3.0, 4.0);
/// assert!((0.05..=8.0).contains(&k));
/// assert_eq!(object.zero_force_drift_mm(0.0), 0.0);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct GeneralizedObject {
    /// Spacing of the characteristic force points, in N.
    force_step_n: f64,
    /// ln k_0 at the characteristic points.
    ln_k: Vec<f64>,
    /// 1 / k_0 at the characteristic points, in mm/N.
    compliance: Vec<f64>,
    /// d ln k_0 / dF on the segment starting at each point (0 on the last), in 1/N.
    slope: Vec<f64>,
    /// X_0(F_i) = int_0^{F_i} dF / k_0 at the characteristic points, in mm.
    cum_compliance_mm: Vec<f64>,
    min_stiffness_n_per_mm: f64,
    max_stiffness_n_per_mm: f64,
    /// g(t): k_t(F) = k_0(F) g(t).
    stiffness_scale: KnotSeries,
    /// C'(t), in mm.
    zero_force_drift: KnotSeries,
    /// The loading/unloading hysteresis of the `law:hysteresis` family.
    play: Option<Play>,
    families: SequenceFamilies,
    last_time_s: f64,
    last_force_n: f64,
}

impl GeneralizedObject {
    /// Draws an object; the same seed and settings give the same object. Invalid settings are
    /// replaced field by field with their defaults ([`GeneratorSettings::sanitized`]); use
    /// [`try_random`](Self::try_random) to be told instead.
    pub fn random(seed: u64, settings: &GeneratorSettings) -> Self {
        Self::draw(seed, &settings.sanitized())
    }

    /// Draws an object after validating the settings.
    ///
    /// ```
    /// use adaptigrip_plants::{GeneralizedObject, GeneratorSettings};
    /// let bad = GeneratorSettings { characteristic_points: 1, ..Default::default() };
    /// assert!(GeneralizedObject::try_random(0, &bad).is_err());
    /// ```
    pub fn try_random(seed: u64, settings: &GeneratorSettings) -> Result<Self, PlantsError> {
        settings.validate()?;
        Ok(Self::draw(seed, settings))
    }

    fn draw(seed: u64, s: &GeneratorSettings) -> Self {
        let families = SequenceFamilies::draw(seed, s.families);
        let rng = &mut object_rng(seed);
        // What only the non-paper families draw has its own stream, so the paper families
        // draw exactly what they drew before families existed.
        let family_rng = &mut ChaCha8Rng::seed_from_u64(seed);
        family_rng.set_stream(3);
        let (k_min, k_max) = (s.min_stiffness_n_per_mm, s.max_stiffness_n_per_mm);
        // Loading is softer than unloading by 1 + softening: the base law is drawn so that
        // both branches stay within [k_min, k_max].
        let softening = match families.law {
            Family::LawHysteresis => uniform(family_rng, 0.5, 3.0),
            _ => 0.0,
        };
        let stiffness = base_law(rng, family_rng, s, families.law, softening);
        let n = stiffness.len();
        let ln_k: Vec<f64> = stiffness.iter().map(|k| k.ln()).collect();
        let compliance: Vec<f64> = stiffness.iter().map(|k| 1.0 / k).collect();
        let force_step_n = s.max_force_n / (n - 1) as f64;
        let mut slope: Vec<f64> = ln_k
            .windows(2)
            .map(|w| (w[1] - w[0]) / force_step_n)
            .collect();
        slope.push(0.0);
        let mut cum_compliance_mm = Vec::with_capacity(n);
        cum_compliance_mm.push(0.0);
        for i in 0..n - 1 {
            let next =
                cum_compliance_mm[i] + segment_compliance_mm(compliance[i], slope[i], force_step_n);
            cum_compliance_mm.push(next);
        }
        let deformation_mm = cum_compliance_mm[n - 1];

        // The drift g(t) keeps k_t = k_0 g within [k_min, k_max] on every branch.
        let k0_min = stiffness.iter().copied().fold(f64::INFINITY, f64::min) / (1.0 + softening);
        let k0_max = stiffness.iter().copied().fold(0.0, f64::max);
        let (stiffness_scale, zero_force_drift) = drift(
            rng,
            family_rng,
            s,
            families.drift,
            (k_min / k0_min, k_max / k0_max),
            deformation_mm,
        );
        let play = (softening > 0.0).then(|| {
            let half_width_mm = uniform(family_rng, 0.02, 0.15) * deformation_mm;
            Play {
                softening,
                half_width_mm,
                state_mm: -half_width_mm,
                dragging: true,
            }
        });

        Self {
            force_step_n,
            ln_k,
            compliance,
            slope,
            cum_compliance_mm,
            min_stiffness_n_per_mm: k_min,
            max_stiffness_n_per_mm: k_max,
            stiffness_scale,
            zero_force_drift,
            play,
            families,
            last_time_s: 0.0,
            last_force_n: 0.0,
        }
    }

    /// The families this object and its sequence were drawn from.
    pub fn families(&self) -> SequenceFamilies {
        self.families
    }

    /// Whether loading and unloading follow different curves (the `law:hysteresis` family):
    /// then the force depends on the path, and [`position_at`](Self::position_at),
    /// [`force_at`](Self::force_at) and [`stiffness_at`](Self::stiffness_at) answer for a move
    /// from the current state, which only [`ObjectModel::advance`] and [`press`](Self::press)
    /// change.
    pub fn is_hysteretic(&self) -> bool {
        self.play.is_some()
    }

    /// The segment holding `force_n` (finite, >= 0) and the offset into it, in N. Beyond the
    /// last characteristic point: the last index (constant stiffness there).
    #[inline]
    fn segment(&self, force_n: f64) -> (usize, f64) {
        let last = self.ln_k.len() - 1;
        let i = ((force_n / self.force_step_n).floor() as usize).min(last);
        let offset = (force_n - i as f64 * self.force_step_n).max(0.0);
        (i, offset)
    }

    /// X_0(F) = int_0^F dF / k_0(F), in mm, for finite F >= 0.
    #[inline]
    fn base_compliance_integral_mm(&self, force_n: f64) -> f64 {
        let (i, s) = self.segment(force_n);
        self.cum_compliance_mm[i] + segment_compliance_mm(self.compliance[i], self.slope[i], s)
    }

    /// The inverse of X_0: F with X_0(F) = `compliance_mm` (finite or +inf, >= 0), in N.
    #[inline]
    fn base_force_n(&self, compliance_mm: f64) -> f64 {
        let last = self.cum_compliance_mm.len() - 1;
        // Largest i with X_0(F_i) <= compliance (cum[0] = 0 <= compliance).
        let i = self
            .cum_compliance_mm
            .partition_point(|&c| c <= compliance_mm)
            .saturating_sub(1)
            .min(last);
        let rest_mm = compliance_mm - self.cum_compliance_mm[i];
        let stiffness = 1.0 / self.compliance[i];
        let b = self.slope[i];
        let offset = if i == last || b == 0.0 {
            rest_mm * stiffness
        } else {
            // (1 - e^{-b s}) / (b k_i) = rest  =>  s = -ln(1 - b k_i rest) / b.
            let s = -(-b * stiffness * rest_mm).ln_1p() / b;
            if s.is_finite() {
                s.clamp(0.0, self.force_step_n)
            } else {
                self.force_step_n
            }
        };
        let force = i as f64 * self.force_step_n + offset;
        if force.is_finite() {
            force.clamp(0.0, MAX_MODEL_FORCE_N)
        } else {
            MAX_MODEL_FORCE_N
        }
    }

    /// The base (t = 0) stiffness k_0(F), in N/mm.
    ///
    /// ```
    /// use adaptigrip_plants::{GeneralizedObject, GeneratorSettings};
    /// let o = GeneralizedObject::random(1, &GeneratorSettings::default());
    /// assert_eq!(o.base_stiffness_at(2.0), o.stiffness_at(0.0, 2.0));
    /// ```
    pub fn base_stiffness_at(&self, force_n: f64) -> f64 {
        let (i, s) = self.segment(sanitize_force(force_n));
        (self.ln_k[i] + self.slope[i] * s)
            .exp()
            .clamp(self.min_stiffness_n_per_mm, self.max_stiffness_n_per_mm)
    }

    /// The drift factor g(t) = k_t(F) / k_0(F) (the same for every F), dimensionless.
    pub fn stiffness_scale_at(&self, time_s: f64) -> f64 {
        self.stiffness_scale.at(sanitize_time(time_s))
    }

    /// k_t(F), the generalized stiffness at time `time_s` and force `force_n`, in N/mm; always
    /// in [min_stiffness, max_stiffness] of the generating settings. For a hysteretic object,
    /// the tangent of the branch that a move from the current state to F travels (the last
    /// branch when F is the current force).
    pub fn stiffness_at(&self, time_s: f64, force_n: f64) -> f64 {
        let t = sanitize_time(time_s);
        let force_n = sanitize_force(force_n);
        let (i, s) = self.segment(force_n);
        let mut k = (self.ln_k[i] + self.slope[i] * s).exp() * self.stiffness_scale.at(t);
        if let Some(play) = &self.play {
            if play.drags(self.elastic_mm(t, force_n)) {
                k /= 1.0 + play.softening;
            }
        }
        k.clamp(self.min_stiffness_n_per_mm, self.max_stiffness_n_per_mm)
    }

    /// The elastic coordinate q = int_0^F dF / k_t(F), in mm, for finite F >= 0 and t >= 0.
    #[inline]
    fn elastic_mm(&self, t: f64, force_n: f64) -> f64 {
        self.base_compliance_integral_mm(force_n) / self.stiffness_scale.at(t)
    }

    /// x(t, F) = int_0^F dF / k_t(F) + C'(t), in mm: the displacement since first contact at
    /// which the object pushes back with `force_n` at `time_s`. Strictly increasing in F.
    /// A hysteretic object adds its play's share of the move from the current state.
    pub fn position_at(&self, time_s: f64, force_n: f64) -> f64 {
        let t = sanitize_time(time_s);
        let q = self.elastic_mm(t, sanitize_force(force_n));
        let play_mm = self
            .play
            .map_or(0.0, |play| play.offset_mm(play.after(q).0));
        q + play_mm + self.zero_force_drift.at(t)
    }

    /// The force, in N, at which x(t, F) = `position_mm`: the inverse of
    /// [`position_at`](Self::position_at) in F, in closed form. 0 when the position is at or
    /// below C'(t) (no contact) or NaN; capped at [`MAX_MODEL_FORCE_N`] (also for +inf).
    ///
    /// ```
    /// use adaptigrip_plants::{GeneralizedObject, GeneratorSettings};
    /// let o = GeneralizedObject::random(3, &GeneratorSettings::default());
    /// assert_eq!(o.force_at(1.0, o.zero_force_drift_mm(1.0) - 0.1), 0.0);
    /// assert_eq!(o.force_at(1.0, f64::NAN), 0.0);
    /// assert!(o.force_at(1.0, f64::INFINITY).is_finite());
    /// ```
    pub fn force_at(&self, time_s: f64, position_mm: f64) -> f64 {
        let t = sanitize_time(time_s);
        self.force_of_elastic(t, self.elastic_of_position(t, position_mm))
    }

    /// The elastic coordinate q at `position_mm` (NaN for NaN), moving from the current state.
    fn elastic_of_position(&self, t: f64, position_mm: f64) -> f64 {
        let y = position_mm - self.zero_force_drift.at(t);
        match &self.play {
            Some(play) => play.elastic_at(y),
            None => y,
        }
    }

    /// The force at elastic coordinate `q_mm` (0 at or below 0, and for NaN).
    fn force_of_elastic(&self, t: f64, q_mm: f64) -> f64 {
        let compliance_mm = q_mm * self.stiffness_scale.at(t);
        if compliance_mm > 0.0 {
            self.base_force_n(compliance_mm)
        } else {
            0.0
        }
    }

    /// Presses the object to force `force_n` at `time_s` and returns the position and the
    /// tangent stiffness there, `(x, k)`: [`position_at`](Self::position_at) and
    /// [`stiffness_at`](Self::stiffness_at), after which a hysteretic object's state is the
    /// one this move left. What an open-loop sequence does at each sample.
    pub fn press(&mut self, time_s: f64, force_n: f64) -> (f64, f64) {
        let x = self.position_at(time_s, force_n);
        let k = self.stiffness_at(time_s, force_n);
        let (t, force_n) = (sanitize_time(time_s), sanitize_force(force_n));
        // Only a hysteretic object has a state to move.
        let q = self.play.is_some().then(|| self.elastic_mm(t, force_n));
        if let (Some(play), Some(q)) = (&mut self.play, q) {
            play.commit(q);
        }
        self.last_time_s = t;
        self.last_force_n = force_n;
        (x, k)
    }

    /// C'(t), the zero-force drift at `time_s`, in mm (C'(0) = 0).
    pub fn zero_force_drift_mm(&self, time_s: f64) -> f64 {
        self.zero_force_drift.at(sanitize_time(time_s))
    }

    /// The object's typical deformation int_0^{F_max} dF / k_0(F), in mm (the scale of C').
    pub fn deformation_scale_mm(&self) -> f64 {
        self.cum_compliance_mm.last().copied().unwrap_or(0.0)
    }

    /// The characteristic force points, in N.
    pub fn characteristic_forces_n(&self) -> Vec<f64> {
        (0..self.ln_k.len())
            .map(|i| i as f64 * self.force_step_n)
            .collect()
    }
}

/// int_0^s dF / (k_i e^{b F}) = (1 - e^{-b s}) / (b k_i), written with `exp_m1` so it stays
/// accurate for small b s; b = 0 gives s / k_i.
#[inline]
fn segment_compliance_mm(compliance: f64, slope: f64, offset_n: f64) -> f64 {
    if slope == 0.0 {
        compliance * offset_n
    } else {
        -(-slope * offset_n).exp_m1() / slope * compliance
    }
}

fn object_rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn profile_rng(seed: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(1);
    rng
}

impl ObjectModel for GeneralizedObject {
    /// Evaluates [`force_at`](GeneralizedObject::force_at)`(time_s, compression_mm)` and
    /// remembers the state for [`stiffness_n_per_mm`](ObjectModel::stiffness_n_per_mm).
    fn advance(&mut self, time_s: f64, _dt_s: f64, compression_mm: f64) -> f64 {
        let t = sanitize_time(time_s);
        let q = self.elastic_of_position(t, compression_mm);
        let force = self.force_of_elastic(t, q);
        if let Some(play) = &mut self.play {
            if q.is_finite() {
                play.commit(q);
            }
        }
        self.last_time_s = t;
        self.last_force_n = force;
        force
    }

    fn boxed_clone(&self) -> Box<dyn ObjectModel> {
        Box::new(self.clone())
    }

    fn reset(&mut self) {
        self.last_time_s = 0.0;
        self.last_force_n = 0.0;
        if let Some(play) = &mut self.play {
            *play = Play::virgin(play.softening, play.half_width_mm);
        }
    }

    /// k_t(F) at the last advanced state: the tangent of the force-position curve, and
    /// k_t(0) out of contact (the stiffness the object has at F = 0+).
    fn stiffness_n_per_mm(&self) -> Option<f64> {
        Some(self.stiffness_at(self.last_time_s, self.last_force_n))
    }

    fn probe(&self, time_s: f64, _dt_s: f64, compression_mm: f64) -> f64 {
        self.force_at(time_s, compression_mm)
    }
}

/// One open-loop sequence of the paper's training protocol: a random force profile F(t)
/// pressed into a random [`GeneralizedObject`], sampled every `period_s`. Element i is at
/// t = i * period_s.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OpenLoopSequence {
    /// Sampling period, in seconds.
    pub period_s: f64,
    /// F(t_i), in N.
    pub force_n: Vec<f64>,
    /// x(t_i) = x(t_i, F(t_i)), in mm.
    pub position_mm: Vec<f64>,
    /// k_t(F(t_i)), the target output of an estimator, in N/mm.
    pub stiffness_n_per_mm: Vec<f64>,
}

impl OpenLoopSequence {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.force_n.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.force_n.is_empty()
    }

    /// Time of sample `index`, in seconds.
    pub fn time_s(&self, index: usize) -> f64 {
        index as f64 * self.period_s
    }
}

/// Draws one open-loop sequence: the object is
/// [`GeneralizedObject::random`]`(seed, settings)`, the force profile is drawn as described in
/// [the module](self), and x and k are evaluated from eq. 19. 2000 steps with the default
/// settings. Invalid settings are replaced by their defaults
/// ([`GeneratorSettings::sanitized`]); [`try_generate_sequence`] reports them instead.
///
/// ```
/// use adaptigrip_plants::{generate_sequence, GeneratorSettings};
/// let s = generate_sequence(42, &GeneratorSettings::default());
/// assert_eq!(s.len(), 2000);
/// assert!(s.force_n.iter().all(|f| (0.1..=10.0).contains(f)));
/// assert_eq!(s, generate_sequence(42, &GeneratorSettings::default()));
/// ```
pub fn generate_sequence(seed: u64, settings: &GeneratorSettings) -> OpenLoopSequence {
    sequence_unchecked(seed, &settings.sanitized())
}

/// [`generate_sequence`] after validating the settings.
pub fn try_generate_sequence(
    seed: u64,
    settings: &GeneratorSettings,
) -> Result<OpenLoopSequence, PlantsError> {
    settings.validate()?;
    Ok(sequence_unchecked(seed, settings))
}

fn sequence_unchecked(seed: u64, settings: &GeneratorSettings) -> OpenLoopSequence {
    let mut object = GeneralizedObject::draw(seed, settings);
    let force_n = force_profile(seed, settings, object.families());
    let mut position_mm = Vec::with_capacity(force_n.len());
    let mut stiffness_n_per_mm = Vec::with_capacity(force_n.len());
    for (i, &f) in force_n.iter().enumerate() {
        let (x, k) = object.press(i as f64 * settings.period_s, f);
        position_mm.push(x);
        stiffness_n_per_mm.push(k);
    }
    OpenLoopSequence {
        period_s: settings.period_s,
        force_n,
        position_mm,
        stiffness_n_per_mm,
    }
}

/// The random force profile of the sequence `seed`: its start ([`Family`] of the start axis)
/// and then its profile family, every sample in [min_force_n, max_force_n].
fn force_profile(seed: u64, s: &GeneratorSettings, families: SequenceFamilies) -> Vec<f64> {
    let steps = s.steps();
    let rng = &mut profile_rng(seed);
    // The start's parameters have their own stream: the paper profile draws from its stream
    // exactly what it drew before families existed.
    let start_rng = &mut ChaCha8Rng::seed_from_u64(seed);
    start_rng.set_stream(4);
    let (f_min, f_max) = (s.min_force_n, s.max_force_n);
    let mut out = Vec::with_capacity(steps);
    // Whether the first segment may be anything (else it loads: a grasp starts by pressing,
    // and during a hold at first contact no estimator could know anything about k).
    let free_first = match families.start {
        Family::StartPreloaded => {
            out.push(uniform(start_rng, 0.5, 6.0).clamp(f_min, f_max));
            true
        }
        Family::StartGentle => {
            out.push(f_min);
            let rate_n_per_s = uniform(start_rng, 0.05, 0.5);
            let n = (uniform(start_rng, 1.0, 4.0) / s.period_s).ceil() as usize;
            for i in 1..=n.min(steps) {
                out.push((f_min + rate_n_per_s * i as f64 * s.period_s).min(f_max));
            }
            true
        }
        _ => {
            out.push(f_min);
            false
        }
    };
    match families.profile {
        Family::ProfileSmooth => smooth_profile(rng, s, &mut out),
        Family::ProfileSteps => segment_profile(rng, s, &mut out, free_first, step_segment),
        Family::ProfileRamps => segment_profile(rng, s, &mut out, free_first, ramp_segment),
        _ => paper_profile(rng, s, &mut out, free_first),
    }
    out.truncate(steps);
    out
}

/// Appends a move from `current` to `target` over `n` samples along `shape` (0 to 1 on 0 to
/// 1), clamped to the force range.
fn append_move(
    out: &mut Vec<f64>,
    s: &GeneratorSettings,
    (current, target): (f64, f64),
    n: usize,
    shape: fn(f64) -> f64,
) {
    let steps = s.steps();
    for i in 1..=n.max(1) {
        if out.len() >= steps {
            return;
        }
        let u = i as f64 / n.max(1) as f64;
        out.push((current + (target - current) * shape(u)).clamp(s.min_force_n, s.max_force_n));
    }
}

/// The last sample of a profile (every profile starts with one).
fn last(out: &[f64]) -> f64 {
    out.last().copied().unwrap_or(0.0)
}

fn smoothstep(u: f64) -> f64 {
    u * u * (3.0 - 2.0 * u)
}

fn linear(u: f64) -> f64 {
    u
}

/// A target on the force range: uniform, or above the current force when the segment must load.
fn next_target(rng: &mut ChaCha8Rng, s: &GeneratorSettings, current: f64, load: bool) -> f64 {
    let lo = if load {
        current.max(s.min_force_n)
    } else {
        s.min_force_n
    };
    uniform(rng, lo, s.max_force_n)
}

/// The paper family: holds and smoothstep ramps between uniform and arcsine targets,
/// rate-bounded.
fn paper_profile(
    rng: &mut ChaCha8Rng,
    s: &GeneratorSettings,
    out: &mut Vec<f64>,
    free_first: bool,
) {
    let steps = s.steps();
    let (f_min, f_max) = (s.min_force_n, s.max_force_n);
    let mut current = last(out);
    while out.len() < steps {
        let hold = rng.random::<f64>() < s.hold_probability && (out.len() > 1 || free_first);
        let (target, duration_s) = if hold {
            (current, uniform(rng, HOLD_S.0, HOLD_S.1))
        } else {
            // Half uniform, half arcsine: the arcsine half adds weight at the ends of the
            // range, which ramps between uniform targets cross less often than the middle.
            let u: f64 = rng.random();
            let arcsine = rng.random::<f64>() < 0.5;
            let w = if arcsine {
                0.5 * (1.0 - (std::f64::consts::PI * u).cos())
            } else {
                u
            };
            let target = f_min + (f_max - f_min) * w;
            let duration_s = uniform(rng, RAMP_S.0, RAMP_S.1)
                .max(SMOOTHSTEP_PEAK * (target - current).abs() / s.max_force_rate_n_per_s);
            (target, duration_s)
        };
        let n = ((duration_s / s.period_s).ceil().max(1.0) as usize).min(steps);
        append_move(out, s, (current, target), n, smoothstep);
        current = target;
    }
}

/// The `profile:smooth` family: a sum of four sinusoids (time scale 0.5 to 8 s, amplitudes
/// falling as 1 / j) over a random sub-range at least 1 N wide, followed from the start at
/// most at the rate bound.
fn smooth_profile(rng: &mut ChaCha8Rng, s: &GeneratorSettings, out: &mut Vec<f64>) {
    let (f_min, f_max) = (s.min_force_n, s.max_force_n);
    let scale_s = log_uniform(rng, 0.5, 8.0);
    let (a, b) = (uniform(rng, f_min, f_max), uniform(rng, f_min, f_max));
    let width = (a - b).abs().max(1.0_f64.min(f_max - f_min));
    let lo = a.min(b).min(f_max - width);
    let components: Vec<(f64, f64, f64)> = (1..=4)
        .map(|j| {
            let frequency_hz = uniform(rng, 0.3, 1.2) * j as f64 / scale_s;
            let phase = uniform(rng, 0.0, std::f64::consts::TAU);
            (1.0 / j as f64, frequency_hz, phase)
        })
        .collect();
    let total: f64 = components.iter().map(|c| c.0).sum();
    let step_n = s.max_force_rate_n_per_s * s.period_s;
    while out.len() < s.steps() {
        let t = out.len() as f64 * s.period_s;
        let y: f64 = components
            .iter()
            .map(|(amplitude, f, phase)| amplitude * (std::f64::consts::TAU * f * t + phase).sin())
            .sum();
        let target = lo + width * 0.5 * (1.0 + (y / (0.6 * total)).clamp(-1.0, 1.0));
        let current = last(out);
        out.push((current + (target - current).clamp(-step_n, step_n)).clamp(f_min, f_max));
    }
}

/// Appends a constant-rate move from `current` to `target` at `rate_n_per_s`.
fn append_linear_ramp(
    out: &mut Vec<f64>,
    s: &GeneratorSettings,
    (current, target): (f64, f64),
    rate_n_per_s: f64,
) {
    let n = ((target - current).abs() / rate_n_per_s / s.period_s).ceil() as usize;
    append_move(out, s, (current, target), n, linear);
}

/// Draws one segment of a profile from the last sample `current` onto `out`; `load`: the
/// segment must load.
type Segment = fn(&mut ChaCha8Rng, &GeneratorSettings, &mut Vec<f64>, f64, bool);

/// Appends `segment`s until the profile is full; the first loads unless `free_first`.
fn segment_profile(
    rng: &mut ChaCha8Rng,
    s: &GeneratorSettings,
    out: &mut Vec<f64>,
    free_first: bool,
    segment: Segment,
) {
    let mut load = !free_first;
    while out.len() < s.steps() {
        segment(rng, s, out, last(out), load);
        load = false;
    }
}

/// A segment of the `profile:steps` family: a hold of 0.3 to 3 s (not before a first
/// loading segment), then a near-step (linear, at 2.5 to 5 times the rate bound) to a uniform
/// target at least 0.3 N away.
fn step_segment(
    rng: &mut ChaCha8Rng,
    s: &GeneratorSettings,
    out: &mut Vec<f64>,
    current: f64,
    load: bool,
) {
    if !load {
        let hold = (uniform(rng, 0.3, 3.0) / s.period_s).ceil() as usize;
        append_move(out, s, (current, current), hold, linear);
    }
    let mut target = next_target(rng, s, current, load);
    if (target - current).abs() < 0.3 {
        target = if current + 0.3 <= s.max_force_n {
            current + 0.3
        } else {
            current - 0.3
        };
    }
    let rate = uniform(rng, 2.5, 5.0) * s.max_force_rate_n_per_s;
    append_linear_ramp(out, s, (current, target), rate);
}

/// A segment of the `profile:ramps` family: a constant-rate ramp at 0.01 to 1 times the rate
/// bound (log-uniform: 0.2 to 20 N/s by default) to a uniform target, then a plateau of 0 to
/// 3 s.
fn ramp_segment(
    rng: &mut ChaCha8Rng,
    s: &GeneratorSettings,
    out: &mut Vec<f64>,
    current: f64,
    load: bool,
) {
    let target = next_target(rng, s, current, load);
    let rate = log_uniform(rng, 0.01, 1.0) * s.max_force_rate_n_per_s;
    append_linear_ramp(out, s, (current, target), rate);
    let plateau = (uniform(rng, 0.0, 3.0) / s.period_s).round() as usize;
    if plateau > 0 {
        append_move(out, s, (target, target), plateau, linear);
    }
}

fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

fn log_uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    (lo.ln() + (hi.ln() - lo.ln()) * rng.random::<f64>()).exp()
}

/// k_0 at evenly spaced points on [0, max_force_n], by the law's family. The paper family
/// (and the hysteretic one, whose loading branch is `1 + softening` times softer) draws
/// `characteristic_points` independent log-uniform values from `rng`; the shaped families
/// draw their parameters from `family_rng` and sample the shape finely (4 or 8 points per
/// paper segment).
fn base_law(
    rng: &mut ChaCha8Rng,
    family_rng: &mut ChaCha8Rng,
    s: &GeneratorSettings,
    law: Family,
    softening: f64,
) -> Vec<f64> {
    let (k_min, k_max) = (s.min_stiffness_n_per_mm, s.max_stiffness_n_per_mm);
    let n = s.characteristic_points.max(2);
    let clamp_ln = |ln_k: f64| ln_k.clamp(k_min.ln(), k_max.ln()).exp();
    match law {
        Family::LawStiffening | Family::LawSoftening => {
            let m = 4 * (n - 1) + 1;
            let k_lo = log_uniform(family_rng, k_min, (k_max / 2.0).max(k_min));
            let k_hi = log_uniform(family_rng, (2.0 * k_lo).min(k_max), k_max);
            let power = log_uniform(family_rng, 1.0 / 3.0, 3.0);
            (0..m)
                .map(|i| {
                    let u = (i as f64 / (m - 1) as f64).powf(power);
                    let w = if law == Family::LawStiffening {
                        u
                    } else {
                        1.0 - u
                    };
                    clamp_ln(k_lo.ln() + (k_hi.ln() - k_lo.ln()) * w)
                })
                .collect()
        }
        Family::LawBump => {
            let m = 8 * (n - 1) + 1;
            let base = log_uniform(family_rng, k_min, k_max);
            let sign = if family_rng.random::<f64>() < 0.5 {
                1.0
            } else {
                -1.0
            };
            let amplitude = sign * uniform(family_rng, 0.5, 2.0);
            let centre_n = uniform(family_rng, 0.1, 0.9) * s.max_force_n;
            let width_n = uniform(family_rng, 0.08, 0.3) * s.max_force_n;
            (0..m)
                .map(|i| {
                    let f = i as f64 / (m - 1) as f64 * s.max_force_n;
                    let z = (f - centre_n) / width_n;
                    clamp_ln(base.ln() + amplitude * (-z * z).exp())
                })
                .collect()
        }
        _ => {
            let lo = (k_min * (1.0 + softening)).min(k_max);
            let (ln_min, ln_max) = (lo.ln(), k_max.ln());
            (0..n)
                .map(|_| {
                    let u: f64 = rng.random();
                    (ln_min + (ln_max - ln_min) * u).exp().clamp(lo, k_max)
                })
                .collect()
        }
    }
}

/// Knot spacing of the creep family's exponentials, in seconds.
const CREEP_KNOT_S: f64 = 0.25;

/// The drift factor g(t) and the zero-force drift C'(t), by the drift's family. `g_bounds`
/// are the factors that would take the stiffest or the softest point of k_0 out of range.
fn drift(
    rng: &mut ChaCha8Rng,
    family_rng: &mut ChaCha8Rng,
    s: &GeneratorSettings,
    family: Family,
    (g_floor, g_ceiling): (f64, f64),
    deformation_mm: f64,
) -> (KnotSeries, KnotSeries) {
    let range = |delta: f64| {
        (
            (1.0 - delta).max(g_floor).min(1.0),
            (1.0 + delta).min(g_ceiling).max(1.0),
        )
    };
    // Random knots, always drawn (the same stream whether the drift is on or off).
    let knots =
        |rng: &mut ChaCha8Rng, delta: f64, g_interval_s: f64, c_interval_s: f64, c_scale: f64| {
            let (lo, hi) = range(delta);
            let m = knot_count(s.duration_s, g_interval_s);
            let mut g = Vec::with_capacity(m);
            g.push(1.0);
            for _ in 1..m {
                let u: f64 = rng.random();
                g.push(lo + (hi - lo) * u);
            }
            let g = if delta > 0.0 {
                KnotSeries {
                    rate_per_s: 1.0 / g_interval_s,
                    values: g,
                }
            } else {
                KnotSeries::constant(1.0)
            };
            let m = knot_count(s.duration_s, c_interval_s);
            let (low, high) = (
                c_scale * s.zero_force_drift_low,
                c_scale * s.zero_force_drift_high,
            );
            let mut c = Vec::with_capacity(m);
            c.push(0.0);
            for _ in 1..m {
                let u: f64 = rng.random();
                c.push(deformation_mm * (low + (high - low) * u));
            }
            let c = if s.zero_force_drift {
                KnotSeries {
                    rate_per_s: 1.0 / c_interval_s,
                    values: c,
                }
            } else {
                KnotSeries::constant(0.0)
            };
            (g, c)
        };
    let delta = s.stiffness_drift;
    match family {
        Family::DriftFast => {
            let g_interval_s = uniform(family_rng, 0.5, 1.25);
            let c_interval_s = uniform(family_rng, 0.5, 1.25);
            knots(rng, delta, g_interval_s, c_interval_s, 1.0)
        }
        Family::DriftSlow => {
            let g_interval_s = uniform(family_rng, 5.0, 10.0);
            let c_interval_s = uniform(family_rng, 5.0, 10.0);
            knots(
                rng,
                (1.5 * delta).min(delta.max(0.9)),
                g_interval_s,
                c_interval_s,
                1.5,
            )
        }
        Family::DriftCreep => {
            let g = if delta > 0.0 {
                let (lo, hi) = range(delta);
                let sign = if family_rng.random::<f64>() < 0.5 {
                    1.0
                } else {
                    -1.0
                };
                let end = (1.0 + sign * uniform(family_rng, 0.3, 1.0) * delta).clamp(lo, hi);
                let tau_s = log_uniform(family_rng, 1.0, 20.0);
                exponential_knots(s.duration_s, 1.0, end - 1.0, tau_s)
            } else {
                KnotSeries::constant(1.0)
            };
            let c = if s.zero_force_drift {
                // Creep under load mostly; recovery (a negative drift) a third of the time.
                let end = if family_rng.random::<f64>() < 0.7 {
                    s.zero_force_drift_high
                } else {
                    s.zero_force_drift_low
                };
                let amplitude_mm = deformation_mm * uniform(family_rng, 0.5, 2.5) * end;
                let tau_s = log_uniform(family_rng, 0.5, 10.0);
                exponential_knots(s.duration_s, 0.0, amplitude_mm, tau_s)
            } else {
                KnotSeries::constant(0.0)
            };
            (g, c)
        }
        _ => knots(
            rng,
            delta,
            s.stiffness_drift_interval_s,
            s.zero_force_drift_interval_s,
            1.0,
        ),
    }
}

/// start + amplitude (1 - e^{-t / tau}) on knots every [`CREEP_KNOT_S`] up to `duration_s`,
/// mirrored back down to the start over the next `duration_s`, so the periodic series is
/// continuous where it repeats.
fn exponential_knots(duration_s: f64, start: f64, amplitude: f64, tau_s: f64) -> KnotSeries {
    let m = knot_count(2.0 * duration_s, CREEP_KNOT_S);
    let values = (0..m)
        .map(|j| {
            let t = j as f64 * CREEP_KNOT_S;
            let t = if t <= duration_s {
                t
            } else {
                2.0 * duration_s - t
            };
            start + amplitude * -(-t.max(0.0) / tau_s).exp_m1()
        })
        .collect();
    KnotSeries {
        rate_per_s: 1.0 / CREEP_KNOT_S,
        values,
    }
}

/// The hysteresis of the `law:hysteresis` family: a play operator on the elastic coordinate
/// q = int_0^F dF / k_t. Its state p follows q within a band of half-width r; the position is
/// x = q + softening (p + r) + C'. While q drags p (loading, or unloading past the band) the
/// tangent compliance is (1 + softening) / k_t; inside the band (just after a reversal) it is
/// 1 / k_t: unloading is stiffer than loading, as in elasto-plastic and granular contacts.
/// Closed form both ways, like the rest of the object.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Play {
    softening: f64,
    half_width_mm: f64,
    /// p, in mm; at least -r (the virgin state, where loading drags at once).
    state_mm: f64,
    /// Whether the last move that changed q dragged p.
    dragging: bool,
}

impl Play {
    fn virgin(softening: f64, half_width_mm: f64) -> Self {
        Self {
            softening,
            half_width_mm,
            state_mm: -half_width_mm,
            dragging: true,
        }
    }

    /// The state after a move to `q_mm`, and whether the move dragged it.
    fn after(&self, q_mm: f64) -> (f64, bool) {
        let r = self.half_width_mm;
        if q_mm > self.state_mm + r {
            (q_mm - r, true)
        } else if q_mm < self.state_mm - r {
            ((q_mm + r).max(-r), true)
        } else {
            (self.state_mm, false)
        }
    }

    /// The play's share of the position for state `state_mm`, in mm.
    fn offset_mm(&self, state_mm: f64) -> f64 {
        self.softening * (state_mm + self.half_width_mm)
    }

    /// Whether a move to `q_mm` travels the soft (dragging) branch; at the band's edge in
    /// the last move's direction, or at rest, the last branch.
    fn drags(&self, q_mm: f64) -> bool {
        if self.at_edge(q_mm) {
            self.dragging
        } else {
            self.after(q_mm).1
        }
    }

    /// Whether `q_mm` is on an edge of the band (where a committed drag leaves it).
    fn at_edge(&self, q_mm: f64) -> bool {
        let near = |edge: f64| (q_mm - edge).abs() <= 1e-12 * (1.0 + edge.abs());
        near(self.state_mm + self.half_width_mm) || near(self.state_mm - self.half_width_mm)
    }

    /// The elastic coordinate at y = x - C' (the inverse of q + offset(after(q))).
    fn elastic_at(&self, y_mm: f64) -> f64 {
        let (b, r, p) = (self.softening, self.half_width_mm, self.state_mm);
        let inside = y_mm - self.offset_mm(p);
        if inside > p + r {
            // Dragging up: p = q - r, y = q (1 + b).
            y_mm / (1.0 + b)
        } else if inside < p - r {
            // Dragging down: p = q + r, y = q (1 + b) + 2 b r; below -2r p stays at -r.
            let q = (y_mm - 2.0 * b * r) / (1.0 + b);
            if q < -2.0 * r {
                y_mm
            } else {
                q
            }
        } else {
            inside
        }
    }

    /// Moves to `q_mm`.
    fn commit(&mut self, q_mm: f64) {
        let (state, dragged) = self.after(q_mm);
        if dragged {
            self.dragging = true;
        } else if !self.at_edge(q_mm) {
            self.dragging = false;
        }
        self.state_mm = state;
    }
}
