//! Scenario files: the benchmark conditions, the reference and the objects, in TOML.
//!
//! ```toml
//! [conditions]            # optional: overrides of the benchmark defaults
//! force_noise_n = 0.01
//!
//! [reference]             # optional: the benchmark trapezoid by default
//! kind = "trapezoid"      # or "step" (before_n, after_n, at_s) or "sine" (mean_n, amplitude_n, period_s)
//! low_n = 1.0
//! high_n = 6.0
//!
//! [[object]]
//! name = "foam"
//! model = "linear"
//! stiffness_n_per_mm = 0.4
//!
//! [[object]]
//! name = "random-7"
//! model = "generalized"
//! seed = 7
//! ```
//!
//! The file is read into a TOML table and walked by hand rather than deserialised with
//! serde derive, so that every error names the file, the object and the key (serde's
//! messages name neither the object nor, for tagged enums, the key).

use adaptigrip_core::{Reference, Sine, Step, Trapezoid};
use adaptigrip_plants::{GeneralizedObject, GeneratorSettings, LinearObject, ObjectModel};
use serde::Serialize;
use std::fmt;
use std::path::Path;
use toml::{Table, Value};

/// A scenario file that cannot be used, with where and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}: {place}: {message}")]
pub struct ScenarioError {
    /// The file (or `<builtin>` / `<string>`).
    pub file: String,
    /// Where in it: `[conditions] key`, `object "name" key`, ...
    pub place: String,
    /// What is wrong.
    pub message: String,
}

/// The conditions a run is simulated under (DESIGN.md's benchmark defaults), recorded in
/// every result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Conditions {
    /// Control period T, in seconds.
    pub period_s: f64,
    /// Tracking duration after contact, in seconds.
    pub duration_s: f64,
    /// Standard deviation of the force sensor's noise, in newtons.
    pub force_noise_n: f64,
    /// Position quantization of the encoder, in millimetres.
    pub position_quantum_mm: f64,
    /// Time constant of the actuator's inner velocity loop, in seconds.
    pub velocity_lag_s: f64,
    /// Actuator velocity limit, in mm/s.
    pub max_velocity_mm_s: f64,
    /// Fingertip stiffness in series with every object, in N/mm.
    pub fingertip_n_per_mm: f64,
    /// Force at which contact is detected and tracking starts, in newtons.
    pub contact_force_n: f64,
    /// Closing velocity before contact, in mm/s.
    pub approach_velocity_mm_s: f64,
    /// Seed of the sensor and actuator noise.
    pub seed: u64,
}

impl Default for Conditions {
    fn default() -> Self {
        Self {
            period_s: 0.01,
            duration_s: 80.0,
            force_noise_n: 0.02,
            position_quantum_mm: 0.001,
            velocity_lag_s: 0.005,
            max_velocity_mm_s: 100.0,
            fingertip_n_per_mm: 8.0,
            contact_force_n: 0.5,
            approach_velocity_mm_s: 2.0,
            seed: 1,
        }
    }
}

/// The target-force profile of a scenario.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ReferenceSpec {
    /// The periodic trapezoid.
    Trapezoid(Trapezoid),
    /// A single step.
    Step(Step),
    /// A sinusoid.
    Sine(Sine),
}

impl Default for ReferenceSpec {
    fn default() -> Self {
        Self::Trapezoid(Trapezoid::default())
    }
}

impl ReferenceSpec {
    /// The reference as a trait object for the loop.
    pub fn build(&self) -> Box<dyn Reference + Send + Sync> {
        match *self {
            Self::Trapezoid(r) => Box::new(r),
            Self::Step(r) => Box::new(r),
            Self::Sine(r) => Box::new(r),
        }
    }

    /// The sliding-RMSE window: the reference's cycle, or `fallback_s` for a step.
    pub fn cycle_s(&self, fallback_s: f64) -> f64 {
        self.build().cycle_s().unwrap_or(fallback_s)
    }
}

