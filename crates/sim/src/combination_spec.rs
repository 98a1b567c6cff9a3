//! Estimator/controller combinations named `ESTIMATOR+CONTROLLER`, e.g. `lsm+pi`,
//! `fixed:5+pi`, `oracle:1.3+pi`.
//!
//! Estimators: `lstm` (the shipped model, or `lstm:PATH.onnx`), `lsm`, `kalman`, `fixed:K`
//! (k̂ = K N/mm, K in [1e-9, 1e9]: [`ranges::STIFFNESS_N_PER_MM`]), `oracle:ETA` (k̂ = ETA x
//! true k, ETA in [1e-3, 1e3]: [`ranges::ORACLE_ETA`]; simulation only), `none` (with
//! model-free controllers). Controllers: `pi` (the stiffness-scaled PI with K_P = 1/T, K_I = 1/(2T)),
//! `pi:h2` (the same PI with the gains that minimise the force noise from sensor noise, see
//! [`adaptigrip_controllers::H2_P`]),
//! `mpc` (model-predictive control over the previewed target, solved with clarabel),
//! `mifren` (the MiFREN baseline), `pi:lag` (the PI designed for the run's sensor lag
//! and drive, with feed-forward of the plan; see [`LagSource`]) and `mpc:lag` (the MPC in a
//! Smith predictor for the sensor's lag).
//!
//! **Designed for the lag.** On a rig the force reading is low-passed and late. Three names
//! design a combination for that:
//! * `ESTIMATOR@lag` feeds the estimator positions as late as the force
//!   ([`adaptigrip_estimators::LagAligned`]), so it fits force against positions of the same
//!   instant;
//! * controller `pi:lag` is the PI whose gains [`adaptigrip_stability::design_for_lag`]
//!   designs for the delay, the sensor's filter and the drive's velocity lag, with the plan's
//!   feed-forward read that far ahead;
//! * controller `mpc:lag` is the MPC inside [`adaptigrip_controllers::LagCompensated`]: it is
//!   handed the force predicted for now and the plan read the loop's lag ahead.
//!
//! Plain `@lag`, `pi:lag` and `mpc:lag` take the lag from the run's conditions (a scenario's
//! `[conditions]`, or a preset); `@lag:DELAY_MS:BANDWIDTH_HZ`,
//! `pi:lag:DELAY_MS:BANDWIDTH_HZ` and `mpc:lag:DELAY_MS:BANDWIDTH_HZ` take explicit values (what `adaptigrip identify` measured
//! on a rig), e.g. `kalman@lag:15:20+pi:lag:15:20`.

#[cfg(feature = "mpc")]
use adaptigrip_controllers::Mpc;
use adaptigrip_controllers::{
    CompensatedLag, Mifren, MifrenSettings, MpcSettings, PiSettings, StiffnessScaledPi,
};
use adaptigrip_core::{Controller, StiffnessEstimator};
#[cfg(feature = "lstm")]
use adaptigrip_estimators::LstmEstimator;
use adaptigrip_estimators::{
    Fixed, Kalman, KalmanSettings, LagAligned, Lsm, LsmSettings, Oracle, SensorLag,
};
use adaptigrip_plants::{ranges, Conditions, Range};
use adaptigrip_stability::{design_for_lag, LoopLag, PiGains};
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// A combination name that cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("combo \"{combo}\": {message}")]
pub struct CombinationError {
    /// The combination as written.
    pub combo: String,
    /// What is wrong with it.
    pub message: String,
}

/// Where the shipped LSTM model is looked for, in order: `$ADAPTIGRIP_MODEL` if set (and
/// nothing else then); `models/lstm.onnx` beside the running executable (an installation);
/// `models/lstm.onnx` under the current directory (a checkout); the `models/` of the
/// checkout this crate was compiled in.
pub fn model_candidates() -> Vec<PathBuf> {
    if let Some(path) = std::env::var_os("ADAPTIGRIP_MODEL") {
        return vec![PathBuf::from(path)];
    }
    let shipped = Path::new("models").join("lstm.onnx");
    let mut candidates = Vec::new();
    if let Some(dir) = std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().map(Path::to_path_buf))
    {
        candidates.push(dir.join(&shipped));
    }
    candidates.push(shipped.clone());
    candidates.push(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../..")
            .join(&shipped),
    );
    candidates
}

/// The shipped LSTM model: the first of [`model_candidates`] that exists, or the first
/// candidate (so that the error names where it was expected).
pub fn default_model_path() -> PathBuf {
    let candidates = model_candidates();
    candidates
        .iter()
        .find(|p| p.is_file())
        .or(candidates.first())
        .cloned()
        .unwrap_or_else(|| PathBuf::from("models/lstm.onnx"))
}

/// The combinations a benchmark compares when it is given none (`adaptigrip bench`, Python's
/// `bench()`). The `@lag`, `pi:lag` and `mpc:lag` ones are designed for the scenario's own
/// conditions (its sensor delay and filter and its drive), so every scenario, a preset or a
/// file's `[conditions]`, is benched with the loop designed for it.
///
/// ```
/// let list = adaptigrip_sim::CombinationSpec::parse_list(adaptigrip_sim::combination_spec::DEFAULT_BENCH_COMBOS).unwrap();
/// assert_eq!(list.len(), 12);
/// ```
pub const DEFAULT_BENCH_COMBOS: &str = "lstm+pi,lstm+pi:h2,lstm@lag+pi:lag,lsm+pi,kalman+pi,kalman@lag+pi:lag,lstm+mpc,lstm@lag+mpc:lag,none+mifren,oracle:1+pi,fixed:5+pi,fixed:0.8+pi";

