//! The generator's and the dataset files' tests.

mod unit {
    use crate::*;
    use adaptigrip_estimators::{FeatureNormalization, LstmFrontEnd};
    use adaptigrip_plants::{generate_sequence, Family, GeneratorSettings};
    use ndarray::{Array2, Array3};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use serde_json::json;
    use std::path::Path;

    /// [`make_sequence`], which must not fail on these settings.
    fn sequence(seed: u64, settings: &DatasetSettings) -> Sequence {
        make_sequence(seed, settings).unwrap_or_else(|e| panic!("sequence {seed}: {e}"))
    }

    fn closed(seed: u64) -> Sequence {
        let settings = DatasetSettings {
            closed_loop_fraction: 1.0,
            noise_n: 0.01,
            ..DatasetSettings::default()
        };
        sequence(seed, &settings)
    }

    /// Mean |F - profile| over the last half of a closed-loop sequence, the profile started at
    /// the sequence's contact (the first force at or above [`CONTACT_FORCE_N`]).
    fn mean_tracking_error_n(sequence: &Sequence, profile_n: &[f64]) -> f64 {
        let contact = sequence
            .force_n
            .iter()
            .position(|&f| f as f64 >= CONTACT_FORCE_N)
            .expect("the approach ends in contact");
        let steps = sequence.force_n.len();
        let half = steps / 2;
        (half..steps)
            .map(|i| {
                (sequence.force_n[i] as f64 - profile_n[(i - contact).min(profile_n.len() - 1)])
                    .abs()
            })
            .sum::<f64>()
            / half as f64
    }

    /// Noisy closed-loop settings, every sequence in closed loop.
    fn closed_only() -> DatasetSettings {
        DatasetSettings {
            closed_loop_fraction: 1.0,
            noise_n: 0.01,
            ..DatasetSettings::default()
        }
    }

    /// Seeds 0..16 split by whether `with` makes another sequence than `without`: each seed
    /// it changes with its sequence under `with`, and the seeds it leaves byte-identical. Both
    /// lists are non-empty (16 draws of a fair coin: fails with probability 2^-15).
    fn split_by_change(
        with: &DatasetSettings,
        without: &DatasetSettings,
    ) -> (Vec<(u64, Sequence)>, Vec<u64>) {
        let (mut changed, mut same) = (Vec::new(), Vec::new());
        for seed in 0..16u64 {
            let made = sequence(seed, with);
            if made == sequence(seed, without) {
                same.push(seed);
            } else {
                changed.push((seed, made));
            }
        }
        assert!(
            !changed.is_empty() && !same.is_empty(),
            "changed {}, unchanged {same:?}",
            changed.len()
        );
        (changed, same)
    }

    /// A loop estimator drives its fraction of the closed-loop sequences with its own k̂ and
    /// leaves every other sequence exactly as it is without one: the exact stiffness tracks
    /// the profile, and an estimate 4 times too low (η = 0.25, outside the PI's stability
    /// interval) oscillates about it.
    #[test]
    fn a_loop_estimator_drives_its_fraction_and_leaves_the_others_unchanged() {
        let closed_only = closed_only();
        let period_s = closed_only.generator.period_s;
        let shared = |name: &str, fraction: f64| {
            std::sync::Arc::new(LoopEstimator::new(name, fraction, period_s).unwrap())
        };
        let exact = DatasetSettings {
            loop_estimator: Some(shared("oracle:1", 0.5)),
            ..closed_only.clone()
        };
        let unstable = DatasetSettings {
            loop_estimator: Some(shared("oracle:0.25", 0.5)),
            ..closed_only.clone()
        };
        let (driven, same) = split_by_change(&exact, &closed_only);
        for (seed, with) in driven {
            let profile = generate_sequence(seed, &closed_only.generator).force_n;
            let exact_n = mean_tracking_error_n(&with, &profile);
            let unstable_n = mean_tracking_error_n(&sequence(seed, &unstable), &profile);
            assert!(exact_n < 0.3, "seed {seed}: exact k̂ tracks to {exact_n} N");
            assert!(
                unstable_n > 3.0 * exact_n,
                "seed {seed}: k̂/4 tracks to {unstable_n} N, exact to {exact_n} N"
            );
        }
        // The draw does not depend on the estimator.
        for seed in same {
            assert_eq!(
                sequence(seed, &unstable),
                sequence(seed, &closed_only),
                "seed {seed}"
            );
        }
    }

