//! Lifting a grasped object: the tangential load that the paper's grasp application
//! (section 5) plans its target force from, and the slip and damage that decide whether the
//! grasp succeeded.
//!
//! The arm lifts the gripper a fixed delay after the fingers first reach the contact force.
//! Each of the two finger contacts then carries half of the object's inertial load,
//! `F_T = m (g + a(t)) / 2`, through friction: the table's support is handed over to the
//! fingers during `transfer_s`, the arm accelerates upward for `accelerate_s`, moves at
//! constant speed for `cruise_s`, decelerates for `accelerate_s` and holds. Both the
//! hand-over and the acceleration pulses are smooth (a smoothstep and a sine-squared pulse),
//! as a jerk-limited arm produces them: a step in the load would make every controller lag
//! behind it for a period, whatever it estimates. The object slips
//! whenever the true normal force is below `F_T / mu` (Coulomb, equal static and kinetic
//! coefficients): it then accelerates relative to the fingers by `2 (F_T - mu F) / m`, and
//! friction brakes it again once the grip is back above the bound. The slip distance so
//! integrated separates incipient slip (a few milliseconds below the bound, fractions of a
//! millimetre: what any controller shows when it tracks a noisy target with a 20 % margin)
//! from a grasp that lets go. The model does not let the object fall: the load stays what
//! holding it requires, so a run shows how far a controller let the grasp slide rather than
//! stopping at the first instant.

use adaptigrip_core::{Plant, PlantError, Sample};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{check_non_negative, check_positive, invalid};
use crate::{PlantsError, SimulatedPlant};

/// Standard gravity, in m/s^2.
pub const GRAVITY_M_S2: f64 = 9.80665;

/// Finger contacts sharing the load: a two-finger gripper.
pub const CONTACTS: f64 = 2.0;

/// When and how the arm lifts.
///
/// ```
/// use adaptigrip_plants::LiftProfile;
/// let p = LiftProfile::default();
/// // Before the lift the table carries the object; when held, each finger carries half of
/// // its weight.
/// assert_eq!(p.tangential_force_n(0.2, -1.0), 0.0);
/// assert!((p.tangential_force_n(0.2, 100.0) - 0.2 * 9.80665 / 2.0).abs() < 1e-12);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LiftProfile {
    /// Time from the first contact to the start of the lift, in s.
    pub delay_s: f64,
    /// Time over which the table's support passes to the fingers, in s.
    pub transfer_s: f64,
    /// The arm's upward acceleration (and, later, deceleration), in m/s^2.
    pub acceleration_m_s2: f64,
    /// Duration of the acceleration and of the deceleration phase, in s.
    pub accelerate_s: f64,
    /// Constant-speed travel between them, in s.
    pub cruise_s: f64,
}

impl Default for LiftProfile {
    /// A brisk pick, as in the paper's demonstrations: lift 1 s after contact, the table's
    /// support handed over in 0.5 s while the arm accelerates (peak 3 m/s^2 over 0.5 s: a
    /// 0.75 m/s lift), 1.5 s of travel, the same deceleration, then hold.
    fn default() -> Self {
        Self {
            delay_s: 1.0,
            transfer_s: 0.5,
            acceleration_m_s2: 3.0,
            accelerate_s: 0.5,
            cruise_s: 1.5,
        }
    }
}

impl LiftProfile {
    /// Checks every field is finite, durations > 0 (delay >= 0), and the deceleration does
    /// not exceed gravity (the object would leave the fingers upward).
    ///
    /// ```
    /// use adaptigrip_plants::LiftProfile;
    /// assert!(LiftProfile::default().validate().is_ok());
    /// assert!(LiftProfile { acceleration_m_s2: 12.0, ..LiftProfile::default() }.validate().is_err());
    /// ```
    pub fn validate(&self) -> Result<(), PlantsError> {
        check_non_negative("lift.delay_s", self.delay_s)?;
        check_positive("lift.transfer_s", self.transfer_s)?;
        check_non_negative("lift.acceleration_m_s2", self.acceleration_m_s2)?;
        check_positive("lift.accelerate_s", self.accelerate_s)?;
        check_non_negative("lift.cruise_s", self.cruise_s)?;
        if self.acceleration_m_s2 >= GRAVITY_M_S2 {
            return Err(invalid(
                "lift.acceleration_m_s2",
                self.acceleration_m_s2,
                "must be below gravity (9.81 m/s^2)",
            ));
        }
        Ok(())
    }