/// The combinations the grasp test compares when it is given none: the paper's ablation
/// (the LSTM's estimate against a fixed stiff and a fixed soft one).
pub const DEFAULT_GRASP_COMBOS: &str = "lstm+pi,fixed:5+pi,fixed:0.8+pi";

/// Which stiffness estimator.
#[derive(Debug, Clone, PartialEq)]
pub enum EstimatorKind {
    /// The LSTM residual estimator; `None` is the shipped model.
    Lstm(Option<PathBuf>),
    /// Least squares with the hold rule.
    Lsm,
    /// The Kalman filter on compliance and drift.
    Kalman,
    /// No estimate (for model-free controllers, which ignore k̂).
    None,
    /// A constant k̂, in N/mm.
    Fixed(f64),
    /// η times the true stiffness.
    Oracle(f64),
}

/// An estimator's name, as in a combination before its `+` (`lsm`, `kalman`, `lstm`,
/// `lstm:PATH`, `fixed:K`, `oracle:ETA`, `none`): the one parser of estimator names, which
/// combinations, `replay --estimators` and `eval-estimators --estimators` share. The error
/// is the message alone (the caller names where the name came from).
///
/// ```
/// use adaptigrip_sim::EstimatorKind;
/// assert_eq!("fixed:5".parse::<EstimatorKind>(), Ok(EstimatorKind::Fixed(5.0)));
/// assert_eq!(EstimatorKind::Oracle(0.5).to_string(), "oracle:0.5");
/// assert!("fixed:-1".parse::<EstimatorKind>().unwrap_err().contains("fixed:K"));
/// ```
impl FromStr for EstimatorKind {
    type Err = String;

    fn from_str(estimator: &str) -> Result<Self, Self::Err> {
        let estimator = estimator.trim();
        Ok(match estimator.split_once(':') {
            None if estimator == "lsm" => EstimatorKind::Lsm,
            None if estimator == "kalman" => EstimatorKind::Kalman,
            None if estimator == "none" => EstimatorKind::None,
            None if estimator == "lstm" => EstimatorKind::Lstm(None),
            Some(("lstm", path)) if !path.is_empty() => {
                EstimatorKind::Lstm(Some(PathBuf::from(path)))
            }
            Some(("fixed", k)) => {
                EstimatorKind::Fixed(ranged_number("fixed:K", k, &ranges::STIFFNESS_N_PER_MM)?)
            }
            Some(("oracle", eta)) => {
                EstimatorKind::Oracle(ranged_number("oracle:ETA", eta, &ranges::ORACLE_ETA)?)
            }
            _ => {
                return Err(format!(
                    "unknown estimator \"{estimator}\" (expected lstm, lstm:PATH, lsm, kalman, fixed:K or oracle:ETA)"
                ))
            }
        })
    }
}

impl fmt::Display for EstimatorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EstimatorKind::Lstm(None) => write!(f, "lstm"),
            EstimatorKind::Lstm(Some(path)) => write!(f, "lstm:{}", path.display()),
            EstimatorKind::Lsm => write!(f, "lsm"),
            EstimatorKind::Kalman => write!(f, "kalman"),
            EstimatorKind::None => write!(f, "none"),
            EstimatorKind::Fixed(k) => write!(f, "fixed:{k}"),
            EstimatorKind::Oracle(eta) => write!(f, "oracle:{eta}"),
        }
    }
}

/// A name's numeric parameter `text`, called `name` in the message, checked against `range`.
fn ranged_number(name: &str, text: &str, range: &Range) -> Result<f64, String> {
    let v: f64 = text
        .parse()
        .map_err(|_| format!("{name} needs a number in {range}, got \"{text}\""))?;
    if range.contains(v) {
        Ok(v)
    } else {
        Err(format!("{name} {}", range.message(v)))
    }
}

/// Where a lag-designed part takes the force sensor's lag from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LagSource {
    /// The run's conditions: `force_delay_s` and `force_bandwidth_hz`.
    Conditions,
    /// Explicit values (e.g. identified on a rig).
    Explicit {
        /// How late the force reading is, in seconds.
        force_delay_s: f64,
        /// The sensor's low-pass corner, in Hz (0: unfiltered).
        force_bandwidth_hz: f64,
    },
}

impl LagSource {
    /// The sensor lag under `conditions`.
    pub fn sensor_lag(&self, conditions: &Conditions) -> SensorLag {
        match *self {
            Self::Conditions => SensorLag {
                force_delay_s: conditions.force_delay_s,
                force_bandwidth_hz: conditions.force_bandwidth_hz,
            },
            Self::Explicit {
                force_delay_s,
                force_bandwidth_hz,
            } => SensorLag {
                force_delay_s,
                force_bandwidth_hz,
            },
        }
    }

