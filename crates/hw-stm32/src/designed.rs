//! The built-in image's parts, built from a [`PartsDesign`]: one firmware image runs every
//! combination of a built-in estimator (least squares, the Kalman filter, the LSTM, a fixed
//! k̂), `@lag` alignment or none, and either the stiffness-scaled PI with the gains and
//! feed-forward the host designed (`pi`, `pi:h2`, `pi:lag`, `pi:P:I`) or the MPC with the
//! host's settings, in a Smith predictor for `mpc:lag` (`mpc`, `mpc:lag`; its QP solved by
//! [`ActiveSetMpc`], the `no_std` solver the host's parity tests hold to clarabel's plans).
//!
//! Why parameters over the wire rather than an image per combination: a design is a handful
//! of numbers (the PI's P and I, a lead, a lag), and the host's design of them (`pi:lag` for
//! an identified lag, a Kalman filter for the rig's noise) changes with every rig. One image,
//! flashed once, serves every designed loop; the host sends the design with its
//! `Configure`, the device checks every value against its range ([`PartsDesign::problem`])
//! and builds the parts with the same code the host's bench builds them with, and the
//! design in force goes into the handshake's answer and every run's record.
//!
//! The parts are the host's own types: [`LagAligned`] around a [`DeviceEstimator`], and
//! [`StiffnessScaledPi`] with [`PiSettings`] made from the design (or [`LagCompensated`]
//! around [`ActiveSetMpc`] with [`MpcSettings`]), so the loop the host benches and the loop
//! the device closes are the same code with the same parameters (up to the design's f32 on
//! the wire; the MPC's QP is solved by another method, to the same optimum).

use crate::protocol::{
    ControllerDesign, DesignParameter, DesignProblem, EstimatorDesign, PartsDesign,
};
use adaptigrip_controllers::{
    ActiveSetMpc, CompensatedLag, LagCompensated, MpcSettings, PiSettings, StiffnessScaledPi,
};
use adaptigrip_core::{Controller, Sample, StiffnessEstimator, Target};
use adaptigrip_estimators::{
    Fixed, Kalman, KalmanSettings, LagAligned, Lsm, LsmSettings, NativeLstmEstimator, SensorLag,
};

/// The shape of the network the built-in image carries (the shipped model's: 2 layers of 64).
pub type DeviceLstm<'m> = NativeLstmEstimator<'m, 2, 64>;

/// One of the built-in estimators, chosen by a design at run time. Held in place, not boxed:
/// the device has no heap, and its RAM holds the largest variant (the LSTM's state) anyway.
#[derive(Clone, Debug)]
#[allow(clippy::large_enum_variant)]
pub enum DeviceEstimator<'m> {
    /// Least squares with the hold rule.
    Lsm(Lsm),
    /// The Kalman filter on compliance and drift.
    Kalman(Kalman),
    /// The LSTM residual estimator on the image's network.
    Lstm(DeviceLstm<'m>),
    /// A constant k̂ (also what split mode's device holds: the host's estimate replaces it).
    Fixed(Fixed),
}

impl StiffnessEstimator for DeviceEstimator<'_> {
    fn update(&mut self, sample: &Sample) -> f64 {
        match self {
            Self::Lsm(e) => e.update(sample),
            Self::Kalman(e) => e.update(sample),
            Self::Lstm(e) => e.update(sample),
            Self::Fixed(e) => e.update(sample),
        }
    }

    fn reset(&mut self) {
        match self {
            Self::Lsm(e) => e.reset(),
            Self::Kalman(e) => e.reset(),
            Self::Lstm(e) => e.reset(),
            Self::Fixed(e) => e.reset(),
        }
    }

    fn period_s(&self) -> Option<f64> {
        match self {
            Self::Lsm(e) => e.period_s(),
            Self::Kalman(e) => e.period_s(),
            Self::Lstm(e) => e.period_s(),
            Self::Fixed(e) => e.period_s(),
        }
    }
}

/// The estimator a design builds: the chosen one, its positions aligned when the design
/// says `@lag` (a lag of zero passes them through).
pub type DesignedEstimator<'m> = LagAligned<DeviceEstimator<'m>>;

