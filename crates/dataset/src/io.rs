//! A dataset on disk: `.npy` arrays and a manifest, written atomically and read back with
//! every value checked.

use crate::*;
use adaptigrip_estimators::{FeatureSet, LsmSettings};
use adaptigrip_plants::{Axis, Family, SequenceFamilies};
use anyhow::{ensure, Context};
use ndarray::{Array2, Array3};
use rayon::prelude::*;
use serde_json::json;
use std::path::Path;

/// The dataset format written into `manifest.json`.
pub const DATASET_FORMAT: &str = "adaptigrip-dataset-v3";
/// The formats [`read_split`] reads: v1 lacks the features file (which it does not read),
/// v1 and v2 the families file (their sequences are all of the paper families).
pub const READABLE_DATASET_FORMATS: [&str; 3] = [
    "adaptigrip-dataset-v1",
    "adaptigrip-dataset-v2",
    DATASET_FORMAT,
];
/// The code a families file stores for an axis that does not apply to a sequence (the law
/// and drift of a sequence on a physical object).
pub const NO_FAMILY: u8 = u8::MAX;
/// The feature set a dataset's features file holds.
pub const DATASET_FEATURES: FeatureSet = FeatureSet::V2;

fn stack(sequences: &[Sequence], field: Field) -> anyhow::Result<Array2<f32>> {
    let steps = sequences.first().map(|s| field(s).len()).unwrap_or(0);
    let mut flat = Vec::with_capacity(sequences.len() * steps);
    for s in sequences {
        ensure!(field(s).len() == steps, "sequences of unequal length");
        flat.extend_from_slice(field(s));
    }
    Ok(Array2::from_shape_vec((sequences.len(), steps), flat)?)
}

/// Picks one array of a sequence.
pub(crate) type Field = fn(&Sequence) -> &Vec<f32>;

/// The four arrays of a split, by file stem.
pub(crate) const FIELDS: [(&str, Field); 4] = [
    ("force_n", |s| &s.force_n),
    ("position_mm", |s| &s.position_mm),
    ("lsm_n_per_mm", |s| &s.lsm_n_per_mm),
    ("stiffness_n_per_mm", |s| &s.stiffness_n_per_mm),
];

fn lsm_json(lsm: &LsmSettings) -> serde_json::Value {
    json!({
        "window": lsm.window,
        "hold_threshold_n": lsm.hold_threshold_n,
        "min_force_span_n": lsm.min_force_span_n,
        "min_stiffness_n_per_mm": lsm.min_stiffness_n_per_mm,
        "max_stiffness_n_per_mm": lsm.max_stiffness_n_per_mm,
        "initial_stiffness_n_per_mm": lsm.initial_stiffness_n_per_mm,
    })
}

/// The files a dataset directory holds.
fn dataset_files() -> Vec<String> {
    let mut files = vec!["manifest.json".to_string()];
    for split in [Split::Train, Split::Val] {
        for (stem, _) in FIELDS {
            files.push(format!("{}_{stem}.npy", split.prefix()));
        }
        files.push(format!("{}_features.npy", split.prefix()));
        files.push(format!("{}_families.npy", split.prefix()));
    }
    files
}

/// Whether a sequence on a physical object has a family of `family`'s axis: a profile and a
/// start, but no law and no drift.
pub(crate) fn describes_physical(family: Family) -> bool {
    matches!(family.axis(), Axis::Profile | Axis::Start)
}

/// The families of `sequences` as a families file stores them: one row per sequence, one
/// code per axis ([`Family::code`], [`NO_FAMILY`] where the axis does not apply).
fn family_codes(sequences: &[Sequence]) -> anyhow::Result<Array2<u8>> {
    let mut flat = Vec::with_capacity(sequences.len() * Axis::ALL.len());
    for s in sequences {
        for axis in Axis::ALL {
            let code = s.families.iter().find(|f| f.axis() == axis);
            flat.push(code.map_or(NO_FAMILY, |f| f.code()));
        }
    }
    Ok(Array2::from_shape_vec(
        (sequences.len(), Axis::ALL.len()),
        flat,
    )?)
}