    /// The loop's lag under `conditions`: the sensor's, with the conditions' period and
    /// velocity lag.
    pub fn loop_lag(&self, conditions: &Conditions) -> LoopLag {
        let sensor = self.sensor_lag(conditions);
        LoopLag {
            period_s: conditions.period_s,
            force_delay_s: sensor.force_delay_s,
            force_bandwidth_hz: sensor.force_bandwidth_hz,
            velocity_lag_s: conditions.velocity_lag_s,
        }
    }

    /// Parses what follows `lag` in a name: nothing, or `:DELAY_MS:BANDWIDTH_HZ`.
    fn parse(rest: &str) -> Result<Self, String> {
        if rest.is_empty() {
            return Ok(Self::Conditions);
        }
        let usage = "expected lag or lag:DELAY_MS:BANDWIDTH_HZ, e.g. lag:15:20";
        let values = rest.strip_prefix(':').ok_or_else(|| usage.to_string())?;
        let (delay, bandwidth) = values.split_once(':').ok_or_else(|| usage.to_string())?;
        let delay_ms = ranged_number("lag DELAY_MS", delay, &ranges::LAG_DELAY_MS)?;
        let bandwidth_hz =
            ranged_number("lag BANDWIDTH_HZ", bandwidth, &ranges::FORCE_BANDWIDTH_HZ)?;
        Ok(Self::Explicit {
            force_delay_s: delay_ms * 1e-3,
            force_bandwidth_hz: bandwidth_hz,
        })
    }
}

impl fmt::Display for LagSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Conditions => write!(f, "lag"),
            Self::Explicit {
                force_delay_s,
                force_bandwidth_hz,
            } => write!(f, "lag:{}:{}", round_ms(*force_delay_s), force_bandwidth_hz),
        }
    }
}

/// The `pi:lag` gains for `lag` ([`design_for_lag`]), designed once per
/// lag in a process and kept (a design is about 0.1 s, and a bench builds a controller per
/// run); `None` where no gains meet the design.
pub fn lag_designed_gains(lag: &LoopLag) -> Option<PiGains> {
    use std::sync::Mutex;
    type Key = [u64; 4];
    static DESIGNS: Mutex<Vec<(Key, Option<PiGains>)>> = Mutex::new(Vec::new());
    let key = [
        lag.period_s.to_bits(),
        lag.force_delay_s.to_bits(),
        lag.force_bandwidth_hz.to_bits(),
        lag.velocity_lag_s.to_bits(),
    ];
    let lookup = |designs: &Vec<(Key, Option<PiGains>)>| {
        designs.iter().find(|(k, _)| *k == key).map(|(_, g)| *g)
    };
    if let Some(found) = DESIGNS.lock().ok().as_deref().and_then(lookup) {
        return found;
    }
    let gains = design_for_lag(*lag).map(|(_, g, _)| g);
    if let Ok(mut designs) = DESIGNS.lock() {
        designs.push((key, gains));
    }
    gains
}

/// The `pi:lag` controller for `conditions`, with the lag taken from `source`: the gains
/// of [`lag_designed_gains`] and the plan's feed-forward [`LoopLag::lead_s`] ahead, limited
/// to the conditions' velocity. The same PI a user's own combination can take.
///
/// ```
/// use adaptigrip_core::Controller;
/// use adaptigrip_sim::combination_spec::{lag_designed_pi, LagSource};
/// let pi = lag_designed_pi(&LagSource::Conditions, &adaptigrip_plants::Conditions::rig()).unwrap();
/// assert!(pi.preview_steps() > 0); // it reads the plan ahead
/// ```
pub fn lag_designed_pi(
    source: &LagSource,
    conditions: &Conditions,
) -> Result<StiffnessScaledPi, String> {
    StiffnessScaledPi::new(lag_designed_pi_settings(source, conditions)?).map_err(|e| e.to_string())
}

/// The settings of [`lag_designed_pi`].
fn lag_designed_pi_settings(
    source: &LagSource,
    conditions: &Conditions,
) -> Result<PiSettings, String> {
    let lag = source.loop_lag(conditions);
    check_lag(&lag)?;
    let gains = lag_designed_gains(&lag).ok_or_else(|| {
        format!(
            "no PI gains meet the lag design for {}, even relaxed",
            describe_lag(&lag)
        )
    })?;
    Ok(PiSettings {
        proportional_gain_per_s: gains.p / conditions.period_s,
        integral_gain_per_s: gains.i / conditions.period_s,
        max_velocity_mm_s: conditions.max_velocity_mm_s,
        feedforward_lead_s: Some(lag.lead_s()),
        period_s: conditions.period_s,
    })
}

/// A loop's lag in words: `a 15 ms delay, a 20 Hz sensor filter and a 5 ms drive lag at a
/// 10 ms period`.
///
/// ```
/// use adaptigrip_sim::combination_spec::describe_lag;
/// let lag = adaptigrip_stability::LoopLag { period_s: 0.01, force_delay_s: 0.015, force_bandwidth_hz: 20.0, velocity_lag_s: 0.005 };
/// assert_eq!(describe_lag(&lag), "a 15 ms delay, a 20 Hz sensor filter and a 5 ms drive lag at a 10 ms period");
/// ```
pub fn describe_lag(lag: &LoopLag) -> String {
    let filter = if lag.force_bandwidth_hz > 0.0 {
        format!("a {} Hz sensor filter", lag.force_bandwidth_hz)
    } else {
        "no sensor filter".to_string()
    };
    format!(
        "a {} ms delay, {filter} and a {} ms drive lag at a {} ms period",
        round_ms(lag.force_delay_s),
        round_ms(lag.velocity_lag_s),
        round_ms(lag.period_s)
    )
}