/// The controller a design builds. Held in place (no heap), like [`DeviceEstimator`].
#[derive(Clone, Debug)]
#[allow(clippy::large_enum_variant)]
pub enum DesignedController {
    /// The stiffness-scaled PI.
    Pi(StiffnessScaledPi),
    /// The MPC, in a Smith predictor (a lag of zero for plain `mpc` passes the force and
    /// the plan through).
    Mpc(LagCompensated<ActiveSetMpc>),
}

impl Controller for DesignedController {
    fn update(&mut self, sample: &Sample, target: &Target<'_>, stiffness_n_per_mm: f64) -> f64 {
        match self {
            Self::Pi(c) => c.update(sample, target, stiffness_n_per_mm),
            Self::Mpc(c) => c.update(sample, target, stiffness_n_per_mm),
        }
    }

    fn reset(&mut self) {
        match self {
            Self::Pi(c) => c.reset(),
            Self::Mpc(c) => c.reset(),
        }
    }

    fn period_s(&self) -> Option<f64> {
        match self {
            Self::Pi(c) => c.period_s(),
            Self::Mpc(c) => c.period_s(),
        }
    }

    fn preview_steps(&self) -> usize {
        match self {
            Self::Pi(c) => c.preview_steps(),
            Self::Mpc(c) => c.preview_steps(),
        }
    }
}

/// Builds the parts of `design` for the control period `period_s`, the LSTM on `network`
/// (the image's native blob; `None`: an image without one, which refuses `lstm`). A value
/// outside the device's range is refused naming it ([`PartsDesign::problem`]), and so is
/// one the parts' own checks refuse.
///
/// ```
/// use adaptigrip_core::Controller;
/// use adaptigrip_hw_stm32::designed::build;
/// use adaptigrip_hw_stm32::protocol::{ControllerDesign, EstimatorDesign, LagDesign, PartsDesign};
/// let design = PartsDesign {
///     estimator: EstimatorDesign::Kalman { force_noise_n: 0.05 },
///     aligned: Some(LagDesign { force_delay_s: 0.015, force_bandwidth_hz: 20.0 }),
///     controller: ControllerDesign::Pi { p: 0.3, i: 0.04, feedforward_lead_s: Some(0.028), max_velocity_mm_s: 100.0 },
/// };
/// let (_estimator, controller) = build(&design, 0.01, None).unwrap();
/// assert_eq!(controller.preview_steps(), 5); // ⌈2.8⌉ + 2: the plan 28 ms ahead
/// let lstm = PartsDesign { estimator: EstimatorDesign::Lstm, ..design };
/// assert!(build(&lstm, 0.01, None).is_err()); // no network in this image
/// ```
pub fn build<'m>(
    design: &PartsDesign,
    period_s: f64,
    network: Option<&'m [u8]>,
) -> Result<(DesignedEstimator<'m>, DesignedController), DesignProblem> {
    if let Some(problem) = design.problem() {
        return Err(problem);
    }
    let estimator = build_estimator(design, network)?;
    let lag = design
        .aligned
        .map_or(SensorLag::default(), |lag| SensorLag {
            force_delay_s: lag.force_delay_s as f64,
            force_bandwidth_hz: lag.force_bandwidth_hz as f64,
        });
    let delay = design.aligned.map_or(0.0, |lag| lag.force_delay_s);
    let estimator = LagAligned::new(estimator, lag).map_err(|_| {
        refused(
            DesignParameter::AlignedDelay,
            delay,
            PartsDesign::ALIGNED_DELAY_S,
        )
    })?;
    let controller = build_controller(design, period_s)?;
    Ok((estimator, controller))
}

/// A refusal of `parameter` = `value` against its range.
fn refused(parameter: DesignParameter, value: f32, (min, max): (f32, f32)) -> DesignProblem {
    DesignProblem {
        parameter,
        value,
        min,
        max,
    }
}

