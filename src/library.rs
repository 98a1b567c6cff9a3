//! The built-in objects, usable by name wherever a scenario object is expected.
//!
//! A stiffness sweep of linear objects across the range the paper's estimator is trained on
//! (0.05..8 N/mm, in series with the 8 N/mm fingertip) and random objects of the
//! generalized-stiffness model itself (eq. 19, the training distribution, fixed seeds).

use crate::scenario::{ModelSpec, ObjectSpec, Scenario};

/// The built-in objects.
pub fn builtin_objects() -> Vec<ObjectSpec> {
    let linear = [
        ("linear_0.1", 0.1),
        ("linear_0.3", 0.3),
        ("linear_1", 1.0),
        ("linear_3", 3.0),
        ("linear_8", 8.0),
    ];
    let mut objects: Vec<ObjectSpec> = linear
        .iter()
        .map(|&(name, k)| {
            ObjectSpec::new(
                name,
                ModelSpec::Linear {
                    stiffness_n_per_mm: k,
                },
            )
        })
        .collect();
    objects.extend((1..=5).map(|seed| {
        ObjectSpec::new(
            &format!("generalized_{seed}"),
            ModelSpec::Generalized { seed },
        )
    }));
    objects
}

/// The built-in objects under the default conditions and reference.
pub fn builtin_scenario() -> Scenario {
    Scenario {
        objects: builtin_objects(),
        ..Scenario::default()
    }
}