/// Seconds as milliseconds, without float noise (`0.015` s is `15`, not `15.000000000000002`).
fn round_ms(s: f64) -> f64 {
    (s * 1e3 * 1e6).round() / 1e6
}

/// Checks a lag a design is asked for (`pi:lag` and `mpc:lag` alike): [`LoopLag::validate`],
/// with the delay's limit said in milliseconds and periods.
fn check_lag(lag: &LoopLag) -> Result<(), String> {
    use adaptigrip_stability::MAX_LAG_DELAY_PERIODS;
    if lag.period_s > 0.0 && lag.delay_periods() > MAX_LAG_DELAY_PERIODS {
        return Err(format!(
            "the lag's delay, {} ms, is {} periods of {} ms: a lag design covers at most {MAX_LAG_DELAY_PERIODS} ({} ms at this period)",
            round_ms(lag.force_delay_s),
            (lag.delay_periods() * 1e3).round() / 1e3,
            round_ms(lag.period_s),
            round_ms(MAX_LAG_DELAY_PERIODS * lag.period_s)
        ));
    }
    lag.validate().map_err(str::to_string)
}

/// The MPC's settings as the combinations build it for `conditions`: their period and
/// velocity limit, no wall-clock limit on a solve (a loaded machine must not change the
/// results; the iteration limit still bounds every solve).
fn bench_mpc_settings(conditions: &Conditions) -> MpcSettings {
    MpcSettings {
        period_s: conditions.period_s,
        max_velocity_mm_s: conditions.max_velocity_mm_s,
        solver_time_limit_s: f64::INFINITY,
        ..MpcSettings::default()
    }
}

/// An MPC as a combination builds it ([`CombinationSpec::mpc_design`]): its settings, and the
/// lag its Smith predictor compensates (`mpc:lag`; `None` for plain `mpc`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MpcDesign {
    /// The QP's settings.
    pub settings: MpcSettings,
    /// The sensor lag and the plan's lead of `mpc:lag`'s [`LagCompensated`](adaptigrip_controllers::LagCompensated).
    pub compensation: Option<CompensatedLag>,
}

/// Which controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControllerKind {
    /// The stiffness-scaled PI with the paper's gains K_P = 1/T, K_I = 1/(2T).
    Pi,
    /// `pi:h2`: the stiffness-scaled PI with the noise-optimal gains
    /// ([`adaptigrip_controllers::H2_P`], [`adaptigrip_controllers::H2_I`]).
    PiH2,
    /// The MiFREN baseline (model-free; ignores k̂).
    Mifren,
    /// Model-predictive control over the previewed target (a QP solved by clarabel).
    Mpc,
    /// `pi:lag`: the stiffness-scaled PI designed for the sensor's lag and the drive
    /// ([`lag_designed_gains`]), with the plan's feed-forward [`LoopLag::lead_s`] ahead.
    PiLag(LagSource),
    /// `mpc:lag`: the MPC inside a Smith predictor for the sensor's lag
    /// ([`adaptigrip_controllers::LagCompensated`]), told the predicted force now and the
    /// plan [`LoopLag::lead_s`] ahead.
    MpcLag(LagSource),
    /// `pi:P:I` or `pi:P:I:LEAD_MS`: the stiffness-scaled PI with explicit gains `P = K_P T`
    /// and `I = K_I T` (e.g. `stability --gains`' or a device record's), and the plan's
    /// feed-forward `LEAD_MS` ahead when given.
    PiGains {
        /// `P = K_P T`.
        p: f64,
        /// `I = K_I T`.
        i: f64,
        /// The feed-forward's lead, in ms (`None`: no feed-forward).
        lead_ms: Option<f64>,
    },
}

/// Parses what follows `pi:` in an explicit-gains name: `P:I` or `P:I:LEAD_MS`.
fn parse_pi_gains(values: &str) -> Result<ControllerKind, String> {
    let usage = "expected pi:P:I or pi:P:I:LEAD_MS, e.g. pi:0.5:0.1";
    let mut parts = values.split(':');
    let (Some(p), Some(i)) = (parts.next(), parts.next()) else {
        return Err(usage.to_string());
    };
    let lead = parts.next();
    if parts.next().is_some() {
        return Err(usage.to_string());
    }
    Ok(ControllerKind::PiGains {
        p: ranged_number("pi P", p, &ranges::PI_GAIN_P)?,
        i: ranged_number("pi I", i, &ranges::PI_GAIN_I)?,
        lead_ms: lead
            .map(|lead| ranged_number("pi LEAD_MS", lead, &ranges::LAG_DELAY_MS))
            .transpose()?,
    })
}