/// The mechanics of one object.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "model", rename_all = "snake_case")]
pub enum ModelSpec {
    /// F = k x.
    Linear {
        /// k, in N/mm.
        stiffness_n_per_mm: f64,
    },
    /// A random object of the paper's generalized-stiffness model (eq. 19), drawn from the
    /// training distribution with this seed.
    Generalized {
        /// Generator seed.
        seed: u64,
    },
}

/// A named object of a scenario.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObjectSpec {
    /// The object's name.
    pub name: String,
    /// Its mechanics.
    #[serde(flatten)]
    pub model: ModelSpec,
    /// Fingertip stiffness for this object, in N/mm (default: the conditions').
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fingertip_n_per_mm: Option<f64>,
}

impl ObjectSpec {
    /// The object's model, ready for a simulated plant.
    pub fn build(&self) -> Box<dyn ObjectModel> {
        match self.model {
            ModelSpec::Linear { stiffness_n_per_mm } => Box::new(
                LinearObject::new(stiffness_n_per_mm)
                    .expect("stiffness validated when the scenario was read"),
            ),
            ModelSpec::Generalized { seed } => Box::new(GeneralizedObject::random(
                seed,
                &GeneratorSettings::default(),
            )),
        }
    }
}

impl fmt::Display for ObjectSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.model {
            ModelSpec::Linear { stiffness_n_per_mm } => {
                write!(f, "{}: linear, k = {stiffness_n_per_mm} N/mm", self.name)
            }
            ModelSpec::Generalized { seed } => {
                write!(f, "{}: generalized-stiffness model, seed {seed}", self.name)
            }
        }
    }
}

/// A whole scenario: conditions, reference, objects.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct Scenario {
    /// The simulation conditions.
    pub conditions: Conditions,
    /// The target force.
    pub reference: ReferenceSpec,
    /// The objects, in file order.
    pub objects: Vec<ObjectSpec>,
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn from_path(path: &Path) -> Result<Self, ScenarioError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
            file: file.clone(),
            place: "file".into(),
            message: format!("cannot read: {e}"),
        })?;
        Self::from_toml(&text, &file)
    }

    /// Parses and validates scenario text; `file` names it in errors.
    pub fn from_toml(text: &str, file: &str) -> Result<Self, ScenarioError> {
        let err = |place: &str, message: String| ScenarioError {
            file: file.to_string(),
            place: place.to_string(),
            message,
        };
        let table: Table = text
            .parse()
            .map_err(|e: toml::de::Error| err("syntax", e.to_string().trim().to_string()))?;
        let mut scenario = Scenario::default();
        for (key, value) in &table {
            match key.as_str() {
                "conditions" => {
                    let t = as_table(value)
                        .ok_or_else(|| err("[conditions]", "must be a table".into()))?;
                    scenario.conditions = parse_conditions(t, file)?;
                }
                "reference" => {
                    let t = as_table(value)
                        .ok_or_else(|| err("[reference]", "must be a table".into()))?;
                    scenario.reference = parse_reference(t, file)?;
                }
                "object" => {
                    let list = value.as_array().ok_or_else(|| {
                        err(
                            "object",
                            "must be an array of tables: write [[object]]".into(),
                        )
                    })?;
                    for (index, item) in list.iter().enumerate() {
                        let t = as_table(item).ok_or_else(|| {
                            err(&format!("object #{}", index + 1), "must be a table".into())
                        })?;
                        scenario.objects.push(parse_object(t, index, file)?);
                    }
                }
                other => {
                    return Err(err(
                        other,
                        "unknown top-level key (expected [conditions], [reference] or [[object]])"
                            .into(),
                    ))
                }
            }
        }
        let mut seen = std::collections::HashSet::new();
        for o in &scenario.objects {
            if !seen.insert(o.name.clone()) {
                return Err(err(
                    &format!("object \"{}\"", o.name),
                    "name used twice".into(),
                ));
            }
        }
        Ok(scenario)
    }

    /// The object called `name`.
    pub fn object(&self, name: &str) -> Option<&ObjectSpec> {
        self.objects.iter().find(|o| o.name == name)
    }
}