    /// The arm's vertical acceleration `since_lift_s` after the lift began, in m/s^2: a
    /// sine-squared pulse of peak `acceleration_m_s2` up, cruise, the same pulse down.
    pub fn acceleration_at_m_s2(&self, since_lift_s: f64) -> f64 {
        let t = since_lift_s;
        let up_end = self.accelerate_s;
        let down_start = up_end + self.cruise_s;
        let pulse = |u: f64| {
            let s = (core::f64::consts::PI * u / self.accelerate_s).sin();
            self.acceleration_m_s2 * s * s
        };
        if t < 0.0 {
            0.0
        } else if t < up_end {
            pulse(t)
        } else if t < down_start {
            0.0
        } else if t < down_start + self.accelerate_s {
            -pulse(t - down_start)
        } else {
            0.0
        }
    }

    /// Tangential force at one finger contact for an object of `mass_kg`, `since_lift_s`
    /// after the lift began (negative: not yet), in N.
    pub fn tangential_force_n(&self, mass_kg: f64, since_lift_s: f64) -> f64 {
        if since_lift_s < 0.0 {
            return 0.0;
        }
        let u = (since_lift_s / self.transfer_s).min(1.0);
        let carried = u * u * (3.0 - 2.0 * u);
        let vertical = GRAVITY_M_S2 * carried + self.acceleration_at_m_s2(since_lift_s);
        mass_kg * vertical.max(0.0) / CONTACTS
    }

    /// Time from the lift's start to the end of its motion, in s.
    pub fn motion_s(&self) -> f64 {
        2.0 * self.accelerate_s + self.cruise_s
    }
}

/// What lifting an object did to the grasp.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct GraspOutcome {
    /// Time the lift began, in s (None: contact never reached).
    pub lift_start_s: Option<f64>,
    /// Total time the grasp was below the Coulomb bound, in s.
    pub slip_s: f64,
    /// First instant below the Coulomb bound, in s.
    pub first_slip_s: Option<f64>,
    /// Distance the object slid relative to the fingers, in mm.
    pub slip_mm: f64,
    /// Largest true normal force, in N.
    pub peak_force_n: f64,
    /// Largest tangential load per contact, in N.
    pub peak_tangential_force_n: f64,
}

impl GraspOutcome {
    /// Whether the object slid more than `tolerance_mm` relative to the fingers.
    pub fn slipped(&self, tolerance_mm: f64) -> bool {
        self.slip_mm > tolerance_mm
    }
}

/// A [`SimulatedPlant`] whose object is lifted: its samples carry the tangential force a
/// fingertip sensor measures (with the plant's force noise), and it keeps the grasp's
/// [`GraspOutcome`].
///
/// ```
/// use adaptigrip_core::Plant;
/// use adaptigrip_plants::{LiftProfile, LiftedPlant, LinearObject, SimulatedPlant, SimulationSettings};
/// let plant = SimulatedPlant::new(Box::new(LinearObject::new(1.0).unwrap()), SimulationSettings::ideal(0.01)).unwrap();
/// let mut lifted = LiftedPlant::new(plant, 0.2, 0.5, 1.0, LiftProfile::default()).unwrap();
/// lifted.actuate(0.0).unwrap();
/// assert_eq!(lifted.read().unwrap().tangential_force_n, 0.0);
/// assert!(!lifted.outcome().slipped(0.0));
/// ```
pub struct LiftedPlant {
    plant: SimulatedPlant,
    mass_kg: f64,
    friction_mu: f64,
    contact_force_n: f64,
    profile: LiftProfile,
    contact_at_s: Option<f64>,
    outcome: GraspOutcome,
    slip_velocity_m_s: f64,
    rng: ChaCha8Rng,
}