/// The design's estimator. Its own function, not inlined, like [`build_controller`]: the
/// device's stack then holds one part under construction at a time, not every variant's.
#[inline(never)]
fn build_estimator<'m>(
    design: &PartsDesign,
    network: Option<&'m [u8]>,
) -> Result<DeviceEstimator<'m>, DesignProblem> {
    Ok(match design.estimator {
        EstimatorDesign::Lsm => DeviceEstimator::Lsm(
            Lsm::new(LsmSettings::default())
                .map_err(|_| refused(DesignParameter::Estimator, f32::NAN, (0.0, 0.0)))?,
        ),
        EstimatorDesign::Kalman { force_noise_n } => DeviceEstimator::Kalman(
            Kalman::new(KalmanSettings {
                force_noise_n: force_noise_n as f64,
                ..KalmanSettings::default()
            })
            .map_err(|_| {
                refused(
                    DesignParameter::KalmanForceNoise,
                    force_noise_n,
                    PartsDesign::FORCE_NOISE_N,
                )
            })?,
        ),
        EstimatorDesign::Lstm => {
            let lstm = network
                .and_then(|blob| DeviceLstm::from_blob(blob).ok())
                .ok_or_else(|| refused(DesignParameter::Estimator, f32::NAN, (0.0, 0.0)))?;
            DeviceEstimator::Lstm(lstm)
        }
        EstimatorDesign::Fixed { stiffness_n_per_mm } => {
            DeviceEstimator::Fixed(Fixed::new(stiffness_n_per_mm as f64).map_err(|_| {
                refused(
                    DesignParameter::FixedStiffness,
                    stiffness_n_per_mm,
                    PartsDesign::STIFFNESS_N_PER_MM,
                )
            })?)
        }
        // Split mode: the host's estimate replaces the device's every period.
        EstimatorDesign::Host => DeviceEstimator::Fixed(
            Fixed::new(1.0).map_err(|_| refused(DesignParameter::Estimator, 1.0, (1.0, 1.0)))?,
        ),
    })
}

/// The design's controller for the period `period_s`.
#[inline(never)]
fn build_controller(
    design: &PartsDesign,
    period_s: f64,
) -> Result<DesignedController, DesignProblem> {
    Ok(match design.controller {
        ControllerDesign::Pi {
            p,
            i,
            feedforward_lead_s,
            max_velocity_mm_s,
        } => DesignedController::Pi(
            StiffnessScaledPi::new(PiSettings {
                period_s,
                proportional_gain_per_s: p as f64 / period_s,
                integral_gain_per_s: i as f64 / period_s,
                max_velocity_mm_s: max_velocity_mm_s as f64,
                feedforward_lead_s: feedforward_lead_s.map(|lead| lead as f64),
            })
            .map_err(|_| refused(DesignParameter::PiP, p, PartsDesign::PI_P))?,
        ),
        ControllerDesign::Mpc {
            horizon_steps,
            force_weight_per_n2,
            velocity_weight_s2_per_mm2,
            velocity_change_weight_s2_per_mm2,
            max_velocity_mm_s,
            max_velocity_change_mm_s,
            max_force_n,
            compensation,
        } => {
            let mpc = ActiveSetMpc::new(MpcSettings {
                period_s,
                horizon_steps: usize::from(horizon_steps),
                force_weight_per_n2: force_weight_per_n2 as f64,
                velocity_weight_s2_per_mm2: velocity_weight_s2_per_mm2 as f64,
                velocity_change_weight_s2_per_mm2: velocity_change_weight_s2_per_mm2 as f64,
                max_velocity_mm_s: max_velocity_mm_s as f64,
                max_velocity_change_mm_s: max_velocity_change_mm_s as f64,
                max_force_n: max_force_n as f64,
                ..MpcSettings::default()
            })
            .map_err(|_| {
                refused(
                    DesignParameter::MpcHorizon,
                    f32::from(horizon_steps),
                    PartsDesign::MPC_HORIZON_STEPS,
                )
            })?;
            let lag = compensation.map_or(
                CompensatedLag {
                    period_s,
                    force_delay_s: 0.0,
                    force_bandwidth_hz: 0.0,
                    lead_s: 0.0,
                },
                |lag| CompensatedLag {
                    period_s,
                    force_delay_s: lag.force_delay_s as f64,
                    force_bandwidth_hz: lag.force_bandwidth_hz as f64,
                    lead_s: lag.lead_s as f64,
                },
            );
            let lead = compensation.map_or(0.0, |lag| lag.lead_s);
            DesignedController::Mpc(LagCompensated::new(mpc, lag).map_err(|_| {
                refused(
                    DesignParameter::CompensatedLead,
                    lead,
                    PartsDesign::COMPENSATED_LEAD_S,
                )
            })?)
        }
    })
}