fn as_table(value: &Value) -> Option<&Table> {
    value.as_table()
}

/// Reads keys of one table, checking each and remembering which were used.
struct Fields<'a> {
    table: &'a Table,
    file: &'a str,
    place: String,
}

impl<'a> Fields<'a> {
    fn err(&self, key: &str, message: impl Into<String>) -> ScenarioError {
        ScenarioError {
            file: self.file.to_string(),
            place: if key.is_empty() {
                self.place.clone()
            } else {
                format!("{} key `{key}`", self.place)
            },
            message: message.into(),
        }
    }

    fn number(&self, key: &str) -> Result<Option<f64>, ScenarioError> {
        match self.table.get(key) {
            None => Ok(None),
            Some(Value::Float(v)) => {
                if v.is_finite() {
                    Ok(Some(*v))
                } else {
                    Err(self.err(key, format!("must be a finite number, got {v}")))
                }
            }
            Some(Value::Integer(v)) => Ok(Some(*v as f64)),
            Some(other) => {
                Err(self.err(key, format!("must be a number, got {}", other.type_str())))
            }
        }
    }

    fn positive(&self, key: &str) -> Result<Option<f64>, ScenarioError> {
        match self.number(key)? {
            Some(v) if v <= 0.0 => Err(self.err(key, format!("must be > 0, got {v}"))),
            other => Ok(other),
        }
    }

    fn non_negative(&self, key: &str) -> Result<Option<f64>, ScenarioError> {
        match self.number(key)? {
            Some(v) if v < 0.0 => Err(self.err(key, format!("must be >= 0, got {v}"))),
            other => Ok(other),
        }
    }

    fn required_positive(&self, key: &str) -> Result<f64, ScenarioError> {
        self.positive(key)?
            .ok_or_else(|| self.err(key, "is required"))
    }

    fn unsigned(&self, key: &str) -> Result<Option<u64>, ScenarioError> {
        match self.table.get(key) {
            None => Ok(None),
            Some(Value::Integer(v)) if *v >= 0 => Ok(Some(*v as u64)),
            Some(other) => Err(self.err(
                key,
                format!("must be a non-negative integer, got {}", other),
            )),
        }
    }

    fn string(&self, key: &str) -> Result<Option<&'a str>, ScenarioError> {
        match self.table.get(key) {
            None => Ok(None),
            Some(Value::String(s)) => Ok(Some(s.as_str())),
            Some(other) => {
                Err(self.err(key, format!("must be a string, got {}", other.type_str())))
            }
        }
    }

    fn only(&self, allowed: &[&str]) -> Result<(), ScenarioError> {
        for key in self.table.keys() {
            if !allowed.contains(&key.as_str()) {
                return Err(self.err(
                    key,
                    format!("unknown key (allowed here: {})", allowed.join(", ")),
                ));
            }
        }
        Ok(())
    }
}

fn parse_conditions(table: &Table, file: &str) -> Result<Conditions, ScenarioError> {
    let f = Fields {
        table,
        file,
        place: "[conditions]".into(),
    };
    f.only(&[
        "period_s",
        "duration_s",
        "force_noise_n",
        "position_quantum_mm",
        "velocity_lag_s",
        "max_velocity_mm_s",
        "fingertip_n_per_mm",
        "contact_force_n",
        "approach_velocity_mm_s",
        "seed",
    ])?;
    let d = Conditions::default();
    Ok(Conditions {
        period_s: f.positive("period_s")?.unwrap_or(d.period_s),
        duration_s: f.positive("duration_s")?.unwrap_or(d.duration_s),
        force_noise_n: f.non_negative("force_noise_n")?.unwrap_or(d.force_noise_n),
        position_quantum_mm: f
            .non_negative("position_quantum_mm")?
            .unwrap_or(d.position_quantum_mm),
        velocity_lag_s: f
            .non_negative("velocity_lag_s")?
            .unwrap_or(d.velocity_lag_s),
        max_velocity_mm_s: f
            .positive("max_velocity_mm_s")?
            .unwrap_or(d.max_velocity_mm_s),
        fingertip_n_per_mm: f
            .positive("fingertip_n_per_mm")?
            .unwrap_or(d.fingertip_n_per_mm),
        contact_force_n: f.positive("contact_force_n")?.unwrap_or(d.contact_force_n),
        approach_velocity_mm_s: f
            .positive("approach_velocity_mm_s")?
            .unwrap_or(d.approach_velocity_mm_s),
        seed: f.unsigned("seed")?.unwrap_or(d.seed),
    })
}

