//! Deploying a [`Combination`] to the STM32 gripper, with a reference, in host, split or
//! onboard mode: the hardware counterpart of `adaptigrip_sim::simulate`, which takes the same
//! combination and reference.
//!
//! The runners of `adaptigrip_hw_stm32::runner` take parts (an estimator, a controller); this
//! crate builds them from a `Combination` for the gripper's control period, turns the
//! scenario's reference into one the device computes, and checks, in split and onboard mode,
//! that the firmware image runs the combination's controller or the combination itself.
//! [`hil`] runs a firmware image in lockstep with a simulated plant (hardware in the loop).
#![warn(missing_docs)]

/// The README's examples, compiled as doc tests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;

pub mod hil;

use adaptigrip_hw_stm32::firmware::DeviceReference;
use adaptigrip_hw_stm32::link::ByteLink;
use adaptigrip_hw_stm32::protocol::{
    CompensationDesign, ControllerDesign, EstimatorDesign, LagDesign, Mode, PartsDesign,
};
use adaptigrip_hw_stm32::qemu::{
    emulated_settings, find_firmware_for_mode, image_name, EmulatedGripper, QemuError,
    DESIGNED_IMAGE,
};
use adaptigrip_hw_stm32::runner::{
    run_host, run_onboard, run_split, RunError, RunReport, RunSettings,
};
use adaptigrip_plants::{ranges, Conditions, ReferenceSpec};
use adaptigrip_sim::combination_spec::EstimatorKind;
use adaptigrip_sim::{BuildError, Combination, CombinationSpec};
use std::path::Path;

