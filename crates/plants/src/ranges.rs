//! The valid range of every physical parameter a user can set: in a scenario file, in a
//! combination name (`fixed:K`, `oracle:ETA`) or on the command line.
//!
//! One table, applied everywhere: the scenario parser ([`crate::scenario`]) refuses a value
//! outside its range with the file, the object, the key and the range; the runners check
//! [`Conditions::validate`](crate::Conditions::validate) and
//! [`ObjectSpec::validate`](crate::ObjectSpec::validate) before anything moves, so a
//! scenario built in code gets the same answer. The ranges are what a real gripper can be
//! and what the models represent with every force, stiffness and metric finite; the
//! series-fingertip solve is exercised over the whole stiffness range by the plants' tests.
//!
//! | parameter | range | why |
//! |---|---|---|
//! | `period_s` | [1e-4, 1] s | a 10 kHz to 1 Hz control loop; the actuator's inner loop needs a whole step |
//! | `duration_s` | (0, 3600] s | an hour of tracking; also 10 to 1e6 control periods ([`TRACKING_STEPS`]) |
//! | `force_noise_n` | [0, 10] N | a force sensor noisier than 10 N measures nothing a gripper uses |
//! | `position_quantum_mm` | [0, 1] mm | an encoder coarser than 1 mm cannot resolve a grasp |
//! | `velocity_lag_s` | [0, 1] s | the inner velocity loop's time constant |
//! | `max_velocity_mm_s` | [1e-3, 1e4] mm/s | up to 10 m/s finger speed |
//! | `approach_velocity_mm_s` | [1e-3, 1000] mm/s | the closing speed before contact |
//! | `force_delay_s` | [0, 1] s | conversion and transport of a force reading (0: none) |
//! | `@lag:DELAY_MS:…`, `pi:lag:DELAY_MS:…` | [0, 1000] ms | `force_delay_s` in ms |
//! | `force_bandwidth_hz` | [0, 1e5] Hz | the force sensor's first-order low-pass corner (0: no filter) |
//! | `force_bias_drift_n_per_sqrt_s` | [0, 1] N/√s | the sensor's zero drift as a random walk (0: none) |
//! | `backlash_mm` | [0, 10] mm | lost motion of the drive at a reversal (0: none) |
//! | `period_jitter_s` | [0, 0.1] s | the host period's standard deviation; each period is clipped to [T/2, 3T/2] (0: none) |
//! | stiffnesses (`*_n_per_mm`, `k_n_per_mm1_5`, `fixed:K`) | [1e-9, 1e9] | the physical models' parameter bounds; the series solve converges over all of it |
//! | `fingertip_n_per_mm` | [0.1, 100] N/mm | a fingertip pad; it bounds the stiffness the loop sees, so one period's motion at contact moves the force by newtons |
//! | `hardening_n_per_mm` | [0, 1e9] N/mm | 0 is perfectly plastic |
//! | dampings (`*_n_s_per_mm`) | [1e-9, 1e9] N s/mm | the physical models' parameter bounds |
//! | forces (`contact_force_n`, targets, `yield_force_n`, `break_force_n`) | (0, 1e4] N | 10 kN is beyond any gripper; keeps every force and metric finite |
//! | `amplitude_n` | [0, 1e4] N | a force, and below the sine's mean |
//! | reference ramps and sine period (`rise_s`, `fall_s`, `period_s`) | [1e-4, 3600] s | no shorter than the shortest control period |
//! | reference holds and step time (`hold_*_s`, `at_s`) | [0, 3600] s | within an hour's run |
//! | `breakpoints_mm` | (0, 1000] mm | a gripper's stroke |
//! | `drift_mm` | (0, 10] mm | a slow shift of the contact point (breathing, swelling) |
//! | `drift_period_s` | [0.01, 3600] s | slow against the control loop |
//! | `friction_mu` | [0.01, 10] | the grasp planner divides by mu: F_d = 1.2 F_T / mu |
//! | `mass_kg` | (0, 100] kg | what a gripper lifts |
//! | `oracle:ETA` | [1e-3, 1000] | k̂ / k, a ratio around the stable interval (0.63, 2.37) |
//! | `bench --seeds` | [1, 1000] | bounds the benchmark's work |
//! | `stability --delay-steps` | [0, 20] control periods | 0.2 s at 100 Hz; the analysis solves on (D + 2)² unknowns, and longer delays are only stable for tiny gains |
//! | `stability --gains P,I`: P = K_P T | (0, 10] | ten times the paper's P = 1 |
//! | `stability --gains P,I`: I = K_I T | [0, 10] | twenty times the paper's I = 0.5 |

