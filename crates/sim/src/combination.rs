//! A named estimator + controller factory: what every runner takes.

use crate::combination_spec::{CombinationError, CombinationSpec};
use crate::SimError;
use adaptigrip_controllers::{ExcitationSettings, Excited};
use adaptigrip_core::{Controller, StiffnessEstimator};
use adaptigrip_plants::Conditions;
use std::fmt;
use std::str::FromStr;
use std::sync::Arc;

/// What a factory may fail with: any error, described by its message.
pub type BuildError = Box<dyn std::error::Error + Send + Sync>;

/// A freshly built estimator and controller, boxed.
pub type BoxedParts = (
    Box<dyn StiffnessEstimator + Send>,
    Box<dyn Controller + Send>,
);

type Factory = dyn Fn(&Conditions) -> Result<BoxedParts, BuildError> + Send + Sync;

/// A name and a factory that builds a fresh estimator and controller for each run.
///
/// The factory is handed the run's [`Conditions`], so parts that depend on the control
/// period (the PI's gains, the MPC's model) are built for the period they will run at; the
/// loop refuses parts whose declared period differs from the plant's.
///
/// ```
/// use adaptigrip_sim::{Combination, CombinationSpec, Conditions};
/// use adaptigrip_controllers::{PiSettings, StiffnessScaledPi};
/// use adaptigrip_estimators::{Lsm, LsmSettings};
///
/// let mine = Combination::new("my-lsm+pi", |c| {
///     Ok((Lsm::new(LsmSettings::default())?, StiffnessScaledPi::new(PiSettings::for_period(c.period_s))?))
/// });
/// assert_eq!(mine.name(), "my-lsm+pi");
/// assert!(mine.build(&Conditions::default()).is_ok());
///
/// let builtin = Combination::from("fixed:5+pi".parse::<CombinationSpec>().unwrap());
/// assert_eq!(builtin.name(), "fixed:5+pi");
/// ```
#[derive(Clone)]
pub struct Combination {
    name: String,
    factory: Arc<Factory>,
    /// The built-in parts it is made of, where it is a [`CombinationSpec`]'s (`None`: a
    /// user's own parts, which only their factory knows).
    spec: Option<CombinationSpec>,
}

impl Combination {
    /// A combination called `name` whose parts `factory` builds.
    pub fn new<E, C, F>(name: impl Into<String>, factory: F) -> Self
    where
        E: StiffnessEstimator + Send + 'static,
        C: Controller + Send + 'static,
        F: Fn(&Conditions) -> Result<(E, C), BuildError> + Send + Sync + 'static,
    {
        Self {
            name: name.into(),
            factory: Arc::new(move |conditions| {
                let (estimator, controller) = factory(conditions)?;
                Ok((
                    Box::new(estimator) as Box<dyn StiffnessEstimator + Send>,
                    Box::new(controller) as Box<dyn Controller + Send>,
                ))
            }),
            spec: None,
        }
    }

    /// The built-in parts of a combination made from a [`CombinationSpec`] (its name
    /// parsed), which a designable device builds from their parameters; `None` for a
    /// combination of a user's own parts, or one wrapped in more ([`Combination::excited`]).
    ///
    /// ```
    /// let c: adaptigrip_sim::Combination = "lsm+pi:h2".parse().unwrap();
    /// assert_eq!(c.spec().unwrap().to_string(), "lsm+pi:h2");
    /// ```
    pub fn spec(&self) -> Option<&CombinationSpec> {
        self.spec.as_ref()
    }

    /// The name reports and tables show.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Builds a fresh estimator and controller for a run under `conditions`.
    pub fn build(&self, conditions: &Conditions) -> Result<BoxedParts, BuildError> {
        (self.factory)(conditions)
    }

    /// The same combination, under the same name, with the identification experiment of
    /// [`Excited`] (a 4 s relay after contact, [`ExcitationSettings::for_period`] at the
    /// run's period, velocity limit and seed) before its controller takes over: a run that
    /// records what `adaptigrip identify` needs.
    ///
    /// ```
    /// use adaptigrip_sim::Combination;
    /// let c: Combination = "lsm+pi".parse().unwrap();
    /// let excited = c.excited();
    /// assert_eq!(excited.name(), "lsm+pi");
    /// assert!(excited.build(&Default::default()).is_ok());
    /// ```
    pub fn excited(self) -> Self {
        let name = self.name.clone();
        Self::new(name, move |conditions| {
            let (estimator, controller) = self.build(conditions)?;
            let settings = ExcitationSettings {
                max_velocity_mm_s: conditions.max_velocity_mm_s,
                seed: conditions.seed,
                ..ExcitationSettings::for_period(conditions.period_s)
            };
            Ok((estimator, Excited::new(controller, settings)?))
        })
    }