fn parse_reference(table: &Table, file: &str) -> Result<ReferenceSpec, ScenarioError> {
    let f = Fields {
        table,
        file,
        place: "[reference]".into(),
    };
    let kind = f.string("kind")?.unwrap_or("trapezoid");
    match kind {
        "trapezoid" => {
            f.only(&[
                "kind",
                "low_n",
                "high_n",
                "rise_s",
                "hold_high_s",
                "fall_s",
                "hold_low_s",
            ])?;
            let d = Trapezoid::default();
            let r = Trapezoid {
                low_n: f.positive("low_n")?.unwrap_or(d.low_n),
                high_n: f.positive("high_n")?.unwrap_or(d.high_n),
                rise_s: f.positive("rise_s")?.unwrap_or(d.rise_s),
                hold_high_s: f.non_negative("hold_high_s")?.unwrap_or(d.hold_high_s),
                fall_s: f.positive("fall_s")?.unwrap_or(d.fall_s),
                hold_low_s: f.non_negative("hold_low_s")?.unwrap_or(d.hold_low_s),
            };
            if r.high_n < r.low_n {
                return Err(f.err("high_n", format!("must be >= low_n ({})", r.low_n)));
            }
            Ok(ReferenceSpec::Trapezoid(r))
        }
        "step" => {
            f.only(&["kind", "before_n", "after_n", "at_s"])?;
            Ok(ReferenceSpec::Step(Step {
                before_n: f.positive("before_n")?.unwrap_or(1.0),
                after_n: f.required_positive("after_n")?,
                at_s: f.non_negative("at_s")?.unwrap_or(0.0),
            }))
        }
        "sine" => {
            f.only(&["kind", "mean_n", "amplitude_n", "period_s"])?;
            let r = Sine {
                mean_n: f.required_positive("mean_n")?,
                amplitude_n: f.non_negative("amplitude_n")?.unwrap_or(0.0),
                period_s: f.required_positive("period_s")?,
            };
            if r.amplitude_n >= r.mean_n {
                return Err(f.err(
                    "amplitude_n",
                    "must be below mean_n: the target force must stay positive",
                ));
            }
            Ok(ReferenceSpec::Sine(r))
        }
        other => Err(f.err(
            "kind",
            format!("unknown reference kind \"{other}\" (expected trapezoid, step or sine)"),
        )),
    }
}

