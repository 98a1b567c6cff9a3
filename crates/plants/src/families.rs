//! Generator families: for each choice the paper's training protocol leaves open, several ways
//! to make it, so that a network trained across them learns the protocol and not one
//! generator's particular choices.
//!
//! The protocol fixes the ranges (k in [0.05, 8] N/mm, F in [0.1, 10] N, 2000 steps of 10 ms)
//! and the model (the generalized stiffness with a time drift and a creep term). It leaves
//! open four things, the *axes*; each has the paper family (the choices documented in
//! [`generalized`](crate::generalized), which every earlier dataset used) and others:
//!
//! | axis | family | what it draws |
//! |---|---|---|
//! | profile | `paper` | smoothstep ramps to uniform/arcsine targets and holds, 0.2-3 s |
//! | profile | `smooth` | a sum of four sinusoids on a time scale of 0.5-8 s over a random sub-range, rate-limited |
//! | profile | `steps` | near-steps (transitions at 2.5-5 x the rate bound) and holds of 0.3-3 s |
//! | profile | `ramps` | constant-rate ramps at 0.2-20 N/s with plateaus of 0-3 s |
//! | law | `paper` | ln k_0 log-linear between 5 independent log-uniform points |
//! | law | `stiffening` | ln k_0 rising from k_lo to k_hi as (F / F_max)^p, p in [1/3, 3] |
//! | law | `softening` | the same, falling |
//! | law | `bump` | a log-uniform base with a Gaussian bump or dip of 0.5-2 in ln k (non-monotone) |
//! | law | `hysteresis` | the paper's law, and loading softer than unloading by 1.5-4x (a play operator) |
//! | drift | `paper` | random knots every 2.5 s: |g - 1| <= 0.3, C' in [-0.02, 0.04] X_0 |
//! | drift | `fast` | the same amplitudes, knots every 0.5-1.25 s |
//! | drift | `slow` | 1.5 x the amplitudes, knots every 5-10 s |
//! | drift | `creep` | monotone exponentials: g to 1 +- (0.3-1) Delta_k (time constant 1-20 s), C' to (0.5-2.5) x the paper's upper end (creep, 70 %) or lower end (recovery), time constant 0.5-10 s |
//! | start | `paper` | 0.1 N, the first segment loads |
//! | start | `preloaded` | 0.5-6 N at t = 0 (a sequence that begins mid-grasp), any first move |
//! | start | `gentle` | 0.1 N, then a slow first ramp at 0.05-0.5 N/s for 1-4 s |
//!
//! A [`FamilySet`] says which families a generator may draw; each sequence draws one family per
//! axis, uniformly among the enabled ones of that axis ([`SequenceFamilies::draw`], its own
//! random stream), so a set holding only the paper families generates exactly the sequences it
//! generated before families existed. Every family keeps the protocol's ranges: k within
//! [min, max] stiffness (the hysteretic object on both branches), F within [min, max] force.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// One of the four choices the protocol leaves open.
///
/// ```
/// use adaptigrip_plants::families::{Axis, Family};
/// assert_eq!(Family::LawHysteresis.axis(), Axis::Law);
/// assert_eq!(Axis::Law.name(), "law");
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Axis {
    /// The force profile F(t).
    Profile,
    /// The base stiffness law k_0(F).
    Law,
    /// The time drift g(t) and the creep term C'(t).
    Drift,
    /// Where the sequence starts: the first force and its first moves.
    Start,
}

impl Axis {
    /// Every axis, in the order of [`SequenceFamilies`].
    pub const ALL: [Axis; 4] = [Axis::Profile, Axis::Law, Axis::Drift, Axis::Start];

    /// The axis's name, the prefix of its families' names.
    pub fn name(self) -> &'static str {
        match self {
            Axis::Profile => "profile",
            Axis::Law => "law",
            Axis::Drift => "drift",
            Axis::Start => "start",
        }
    }
}