/// The description of a built-in combination, a parsed `ESTIMATOR+CONTROLLER` name: what a
/// [`Combination`](crate::Combination) is built from, as an
/// [`ObjectSpec`](adaptigrip_plants::ObjectSpec) is what an object is built from. Runners take
/// a `Combination` (built-in or a user's own); this type only names the built-in parts.
///
/// ```
/// use adaptigrip_sim::combination_spec::{CombinationSpec, EstimatorKind};
/// let c: CombinationSpec = "fixed:0.8+pi".parse().unwrap();
/// assert_eq!(c.estimator, EstimatorKind::Fixed(0.8));
/// assert_eq!(c.to_string(), "fixed:0.8+pi");
/// assert!("lsm+pid".parse::<CombinationSpec>().is_err());
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct CombinationSpec {
    /// The estimator.
    pub estimator: EstimatorKind,
    /// The controller.
    pub controller: ControllerKind,
    /// `ESTIMATOR@lag`: the estimator's positions are delayed and filtered like the force
    /// reading ([`LagAligned`]); `None`: as read.
    pub aligned: Option<LagSource>,
}

impl FromStr for CombinationSpec {
    type Err = CombinationError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let err = |message: String| CombinationError {
            combo: text.to_string(),
            message,
        };
        let (estimator, controller) = text
            .trim()
            .split_once('+')
            .ok_or_else(|| err("expected ESTIMATOR+CONTROLLER, e.g. lsm+pi".into()))?;
        let (estimator, aligned) = match estimator.rsplit_once('@') {
            Some((name, suffix)) => {
                let rest = suffix.strip_prefix("lag").ok_or_else(|| {
                    err(format!(
                        "unknown estimator suffix \"@{suffix}\" (expected @lag or @lag:DELAY_MS:BANDWIDTH_HZ)"
                    ))
                })?;
                (name, Some(LagSource::parse(rest).map_err(err)?))
            }
            None => (estimator, None),
        };
        let estimator: EstimatorKind = estimator.parse().map_err(err)?;
        let controller = match controller {
            "pi" => ControllerKind::Pi,
            "pi:h2" => ControllerKind::PiH2,
            "mifren" => ControllerKind::Mifren,
            "mpc" => ControllerKind::Mpc,
            other if other.starts_with("pi:lag") => {
                ControllerKind::PiLag(LagSource::parse(&other["pi:lag".len()..]).map_err(err)?)
            }
            other if other.starts_with("mpc:lag") => {
                ControllerKind::MpcLag(LagSource::parse(&other["mpc:lag".len()..]).map_err(err)?)
            }
            other
                if other
                    .strip_prefix("pi:")
                    .is_some_and(|v| v.starts_with(|c: char| c.is_ascii_digit() || c == '.')) =>
            {
                parse_pi_gains(&other["pi:".len()..]).map_err(err)?
            }
            other => {
                return Err(err(format!(
                    "unknown controller \"{other}\" (expected pi, pi:h2, pi:lag, pi:lag:DELAY_MS:BANDWIDTH_HZ, pi:P:I, pi:P:I:LEAD_MS, mpc, mpc:lag, mpc:lag:DELAY_MS:BANDWIDTH_HZ or mifren)"
                )))
            }
        };
        if estimator == EstimatorKind::None && controller != ControllerKind::Mifren {
            return Err(err(
                "the estimator \"none\" only goes with a model-free controller (mifren)".into(),
            ));
        }
        if aligned.is_some() && estimator == EstimatorKind::None {
            return Err(err(
                "the estimator \"none\" makes no estimate to align (drop @lag)".into(),
            ));
        }
        Ok(Self {
            estimator,
            controller,
            aligned,
        })
    }
}

impl fmt::Display for CombinationSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.estimator)?;
        if let Some(source) = &self.aligned {
            write!(f, "@{source}")?;
        }
        match self.controller {
            ControllerKind::Pi => write!(f, "+pi"),
            ControllerKind::PiH2 => write!(f, "+pi:h2"),
            ControllerKind::Mifren => write!(f, "+mifren"),
            ControllerKind::Mpc => write!(f, "+mpc"),
            ControllerKind::PiLag(source) => write!(f, "+pi:{source}"),
            ControllerKind::MpcLag(source) => write!(f, "+mpc:{source}"),
            ControllerKind::PiGains { p, i, lead_ms } => {
                write!(f, "+pi:{p}:{i}")?;
                match lead_ms {
                    Some(lead_ms) => write!(f, ":{lead_ms}"),
                    None => Ok(()),
                }
            }
        }
    }
}

impl CombinationSpec {
    /// Parses a comma-separated list of combinations.
    ///
    /// ```
    /// let list = adaptigrip_sim::CombinationSpec::parse_list("lsm+pi, fixed:5+pi").unwrap();
    /// assert_eq!(list.len(), 2);
    /// ```
    pub fn parse_list(text: &str) -> Result<Vec<Self>, CombinationError> {
        text.split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(str::parse)
            .collect()
    }

    /// The estimator, boxed, for the given conditions.
    pub fn build_estimator(
        &self,
        conditions: &Conditions,
    ) -> Result<Box<dyn StiffnessEstimator + Send>, CombinationError> {
        let estimator = self.build_bare_estimator(conditions)?;
        self.align(estimator, conditions)
    }