use std::fmt;

/// A closed interval [min, max], or (min, max] when `min_exclusive`, with its unit and the
/// reason it is what it is.
///
/// ```
/// use adaptigrip_plants::ranges::STIFFNESS_N_PER_MM;
/// assert!(STIFFNESS_N_PER_MM.contains(8.0));
/// assert!(!STIFFNESS_N_PER_MM.contains(1e200));
/// assert!(!STIFFNESS_N_PER_MM.contains(f64::NAN));
/// assert_eq!(STIFFNESS_N_PER_MM.to_string(), "[1e-9, 1e9] N/mm");
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    /// Lower bound.
    pub min: f64,
    /// Upper bound (inclusive).
    pub max: f64,
    /// Whether `min` itself is outside the range.
    pub min_exclusive: bool,
    /// The unit, as written after the interval (empty for ratios and counts).
    pub unit: &'static str,
    /// Why the range is what it is.
    pub why: &'static str,
}

impl Range {
    /// [min, max].
    pub const fn closed(min: f64, max: f64, unit: &'static str, why: &'static str) -> Self {
        Self {
            min,
            max,
            min_exclusive: false,
            unit,
            why,
        }
    }

    /// (min, max].
    pub const fn above(min: f64, max: f64, unit: &'static str, why: &'static str) -> Self {
        Self {
            min,
            max,
            min_exclusive: true,
            unit,
            why,
        }
    }

    /// Whether `value` is finite and inside.
    pub fn contains(&self, value: f64) -> bool {
        value.is_finite()
            && value <= self.max
            && if self.min_exclusive {
                value > self.min
            } else {
                value >= self.min
            }
    }

    /// `Ok(value)` inside, else the error naming `key`, the value and the range.
    pub fn check(&self, key: &str, value: f64) -> Result<f64, RangeError> {
        if self.contains(value) {
            Ok(value)
        } else {
            Err(RangeError {
                key: key.to_string(),
                value,
                range: *self,
            })
        }
    }

    /// What a value outside is told: `must be a finite number in [a, b] unit, got v`.
    pub fn message(&self, value: f64) -> String {
        format!("must be a finite number in {self}, got {}", Short(value))
    }
}

impl fmt::Display for Range {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let open = if self.min_exclusive { '(' } else { '[' };
        write!(f, "{open}{}, {}]", Short(self.min), Short(self.max))?;
        if !self.unit.is_empty() {
            write!(f, " {}", self.unit)?;
        }
        Ok(())
    }
}

/// A number as a person writes it in a range: `1e-9`, `0.01`, `3600`, `1e4`.
struct Short(f64);

impl fmt::Display for Short {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = self.0;
        if v.is_finite() && v != 0.0 && (v.abs() >= 1e4 || v.abs() < 1e-2) {
            write!(f, "{v:e}")
        } else {
            write!(f, "{v}")
        }
    }
}