/// Refuses a `dir` that must not be replaced: anything but a directory, a non-empty
/// directory unless `replace`, and (even with `replace`) a directory holding anything but a
/// dataset's files.
fn check_target(dir: &Path, replace: bool) -> anyhow::Result<bool> {
    let metadata = match std::fs::symlink_metadata(dir) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
        Err(e) => anyhow::bail!("cannot inspect {}: {e}", dir.display()),
    };
    ensure!(
        metadata.is_dir(),
        "{} exists and is not a directory; refusing to replace it",
        dir.display()
    );
    let known = dataset_files();
    let mut entries = Vec::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))? {
        let entry = entry.with_context(|| format!("cannot read {}", dir.display()))?;
        entries.push(entry.file_name().to_string_lossy().into_owned());
    }
    if entries.is_empty() {
        return Ok(true);
    }
    ensure!(
        replace,
        "{} already exists and is not empty; refusing to overwrite it (pass --force to replace a dataset)",
        dir.display()
    );
    entries.sort();
    if let Some(other) = entries.iter().find(|e| !known.contains(e)) {
        anyhow::bail!(
            "{} holds {other}, which is not a dataset file; refusing to replace it even with --force",
            dir.display()
        );
    }
    Ok(true)
}

/// Removes the temporary directories beside `dir` that an interrupted run left behind
/// (a SIGINT or a kill skips the clean-up on drop): those named like its staging directories
/// whose process is gone. Returns what it removed, for the caller to say so.
pub fn remove_stale_partials(dir: &Path) -> Vec<std::path::PathBuf> {
    let (parent, name) = parent_and_name(dir);
    let Some(name) = name else {
        return Vec::new();
    };
    let Ok(entries) = std::fs::read_dir(&parent) else {
        return Vec::new();
    };
    let mut removed = Vec::new();
    for entry in entries.flatten() {
        let file_name = entry.file_name().to_string_lossy().into_owned();
        let Some(rest) = ["partial", "old"]
            .iter()
            .find_map(|tag| file_name.strip_prefix(&format!(".{name}.{tag}-")))
        else {
            continue;
        };
        let Some(pid) = rest.split('-').next().and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        // Another run still writing is left alone; without /proc, nothing is removed.
        let gone = Path::new("/proc/self").exists() && !Path::new(&format!("/proc/{pid}")).exists();
        if pid != std::process::id() && gone && std::fs::remove_dir_all(entry.path()).is_ok() {
            removed.push(entry.path());
        }
    }
    removed
}

/// The directory `dir` sits in (`.` for a bare name) and its own name, where it has one.
fn parent_and_name(dir: &Path) -> (std::path::PathBuf, Option<String>) {
    let parent = match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned());
    (parent, name)
}

/// A fresh directory beside `dir` (same parent, hidden name), for writing or moving aside.
fn sibling_dir(dir: &Path, tag: &str) -> anyhow::Result<std::path::PathBuf> {
    let (parent, name) = parent_and_name(dir);
    std::fs::create_dir_all(&parent)
        .with_context(|| format!("cannot create {}", parent.display()))?;
    let name = name.with_context(|| format!("{} has no directory name", dir.display()))?;
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    for attempt in 0..100u32 {
        let path = parent.join(format!(
            ".{name}.{tag}-{}-{nanos}-{attempt}",
            std::process::id()
        ));
        match std::fs::create_dir(&path) {
            Ok(()) => return Ok(path),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => anyhow::bail!("cannot create {}: {e}", path.display()),
        }
    }
    anyhow::bail!(
        "cannot create a temporary directory beside {}",
        dir.display()
    )
}