/// One way of making one axis's choice; named `axis:family` (`law:hysteresis`). See [the
/// module](self) for what each draws.
///
/// ```
/// use adaptigrip_plants::families::Family;
/// assert_eq!(Family::ProfileSteps.name(), "profile:steps");
/// assert_eq!(Family::from_name("profile:steps"), Some(Family::ProfileSteps));
/// assert!(Family::ProfilePaper.is_paper());
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum Family {
    /// Smoothstep ramps and holds (the paper family of the profile axis).
    ProfilePaper = 0,
    /// A rate-limited sum of sinusoids.
    ProfileSmooth = 1,
    /// Near-steps and holds.
    ProfileSteps = 2,
    /// Constant-rate ramps with plateaus.
    ProfileRamps = 3,
    /// Log-linear between independent points (the paper family of the law axis).
    LawPaper = 4,
    /// Stiffening with the force.
    LawStiffening = 5,
    /// Softening with the force.
    LawSoftening = 6,
    /// A bump or a dip: non-monotone.
    LawBump = 7,
    /// Loading softer than unloading.
    LawHysteresis = 8,
    /// Random knots every 2.5 s (the paper family of the drift axis).
    DriftPaper = 9,
    /// Random knots every 0.5 to 1.25 s.
    DriftFast = 10,
    /// Larger random knots every 5 to 10 s.
    DriftSlow = 11,
    /// Monotone exponential creep and stiffness trend.
    DriftCreep = 12,
    /// 0.1 N, loading first (the paper family of the start axis).
    StartPaper = 13,
    /// Begins mid-grasp.
    StartPreloaded = 14,
    /// A slow first ramp.
    StartGentle = 15,
}

impl Family {
    /// Every family, in code order.
    pub const ALL: [Family; 16] = [
        Family::ProfilePaper,
        Family::ProfileSmooth,
        Family::ProfileSteps,
        Family::ProfileRamps,
        Family::LawPaper,
        Family::LawStiffening,
        Family::LawSoftening,
        Family::LawBump,
        Family::LawHysteresis,
        Family::DriftPaper,
        Family::DriftFast,
        Family::DriftSlow,
        Family::DriftCreep,
        Family::StartPaper,
        Family::StartPreloaded,
        Family::StartGentle,
    ];

    /// The axis this family makes the choice of.
    pub fn axis(self) -> Axis {
        match self as u8 {
            0..=3 => Axis::Profile,
            4..=8 => Axis::Law,
            9..=12 => Axis::Drift,
            _ => Axis::Start,
        }
    }

    /// Whether this is its axis's paper family.
    pub fn is_paper(self) -> bool {
        matches!(
            self,
            Family::ProfilePaper | Family::LawPaper | Family::DriftPaper | Family::StartPaper
        )
    }

    /// The code stored in a dataset's families file (the `repr(u8)` value).
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The family of a stored code.
    pub fn from_code(code: u8) -> Option<Family> {
        Family::ALL.get(code as usize).copied()
    }

    /// `axis:family`.
    pub fn name(self) -> &'static str {
        match self {
            Family::ProfilePaper => "profile:paper",
            Family::ProfileSmooth => "profile:smooth",
            Family::ProfileSteps => "profile:steps",
            Family::ProfileRamps => "profile:ramps",
            Family::LawPaper => "law:paper",
            Family::LawStiffening => "law:stiffening",
            Family::LawSoftening => "law:softening",
            Family::LawBump => "law:bump",
            Family::LawHysteresis => "law:hysteresis",
            Family::DriftPaper => "drift:paper",
            Family::DriftFast => "drift:fast",
            Family::DriftSlow => "drift:slow",
            Family::DriftCreep => "drift:creep",
            Family::StartPaper => "start:paper",
            Family::StartPreloaded => "start:preloaded",
            Family::StartGentle => "start:gentle",
        }
    }

    /// The family named `axis:family`.
    pub fn from_name(name: &str) -> Option<Family> {
        Family::ALL.into_iter().find(|f| f.name() == name)
    }
}

