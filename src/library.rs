//! The built-in objects, usable by name wherever a scenario object is expected
//! (`adaptigrip objects` lists them, `adaptigrip objects --toml` prints them as a scenario).
//!
//! Three groups:
//! * **Sweep**: linear objects across the stiffness range the estimator is trained on
//!   (0.05..8 N/mm; every object is in series with the 8 N/mm fingertip of the conditions).
//! * **Generalized**: random objects of the paper's generalized-stiffness model itself
//!   (eq. 19, the training distribution) with fixed seeds.
//! * **Paper**: the 14 objects of the paper's Table I, each a documented choice of an
//!   established mechanical model and parameters reproducing what the paper reports about it
//!   (its stiffness class, stiffening, plasticity, viscoelasticity). The parameters are
//!   engineering estimates for a two-finger grasp with fingertip pads, not measurements; the
//!   comment on each says what it is meant to show.

use crate::scenario::{DriftSpec, ModelSpec, ObjectSpec, Scenario};

/// Which group an object belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Group {
    /// Linear stiffness sweep.
    Sweep,
    /// Random objects of the generalized-stiffness model.
    Generalized,
    /// The paper's Table I objects.
    Paper,
}

fn object(name: &str, model: ModelSpec) -> ObjectSpec {
    ObjectSpec::new(name, model)
}

/// The linear stiffness sweep.
pub fn sweep_objects() -> Vec<ObjectSpec> {
    [
        ("linear_0.1", 0.1),
        ("linear_0.3", 0.3),
        ("linear_1", 1.0),
        ("linear_3", 3.0),
        ("linear_8", 8.0),
    ]
    .iter()
    .map(|&(name, k)| {
        object(
            name,
            ModelSpec::Linear {
                stiffness_n_per_mm: k,
            },
        )
    })
    .collect()
}

/// Five objects of the generalized-stiffness model (seeds 1..=5).
pub fn generalized_objects() -> Vec<ObjectSpec> {
    (1..=5)
        .map(|seed| {
            object(
                &format!("generalized_{seed}"),
                ModelSpec::Generalized { seed },
            )
        })
        .collect()
}