/// Writes a whole dataset into `dir` and returns its manifest.
///
/// The settings are checked first ([`DatasetSettings::validate`]). An existing non-empty
/// `dir` is refused unless `replace` (and even then it must hold only a dataset's files).
/// The dataset is written into a temporary directory beside `dir` and renamed into place
/// once complete, so a failed or interrupted run leaves `dir` as it was.
pub fn write_dataset(
    dir: &Path,
    settings: &DatasetSettings,
    replace: bool,
    on_done: &(dyn Fn() + Sync),
) -> anyhow::Result<serde_json::Value> {
    settings.validate()?;
    let exists = check_target(dir, replace)?;
    // Removed on every way out (an error, a panic) until it has become `dir`.
    let staging = Scratch(sibling_dir(dir, "partial")?);
    let manifest = write_files(&staging.0, settings, on_done)?;
    if exists {
        // Move the old dataset aside (renaming a directory onto a non-empty one fails), put
        // the new one in its place, then delete the old; on failure the old one is put back.
        let old = Scratch(sibling_dir(dir, "old")?);
        let aside = old.0.join("dataset");
        std::fs::rename(dir, &aside)
            .with_context(|| format!("cannot move the old {} aside", dir.display()))?;
        if let Err(e) = std::fs::rename(&staging.0, dir) {
            if std::fs::rename(&aside, dir).is_err() {
                // Keep the old dataset where it is rather than lose it.
                let kept = aside.display().to_string();
                std::mem::forget(old);
                anyhow::bail!(
                    "cannot move the new dataset to {}: {e}; the old one is in {kept}",
                    dir.display()
                );
            }
            anyhow::bail!("cannot move the new dataset to {}: {e}", dir.display());
        }
    } else {
        std::fs::rename(&staging.0, dir)
            .with_context(|| format!("cannot move the new dataset to {}", dir.display()))?;
    }
    Ok(manifest)
}