    /// [`build`](Self::build), with a failure named after the combination.
    pub(crate) fn build_for_run(&self, conditions: &Conditions) -> Result<BoxedParts, SimError> {
        self.build(conditions).map_err(|error| SimError::Build {
            combination: self.name.clone(),
            error,
        })
    }
}

impl fmt::Debug for Combination {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Combination")
            .field("name", &self.name)
            .finish_non_exhaustive()
    }
}

impl fmt::Display for Combination {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name)
    }
}

/// The combination a [`CombinationSpec`] names, each run's parts built by [`CombinationSpec::build_estimator`]
/// and [`CombinationSpec::build_controller`]. Its `lstm` is the ONNX Runtime estimator
/// ([`LstmEstimator`](adaptigrip_estimators::LstmEstimator)), loaded for every run; the
/// command line's `bench` uses [`Combination::with_native_lstm`]
/// instead (the same weights on the native network, read once; outputs equal up to f32
/// rounding, `check-model` measures the gap).
impl From<CombinationSpec> for Combination {
    fn from(combo: CombinationSpec) -> Self {
        let name = combo.to_string();
        let spec = Some(combo.clone());
        Self {
            name,
            spec,
            factory: Arc::new(move |conditions| {
                // A CombinationError names the combination, which the runner's error names too.
                let parts = combo
                    .build_estimator(conditions)
                    .and_then(|e| Ok((e, combo.build_controller(conditions)?)));
                parts.map_err(|e| e.message.into())
            }),
        }
    }
}

/// A built-in combination by its `ESTIMATOR+CONTROLLER` name (see [`CombinationSpec`]).
///
/// ```
/// let c: adaptigrip_sim::Combination = "kalman+pi".parse().unwrap();
/// assert_eq!(c.name(), "kalman+pi");
/// assert!("kalman+pid".parse::<adaptigrip_sim::Combination>().is_err());
/// ```
impl FromStr for Combination {
    type Err = CombinationError;

    fn from_str(name: &str) -> Result<Self, Self::Err> {
        Ok(name.parse::<CombinationSpec>()?.into())
    }
}

#[cfg(feature = "lstm")]
impl Combination {
    /// The built-in combination `combo` with its `lstm` estimator computed by the native
    /// network ([`NativeLstmEstimator`](adaptigrip_estimators::NativeLstmEstimator), no ONNX
    /// Runtime) instead of [`LstmEstimator`](adaptigrip_estimators::LstmEstimator): the same
    /// weights, read from the ONNX model itself (checked against its metadata), the same
    /// outputs up to f32 rounding, about twice as fast per step. The model is read once,
    /// here; any other combination is returned as [`From<CombinationSpec>`] makes it. The name is the
    /// combination's own (`lstm+pi`).
    ///
    /// ```
    /// let c = adaptigrip_sim::Combination::with_native_lstm("lstm+pi".parse().unwrap()).unwrap();
    /// assert_eq!(c.name(), "lstm+pi");
    /// ```
    pub fn with_native_lstm(combo: CombinationSpec) -> Result<Self, CombinationError> {
        use adaptigrip_estimators::onnx_import::blob_from_onnx;
        use adaptigrip_estimators::SharedNativeLstmEstimator;
        let crate::combination_spec::EstimatorKind::Lstm(path) = &combo.estimator else {
            return Ok(combo.into());
        };
        let err = |message: String| CombinationError {
            combo: combo.to_string(),
            message,
        };
        let model = combo.lstm_model_path(path)?;
        let blob = blob_from_onnx(&model, &model.with_extension("json"))
            .map_err(|e| err(e.to_string()))?;
        // One copy of the weights, shared by every run's estimator (and freed with the
        // last of them); checked once here, so that a run cannot fail on it.
        let blob: Arc<[u8]> = blob.into();
        SharedNativeLstmEstimator::new(blob.clone()).map_err(|e| err(e.to_string()))?;
        let name = combo.to_string();
        let spec = Some(combo.clone());
        Ok(Self {
            name,
            spec,
            factory: Arc::new(move |conditions| {
                let estimator =
                    SharedNativeLstmEstimator::new(blob.clone()).map_err(|e| e.to_string())?;
                let estimator = combo
                    .align(Box::new(estimator), conditions)
                    .map_err(|e| e.message)?;
                let controller = combo.build_controller(conditions).map_err(|e| e.message)?;
                Ok((estimator, controller))
            }),
        })
    }
}

impl Combination {
    /// Built-in combinations from a comma-separated list of names.
    ///
    /// ```
    /// let list = adaptigrip_sim::Combination::parse_list("lsm+pi, fixed:5+pi").unwrap();
    /// assert_eq!(list[1].name(), "fixed:5+pi");
    /// ```
    pub fn parse_list(text: &str) -> Result<Vec<Self>, CombinationError> {
        Ok(CombinationSpec::parse_list(text)?
            .into_iter()
            .map(Self::from)
            .collect())
    }
}