/// A value outside its [`Range`].
///
/// ```
/// use adaptigrip_plants::ranges::PERIOD_S;
/// let e = PERIOD_S.check("period_s", 10.0).unwrap_err();
/// assert_eq!(e.to_string(), "`period_s` must be a finite number in [1e-4, 1] s, got 10");
/// ```
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{key}` {}", range.message(*value))]
pub struct RangeError {
    /// The parameter, as the user wrote it (key, flag or combination part).
    pub key: String,
    /// The refused value.
    pub value: f64,
    /// Its range.
    pub range: Range,
}

/// Control period T.
pub const PERIOD_S: Range = Range::closed(
    1e-4,
    1.0,
    "s",
    "a 10 kHz to 1 Hz control loop: slower cannot track a grasp, faster is below the actuator's inner-loop step",
);

/// Tracking duration after contact.
pub const DURATION_S: Range = Range::above(
    0.0,
    3600.0,
    "s",
    "an hour of tracking at most, so every run's steps and memory are bounded",
);

/// Tracking periods of a run, `duration_s / period_s` (rounded).
pub const TRACKING_STEPS: Range = Range::closed(
    10.0,
    1e6,
    "control periods",
    "at least 10 periods for the metrics to mean anything, at most 1e6 (a trace of about 80 MB)",
);

/// Standard deviation of the force sensor's noise.
pub const FORCE_NOISE_N: Range = Range::closed(
    0.0,
    10.0,
    "N",
    "a force sensor noisier than 10 N measures nothing a gripper uses",
);

/// The encoder's position quantum.
pub const POSITION_QUANTUM_MM: Range = Range::closed(
    0.0,
    1.0,
    "mm",
    "an encoder coarser than 1 mm cannot resolve a grasp (0: unquantized)",
);

/// Time constant of the actuator's inner velocity loop.
pub const VELOCITY_LAG_S: Range = Range::closed(
    0.0,
    1.0,
    "s",
    "a velocity loop slower than 1 s is no longer a velocity source (0: ideal)",
);

/// The actuator's velocity limit.
pub const MAX_VELOCITY_MM_S: Range = Range::closed(
    1e-3,
    1e4,
    "mm/s",
    "from a micrometre per second to 10 m/s finger speed",
);

/// The closing velocity before contact.
pub const APPROACH_VELOCITY_MM_S: Range = Range::closed(
    1e-3,
    1e3,
    "mm/s",
    "from a micrometre per second to 1 m/s closing speed",
);

/// Every stiffness of an object's model, and `fixed:K`.
pub const STIFFNESS_N_PER_MM: Range = Range::closed(
    crate::MIN_PARAMETER,
    crate::MAX_PARAMETER,
    "N/mm",
    "the physical models' parameter bounds; the series-fingertip solve converges over all of it",
);

/// The fingertip's stiffness, in series with every object.
pub const FINGERTIP_N_PER_MM: Range = Range::closed(
    0.1,
    100.0,
    "N/mm",
    "a fingertip pad, soft silicone to hard rubber; it bounds the stiffness the loop sees, so one period's motion at contact changes the force by newtons, not meganewtons",
);

/// The Hertzian contact constant K of F = K x^1.5.
pub const HERTZ_K_N_PER_MM1_5: Range = Range::closed(
    crate::MIN_PARAMETER,
    crate::MAX_PARAMETER,
    "N/mm^1.5",
    "the physical models' parameter bounds",
);

/// The elasto-plastic hardening modulus.
pub const HARDENING_N_PER_MM: Range = Range::closed(
    0.0,
    crate::MAX_PARAMETER,
    "N/mm",
    "0 is perfectly plastic; at most the largest stiffness",
);

/// Every damping.
pub const DAMPING_N_S_PER_MM: Range = Range::closed(
    crate::MIN_PARAMETER,
    crate::MAX_PARAMETER,
    "N s/mm",
    "the physical models' parameter bounds",
);

/// Every positive force: contact force, reference targets, yield and break forces.
pub const FORCE_N: Range = Range::above(
    0.0,
    1e4,
    "N",
    "10 kN is beyond any gripper, and keeps every force and metric finite",
);

/// A force amplitude (the sine reference's).
pub const FORCE_AMPLITUDE_N: Range = Range::closed(
    0.0,
    1e4,
    "N",
    "a force, and below the sine's mean so that the target stays positive",
);

/// Reference ramps and the sine's period.
pub const REFERENCE_RAMP_S: Range = Range::closed(
    1e-4,
    3600.0,
    "s",
    "no shorter than the shortest control period, no longer than the longest run",
);

/// Reference holds and the step's time.
pub const REFERENCE_HOLD_S: Range = Range::closed(0.0, 3600.0, "s", "within the longest run");

/// The piecewise object's breakpoints.
pub const BREAKPOINT_MM: Range = Range::above(0.0, 1e3, "mm", "within a gripper's stroke");

/// The amplitude of an object's zero-force drift.
pub const DRIFT_MM: Range = Range::above(
    0.0,
    10.0,
    "mm",
    "a slow shift of the contact point (breathing, swelling), not a second stroke",
);

/// The period of an object's zero-force drift.
pub const DRIFT_PERIOD_S: Range = Range::closed(
    0.01,
    3600.0,
    "s",
    "a drift is slow against the control loop; faster is vibration the sampled loop cannot see",
);

/// The fingertip-object friction coefficient.
pub const FRICTION_MU: Range = Range::closed(
    0.01,
    10.0,
    "",
    "the grasp planner divides by mu (F_d = 1.2 F_T / mu): from ice on steel to adhesive pads",
);

/// An object's mass.
pub const MASS_KG: Range = Range::above(0.0, 100.0, "kg", "what a gripper lifts");

/// `oracle:ETA`: k̂ / k.
pub const ORACLE_ETA: Range = Range::closed(
    1e-3,
    1e3,
    "",
    "a ratio around the stable interval (0.63, 2.37); far outside it is only a saturated loop",
);

/// `bench --seeds`: noise seeds per object x combination.
pub const BENCH_SEEDS: Range = Range::closed(
    1.0,
    1000.0,
    "",
    "bounds the benchmark's work: objects x combinations x seeds runs",
);

/// The force sensor's delay (a rig-like condition).
pub const FORCE_DELAY_S: Range = Range::closed(
    0.0,
    1.0,
    "s",
    "conversion and transport of a force reading: a few ms to a few periods (0: none)",
);

/// The delay of a lag-designed part's name (`@lag:DELAY_MS:BANDWIDTH_HZ`,
/// `pi:lag:DELAY_MS:BANDWIDTH_HZ`), in milliseconds: [`FORCE_DELAY_S`] in ms.
pub const LAG_DELAY_MS: Range = Range::closed(
    0.0,
    1000.0,
    "ms",
    "the force reading's delay, as in force_delay_s (0: none)",
);

/// The force sensor's bandwidth, the corner of a first-order low-pass (0: unfiltered).
pub const FORCE_BANDWIDTH_HZ: Range = Range::closed(
    0.0,
    1e5,
    "Hz",
    "a strain-gauge amplifier's or tactile sensor's filter corner (0: no filter)",
);

/// The force sensor's bias drift, a random walk.
pub const FORCE_BIAS_DRIFT: Range = Range::closed(
    0.0,
    1.0,
    "N/sqrt(s)",
    "the zero drift of a strain-gauge bridge (thermal, creep), as a random walk (0: none)",
);

/// Lost motion of the drive at a direction reversal.
pub const BACKLASH_MM: Range = Range::closed(
    0.0,
    10.0,
    "mm",
    "play of a lead-screw nut and gears, within a gripper's stroke (0: none)",
);

/// Standard deviation of the host's control period around its nominal value.
pub const PERIOD_JITTER_S: Range = Range::closed(
    0.0,
    0.1,
    "s",
    "scheduling and USB-frame jitter of a host loop; the model clips each period to T/2 .. 3T/2 (0: none)",
);

/// `stability --delay-steps`: how many control periods old the force measurement is.
pub const DELAY_STEPS: Range = Range::closed(
    0.0,
    20.0, // adaptigrip_stability::MAX_DELAY_STEPS (tests/stability.rs checks they agree)
    "control periods",
    "0.2 s at 100 Hz; the analysis solves on (D + 2)^2 unknowns, and a longer delay is only stable for tiny gains",
);

/// `stability --gains P,I`: the normalised proportional gain P = K_P T.
pub const PI_GAIN_P: Range = Range::above(
    0.0,
    10.0,
    "",
    "up to ten times the paper's P = 1; 0 has no proportional action to scale",
);

/// `stability --gains P,I`: the normalised integral gain I = K_I T.
pub const PI_GAIN_I: Range = Range::closed(
    0.0,
    10.0,
    "",
    "up to twenty times the paper's I = 0.5 (0: a P controller)",
);

/// Every range by the name it is documented under, for listings and tests.
pub const TABLE: &[(&str, Range)] = &[
    ("period_s", PERIOD_S),
    ("duration_s", DURATION_S),
    ("tracking steps (duration_s / period_s)", TRACKING_STEPS),
    ("force_noise_n", FORCE_NOISE_N),
    ("position_quantum_mm", POSITION_QUANTUM_MM),
    ("velocity_lag_s", VELOCITY_LAG_S),
    ("max_velocity_mm_s", MAX_VELOCITY_MM_S),
    ("approach_velocity_mm_s", APPROACH_VELOCITY_MM_S),
    ("force_delay_s", FORCE_DELAY_S),
    ("force_bandwidth_hz", FORCE_BANDWIDTH_HZ),
    ("force_bias_drift_n_per_sqrt_s", FORCE_BIAS_DRIFT),
    ("backlash_mm", BACKLASH_MM),
    ("period_jitter_s", PERIOD_JITTER_S),
    ("stiffness (N/mm), fixed:K", STIFFNESS_N_PER_MM),
    ("fingertip_n_per_mm", FINGERTIP_N_PER_MM),
    ("k_n_per_mm1_5", HERTZ_K_N_PER_MM1_5),
    ("hardening_n_per_mm", HARDENING_N_PER_MM),
    ("damping (N s/mm)", DAMPING_N_S_PER_MM),
    ("forces (contact, targets, yield, break)", FORCE_N),
    ("amplitude_n", FORCE_AMPLITUDE_N),
    ("rise_s, fall_s, sine period_s", REFERENCE_RAMP_S),
    ("hold_high_s, hold_low_s, at_s", REFERENCE_HOLD_S),
    ("breakpoints_mm", BREAKPOINT_MM),
    ("drift_mm", DRIFT_MM),
    ("drift_period_s", DRIFT_PERIOD_S),
    ("friction_mu", FRICTION_MU),
    ("mass_kg", MASS_KG),
    ("oracle:ETA", ORACLE_ETA),
    ("bench --seeds", BENCH_SEEDS),
    ("stability --delay-steps", DELAY_STEPS),
    ("stability --gains P", PI_GAIN_P),
    ("stability --gains I", PI_GAIN_I),
];

/// A run whose duration is too few or too many control periods ([`TRACKING_STEPS`]).
///
/// ```
/// use adaptigrip_plants::ranges::check_steps;
/// let e = check_steps("duration_s", 5.0, 1.0).unwrap_err();
/// assert_eq!(e.steps, 5.0);
/// assert!(e.to_string().contains("at least 10"));
/// ```
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "`{key}` = {duration_s} s at a period of {period_s} s is {steps} control periods: a run needs at least 10 and at most 1e6 ({})",
    TRACKING_STEPS.why
)]
pub struct StepsError {
    /// The duration's key or flag, as the user wrote it.
    pub key: String,
    /// The run's duration.
    pub duration_s: f64,
    /// The control period.
    pub period_s: f64,
    /// `duration_s / period_s`, rounded.
    pub steps: f64,
}