impl std::fmt::Display for Family {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Which families a generator may draw. Every axis must keep at least one.
///
/// Parsed from a comma-separated list of terms, applied in order: `paper` (the paper family of
/// each axis), `all`, an axis (`law`: all its families), a family (`law:bump`), and any of
/// these prefixed with `-` to remove it. `all,-law:hysteresis` is every family but one.
///
/// ```
/// use adaptigrip_plants::families::{Family, FamilySet};
/// let set = FamilySet::parse("all,-law:hysteresis").unwrap();
/// assert!(set.contains(Family::LawBump) && !set.contains(Family::LawHysteresis));
/// assert_eq!(FamilySet::parse("paper").unwrap(), FamilySet::PAPER);
/// assert!(FamilySet::parse("all,-law").is_err()); // the law axis would be empty
/// assert!(FamilySet::parse("law:soft").unwrap_err().contains("law:soft"));
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FamilySet(u32);

impl Default for FamilySet {
    /// [`FamilySet::PAPER`].
    fn default() -> Self {
        Self::PAPER
    }
}

impl FamilySet {
    /// The paper family of each axis: the generator as it was before families.
    pub const PAPER: FamilySet = FamilySet(
        1 << Family::ProfilePaper as u32
            | 1 << Family::LawPaper as u32
            | 1 << Family::DriftPaper as u32
            | 1 << Family::StartPaper as u32,
    );
    /// Every family.
    pub const ALL: FamilySet = FamilySet((1 << Family::ALL.len()) - 1);

    /// The paper families with `family` in place of its axis's: that family alone, on the
    /// paper generator.
    ///
    /// ```
    /// use adaptigrip_plants::families::{Axis, Family, FamilySet};
    /// let set = FamilySet::alone(Family::LawBump);
    /// assert_eq!(set.of_axis(Axis::Law).collect::<Vec<_>>(), [Family::LawBump]);
    /// assert!(set.contains(Family::DriftPaper));
    /// ```
    pub fn alone(family: Family) -> Self {
        let mut set = FamilySet::PAPER;
        for other in FamilySet::ALL.of_axis(family.axis()) {
            set = set.without(other);
        }
        set.with(family)
    }

    /// The set as a bit mask (bit i: the family of code i).
    pub fn bits(self) -> u32 {
        self.0
    }

    /// Whether `family` is in the set.
    pub fn contains(self, family: Family) -> bool {
        self.0 & (1 << family as u32) != 0
    }

    /// The set with `family` added.
    pub fn with(self, family: Family) -> Self {
        Self(self.0 | 1 << family as u32)
    }

    /// The set without `family`.
    pub fn without(self, family: Family) -> Self {
        Self(self.0 & !(1 << family as u32))
    }

    /// The enabled families of `axis`, in code order.
    pub fn of_axis(self, axis: Axis) -> impl Iterator<Item = Family> {
        Family::ALL
            .into_iter()
            .filter(move |f| f.axis() == axis && self.contains(*f))
    }

    /// The enabled families, in code order.
    pub fn families(self) -> impl Iterator<Item = Family> {
        Family::ALL.into_iter().filter(move |f| self.contains(*f))
    }

    /// The families' names, comma-separated (what [`parse`](Self::parse) reads back).
    pub fn names(self) -> String {
        self.families()
            .map(Family::name)
            .collect::<Vec<_>>()
            .join(",")
    }

    /// Checks that every axis keeps a family; the error names the first that does not.
    pub fn validate(self) -> Result<(), String> {
        for axis in Axis::ALL {
            if self.of_axis(axis).next().is_none() {
                return Err(format!(
                    "the {} axis has no family left (keep at least one of {})",
                    axis.name(),
                    FamilySet::ALL
                        .of_axis(axis)
                        .map(Family::name)
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
            }
        }
        Ok(())
    }

    /// Parses a list of terms (see [the type](Self)); the error names the term that is wrong.
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut set = FamilySet(0);
        let mut any = false;
        for raw in text.split(',').map(str::trim).filter(|t| !t.is_empty()) {
            any = true;
            let (remove, term) = match raw.strip_prefix('-') {
                Some(rest) => (true, rest.trim()),
                None => (false, raw),
            };
            let members: Vec<Family> = match term {
                "all" => Family::ALL.to_vec(),
                "paper" => Family::ALL.into_iter().filter(|f| f.is_paper()).collect(),
                _ => match Axis::ALL.into_iter().find(|a| a.name() == term) {
                    Some(axis) => FamilySet::ALL.of_axis(axis).collect(),
                    None => match Family::from_name(term) {
                        Some(f) => vec![f],
                        None => {
                            return Err(format!(
                                "unknown family \"{term}\" (expected all, paper, an axis \
                                 (profile, law, drift, start) or one of {})",
                                FamilySet::ALL.names()
                            ))
                        }
                    },
                },
            };
            for f in members {
                set = if remove { set.without(f) } else { set.with(f) };
            }
        }
        if !any {
            return Err("an empty family list (expected e.g. all or paper)".into());
        }
        set.validate()?;
        Ok(set)
    }
}

impl Serialize for FamilySet {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(&self.names())
    }
}

impl<'de> Deserialize<'de> for FamilySet {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let text = String::deserialize(deserializer)?;
        FamilySet::parse(&text).map_err(serde::de::Error::custom)
    }
}