/// The 14 objects of the paper's Table I.
pub fn paper_objects() -> Vec<ObjectSpec> {
    use ModelSpec::*;
    vec![
        // A steel weight: far stiffer than the fingertip, so the equivalent object is the
        // fingertip itself (50 N/mm in series with 8 N/mm: 6.9 N/mm), the stiff end of the range.
        object(
            "weight",
            Linear {
                stiffness_n_per_mm: 50.0,
            },
        ),
        // An empty aluminium can: a thin shell in Hertz-like contact with the pads; it stiffens
        // gently as the contact patch grows (2.2 N/mm at 1 N, 3.5 N/mm at 4 N).
        object("empty_can", Hertz { k_n_per_mm1_5: 2.5 }),
        // Tofu: soft and slightly viscous (0.15 N/mm with a 2 s Kelvin-Voigt time constant's
        // worth of damping at grasp rates).
        object(
            "tofu",
            KelvinVoigt {
                stiffness_n_per_mm: 0.15,
                damping_n_s_per_mm: 0.05,
            },
        ),
        // A balloon: very soft at small forces, stiffening as the membrane tightens and the gas
        // compresses; the paper notes its low stiffness under small forces.
        object(
            "balloon",
            Piecewise {
                breakpoints_mm: vec![4.0, 10.0],
                stiffness_n_per_mm: vec![0.08, 0.25, 0.9],
            },
        ),
        // A paper cup around a weight: the cup wall gives (0.35 N/mm) until, at about 2.5 N, it
        // presses on the weight and the stiffness jumps (paper, Fig. 7c).
        object(
            "cup_with_weight",
            Piecewise {
                breakpoints_mm: vec![7.0],
                stiffness_n_per_mm: vec![0.35, 6.0],
            },
        ),
        // A whiteboard eraser: a foam pad on a hard back, a Hertz-like stiffening contact.
        object("whiteboard_eraser", Hertz { k_n_per_mm1_5: 0.7 }),
        // An aluminium tube: the section ovalises easily at first, then the opposite walls
        // meet; low stiffness under small forces, as the paper reports.
        object(
            "aluminum_tube",
            Piecewise {
                breakpoints_mm: vec![3.0, 5.0],
                stiffness_n_per_mm: vec![0.2, 1.0, 4.0],
            },
        ),
        // Modeling clay: plastic from the first cycle on (yield at 1.5 N, then hardening), elastic
        // on unloading, with a permanent set: the generalized stiffness of the first loading
        // differs from the later cycles (paper, Fig. 9).
        object(
            "modeling_clay",
            Elastoplastic {
                stiffness_n_per_mm: 2.0,
                yield_force_n: 1.5,
                hardening_n_per_mm: 0.6,
            },
        ),
        // Toothpaste in its tube: the paste flows (a Maxwell dashpot: permanent deformation under
        // load) around an elastic tube wall (the Kelvin element).
        object(
            "toothpaste",
            Burgers {
                k_maxwell_n_per_mm: 1.2,
                c_maxwell_n_s_per_mm: 30.0,
                k_kelvin_n_per_mm: 0.8,
                c_kelvin_n_s_per_mm: 1.5,
            },
        ),
        // A tomato: viscoelastic, relaxing with a time constant of about 2 s (standard linear
        // solid), stiffer at grasp rates (1.8 N/mm) than at rest (0.6 N/mm).
        object(
            "tomato",
            StandardLinearSolid {
                k_inf_n_per_mm: 0.6,
                k_maxwell_n_per_mm: 1.2,
                damping_n_s_per_mm: 2.4,
            },
        ),
        // Sliced bread: a soft foam that creeps under load and recovers only partly (Burgers).
        object(
            "sliced_bread",
            Burgers {
                k_maxwell_n_per_mm: 0.4,
                c_maxwell_n_s_per_mm: 25.0,
                k_kelvin_n_per_mm: 0.15,
                c_kelvin_n_s_per_mm: 0.6,
            },
        ),
        // A stuffed doll: fabric over loose stuffing that packs and shifts; stiffening with a
        // slow drift of its rest shape.
        ObjectSpec {
            drift: Some(DriftSpec {
                drift_mm: 0.15,
                drift_period_s: 16.0,
            }),
            ..object(
                "doll",
                Piecewise {
                    breakpoints_mm: vec![5.0, 12.0],
                    stiffness_n_per_mm: vec![0.12, 0.3, 0.8],
                },
            )
        },
        // A milk carton: a cardboard box with liquid inside, nearly linear, a little damped.
        object(
            "milk_carton",
            KelvinVoigt {
                stiffness_n_per_mm: 1.0,
                damping_n_s_per_mm: 0.02,
            },
        ),
        // A cake: soft and viscoplastic (yields early, hardens slowly), crushed by its first
        // loading.
        object(
            "cake",
            Elastoplastic {
                stiffness_n_per_mm: 0.35,
                yield_force_n: 1.2,
                hardening_n_per_mm: 0.2,
            },
        ),
    ]
}

/// Every built-in object with its group.
pub fn builtin_library() -> Vec<(Group, ObjectSpec)> {
    let mut all = Vec::new();
    all.extend(sweep_objects().into_iter().map(|o| (Group::Sweep, o)));
    all.extend(
        generalized_objects()
            .into_iter()
            .map(|o| (Group::Generalized, o)),
    );
    all.extend(paper_objects().into_iter().map(|o| (Group::Paper, o)));
    all
}

/// The objects `bench` runs by default: the sweep and the generalized objects.
pub fn builtin_objects() -> Vec<ObjectSpec> {
    let mut objects = sweep_objects();
    objects.extend(generalized_objects());
    objects
}

/// The default benchmark scenario: [`builtin_objects`] under the default conditions and
/// reference.
pub fn builtin_scenario() -> Scenario {
    Scenario {
        objects: builtin_objects(),
        ..Scenario::default()
    }
}

/// Every built-in object as one scenario (for looking up objects by name).
pub fn library_scenario() -> Scenario {
    Scenario {
        objects: builtin_library().into_iter().map(|(_, o)| o).collect(),
        ..Scenario::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_object_builds_and_names_are_unique() {
        let all = builtin_library();
        let mut names = std::collections::HashSet::new();
        for (_, o) in &all {
            assert!(names.insert(o.name.clone()), "{} twice", o.name);
            o.build().unwrap_or_else(|e| panic!("{}: {e}", o.name));
        }
        assert_eq!(all.iter().filter(|(g, _)| *g == Group::Paper).count(), 14);
    }
}
