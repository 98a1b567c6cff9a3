//! A short identification experiment before any controller takes over.

use crate::{ControllerError, SettingError};
use adaptigrip_core::{Controller, Sample, Target};

/// Settings of [`Excited`].
///
/// ```
/// let s = adaptigrip_controllers::ExcitationSettings::for_period(0.01);
/// assert_eq!(s.duration_s, 4.0);
/// assert!(s.validate().is_ok());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExcitationSettings {
    /// Control period T, in seconds.
    pub period_s: f64,
    /// How long the experiment runs after contact, in seconds.
    pub duration_s: f64,
    /// Half-width of the relay's force band, in newtons.
    pub band_n: f64,
    /// The force rates the relay drives at, drawn anew at each switch, in N/s: (lowest,
    /// highest).
    pub rates_n_per_s: (f64, f64),
    /// The lowest force the band is centred on, in newtons (keeps the finger on the object).
    pub min_centre_n: f64,
    /// Velocity command limit, in mm/s.
    pub max_velocity_mm_s: f64,
    /// Seed of the rate draws.
    pub seed: u64,
}

impl ExcitationSettings {
    /// 4 s of a relay with a ±0.15 N band, rates of 4 to 16 N/s, centred on at least 1 N.
    pub fn for_period(period_s: f64) -> Self {
        Self {
            period_s,
            duration_s: 4.0,
            band_n: 0.15,
            rates_n_per_s: (4.0, 16.0),
            min_centre_n: 1.0,
            max_velocity_mm_s: 100.0,
            seed: 1,
        }
    }

    /// Checks every field; the error names the wrong one.
    pub fn validate(&self) -> Result<(), ControllerError> {
        SettingError::require_positive("period_s", self.period_s)?;
        SettingError::require_non_negative("duration_s", self.duration_s)?;
        SettingError::require_positive("band_n", self.band_n)?;
        SettingError::require_positive("rates_n_per_s.0", self.rates_n_per_s.0)?;
        SettingError::require_positive("rates_n_per_s.1", self.rates_n_per_s.1)?;
        SettingError::require_non_negative("min_centre_n", self.min_centre_n)?;
        SettingError::require_positive("max_velocity_mm_s", self.max_velocity_mm_s)?;
        Ok(())
    }
}

/// Runs a relay experiment for `duration_s` after contact, then hands over to `inner`.
///
/// Identification (`adaptigrip identify`) needs a recording whose velocity and force change
/// quickly and at several rates; a tracking run, slow by design, has little of that. The
/// relay is Åström's experiment: it drives the force up at a rate r (the velocity r / k̂)
/// until the reading leaves the band above the centre, then down until it leaves it below,
/// with r drawn from `rates_n_per_s` at each switch, so the switching frequency, set by the
/// rig's lag, varies. The force stays within the band plus r × the rig's lag around the
/// centre (the first target, at least `min_centre_n`), so it stays inside the plan's force
/// range. The plan goes on meanwhile, so the run's metrics count the experiment's distance
/// from it: its first cycle is not a tracking result (a centre that follows the plan was
/// tried: on a 1 N/mm spring under a 15 ms, 20 Hz rig it identified 25.9 Hz and 16.5 ms,
/// the fixed centre 16.5 Hz and 13.3 ms). `inner` starts fresh when the experiment ends (it was not run during it, so its
/// integrator holds nothing of it).
///
/// ```
/// use adaptigrip_core::{Controller, Sample, Target};
/// use adaptigrip_controllers::{ExcitationSettings, Excited, PiSettings, StiffnessScaledPi};
/// let pi = StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap();
/// let mut c = Excited::new(pi, ExcitationSettings::for_period(0.01)).unwrap();
/// // Below the band around 2 N: closing at a rate of 4 to 16 N/s on a 2 N/mm object.
/// let v = c.update(&Sample::new(0.0, 1.5, 0.0), &Target::now(2.0), 2.0);
/// assert!((2.0..=8.0).contains(&v), "{v}");
/// ```
#[derive(Clone, Debug)]
pub struct Excited<C> {
    inner: C,
    settings: ExcitationSettings,
    steps: u64,
    centre_n: Option<f64>,
    direction: f64,
    rate_n_per_s: f64,
    last_stiffness_n_per_mm: f64,
    rng: u64,
}

impl<C: Controller> Excited<C> {
    /// `inner` after the experiment `settings` describes.
    pub fn new(inner: C, settings: ExcitationSettings) -> Result<Self, ControllerError> {
        settings.validate()?;
        let mut s = Self {
            inner,
            settings,
            steps: 0,
            centre_n: None,
            direction: 1.0,
            rate_n_per_s: 0.0,
            last_stiffness_n_per_mm: 1.0,
            rng: 0,
        };
        s.reset_experiment();
        Ok(s)
    }

    /// Whether the experiment is over.
    pub fn done(&self) -> bool {
        self.steps as f64 * self.settings.period_s >= self.settings.duration_s
    }

    fn reset_experiment(&mut self) {
        self.steps = 0;
        self.centre_n = None;
        self.direction = 1.0;
        self.rng = self.settings.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
        self.rate_n_per_s = self.draw_rate();
        self.last_stiffness_n_per_mm = 1.0;
    }

    /// A rate uniform in `rates_n_per_s` (xorshift: the experiment needs no statistical
    /// quality, only reproducibility without a dependency).
    fn draw_rate(&mut self) -> f64 {
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        let u = (self.rng >> 11) as f64 / (1u64 << 53) as f64;
        let (lo, hi) = self.settings.rates_n_per_s;
        lo + u * (hi - lo)
    }
}

impl<C: Controller> Controller for Excited<C> {
    fn update(&mut self, sample: &Sample, target: &Target<'_>, stiffness_n_per_mm: f64) -> f64 {
        if self.done() {
            return self.inner.update(sample, target, stiffness_n_per_mm);
        }
        self.steps += 1;
        if self.done() {
            self.inner.reset();
        }
        if stiffness_n_per_mm.is_finite() && stiffness_n_per_mm > 0.0 {
            self.last_stiffness_n_per_mm = stiffness_n_per_mm;
        }
        if !sample.force_n.is_finite() {
            return 0.0;
        }
        let min_centre = self.settings.min_centre_n;
        let centre = *self.centre_n.get_or_insert(if target.force_n.is_finite() {
            target.force_n.max(min_centre)
        } else {
            min_centre
        });
        let band = self.settings.band_n;
        if self.direction > 0.0 && sample.force_n > centre + band {
            self.direction = -1.0;
            self.rate_n_per_s = self.draw_rate();
        } else if self.direction < 0.0 && sample.force_n < centre - band {
            self.direction = 1.0;
            self.rate_n_per_s = self.draw_rate();
        }
        let limit = self.settings.max_velocity_mm_s;
        (self.direction * self.rate_n_per_s / self.last_stiffness_n_per_mm).clamp(-limit, limit)
    }

    fn reset(&mut self) {
        self.inner.reset();
        self.reset_experiment();
    }

    fn period_s(&self) -> Option<f64> {
        self.inner.period_s()
    }

    fn preview_steps(&self) -> usize {
        self.inner.preview_steps()
    }
}