impl LiftedPlant {
    /// Lifts an object of `mass_kg` held with friction `friction_mu`; the lift begins
    /// `profile.delay_s` after the true force first reaches `contact_force_n`.
    pub fn new(
        plant: SimulatedPlant,
        mass_kg: f64,
        friction_mu: f64,
        contact_force_n: f64,
        profile: LiftProfile,
    ) -> Result<Self, PlantsError> {
        check_positive("mass_kg", mass_kg)?;
        check_positive("friction_mu", friction_mu)?;
        check_positive("contact_force_n", contact_force_n)?;
        profile.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(plant.settings().seed);
        rng.set_stream(11);
        let mut lifted = Self {
            plant,
            mass_kg,
            friction_mu,
            contact_force_n,
            profile,
            contact_at_s: None,
            outcome: GraspOutcome::default(),
            slip_velocity_m_s: 0.0,
            rng,
        };
        lifted.observe();
        Ok(lifted)
    }

    /// The wrapped plant (true force, damage, ...).
    pub fn plant(&self) -> &SimulatedPlant {
        &self.plant
    }

    /// What the lift has done so far.
    pub fn outcome(&self) -> GraspOutcome {
        self.outcome
    }

    /// The true tangential load per contact now, in N.
    pub fn true_tangential_force_n(&self) -> f64 {
        match self.outcome.lift_start_s {
            Some(start) => self
                .profile
                .tangential_force_n(self.mass_kg, self.plant.time_s() - start),
            None => 0.0,
        }
    }

    /// Updates contact, lift and slip bookkeeping for the plant's current state.
    fn observe(&mut self) {
        let now = self.plant.time_s();
        let force = self.plant.true_force_n();
        if self.contact_at_s.is_none() && force >= self.contact_force_n {
            self.contact_at_s = Some(now);
            self.outcome.lift_start_s = Some(now + self.profile.delay_s);
        }
        let load = self.true_tangential_force_n();
        self.outcome.peak_force_n = self.outcome.peak_force_n.max(force);
        self.outcome.peak_tangential_force_n = self.outcome.peak_tangential_force_n.max(load);
        let period_s = self.plant.settings().period_s;
        let deficit_n = load - force.max(0.0) * self.friction_mu;
        if load > 0.0 && deficit_n > 0.0 {
            self.outcome.slip_s += period_s;
            self.outcome.first_slip_s.get_or_insert(now);
        }
        // Relative motion: driven by the deficit while slipping, braked by the surplus after.
        let acceleration_m_s2 = CONTACTS * deficit_n / self.mass_kg;
        self.slip_velocity_m_s = (self.slip_velocity_m_s + acceleration_m_s2 * period_s).max(0.0);
        self.outcome.slip_mm += self.slip_velocity_m_s * period_s * 1000.0;
    }
}

impl Plant for LiftedPlant {
    fn period_s(&self) -> f64 {
        self.plant.period_s()
    }

    /// The wrapped plant's sample with the measured tangential force.
    fn read(&mut self) -> Result<Sample, PlantError> {
        let sample = self.plant.read()?;
        let load = self.true_tangential_force_n();
        let measured = if load > 0.0 {
            self.plant
                .settings()
                .sensor
                .measure_force_n(load, &mut self.rng)
        } else {
            0.0
        };
        Ok(sample.with_tangential_force(measured))
    }

    /// Advances the wrapped plant, then checks contact, lift and slip.
    fn actuate(&mut self, velocity_mm_s: f64) -> Result<(), PlantError> {
        self.plant.actuate(velocity_mm_s)?;
        self.observe();
        Ok(())
    }