    /// `estimator` fed positions as late as the force reading, if the name says `@lag`
    /// (unchanged otherwise).
    pub fn align(
        &self,
        estimator: Box<dyn StiffnessEstimator + Send>,
        conditions: &Conditions,
    ) -> Result<Box<dyn StiffnessEstimator + Send>, CombinationError> {
        let Some(source) = &self.aligned else {
            return Ok(estimator);
        };
        let aligned = LagAligned::new(estimator, source.sensor_lag(conditions)).map_err(|e| {
            CombinationError {
                combo: self.to_string(),
                message: e.to_string(),
            }
        })?;
        Ok(Box::new(aligned))
    }

    /// The error of this combination: `message` says what is wrong with it.
    fn error(&self, message: String) -> CombinationError {
        CombinationError {
            combo: self.to_string(),
            message,
        }
    }

    /// The estimator without its `@lag` alignment. The Kalman filter is told the
    /// conditions' force noise (its measurement model).
    fn build_bare_estimator(
        &self,
        conditions: &Conditions,
    ) -> Result<Box<dyn StiffnessEstimator + Send>, CombinationError> {
        let err = |message: String| self.error(message);
        Ok(match &self.estimator {
            #[cfg(feature = "lstm")]
            EstimatorKind::Lstm(path) => {
                let path = self.lstm_model_path(path)?;
                Box::new(LstmEstimator::load(&path).map_err(|e| err(e.to_string()))?)
            }
            #[cfg(not(feature = "lstm"))]
            EstimatorKind::Lstm(_) => {
                return Err(err(
                    "this build has no LSTM estimator (enable the `lstm` feature)".into(),
                ))
            }
            EstimatorKind::Lsm => {
                Box::new(Lsm::new(LsmSettings::default()).map_err(|e| err(e.to_string()))?)
            }
            EstimatorKind::Kalman => {
                let settings = KalmanSettings {
                    force_noise_n: conditions.force_noise_n,
                    ..KalmanSettings::default()
                };
                Box::new(Kalman::new(settings).map_err(|e| err(e.to_string()))?)
            }
            EstimatorKind::Fixed(k) => Box::new(Fixed::new(*k).map_err(|e| err(e.to_string()))?),
            EstimatorKind::None => Box::new(Fixed::new(1.0).map_err(|e| err(e.to_string()))?),
            EstimatorKind::Oracle(eta) => {
                Box::new(Oracle::new(*eta).map_err(|e| err(e.to_string()))?)
            }
        })
    }

    /// The model file of an `lstm` estimator: `path` when the name gives one, else the
    /// shipped model ([`default_model_path`]); an error lists where it looked when there is
    /// none.
    #[cfg(feature = "lstm")]
    pub(crate) fn lstm_model_path(
        &self,
        path: &Option<PathBuf>,
    ) -> Result<PathBuf, CombinationError> {
        let explicit = path.is_some();
        let path = path.clone().unwrap_or_else(default_model_path);
        if !explicit && !path.is_file() {
            let looked: Vec<String> = model_candidates()
                .iter()
                .map(|p| p.display().to_string())
                .collect();
            return Err(CombinationError {
                combo: self.to_string(),
                message: format!(
                    "no LSTM model found (looked at {}); set ADAPTIGRIP_MODEL to a model file or name one with lstm:PATH.onnx",
                    looked.join(", ")
                ),
            });
        }
        Ok(path)
    }

    /// Whether a part takes its lag from the run's conditions (`@lag`, `pi:lag`, `mpc:lag`
    /// without explicit values): such a combination is designed for the rig it runs on, so
    /// a run on a gripper needs that rig's conditions.
    ///
    /// ```
    /// use adaptigrip_sim::CombinationSpec;
    /// assert!("lstm@lag+pi".parse::<CombinationSpec>().unwrap().designed_for_conditions());
    /// assert!(!"lstm@lag:15:20+pi:lag:15:20".parse::<CombinationSpec>().unwrap().designed_for_conditions());
    /// ```
    pub fn designed_for_conditions(&self) -> bool {
        let controller = match self.controller {
            ControllerKind::PiLag(source) | ControllerKind::MpcLag(source) => Some(source),
            _ => None,
        };
        [self.aligned, controller].contains(&Some(LagSource::Conditions))
    }

    /// The settings of this combination's PI under `conditions` (`pi`, `pi:h2`, `pi:lag`,
    /// `pi:P:I`), as [`build_controller`](Self::build_controller) builds it and a device
    /// is given it; `None` for a controller that is not a PI.
    ///
    /// ```
    /// use adaptigrip_sim::CombinationSpec;
    /// let c: CombinationSpec = "lsm+pi:0.5:0.1:20".parse().unwrap();
    /// let s = c.pi_settings(&Default::default()).unwrap().unwrap();
    /// assert_eq!((s.proportional_gain_per_s, s.feedforward_lead_s), (50.0, Some(0.02)));
    /// ```
    pub fn pi_settings(
        &self,
        conditions: &Conditions,
    ) -> Result<Option<PiSettings>, CombinationError> {
        let period_s = conditions.period_s;
        let gains = match self.controller {
            ControllerKind::Pi => PiSettings::for_period(period_s),
            ControllerKind::PiH2 => PiSettings::h2_for_period(period_s),
            ControllerKind::PiLag(source) => {
                return lag_designed_pi_settings(&source, conditions)
                    .map(Some)
                    .map_err(|message| self.error(message))
            }
            ControllerKind::PiGains { p, i, lead_ms } => PiSettings {
                proportional_gain_per_s: p / period_s,
                integral_gain_per_s: i / period_s,
                feedforward_lead_s: lead_ms.map(|ms| ms * 1e-3),
                ..PiSettings::for_period(period_s)
            },
            _ => return Ok(None),
        };
        Ok(Some(PiSettings {
            max_velocity_mm_s: conditions.max_velocity_mm_s,
            ..gains
        }))
    }