fn parse_object(table: &Table, index: usize, file: &str) -> Result<ObjectSpec, ScenarioError> {
    let mut f = Fields {
        table,
        file,
        place: format!("object #{}", index + 1),
    };
    let name = f
        .string("name")?
        .ok_or_else(|| f.err("name", "is required"))?
        .to_string();
    if name.trim().is_empty() {
        return Err(f.err("name", "must not be empty"));
    }
    f.place = format!("object \"{name}\"");
    let model = f
        .string("model")?
        .ok_or_else(|| f.err("model", "is required (linear or generalized)"))?;
    const COMMON: [&str; 3] = ["name", "model", "fingertip_n_per_mm"];
    let with_common = |keys: &[&'static str]| -> Vec<&'static str> {
        COMMON.iter().copied().chain(keys.iter().copied()).collect()
    };
    let model = match model {
        "linear" => {
            f.only(&with_common(&["stiffness_n_per_mm"]))?;
            ModelSpec::Linear {
                stiffness_n_per_mm: f.required_positive("stiffness_n_per_mm")?,
            }
        }
        "generalized" => {
            f.only(&with_common(&["seed"]))?;
            ModelSpec::Generalized {
                seed: f
                    .unsigned("seed")?
                    .ok_or_else(|| f.err("seed", "is required"))?,
            }
        }
        other => {
            return Err(f.err(
                "model",
                format!("unknown model \"{other}\" (expected linear or generalized)"),
            ))
        }
    };
    Ok(ObjectSpec {
        name,
        model,
        fingertip_n_per_mm: f.positive("fingertip_n_per_mm")?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::from_toml(text, "test.toml")
    }

    #[test]
    fn reads_a_full_scenario() {
        let s = parse(
            r#"
            [conditions]
            force_noise_n = 0.0
            seed = 9
            [reference]
            kind = "step"
            after_n = 3
            [[object]]
            name = "a"
            model = "linear"
            stiffness_n_per_mm = 0.5
            [[object]]
            name = "b"
            model = "generalized"
            seed = 4
            "#,
        )
        .unwrap();
        assert_eq!(s.conditions.force_noise_n, 0.0);
        assert_eq!(s.conditions.seed, 9);
        assert_eq!(s.conditions.period_s, 0.01);
        assert_eq!(s.objects.len(), 2);
        assert_eq!(
            s.object("b").unwrap().model,
            ModelSpec::Generalized { seed: 4 }
        );
        assert!(matches!(s.reference, ReferenceSpec::Step(Step { after_n, .. }) if after_n == 3.0));
    }

    #[test]
    fn errors_name_file_object_and_key() {
        let cases = [
            ("[[object]]\nname = \"x\"\nmodel = \"linear\"\nstiffness_n_per_mm = nan\n", "object \"x\" key `stiffness_n_per_mm`", "finite"),
            ("[[object]]\nname = \"x\"\nmodel = \"linear\"\nstiffness_n_per_mm = -1\n", "object \"x\" key `stiffness_n_per_mm`", "> 0"),
            ("[[object]]\nname = \"x\"\nmodel = \"linear\"\n", "object \"x\" key `stiffness_n_per_mm`", "required"),
            ("[[object]]\nname = \"x\"\nmodel = \"linear\"\nstiffness_n_per_mm = 1\nstifness = 2\n", "object \"x\" key `stifness`", "unknown key"),
            ("[[object]]\nname = \"x\"\nmodel = \"jelly\"\n", "object \"x\" key `model`", "unknown model"),
            ("[[object]]\nmodel = \"linear\"\n", "object #1 key `name`", "required"),
            ("[conditions]\nperiod_s = 0\n", "[conditions] key `period_s`", "> 0"),
            ("[conditions]\nfoo = 1\n", "[conditions] key `foo`", "unknown key"),
            ("[conditions]\nforce_noise_n = inf\n", "[conditions] key `force_noise_n`", "finite"),
            ("[reference]\nkind = \"saw\"\n", "[reference] key `kind`", "unknown reference kind"),
            ("[[object]]\nname = \"x\"\nmodel = \"generalized\"\nseed = -3\n", "object \"x\" key `seed`", "non-negative integer"),
        ];
        for (text, place, message) in cases {
            let e = parse(text).unwrap_err();
            assert_eq!(e.file, "test.toml", "{text}");
            assert_eq!(e.place, place, "{text}");
            assert!(e.message.contains(message), "{text}: {}", e.message);
        }
    }

    #[test]
    fn syntax_errors_name_the_file() {
        let e = parse("[[object]\n").unwrap_err();
        assert!(e.to_string().starts_with("test.toml: syntax"));
    }

    #[test]
    fn duplicate_names_are_rejected() {
        let one = "[[object]]\nname = \"x\"\nmodel = \"linear\"\nstiffness_n_per_mm = 1\n";
        let e = parse(&format!("{one}{one}")).unwrap_err();
        assert!(e.message.contains("twice"));
    }
}
