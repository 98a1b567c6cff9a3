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
    /// The grasp objects of the paper's section 5 (the cake is in [`Group::Paper`]).
    Grasp,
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
        // Tofu: a soft water-filled gel that relaxes under load (standard linear solid): 0.24
        // N/mm when pressed quickly, relaxing to 0.12 N/mm with a 2 s time constant.
        object(
            "tofu",
            StandardLinearSolid {
                k_inf_n_per_mm: 0.12,
                k_maxwell_n_per_mm: 0.12,
                damping_n_s_per_mm: 0.24,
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
        // loading. Also one of the grasp objects: 0.2 kg in a plastic film (mu 0.5).
        ObjectSpec {
            mass_kg: Some(0.2),
            friction_mu: Some(0.5),
            ..object(
                "cake",
                Elastoplastic {
                    stiffness_n_per_mm: 0.35,
                    yield_force_n: 1.2,
                    hardening_n_per_mm: 0.2,
                },
            )
        },
    ]
}

/// An object `grasp` can lift: its mass, friction and (optionally) break force.
fn graspable(
    spec: ObjectSpec,
    mass_kg: f64,
    friction_mu: f64,
    break_force_n: Option<f64>,
) -> ObjectSpec {
    ObjectSpec {
        mass_kg: Some(mass_kg),
        friction_mu: Some(friction_mu),
        break_force_n,
        ..spec
    }
}

/// The grasp objects of the paper's section 5 besides the cake (which is also a Table I
/// object). Masses are typical of the named object; friction coefficients are those of the
/// surface against a silicone pad; break forces are where a two-finger pinch with small pads
/// would crack, crush or burst it. Under the default lift (3 m/s^2) they need target forces of
/// about 2 to 4 N.
pub fn grasp_only_objects() -> Vec<ObjectSpec> {
    use ModelSpec::*;
    vec![
        // A goose egg: a stiff shell in Hertz contact (15 N/mm at 2.5 N, 5.2 N/mm with the
        // fingertip in series: the paper's hand-tuned k̂ = 5 N/mm fits it), 150 g, a smooth
        // shell (mu 0.35), cracking at 10 N.
        graspable(
            object(
                "goose_egg",
                Hertz {
                    k_n_per_mm1_5: 20.0,
                },
            ),
            0.15,
            0.35,
            Some(10.0),
        ),
        // A sandbag: sand flows (yields at 1 N) and packs as it is squeezed; 300 g of
        // fabric-covered sand (mu 0.7).
        graspable(
            object(
                "sandbag",
                Elastoplastic {
                    stiffness_n_per_mm: 1.5,
                    yield_force_n: 1.0,
                    hardening_n_per_mm: 0.8,
                },
            ),
            0.3,
            0.7,
            None,
        ),
        // A water balloon: far softer than the egg (0.15 N/mm, stiffening to 0.3 N/mm as the
        // membrane tightens), 250 g of water in rubber (mu 0.6), bursting at 12 N.
        graspable(
            object(
                "water_balloon",
                Piecewise {
                    breakpoints_mm: vec![8.0],
                    stiffness_n_per_mm: vec![0.15, 0.3],
                },
            ),
            0.25,
            0.6,
            Some(12.0),
        ),
        // A green pepper: a curved, moderately stiff wall (Hertz, 3.9 N/mm at 2 N), 120 g, waxy
        // skin (mu 0.45), crushed at 8 N.
        graspable(
            object("green_pepper", Hertz { k_n_per_mm1_5: 3.0 }),
            0.12,
            0.45,
            Some(8.0),
        ),
        // A cup of ice: the plastic wall gives (0.3 N/mm) until it meets the ice at 1.2 N, where
        // the loose cubes packed against each other stiffen it to 4 N/mm; the cubes shift
        // inside (a 0.1 mm drift of the contact over 3 s); 250 g, a dry plastic cup (mu 0.5).
        graspable(
            ObjectSpec {
                drift: Some(DriftSpec {
                    drift_mm: 0.1,
                    drift_period_s: 3.0,
                }),
                ..object(
                    "ice_cup",
                    Piecewise {
                        breakpoints_mm: vec![4.0],
                        stiffness_n_per_mm: vec![0.3, 4.0],
                    },
                )
            },
            0.25,
            0.5,
            None,
        ),
    ]
}

/// The names of the six objects `grasp` lifts by default (the paper's section 5).
pub const GRASP_OBJECTS: [&str; 6] = [
    "goose_egg",
    "sandbag",
    "water_balloon",
    "green_pepper",
    "cake",
    "ice_cup",
];

/// The six default grasp objects, in [`GRASP_OBJECTS`] order.
pub fn grasp_objects() -> Vec<ObjectSpec> {
    let all = library_scenario().objects;
    GRASP_OBJECTS
        .iter()
        .filter_map(|name| all.iter().find(|o| o.name == *name).cloned())
        .collect()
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
    all.extend(grasp_only_objects().into_iter().map(|o| (Group::Grasp, o)));
    all
}

/// The objects `bench` runs by default: the paper's 14 Table I objects.
pub fn builtin_objects() -> Vec<ObjectSpec> {
    paper_objects()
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

    #[test]
    fn the_six_grasp_objects_are_graspable() {
        let objects = grasp_objects();
        assert_eq!(objects.len(), GRASP_OBJECTS.len());
        for o in objects {
            assert!(o.mass_kg.is_some() && o.friction_mu.is_some(), "{}", o.name);
        }
    }
}