/// Why a combination could not be deployed, or its run failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DeployError {
    /// The reference is one the device cannot compute.
    #[error("the gripper tracks trapezoid and step references; a {kind} reference cannot run on it (the device computes the target in onboard mode, and every mode tracks the same one)")]
    UnsupportedReference {
        /// The reference's kind (`sine`).
        kind: &'static str,
    },
    /// The run asks for what the device or the loop cannot honour (a duration out of range,
    /// a plan whose target the force limit would hold it below): refused before anything
    /// moves, naming the value and its range.
    #[error("{0}")]
    Invalid(String),
    /// The combination cannot run on the device in the mode asked for (a part the device
    /// does not carry): the message says which, and what runs instead.
    #[error("{combination} cannot run on the device in {mode} mode: {reason}")]
    NotOnDevice {
        /// The combination's name.
        combination: String,
        /// The mode asked for.
        mode: Mode,
        /// Which part, and why.
        reason: String,
    },
    /// The combination's parts could not be built.
    #[error("{combination}: {error}")]
    Build {
        /// The combination's name.
        combination: String,
        /// What its factory said.
        error: BuildError,
    },
    /// The firmware image could not be found or booted under QEMU.
    #[error(transparent)]
    Emulation(#[from] QemuError),
    /// The run did not complete; its report, where it got that far, is in the error.
    #[error(transparent)]
    Run(#[from] RunError),
}

impl DeployError {
    /// What the run recorded before it failed, where it got that far.
    pub fn report(&self) -> Option<&RunReport> {
        match self {
            Self::Run(e) => e.report(),
            _ => None,
        }
    }
}

/// The reference the device computes for `reference`: trapezoids and steps (a sine is
/// refused).
///
/// ```
/// use adaptigrip_deploy::device_reference;
/// use adaptigrip_plants::ReferenceSpec;
/// assert!(device_reference(&ReferenceSpec::default()).is_ok());
/// let sine = ReferenceSpec::Sine(adaptigrip_core::Sine { mean_n: 3.0, amplitude_n: 1.0, period_s: 4.0 });
/// assert!(device_reference(&sine).unwrap_err().to_string().contains("sine"));
/// ```
pub fn device_reference(reference: &ReferenceSpec) -> Result<DeviceReference, DeployError> {
    match *reference {
        ReferenceSpec::Trapezoid(t) => Ok(DeviceReference::from(t)),
        ReferenceSpec::Step(s) => Ok(DeviceReference::from(s)),
        ReferenceSpec::Sine(_) => Err(DeployError::UnsupportedReference { kind: "sine" }),
    }
}

/// Checks, before anything moves, what a run on the gripper asks for: the tracking duration
/// (within [`ranges::DURATION_S`], and 10 to 1e6 control periods at the settings' period, as
/// every simulated run), and a plan the force limit lets it track (its highest target below
/// `config.max_force_n`: the device holds the force under the limit, so such a run could only
/// fail to reach its target).
///
/// ```
/// use adaptigrip_deploy::check_run;
/// use adaptigrip_hw_stm32::runner::RunSettings;
/// assert!(check_run(&RunSettings::default()).is_ok());
/// let short = RunSettings { duration_s: 0.001, ..RunSettings::default() };
/// assert!(check_run(&short).unwrap_err().to_string().contains("at least 10"));
/// let mut strong = RunSettings::default();
/// strong.config.max_force_n = 2.0; // the default trapezoid goes up to 6 N
/// assert!(check_run(&strong).unwrap_err().to_string().contains("force limit"));
/// ```
pub fn check_run(settings: &RunSettings) -> Result<(), DeployError> {
    let invalid = |e: &dyn std::fmt::Display| DeployError::Invalid(e.to_string());
    ranges::DURATION_S
        .check("duration_s", settings.duration_s)
        .map_err(|e| invalid(&e))?;
    ranges::check_steps("duration_s", settings.duration_s, settings.period_s)
        .map_err(|e| invalid(&e))?;
    let peak_n = match settings.reference {
        DeviceReference::Trapezoid(t) => t.low_n.max(t.high_n),
        DeviceReference::Step(s) => s.before_n.max(s.after_n),
    };
    let limit_n = settings.config.max_force_n as f64;
    if peak_n >= limit_n {
        return Err(DeployError::Invalid(format!(
            "the plan's highest target, {peak_n} N, is not below the force limit (`max_force_n` = {limit_n} N): the device holds the force under its limit, so the run could not reach its target; lower the reference or raise the limit (at most the board's own, 20 N on the built-in one)"
        )));
    }
    Ok(())
}

/// The design a designable image builds `spec` from under `conditions`, for a run in
/// `mode`: the estimator with its parameters (the Kalman filter told the conditions' noise),
/// the `@lag` alignment, and the PI's gains and feed-forward exactly as the host's own
/// [`CombinationSpec::pi_settings`] makes them (`pi:lag` designed for the conditions' lag or
/// the name's), or the MPC's settings and `mpc:lag`'s compensation as
/// [`CombinationSpec::mpc_design`] makes them. In split mode the estimator is the host's. A
/// part the device does not carry (MiFREN, an oracle, an LSTM of another model) is refused,
/// saying what runs it.
///
/// ```
/// use adaptigrip_deploy::device_design;
/// use adaptigrip_hw_stm32::protocol::{ControllerDesign, Mode};
/// let spec = "kalman@lag+pi:lag".parse().unwrap();
/// let design = device_design(&spec, &adaptigrip_plants::Conditions::rig(), Mode::Onboard).unwrap();
/// let ControllerDesign::Pi { feedforward_lead_s, .. } = design.controller else { panic!() };
/// assert!(feedforward_lead_s.unwrap() > 0.0);
/// let mpc = device_design(&"lsm+mpc:lag".parse().unwrap(), &adaptigrip_plants::Conditions::rig(), Mode::Onboard).unwrap();
/// assert_eq!(mpc.to_string(), "lsm+mpc:lag:15:20");
/// assert!(device_design(&"none+mifren".parse().unwrap(), &Default::default(), Mode::Onboard).is_err());
/// ```
pub fn device_design(
    spec: &CombinationSpec,
    conditions: &Conditions,
    mode: Mode,
) -> Result<PartsDesign, DeployError> {
    let not_on_device = |reason: &str| DeployError::NotOnDevice {
        combination: spec.to_string(),
        mode,
        reason: reason.to_string(),
    };
    let estimator = match (&spec.estimator, mode) {
        (_, Mode::Split) => EstimatorDesign::Host,
        (EstimatorKind::Lsm, _) => EstimatorDesign::Lsm,
        (EstimatorKind::Kalman, _) => EstimatorDesign::Kalman {
            force_noise_n: conditions.force_noise_n as f32,
        },
        (EstimatorKind::Lstm(None), _) => EstimatorDesign::Lstm,
        (EstimatorKind::Fixed(k), _) => EstimatorDesign::Fixed {
            stiffness_n_per_mm: *k as f32,
        },
        (EstimatorKind::Lstm(Some(_)), _) => return Err(not_on_device(
            "the device's LSTM is the network compiled into its image (models/lstm.bin); a model of your own needs an image built with it (examples/firmware-custom), or host or split mode",
        )),
        (EstimatorKind::Oracle(_), _) => return Err(not_on_device(
            "the oracle estimator needs the object's true stiffness, which only a simulation knows",
        )),
        (EstimatorKind::None, _) => return Err(not_on_device(
            "the estimator \"none\" goes with MiFREN, which runs in host mode only",
        )),
    };
    let aligned = match (&spec.aligned, mode) {
        (Some(source), Mode::Onboard) => {
            let lag = source.sensor_lag(conditions);
            Some(LagDesign {
                force_delay_s: lag.force_delay_s as f32,
                force_bandwidth_hz: lag.force_bandwidth_hz as f32,
            })
        }
        _ => None,
    };
    let controller = match spec
        .mpc_design(conditions)
        .map_err(|e| not_on_device(&e.message))?
    {
        Some(mpc) => {
            let s = mpc.settings;
            let horizon_steps = u16::try_from(s.horizon_steps).unwrap_or(u16::MAX);
            ControllerDesign::Mpc {
                horizon_steps,
                force_weight_per_n2: s.force_weight_per_n2 as f32,
                velocity_weight_s2_per_mm2: s.velocity_weight_s2_per_mm2 as f32,
                velocity_change_weight_s2_per_mm2: s.velocity_change_weight_s2_per_mm2 as f32,
                max_velocity_mm_s: s.max_velocity_mm_s as f32,
                max_velocity_change_mm_s: s.max_velocity_change_mm_s as f32,
                max_force_n: s.max_force_n as f32,
                compensation: mpc.compensation.map(|lag| CompensationDesign {
                    force_delay_s: lag.force_delay_s as f32,
                    force_bandwidth_hz: lag.force_bandwidth_hz as f32,
                    lead_s: lag.lead_s as f32,
                }),
            }
        }
        None => {
            let settings = spec
                .pi_settings(conditions)
                .map_err(|e| not_on_device(&e.message))?
                .ok_or_else(|| {
                    not_on_device(
                        "the device runs the stiffness-scaled PI (pi, pi:h2, pi:lag, pi:P:I) and the MPC (mpc, mpc:lag); MiFREN runs in host mode",
                    )
                })?;
            let period_s = settings.period_s;
            ControllerDesign::Pi {
                p: (settings.proportional_gain_per_s * period_s) as f32,
                i: (settings.integral_gain_per_s * period_s) as f32,
                feedforward_lead_s: settings.feedforward_lead_s.map(|lead| lead as f32),
                max_velocity_mm_s: settings.max_velocity_mm_s as f32,
            }
        }
    };
    Ok(PartsDesign {
        estimator,
        aligned,
        controller,
    })
}

/// Runs `combination` on the gripper behind `link` in `mode`, tracking `reference` after the
/// settings' approach, its parts built for `conditions` (the rig's: its lag, noise and
/// velocity limit; a lag-designed combination is designed for them) at the device's period
/// `settings.period_s`. Host mode builds both parts on the host; split mode the estimator,
/// and onboard mode none: a built-in combination is sent to a designable image as its
/// design ([`device_design`]), and a combination of a user's own parts must be what the
/// image runs, under its name. The gripper is stopped at the end and on every error, and a
/// failed run's report is in the error ([`DeployError::report`]).
pub fn run_on_gripper<L: ByteLink>(
    link: L,
    combination: &Combination,
    mode: Mode,
    reference: &ReferenceSpec,
    conditions: &Conditions,
    settings: &RunSettings,
) -> Result<RunReport, DeployError> {
    let conditions = Conditions {
        period_s: settings.period_s,
        ..*conditions
    };
    let design = match (combination.spec(), mode) {
        (Some(spec), Mode::Split | Mode::Onboard) => Some(device_design(spec, &conditions, mode)?),
        _ => None,
    };
    let settings = RunSettings {
        reference: device_reference(reference)?,
        design,
        ..settings.clone()
    };
    check_run(&settings)?;
    let name = combination.name();
    if mode == Mode::Onboard {
        return Ok(run_onboard(link, Some(name), &settings)?);
    }
    let (estimator, controller) =
        combination
            .build(&conditions)
            .map_err(|error| DeployError::Build {
                combination: name.to_string(),
                error,
            })?;
    Ok(match mode {
        Mode::Split => run_split(link, name, estimator, &settings)?,
        _ => run_host(link, name, estimator, controller, &settings)?,
    })
}

/// [`run_on_gripper`] on the firmware under QEMU: the image is `firmware`, else the
/// checkout's `make firmware` image of the combination (the built-in, designable one for a
/// built-in combination, and in host mode, whose parts run on the host). It boots the image,
/// raises the link timeout for emulation ([`emulated_settings`]) and shuts QEMU down
/// afterwards.
pub fn run_emulated(
    firmware: Option<&Path>,
    combination: &Combination,
    mode: Mode,
    reference: &ReferenceSpec,
    conditions: &Conditions,
    settings: &RunSettings,
) -> Result<RunReport, DeployError> {
    check_run(&RunSettings {
        reference: device_reference(reference)?,
        ..settings.clone()
    })?;
    let name = combination.name();
    let image = match combination.spec() {
        Some(_) => DESIGNED_IMAGE.to_string(),
        None => image_name(name),
    };
    let image = find_firmware_for_mode(firmware, name, &image, mode)?;
    let (_qemu, stream) = EmulatedGripper::boot(&image)?;
    run_on_gripper(
        stream,
        combination,
        mode,
        reference,
        conditions,
        &emulated_settings(settings),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use adaptigrip_core::{Reference, Step, Trapezoid};

    #[test]
    fn references_keep_their_values_on_the_way_to_the_device() {
        let step = ReferenceSpec::Step(Step {
            before_n: 1.0,
            after_n: 4.0,
            at_s: 3.0,
        });
        let device = device_reference(&step).unwrap();
        let s = adaptigrip_core::Sample::new(0.0, 0.0, 0.0);
        assert_eq!(device.target_force_n(2.9, &s), 1.0);
        assert_eq!(device.target_force_n(3.1, &s), 4.0);
        let trapezoid = device_reference(&ReferenceSpec::default()).unwrap();
        let t = Trapezoid::default();
        for i in 0..200 {
            let time_s = i as f64 * 0.05;
            assert_eq!(
                trapezoid.target_force_n(time_s, &s),
                t.target_force_n(time_s, &s)
            );
        }
    }
}