    /// The MPC of this combination under `conditions` (`mpc`, `mpc:lag`), as
    /// [`build_controller`](Self::build_controller) builds it and a device is given it;
    /// `None` for a controller that is not an MPC.
    ///
    /// ```
    /// use adaptigrip_sim::CombinationSpec;
    /// let c: CombinationSpec = "lsm+mpc:lag:15:20".parse().unwrap();
    /// let design = c.mpc_design(&Default::default()).unwrap().unwrap();
    /// assert_eq!(design.settings.horizon_steps, 20);
    /// assert_eq!(design.compensation.unwrap().force_delay_s, 0.015);
    /// ```
    pub fn mpc_design(
        &self,
        conditions: &Conditions,
    ) -> Result<Option<MpcDesign>, CombinationError> {
        let compensation = match self.controller {
            ControllerKind::Mpc => None,
            ControllerKind::MpcLag(source) => {
                check_lag(&source.loop_lag(conditions)).map_err(|m| self.error(m))?;
                let sensor = source.sensor_lag(conditions);
                Some(CompensatedLag {
                    period_s: conditions.period_s,
                    force_delay_s: sensor.force_delay_s,
                    force_bandwidth_hz: sensor.force_bandwidth_hz,
                    lead_s: source.loop_lag(conditions).lead_s(),
                })
            }
            _ => return Ok(None),
        };
        Ok(Some(MpcDesign {
            settings: bench_mpc_settings(conditions),
            compensation,
        }))
    }