    fn stop(&mut self) -> Result<(), PlantError> {
        self.plant.stop()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{LinearObject, SimulationSettings};

    fn plant(k: f64) -> SimulatedPlant {
        SimulatedPlant::new(
            Box::new(LinearObject::new(k).unwrap()),
            SimulationSettings::ideal(0.01),
        )
        .unwrap()
    }

    #[test]
    fn load_follows_the_lift_phases() {
        let p = LiftProfile::default();
        let m = 0.5;
        let half_weight = m * GRAVITY_M_S2 / 2.0;
        assert_eq!(p.tangential_force_n(m, -0.1), 0.0);
        // Half-way through the hand-over, accelerating: half the weight plus the inertia.
        // Half-way through the hand-over, at the acceleration's peak: half the weight plus the
        // full inertial load.
        let peak = p.tangential_force_n(m, 0.25);
        assert!((peak - (0.5 * half_weight + m * 3.0 / 2.0)).abs() < 1e-12);
        assert!((p.tangential_force_n(m, 1.0) - half_weight).abs() < 1e-12);
        assert!((p.tangential_force_n(m, 2.25) - (half_weight - m * 3.0 / 2.0)).abs() < 1e-12);
        assert!((p.tangential_force_n(m, 10.0) - half_weight).abs() < 1e-12);
        // Smooth: no step anywhere, in 1 ms steps the load changes by less than 1 %.
        let mut t = -0.1;
        while t < 4.0 {
            let d = p.tangential_force_n(m, t + 0.001) - p.tangential_force_n(m, t);
            assert!(d.abs() < 0.02 * half_weight, "step of {d} N at {t} s");
            t += 0.001;
        }
    }

    #[test]
    fn invalid_profiles_are_refused_by_name() {
        let e = LiftProfile {
            transfer_s: 0.0,
            ..LiftProfile::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.to_string().contains("lift.transfer_s"), "{e}");
        assert!(LiftedPlant::new(plant(1.0), f64::NAN, 0.5, 1.0, LiftProfile::default()).is_err());
        assert!(LiftedPlant::new(plant(1.0), 0.2, 0.0, 1.0, LiftProfile::default()).is_err());
    }

    /// Pressing to a constant 3 N: a 0.2 kg object at mu 0.5 needs at most
    /// 0.2 (9.81 + 3) / 2 / 0.5 = 2.56 N, so it holds; at mu 0.1 it needs 12.8 N and slides
    /// away: with at least 1.25 N of deficit per contact for the 4 s after the hand-over,
    /// over 0.5 * 12.5 m/s^2 * (4 s)^2 = 100 m.
    #[test]
    fn slip_is_the_coulomb_bound_on_the_true_force() {
        for (mu, slips) in [(0.5, false), (0.1, true)] {
            let mut lifted =
                LiftedPlant::new(plant(1.0), 0.2, mu, 1.0, LiftProfile::default()).unwrap();
            // 3 mm into a 1 N/mm object in series with nothing: 3 N.
            for _ in 0..300 {
                let v = if lifted.plant().true_force_n() < 3.0 {
                    10.0
                } else {
                    0.0
                };
                lifted.actuate(v).unwrap();
            }
            for _ in 0..500 {
                lifted.actuate(0.0).unwrap();
            }
            let out = lifted.outcome();
            assert!(out.lift_start_s.is_some());
            assert_eq!(out.slipped(1.0), slips, "mu {mu}: {out:?}");
            assert_eq!(out.first_slip_s.is_some(), slips, "mu {mu}: {out:?}");
            if slips {
                assert!(out.slip_mm > 1.0e5, "{out:?}");
            } else {
                assert_eq!(out.slip_mm, 0.0);
            }
            assert!(out.peak_force_n >= 3.0 && out.peak_force_n < 3.2, "{out:?}");
            let s = lifted.read().unwrap();
            assert!(
                s.tangential_force_n > 0.9 && s.tangential_force_n < 1.0,
                "{s:?}"
            );
        }
    }
}