    /// The contact-step fraction starts some closed-loop targets at a first target above the
    /// contact force, which the force follows (it rises from contact toward the first target
    /// and then tracks the blended target), and leaves every other sequence as it was.
    #[test]
    fn contact_steps_start_the_target_above_contact_and_leave_the_others_unchanged() {
        let closed_only = closed_only();
        let stepped = DatasetSettings {
            contact_step_fraction: 0.5,
            ..closed_only.clone()
        };
        let (changed, same) = split_by_change(&stepped, &closed_only);
        for &seed in &same {
            assert_eq!(ContactStep::draw(seed, &stepped), None);
        }
        for (seed, sequence) in changed {
            let step = ContactStep::draw(seed, &stepped).expect("drawn");
            assert!((CONTACT_FORCE_N..=MAX_FIRST_TARGET_N).contains(&step.first_target_n));
            let profile = generate_sequence(seed, &closed_only.generator).force_n;
            let contact = sequence
                .force_n
                .iter()
                .position(|&f| f as f64 >= CONTACT_FORCE_N)
                .expect("contact");
            // Over the blend, the force tracks the blended target, not the bare profile.
            let blend = contact + 10..contact + step.blend_steps;
            let off = |target: &dyn Fn(usize) -> f64| {
                blend
                    .clone()
                    .map(|i| (sequence.force_n[i] as f64 - target(i - contact)).abs())
                    .sum::<f64>()
                    / blend.len() as f64
            };
            let blended_n = off(&|k| step.target_n(&profile, k));
            let bare_n = off(&|k| profile[k]);
            assert!(
                blended_n < 0.3 && blended_n < bare_n,
                "seed {seed}: {step:?}, {blended_n} N from the blended target, {bare_n} N from the profile"
            );
        }
    }

    /// A loop estimator is refused, naming the flag, for a bad name, an estimator that gives
    /// no stiffness, a fraction outside [0, 1], or a dataset without closed-loop sequences.
    #[test]
    fn bad_loop_estimators_are_refused_naming_the_flag() {
        for (name, fraction, expected) in [
            ("bogus", 0.5, "--loop-estimator bogus"),
            ("none", 0.5, "--loop-estimator none"),
            (
                "lstm:/nonexistent/model.onnx",
                0.5,
                "--loop-estimator lstm:",
            ),
            ("lsm", 1.5, "--loop-estimator-fraction"),
        ] {
            let e = LoopEstimator::new(name, fraction, 0.01)
                .unwrap_err()
                .to_string();
            assert!(e.contains(expected), "{name}: {e}");
        }
        let lsm = std::sync::Arc::new(LoopEstimator::new("lsm", 0.5, 0.01).unwrap());
        let open_loop = DatasetSettings {
            loop_estimator: Some(lsm),
            ..DatasetSettings::default()
        };
        let e = open_loop.validate().unwrap_err().to_string();
        assert!(e.contains("--closed-loop-fraction"), "{e}");
    }

    /// A closed-loop sequence is reproducible, finite, and its force follows the profile the
    /// PI tracked (after the approach), unlike the open-loop sequence's exact profile.
    #[test]
    fn closed_loop_sequences_track_their_profile() {
        let settings = DatasetSettings::default();
        for seed in [3u64, 11, 29] {
            let a = closed(seed);
            assert_eq!(a, closed(seed));
            assert!(a
                .force_n
                .iter()
                .chain(&a.position_mm)
                .all(|v| v.is_finite()));
            assert!(a.stiffness_n_per_mm.iter().all(|&k| k > 0.0));
            let open = sequence(seed, &settings);
            assert_ne!(a.force_n, open.force_n);
            // The last half: the PI has long caught up with the profile.
            let profile = generate_sequence(seed, &settings.generator).force_n;
            let err = mean_tracking_error_n(&a, &profile);
            assert!(err < 0.3, "seed {seed}: mean tracking error {err} N");
        }
    }