    /// The controller, boxed, for the given conditions (period and velocity limit).
    pub fn build_controller(
        &self,
        conditions: &Conditions,
    ) -> Result<Box<dyn Controller + Send>, CombinationError> {
        let err = |message: String| self.error(message);
        Ok(match self.controller {
            ControllerKind::Pi
            | ControllerKind::PiH2
            | ControllerKind::PiLag(_)
            | ControllerKind::PiGains { .. } => {
                let settings = self
                    .pi_settings(conditions)?
                    .ok_or_else(|| err("a PI without settings".into()))?;
                Box::new(StiffnessScaledPi::new(settings).map_err(|e| err(e.to_string()))?)
            }
            #[cfg(not(feature = "mpc"))]
            ControllerKind::Mpc | ControllerKind::MpcLag(_) => {
                return Err(err(
                    "this build has no MPC controller (enable the `mpc` feature)".into(),
                ))
            }
            #[cfg(feature = "mpc")]
            ControllerKind::Mpc | ControllerKind::MpcLag(_) => {
                use adaptigrip_controllers::LagCompensated;
                let design = self
                    .mpc_design(conditions)?
                    .ok_or_else(|| err("an MPC without settings".into()))?;
                let mpc = Mpc::new(design.settings).map_err(|e| err(e.to_string()))?;
                match design.compensation {
                    None => Box::new(mpc),
                    Some(lag) => {
                        Box::new(LagCompensated::new(mpc, lag).map_err(|e| err(e.to_string()))?)
                    }
                }
            }
            ControllerKind::Mifren => {
                let settings = MifrenSettings {
                    period_s: conditions.period_s,
                    max_velocity_mm_s: conditions.max_velocity_mm_s,
                    ..MifrenSettings::default()
                };
                Box::new(Mifren::new(settings).map_err(|e| err(e.to_string()))?)
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A name with explicit lag values prints as it was written (22.7 ms is 0.0227 s, whose
    /// product with 1e3 is 22.700000000000003: no float noise in tables and reports).
    #[test]
    fn explicit_lag_names_print_as_written() {
        for name in [
            "lstm@lag:22.7:0+pi:lag:22.7:0",
            "kalman@lag:15:20+mpc:lag:15:20",
            "lsm@lag:0.3:7.5+pi:lag:0.3:7.5",
        ] {
            let spec: CombinationSpec = name.parse().unwrap();
            assert_eq!(spec.to_string(), name);
        }
    }

    /// A lag longer than a design covers is refused by `pi:lag` and `mpc:lag` alike, before
    /// anything runs, in milliseconds and periods; one within it builds.
    #[cfg(feature = "mpc")]
    #[test]
    fn both_lag_designs_refuse_a_delay_beyond_twenty_periods() {
        let conditions = Conditions::default();
        for controller in ["pi:lag", "mpc:lag"] {
            let spec: CombinationSpec = format!("lsm+{controller}:1000:1e5").parse().unwrap();
            let e = spec.build_controller(&conditions).err().expect("refused");
            assert!(
                e.to_string().contains(
                    "the lag's delay, 1000 ms, is 100 periods of 10 ms: a lag design covers at most 20 (200 ms at this period)"
                ),
                "{controller}: {e}"
            );
            let spec: CombinationSpec = format!("lsm+{controller}:50:20").parse().unwrap();
            assert!(spec.build_controller(&conditions).is_ok(), "{controller}");
        }
    }

    #[test]
    fn parameters_outside_their_range_are_refused_with_it() {
        let cases = [
            (
                "fixed:1e-308+pi",
                "fixed:K must be a finite number in [1e-9, 1e9] N/mm, got 1e-308",
            ),
            ("fixed:1e200+pi", "[1e-9, 1e9] N/mm, got 1e200"),
            ("fixed:nan+pi", "got NaN"),
            ("fixed:inf+pi", "got inf"),
            ("fixed:-5+pi", "got -5"),
            ("fixed:abc+pi", "needs a number in [1e-9, 1e9] N/mm"),
            (
                "oracle:1e-308+pi",
                "oracle:ETA must be a finite number in [1e-3, 1000], got 1e-308",
            ),
            ("oracle:1e4+pi", "[1e-3, 1000], got 1e4"),
        ];
        for (text, message) in cases {
            let e = text.parse::<CombinationSpec>().unwrap_err();
            assert_eq!(e.combo, text);
            assert!(e.message.contains(message), "{text}: {}", e.message);
        }
    }

    /// `pi:P:I[:LEAD_MS]` names the PI by its gains, as a device record prints a design, and
    /// builds exactly those; gains out of their ranges are refused naming them.
    #[test]
    fn explicit_pi_gains_parse_print_and_build_as_named() {
        for name in [
            "lsm+pi:0.5:0.1",
            "kalman@lag:15:20+pi:0.31:0.04:28.5",
            "lstm+pi:1:0.5",
        ] {
            let spec: CombinationSpec = name.parse().unwrap();
            assert_eq!(spec.to_string(), name);
        }
        let spec: CombinationSpec = "lsm+pi:0.31:0.04:28.5".parse().unwrap();
        let s = spec.pi_settings(&Conditions::default()).unwrap().unwrap();
        assert!((s.proportional_gain_per_s - 31.0).abs() < 1e-9, "{s:?}");
        assert!((s.integral_gain_per_s - 4.0).abs() < 1e-9, "{s:?}");
        assert_eq!(s.feedforward_lead_s, Some(0.0285));
        let controller = spec.build_controller(&Conditions::default()).unwrap();
        assert_eq!(controller.preview_steps(), 5);
        for (text, message) in [
            ("lsm+pi:0:0.1", "pi P must be"),
            ("lsm+pi:0.5:-1", "pi I must be"),
            ("lsm+pi:0.5", "expected pi:P:I"),
            ("lsm+pi:0.5:0.1:5:6", "expected pi:P:I"),
            ("lsm+pi:0.5:0.1:-3", "pi LEAD_MS must be"),
        ] {
            let e = text.parse::<CombinationSpec>().unwrap_err();
            assert!(e.message.contains(message), "{text}: {}", e.message);
        }
    }

    #[test]
    fn pi_h2_is_parsed_wherever_pi_is_and_keeps_its_name() {
        for text in [
            "lstm+pi:h2",
            "fixed:5+pi:h2",
            "oracle:1+pi:h2",
            "lsm+pi:h2",
            "kalman+pi:h2",
        ] {
            let c: CombinationSpec = text.parse().unwrap();
            assert_eq!(c.controller, ControllerKind::PiH2, "{text}");
            assert_eq!(c.to_string(), text);
        }
        assert!("none+pi:h2".parse::<CombinationSpec>().is_err());
        let e = "lsm+pi:h3".parse::<CombinationSpec>().unwrap_err();
        assert!(e.message.contains("pi:h2"), "{}", e.message);
    }

    #[test]
    fn pi_h2_builds_the_noise_optimal_gains() {
        let c: CombinationSpec = "fixed:2+pi:h2".parse().unwrap();
        let conditions = Conditions::default();
        let controller = c.build_controller(&conditions).unwrap();
        assert_eq!(controller.period_s(), Some(conditions.period_s));
    }

    #[test]
    fn the_h2_constants_are_the_design_answer() {
        use adaptigrip_stability::{h2_gains, H2Design, PiGains};
        let design = H2Design::DEFAULT;
        let (g, _) = h2_gains(&design).unwrap();
        assert!((g.p - adaptigrip_controllers::H2_P).abs() < 1e-6, "{g:?}");
        assert!((g.i - adaptigrip_controllers::H2_I).abs() < 1e-6, "{g:?}");
        assert!(design.admits(PiGains::new(
            adaptigrip_controllers::H2_P,
            adaptigrip_controllers::H2_I
        )));
    }

    #[test]
    fn parameters_at_the_bounds_are_accepted() {
        for text in [
            "fixed:1e-9+pi",
            "fixed:1e9+pi",
            "oracle:0.001+pi",
            "oracle:1000+mpc",
        ] {
            assert!(text.parse::<CombinationSpec>().is_ok(), "{text}");
        }
    }
}