/// A temporary directory, removed with everything in it when dropped (after a rename it
/// no longer exists, and nothing is removed).
struct Scratch(std::path::PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Writes the dataset's files into the (empty) directory `dir`.
fn write_files(
    dir: &Path,
    settings: &DatasetSettings,
    on_done: &(dyn Fn() + Sync),
) -> anyhow::Result<serde_json::Value> {
    for (split, count) in [(Split::Train, settings.train), (Split::Val, settings.val)] {
        let sequences = make_split(settings, split, count, on_done)?;
        for (stem, field) in FIELDS {
            let path = dir.join(format!("{}_{stem}.npy", split.prefix()));
            let array = stack(&sequences, field)?;
            ndarray_npy::write_npy(&path, &array)
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
        let features: Vec<Vec<f32>> = sequences
            .par_iter()
            .map(|s| sequence_features(s, settings.lsm, settings.generator.period_s))
            .collect::<anyhow::Result<_>>()?;
        let steps = settings.generator.steps();
        let width = DATASET_FEATURES.len();
        let array = Array3::from_shape_vec((count, steps, width), features.concat())
            .context("features of unequal length")?;
        let path = dir.join(format!("{}_features.npy", split.prefix()));
        ndarray_npy::write_npy(&path, &array)
            .with_context(|| format!("cannot write {}", path.display()))?;
        let path = dir.join(format!("{}_families.npy", split.prefix()));
        ndarray_npy::write_npy(&path, &family_codes(&sequences)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    let mut manifest = json!({
        "format": DATASET_FORMAT,
        "feature_version": DATASET_FEATURES.version(),
        "features": DATASET_FEATURES.names(),
        "seed": settings.seed,
        "train": settings.train,
        "val": settings.val,
        "steps": settings.generator.steps(),
        "period_s": settings.generator.period_s,
        "noise_n": settings.noise_n,
        "noise_n_max": settings.noise_n_max,
        "noise_free_fraction": settings.noise_free_fraction,
        "generator": settings.generator,
        "lsm": lsm_json(&settings.lsm),
        "sequence_seed": "splitmix64(seed ^ split_salt ^ index * 0x9E3779B97F4A7C15)",
        "dtype": "float32",
        "family_codes": Family::ALL.map(Family::name),
    });
    manifest
        .as_object_mut()
        .expect("an object")
        .extend(closed_loop_json(settings));
    let path = dir.join("manifest.json");
    std::fs::write(&path, serde_json::to_string_pretty(&manifest)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(manifest)
}

/// How `settings` makes its closed-loop sequences, as the manifest (and `eval-estimators`'s
/// source of fresh sequences) records it.
pub fn closed_loop_json(settings: &DatasetSettings) -> serde_json::Map<String, serde_json::Value> {
    serde_json::Map::from_iter(
        [
            ("closed_loop_fraction", json!(settings.closed_loop_fraction)),
            ("physical_fraction", json!(settings.physical_fraction)),
            (
                "loop_estimator",
                json!(settings.loop_estimator.as_deref().map(LoopEstimator::name)),
            ),
            (
                "loop_estimator_fraction",
                json!(settings
                    .loop_estimator
                    .as_deref()
                    .map(LoopEstimator::fraction)),
            ),
            (
                "contact_step_fraction",
                json!(settings.contact_step_fraction),
            ),
        ]
        .map(|(key, value)| (key.to_owned(), value)),
    )
}

/// The manifest's `key`, a whole number.
fn manifest_count(manifest: &serde_json::Value, key: &str, path: &Path) -> anyhow::Result<usize> {
    manifest[key]
        .as_u64()
        .and_then(|v| usize::try_from(v).ok())
        .with_context(|| {
            format!(
                "{}: {key} is {}, expected a whole number",
                path.display(),
                manifest[key]
            )
        })
}

/// What a value of the array `stem` must be: force and position finite, the LSM estimate
/// and the true stiffness finite and > 0.
fn value_rule(stem: &str) -> (fn(f32) -> bool, &'static str) {
    match stem {
        "lsm_n_per_mm" | "stiffness_n_per_mm" => (|v| v.is_finite() && v > 0.0, "finite and > 0"),
        _ => (|v| v.is_finite(), "finite"),
    }
}

/// Reads one split of a dataset written by [`write_dataset`] and checks it: the manifest's
/// format, `period_s` (finite, > 0), `steps` and split count against every array's shape
/// (a file whose shape disagrees is named, or the manifest when all arrays agree with each
/// other), and every value (force and position finite, stiffnesses finite and > 0; the
/// error names the file, the sequence and the step).
pub fn read_split(dir: &Path, split: Split) -> anyhow::Result<(serde_json::Value, Vec<Sequence>)> {
    let manifest_path = dir.join("manifest.json");
    let manifest: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&manifest_path)
            .with_context(|| format!("cannot read {}", manifest_path.display()))?,
    )
    .with_context(|| format!("{} is not JSON", manifest_path.display()))?;
    ensure!(
        READABLE_DATASET_FORMATS
            .iter()
            .any(|f| manifest["format"] == *f),
        "{}: format is {}, expected one of {READABLE_DATASET_FORMATS:?}",
        manifest_path.display(),
        manifest["format"]
    );
    let period_s = manifest["period_s"].as_f64();
    ensure!(
        period_s.is_some_and(|p| p.is_finite() && p > 0.0 && p <= 1.0),
        "{}: period_s is {}, expected a period in (0, 1] s",
        manifest_path.display(),
        manifest["period_s"]
    );
    let steps = manifest_count(&manifest, "steps", &manifest_path)?;
    let count = manifest_count(&manifest, split.prefix(), &manifest_path)?;
    let mut arrays = Vec::new();
    for (stem, _) in FIELDS {
        let path = dir.join(format!("{}_{stem}.npy", split.prefix()));
        let a: Array2<f32> = ndarray_npy::read_npy(&path)
            .with_context(|| format!("cannot read {} as a float32 2-D array", path.display()))?;
        arrays.push(a);
    }
    let expected = (count, steps);
    if let Some(first) = arrays.iter().map(|a| a.dim()).find(|d| *d != expected) {
        // All four arrays agree with each other: the manifest is what is wrong.
        if arrays.iter().all(|a| a.dim() == first) {
            let key = if first.0 != count {
                split.prefix()
            } else {
                "steps"
            };
            anyhow::bail!(
                "{}: {key} = {}, but the {} arrays are {} sequences of {} steps",
                manifest_path.display(),
                manifest[key],
                split.prefix(),
                first.0,
                first.1
            );
        }
        for (a, (stem, _)) in arrays.iter().zip(FIELDS) {
            ensure!(
                a.dim() == expected,
                "{}: shape {:?}, but manifest.json ({} = {count}, steps = {steps}) implies {expected:?}",
                dir.join(format!("{}_{stem}.npy", split.prefix())).display(),
                a.dim(),
                split.prefix(),
            );
        }
    }
    ensure!(
        count > 0 && steps > 0,
        "{}: the {} split is empty",
        manifest_path.display(),
        split.prefix()
    );
    for (a, (stem, _)) in arrays.iter().zip(FIELDS) {
        let (ok, rule) = value_rule(stem);
        if let Some(((i, t), v)) = a.indexed_iter().find(|(_, v)| !ok(**v)) {
            anyhow::bail!(
                "{}: sequence {i}, step {t}: {v} is not {rule}",
                dir.join(format!("{}_{stem}.npy", split.prefix())).display()
            );
        }
    }
    let families = read_families(dir, split, &manifest, count)?;
    let row = |a: &Array2<f32>, i: usize| a.row(i).to_vec();
    let sequences = (0..count)
        .zip(families)
        .map(|(i, families)| Sequence {
            force_n: row(&arrays[0], i),
            position_mm: row(&arrays[1], i),
            lsm_n_per_mm: row(&arrays[2], i),
            stiffness_n_per_mm: row(&arrays[3], i),
            families,
        })
        .collect();
    Ok((manifest, sequences))
}

/// The families of each of the `count` sequences of `split`: from the families file (v3),
/// checked code by code; for a v1 or v2 dataset, which only the paper families made, those
/// (the profile's and the start's alone when some sequences are on physical objects).
fn read_families(
    dir: &Path,
    split: Split,
    manifest: &serde_json::Value,
    count: usize,
) -> anyhow::Result<Vec<Vec<Family>>> {
    if manifest["format"] != DATASET_FORMAT {
        let physical = manifest["physical_fraction"].as_f64().unwrap_or(0.0) > 0.0;
        let families: Vec<Family> = SequenceFamilies::PAPER
            .as_array()
            .into_iter()
            .filter(|f| !physical || describes_physical(*f))
            .collect();
        return Ok(vec![families; count]);
    }
    let path = dir.join(format!("{}_families.npy", split.prefix()));
    let codes: Array2<u8> = ndarray_npy::read_npy(&path)
        .with_context(|| format!("cannot read {} as a uint8 2-D array", path.display()))?;
    ensure!(
        codes.dim() == (count, Axis::ALL.len()),
        "{}: shape {:?}, expected ({count}, {}): one code per sequence and axis",
        path.display(),
        codes.dim(),
        Axis::ALL.len()
    );
    let mut out = Vec::with_capacity(count);
    for (i, row) in codes.rows().into_iter().enumerate() {
        let mut families = Vec::new();
        for (axis, &code) in Axis::ALL.into_iter().zip(row) {
            if code == NO_FAMILY {
                continue;
            }
            match Family::from_code(code) {
                Some(f) if f.axis() == axis => families.push(f),
                _ => anyhow::bail!(
                    "{}: sequence {i}: code {code} is not a family of the {} axis",
                    path.display(),
                    axis.name()
                ),
            }
        }
        out.push(families);
    }
    Ok(out)
}