/// The family of each axis one sequence was drawn from.
///
/// ```
/// use adaptigrip_plants::families::{FamilySet, SequenceFamilies};
/// let paper = SequenceFamilies::draw(42, FamilySet::PAPER);
/// assert_eq!(paper, SequenceFamilies::PAPER);
/// let mixed = SequenceFamilies::draw(42, FamilySet::ALL);
/// assert_eq!(mixed, SequenceFamilies::draw(42, FamilySet::ALL)); // a seed's own draw
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SequenceFamilies {
    /// The force profile's family.
    pub profile: Family,
    /// The stiffness law's family.
    pub law: Family,
    /// The drift's family.
    pub drift: Family,
    /// The start's family.
    pub start: Family,
}

impl SequenceFamilies {
    /// The paper family of every axis.
    pub const PAPER: SequenceFamilies = SequenceFamilies {
        profile: Family::ProfilePaper,
        law: Family::LawPaper,
        drift: Family::DriftPaper,
        start: Family::StartPaper,
    };

    /// The families of the sequence `seed`: on each axis one of `set`'s, uniformly, from the
    /// seed's random stream 2 (which nothing else draws from). An axis with no family in `set`
    /// gets its paper family.
    pub fn draw(seed: u64, set: FamilySet) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(2);
        let mut pick = |axis: Axis, paper: Family| {
            let enabled: Vec<Family> = set.of_axis(axis).collect();
            let u: f64 = rng.random();
            match enabled.len() {
                0 => paper,
                n => enabled[((u * n as f64) as usize).min(n - 1)],
            }
        };
        Self {
            profile: pick(Axis::Profile, Family::ProfilePaper),
            law: pick(Axis::Law, Family::LawPaper),
            drift: pick(Axis::Drift, Family::DriftPaper),
            start: pick(Axis::Start, Family::StartPaper),
        }
    }

    /// The four families, in [`Axis::ALL`] order.
    pub fn as_array(self) -> [Family; 4] {
        [self.profile, self.law, self.drift, self.start]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_codes_round_trip() {
        for (i, f) in Family::ALL.into_iter().enumerate() {
            assert_eq!(f.code() as usize, i);
            assert_eq!(Family::from_code(f.code()), Some(f));
            assert_eq!(Family::from_name(f.name()), Some(f));
            assert!(f.name().starts_with(f.axis().name()));
        }
        assert_eq!(Family::from_code(16), None);
        let set = FamilySet::parse("paper,law,-law:bump,drift:creep").unwrap();
        assert_eq!(FamilySet::parse(&set.names()).unwrap(), set);
        assert!(!set.contains(Family::LawBump) && set.contains(Family::LawHysteresis));
        assert_eq!(set.of_axis(Axis::Drift).count(), 2);
    }

    #[test]
    fn each_enabled_family_is_drawn_about_equally() {
        let set = FamilySet::parse("all,-profile:steps").unwrap();
        let mut counts = std::collections::HashMap::new();
        for seed in 0..6000 {
            for f in SequenceFamilies::draw(seed, set).as_array() {
                *counts.entry(f).or_insert(0usize) += 1;
            }
        }
        assert_eq!(counts.get(&Family::ProfileSteps), None);
        for axis in Axis::ALL {
            let n = set.of_axis(axis).count();
            for f in set.of_axis(axis) {
                let expected = 6000.0 / n as f64;
                let got = counts[&f] as f64;
                assert!(
                    (got - expected).abs() < 0.15 * expected,
                    "{f}: {got} of {expected}"
                );
            }
        }
    }
}