    /// The noise-free fraction makes some sequences exactly clean (their measured force is
    /// the profile) and leaves the others exactly as they are without it.
    #[test]
    fn noise_free_sequences_are_clean_and_the_others_unchanged() {
        let noisy = DatasetSettings {
            noise_n: 0.01,
            noise_n_max: Some(0.04),
            ..DatasetSettings::default()
        };
        let mixed = DatasetSettings {
            noise_free_fraction: 0.5,
            ..noisy.clone()
        };
        let (mut clean, mut same) = (0, 0);
        for seed in 0..24u64 {
            let profile = generate_sequence(seed, &noisy.generator).force_n;
            let with = sequence(seed, &mixed);
            let without = sequence(seed, &noisy);
            let exact = with
                .force_n
                .iter()
                .zip(&profile)
                .all(|(&f, &p)| f == p as f32);
            if exact {
                clean += 1;
            } else {
                assert_eq!(with, without, "seed {seed}: a noisy sequence changed");
                same += 1;
            }
            assert!(
                without
                    .force_n
                    .iter()
                    .zip(&profile)
                    .any(|(&f, &p)| f != p as f32),
                "seed {seed}: noise level at least 0.01 N but the force is exact"
            );
        }
        // 24 draws of a fair coin: both kinds occur (fails with probability 2^-23).
        assert!(clean > 0 && same > 0, "clean {clean}, noisy {same}");
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]
        /// Every draw is a valid object: inside the documented ranges, and it builds.
        #[test]
        fn random_physical_objects_are_valid(seed in 0u64..u64::MAX) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let spec = random_physical_object(&mut rng);
            proptest::prop_assert!(spec.validate().is_ok(), "{spec}: {:?}", spec.validate());
            proptest::prop_assert!(spec.build().is_ok(), "{spec}");
        }
    }

    /// The physical fraction swaps some closed-loop objects for physical models, which the PI
    /// tracks as well, and leaves every other sequence exactly as it is without it; the draws
    /// cover all seven families.
    #[test]
    fn physical_sequences_track_their_profile_and_the_others_are_unchanged() {
        let closed_only = closed_only();
        let mixed = DatasetSettings {
            physical_fraction: 0.5,
            ..closed_only.clone()
        };
        let (physical, _) = split_by_change(&mixed, &closed_only);
        for (seed, with) in physical {
            assert!(with
                .stiffness_n_per_mm
                .iter()
                .all(|&k| k > 0.0 && k.is_finite()));
            let profile = generate_sequence(seed, &mixed.generator).force_n;
            let err = mean_tracking_error_n(&with, &profile);
            assert!(err < 0.3, "seed {seed}: mean tracking error {err} N");
        }
        let mut families = std::collections::BTreeSet::new();
        for seed in 0..200u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            families.insert(random_physical_object(&mut rng).model.kind());
        }
        assert_eq!(families.len(), 7, "{families:?}");
    }

    #[test]
    fn the_fraction_must_be_a_probability() {
        let settings = DatasetSettings {
            closed_loop_fraction: 1.5,
            train: 1,
            val: 1,
            ..DatasetSettings::default()
        };
        let dir = tempfile::tempdir().unwrap();
        let e = write_dataset(dir.path(), &settings, false, &|| {}).unwrap_err();
        assert!(e.to_string().contains("--closed-loop-fraction"), "{e}");
    }

    fn small() -> DatasetSettings {
        DatasetSettings {
            train: 1,
            val: 2,
            seed: 4,
            ..DatasetSettings::default()
        }
    }

    /// Every file of a dataset directory, by name.
    fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
        let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| {
                let e = e.unwrap();
                (
                    e.file_name().to_string_lossy().into_owned(),
                    std::fs::read(e.path()).unwrap(),
                )
            })
            .collect();
        out.sort();
        out
    }

    #[test]
    fn an_existing_dataset_is_replaced_only_with_force_and_never_half_written() {
        let parent = tempfile::tempdir().unwrap();
        let dir = parent.path().join("data");
        write_dataset(&dir, &small(), false, &|| {}).unwrap();
        let first = files(&dir);
        assert_eq!(first.len(), 13);
        // Without --force: refused, untouched.
        let other = DatasetSettings { seed: 5, ..small() };
        let e = write_dataset(&dir, &other, false, &|| {}).unwrap_err();
        assert!(e.to_string().contains("--force"), "{e}");
        assert_eq!(files(&dir), first);
        // An empty dataset is refused before anything is touched, with --force too.
        for (train, val, flag) in [(0, 0, "--train"), (0, 3, "--train"), (3, 0, "--val")] {
            let empty = DatasetSettings {
                train,
                val,
                ..small()
            };
            let e = write_dataset(&dir, &empty, true, &|| {}).unwrap_err();
            assert!(e.to_string().contains(flag), "{e}");
            assert_eq!(files(&dir), first);
        }
        // A run that fails half way (here: a panic after the first sequence) leaves the old
        // dataset as it was, and no partial one beside it.
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            write_dataset(&dir, &other, true, &|| panic!("interrupted"))
        }));
        assert!(result.is_err());
        assert_eq!(files(&dir), first);
        // With --force: replaced, and nothing but the dataset is left beside it.
        write_dataset(&dir, &other, true, &|| {}).unwrap();
        let second = files(&dir);
        assert_eq!(second.len(), 13);
        assert_ne!(second, first);
        let beside: Vec<String> = std::fs::read_dir(parent.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(beside, ["data"]);
        // A directory that holds anything else is never replaced, and a file is not a
        // dataset directory.
        std::fs::write(dir.join("notes.txt"), "mine").unwrap();
        let e = write_dataset(&dir, &small(), true, &|| {}).unwrap_err();
        assert!(e.to_string().contains("notes.txt"), "{e}");
        assert_eq!(std::fs::read(dir.join("notes.txt")).unwrap(), b"mine");
        let file = parent.path().join("file");
        std::fs::write(&file, "x").unwrap();
        assert!(write_dataset(&file, &small(), true, &|| {}).is_err());
        assert_eq!(std::fs::read(&file).unwrap(), b"x");
        // An existing empty directory is filled.
        let empty = parent.path().join("empty");
        std::fs::create_dir(&empty).unwrap();
        write_dataset(&empty, &small(), false, &|| {}).unwrap();
        assert_eq!(files(&empty), first);
    }

    #[test]
    fn settings_out_of_range_are_refused_naming_the_flag() {
        let cases = [
            (
                DatasetSettings {
                    noise_n: 1e308,
                    ..small()
                },
                "--noise-n",
            ),
            (
                DatasetSettings {
                    noise_n: f64::NAN,
                    ..small()
                },
                "--noise-n",
            ),
            (
                DatasetSettings {
                    noise_n: -0.1,
                    ..small()
                },
                "--noise-n",
            ),
            (
                DatasetSettings {
                    noise_n: 1.5,
                    ..small()
                },
                "--noise-n",
            ),
            (
                DatasetSettings {
                    noise_n_max: Some(1e308),
                    ..small()
                },
                "--noise-n-max",
            ),
            (
                DatasetSettings {
                    noise_n: 0.1,
                    noise_n_max: Some(0.05),
                    ..small()
                },
                "--noise-n-max",
            ),
            (
                DatasetSettings {
                    noise_free_fraction: 1.5,
                    ..small()
                },
                "--noise-free-fraction",
            ),
            (
                DatasetSettings {
                    closed_loop_fraction: f64::NAN,
                    ..small()
                },
                "--closed-loop-fraction",
            ),
            (
                DatasetSettings {
                    train: MAX_SEQUENCES + 1,
                    ..small()
                },
                "--train",
            ),
        ];
        let parent = tempfile::tempdir().unwrap();
        let dir = parent.path().join("data");
        for (settings, flag) in cases {
            let e = write_dataset(&dir, &settings, false, &|| {}).unwrap_err();
            assert!(e.to_string().contains(flag), "{flag}: {e}");
            assert!(!dir.exists());
        }
        assert_eq!(std::fs::read_dir(parent.path()).unwrap().count(), 0);
    }

    /// A small dataset on disk (its val split: 2 sequences), written once per test.
    fn dataset() -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("d");
        write_dataset(&data, &small(), false, &|| {}).unwrap();
        dir
    }

    fn edit_manifest(dir: &Path, edit: impl Fn(&mut serde_json::Value)) {
        let path = dir.join("manifest.json");
        let mut m: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        edit(&mut m);
        std::fs::write(&path, m.to_string()).unwrap();
    }

    fn read_error(dir: &Path) -> String {
        format!("{:#}", read_split(dir, Split::Val).unwrap_err())
    }

    #[test]
    fn a_manifest_that_disagrees_with_the_arrays_is_refused_naming_the_field() {
        let tmp = dataset();
        let dir = tmp.path().join("d");
        let (_, good) = read_split(&dir, Split::Val).unwrap();
        assert_eq!(good.len(), 2);
        let original = std::fs::read(dir.join("manifest.json")).unwrap();
        let cases: [(&str, serde_json::Value); 9] = [
            ("period_s", serde_json::json!(0.0)),
            ("period_s", serde_json::json!(-0.01)),
            ("period_s", serde_json::json!(1e308)),
            ("period_s", serde_json::json!("0.01")),
            ("period_s", serde_json::Value::Null),
            ("val", serde_json::json!(3)),
            ("val", serde_json::json!(-1)),
            ("steps", serde_json::json!(1999)),
            ("steps", serde_json::Value::Null),
        ];
        for (key, value) in cases {
            std::fs::write(dir.join("manifest.json"), &original).unwrap();
            edit_manifest(&dir, |m| m[key] = value.clone());
            let e = read_error(&dir);
            assert!(
                e.contains("manifest.json") && e.contains(key),
                "{key} = {value}: {e}"
            );
        }
    }

    #[test]
    fn an_array_of_the_wrong_shape_is_named() {
        for stem in [
            "force_n",
            "position_mm",
            "lsm_n_per_mm",
            "stiffness_n_per_mm",
        ] {
            let tmp = dataset();
            let dir = tmp.path().join("d");
            let path = dir.join(format!("val_{stem}.npy"));
            let a: Array2<f32> = ndarray_npy::read_npy(&path).unwrap();
            let cut = a.slice(ndarray::s![.., ..1999]).to_owned();
            ndarray_npy::write_npy(&path, &cut).unwrap();
            let e = read_error(&dir);
            assert!(e.contains(&format!("val_{stem}.npy")), "{stem}: {e}");
            for other in [
                "force_n",
                "position_mm",
                "lsm_n_per_mm",
                "stiffness_n_per_mm",
            ] {
                if other != stem {
                    assert!(!e.contains(&format!("val_{other}.npy")), "{stem}: {e}");
                }
            }
        }
    }

    /// The families file holds each sequence's families as made; a code of the wrong axis or
    /// none at all is refused naming the file and the sequence; a v2 dataset reads as the
    /// paper families.
    #[test]
    fn families_are_stored_read_back_and_checked() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("d");
        let settings = DatasetSettings {
            train: 2,
            val: 6,
            seed: 9,
            closed_loop_fraction: 0.5,
            physical_fraction: 0.5,
            generator: GeneratorSettings {
                families: adaptigrip_plants::FamilySet::ALL,
                ..GeneratorSettings::default()
            },
            ..DatasetSettings::default()
        };
        write_dataset(&dir, &settings, false, &|| {}).unwrap();
        let (manifest, read) = read_split(&dir, Split::Val).unwrap();
        assert_eq!(manifest["family_codes"][8], "law:hysteresis");
        let made = make_split(&settings, Split::Val, 6, &|| {}).unwrap();
        for (r, m) in read.iter().zip(&made) {
            assert_eq!(r.families, m.families);
            assert!(r.families.len() == 4 || r.families.len() == 2);
        }
        assert!(
            made.iter().any(|s| s.families.len() == 2),
            "a physical sequence"
        );
        assert!(made
            .iter()
            .any(|s| s.families.iter().any(|f| !f.is_paper())));

        let path = dir.join("val_families.npy");
        let mut codes: Array2<u8> = ndarray_npy::read_npy(&path).unwrap();
        codes[[3, 1]] = Family::DriftFast.code();
        ndarray_npy::write_npy(&path, &codes).unwrap();
        let e = read_error(&dir);
        assert!(
            e.contains("val_families.npy") && e.contains("sequence 3"),
            "{e}"
        );
        assert!(e.contains("law axis"), "{e}");
        ndarray_npy::write_npy(&path, &codes.slice(ndarray::s![..5, ..]).to_owned()).unwrap();
        assert!(read_error(&dir).contains("val_families.npy"));

        edit_manifest(&dir, |m| m["format"] = json!("adaptigrip-dataset-v2"));
        let (_, read) = read_split(&dir, Split::Val).unwrap();
        // Physical sequences were possible: the law and the drift are not known.
        assert!(read
            .iter()
            .all(|s| s.families == [Family::ProfilePaper, Family::StartPaper]));
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]

        /// Every non-finite value, and every stiffness <= 0, anywhere in any array, is
        /// refused naming the file, the sequence and the step.
        #[test]
        fn every_bad_value_is_refused_naming_file_sequence_and_step(
            field in 0usize..4,
            sequence in 0usize..2,
            step in 0usize..2000,
            bad in proptest::prelude::prop_oneof![
                proptest::prelude::Just(f32::NAN),
                proptest::prelude::Just(f32::INFINITY),
                proptest::prelude::Just(f32::NEG_INFINITY),
                proptest::prelude::Just(0.0f32),
                -1e30f32..0.0,
            ],
        ) {
            let stem = FIELDS[field].0;
            let positive = matches!(stem, "lsm_n_per_mm" | "stiffness_n_per_mm");
            if !positive && bad.is_finite() {
                return Ok(()); // a force or position may be 0 or negative
            }
            let tmp = dataset();
            let dir = tmp.path().join("d");
            let path = dir.join(format!("val_{stem}.npy"));
            let mut a: Array2<f32> = ndarray_npy::read_npy(&path).unwrap();
            a[(sequence, step)] = bad;
            ndarray_npy::write_npy(&path, &a).unwrap();
            let e = read_error(&dir);
            let needle = format!("val_{stem}.npy: sequence {sequence}, step {step}");
            proptest::prop_assert!(e.contains(&needle), "{e} does not name {needle}");
        }
    }

    /// The features file holds, for every step, what the estimators' front end computes
    /// online from the stored samples: the training side reads exactly the deployed inputs.
    #[test]
    fn the_features_file_is_the_front_end_on_the_stored_samples() {
        let parent = tempfile::tempdir().unwrap();
        let dir = parent.path().join("data");
        let settings = small();
        let manifest = write_dataset(&dir, &settings, false, &|| {}).unwrap();
        assert_eq!(manifest["feature_version"], DATASET_FEATURES.version());
        let features: Array3<f32> = ndarray_npy::read_npy(dir.join("val_features.npy")).unwrap();
        let (_, sequences) = read_split(&dir, Split::Val).unwrap();
        let width = DATASET_FEATURES.len();
        assert_eq!(
            features.dim(),
            (sequences.len(), settings.generator.steps(), width)
        );
        let period_s = settings.generator.period_s;
        for (i, s) in sequences.iter().enumerate() {
            let mut front = LstmFrontEnd::new(
                settings.lsm,
                FeatureNormalization::identity(DATASET_FEATURES),
            )
            .unwrap();
            for (t, sample) in s.samples(period_s).enumerate() {
                let online = front.step(&sample).unwrap();
                let stored: Vec<f32> = (0..width).map(|j| features[[i, t, j]]).collect();
                assert_eq!(online.features(), &stored[..], "sequence {i}, step {t}");
                assert_eq!(online.lsm_n_per_mm as f32, s.lsm_n_per_mm[t]);
            }
        }
    }
}