/// The number of tracking periods of `duration_s` at `period_s`, checked against
/// [`TRACKING_STEPS`]; the error names `key` (the duration's key or flag).
///
/// ```
/// use adaptigrip_plants::ranges::check_steps;
/// assert!(check_steps("duration_s", 80.0, 0.01).is_ok());
/// assert!(check_steps("duration_s", 5.0, 1.0).is_err());
/// ```
pub fn check_steps(key: &str, duration_s: f64, period_s: f64) -> Result<(), StepsError> {
    let steps = (duration_s / period_s).round();
    if TRACKING_STEPS.contains(steps) {
        Ok(())
    } else {
        Err(StepsError {
            key: key.to_string(),
            duration_s,
            period_s,
            steps,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_range_is_well_formed() {
        for (name, r) in TABLE {
            assert!(
                r.min.is_finite() && r.max.is_finite() && r.min < r.max,
                "{name}"
            );
            assert!(!r.why.is_empty(), "{name}");
            assert!(
                !r.contains(f64::NAN) && !r.contains(f64::INFINITY),
                "{name}"
            );
            assert!(!r.contains(f64::MAX) && !r.contains(-f64::MAX), "{name}");
            assert_eq!(r.contains(r.min), !r.min_exclusive, "{name}");
            assert!(r.contains(r.max), "{name}");
        }
    }

    #[test]
    fn ranges_print_as_written() {
        assert_eq!(DURATION_S.to_string(), "(0, 3600] s");
        assert_eq!(FRICTION_MU.to_string(), "[0.01, 10]");
        assert_eq!(FORCE_N.to_string(), "(0, 1e4] N");
        assert_eq!(
            FORCE_N.message(1e308),
            "must be a finite number in (0, 1e4] N, got 1e308"
        );
        assert_eq!(
            FORCE_N.message(f64::NAN),
            "must be a finite number in (0, 1e4] N, got NaN"
        );
        assert_eq!(
            FORCE_N.message(-1.0),
            "must be a finite number in (0, 1e4] N, got -1"
        );
    }
}
