//! The shipped LSTM model: parity with PyTorch, metadata checks at load, robustness, and the
//! LSTM combinations in the loop.

use adaptigrip::core::{Sample, StiffnessEstimator};
use adaptigrip::estimators::onnx_import::blob_from_onnx;
use adaptigrip::estimators::parity::{check_native_parity, check_parity, sha256_hex};
use adaptigrip::estimators::{
    BlobError, LstmError, LstmEstimator, LstmMetadata, NativeLstmEstimator, NativeModel,
};
use adaptigrip::sim::combination_spec::default_model_path;
use proptest::prelude::*;
use std::path::{Path, PathBuf};

fn model() -> PathBuf {
    default_model_path()
}

#[test]
fn rust_reproduces_pytorch_on_the_committed_fixture() {
    let fixture = model().with_file_name("fixture.json");
    let report = check_parity(&model(), &fixture).unwrap();
    assert!(report.sequences >= 3 && report.steps >= 900, "{report:?}");
    assert!(report.max_relative_error <= 1e-4, "{report:?}");
    assert!(
        report.max_lsm_relative_error <= 1e-6,
        "the Rust LSM is not the one the data was made with: {report:?}"
    );
}

fn blob() -> Vec<u8> {
    std::fs::read(model().with_extension("bin")).unwrap()
}

#[test]
fn the_native_lstm_reproduces_pytorch_on_the_committed_fixture() {
    let fixture = model().with_file_name("fixture.json");
    let report = check_native_parity(&model().with_extension("bin"), &fixture).unwrap();
    assert!(report.sequences >= 3 && report.steps >= 900, "{report:?}");
    assert!(report.max_relative_error <= 1e-4, "{report:?}");
    assert!(report.max_lsm_relative_error <= 1e-6, "{report:?}");
}

#[test]
fn the_committed_blob_is_the_export_of_the_shipped_model() {
    let fresh = blob_from_onnx(&model(), &model().with_extension("json")).unwrap();
    assert!(
        fresh == blob(),
        "models/lstm.bin is stale: run `adaptigrip export-native --model models/lstm.onnx`"
    );
    let m = NativeModel::parse(&fresh).unwrap();
    let meta = LstmMetadata::read(&model().with_extension("json")).unwrap();
    assert_eq!(m.parameters() as u64, meta.parameters);
    assert_eq!(m.header().period_s, meta.period_s().unwrap());
    assert!(fresh.len() < 256 << 10, "{} bytes", fresh.len());
}

#[test]
fn a_truncated_or_corrupt_shipped_blob_is_refused() {
    let good = blob();
    for cut in [0, 7, 9, 100, 223, 224, 1000, good.len() - 5, good.len() - 1] {
        assert!(NativeModel::parse(&good[..cut]).is_err(), "cut at {cut}");
    }
    let mut bad = good.clone();
    bad[5000] ^= 0x40;
    assert!(matches!(
        NativeModel::parse(&bad),
        Err(BlobError::Crc { .. })
    ));
    // The shipped model is 2 x 64: an estimator of another shape refuses it.
    assert!(matches!(
        NativeLstmEstimator::<1, 64>::from_blob(&good),
        Err(BlobError::Shape { .. })
    ));
}

/// A 1 x 8 model with random weights (tests/data/make_tiny_lstm.py): the export reads another
/// shape, and the native estimator, at its exact size or with a larger capacity, follows
/// ONNX Runtime on it.
#[test]
fn a_smaller_model_exports_and_runs_natively_like_onnx_runtime() {
    let onnx = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tiny_lstm.onnx");
    let bytes = blob_from_onnx(&onnx, &onnx.with_extension("json")).unwrap();
    assert_eq!(NativeModel::parse(&bytes).unwrap().parameters(), 457);
    let mut ort = LstmEstimator::load(&onnx).unwrap();
    let mut exact = NativeLstmEstimator::<1, 8>::from_blob(&bytes).unwrap();
    let mut roomy: NativeLstmEstimator = NativeLstmEstimator::from_blob(&bytes).unwrap();
    let (mut f, mut x) = (0.0f64, 0.0f64);
    for i in 0..2000 {
        let r = ((i * 7919) % 1000) as f64 / 1000.0;
        x += 0.02 * r;
        f = (f + 0.05 * (r - 0.3)).max(0.0);
        let s = Sample::new(i as f64 * 0.01, f + 0.3 * x, x);
        let a = ort.update(&s);
        for b in [exact.update(&s), roomy.update(&s)] {
            assert!(((a - b) / a).abs() <= 1e-4, "step {i}: ort {a}, native {b}");
        }
    }
    assert_eq!(
        exact.failures() + roomy.failures() + ort.runtime_failures(),
        0
    );
}

/// Writes the shipped metadata, made to describe the file `onnx` (its name and SHA-256),
/// beside it, and returns its path.
fn metadata_for(onnx: &Path) -> PathBuf {
    let mut meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model().with_extension("json")).unwrap())
            .unwrap();
    meta["model_file"] = onnx.file_name().unwrap().to_str().unwrap().into();
    meta["model_sha256"] = sha256_hex(onnx).unwrap().into();
    let path = onnx.with_extension("json");
    std::fs::write(&path, meta.to_string()).unwrap();
    path
}

#[test]
fn an_onnx_file_that_is_not_a_model_is_refused_by_the_export() {
    let dir = tempfile::tempdir().unwrap();
    let onnx = dir.path().join("m.onnx");
    std::fs::write(&onnx, b"not an onnx graph").unwrap();
    let meta = metadata_for(&onnx);
    let e = blob_from_onnx(&onnx, &meta).unwrap_err();
    assert!(
        e.to_string().contains("m.onnx") && e.to_string().contains("not an ONNX model"),
        "{e}"
    );
    let e = blob_from_onnx(Path::new("/nonexistent/m.onnx"), &meta).unwrap_err();
    assert!(e.to_string().contains("cannot read"), "{e}");
}

#[test]
fn shipped_model_and_metadata_agree_and_are_small() {
    let e = LstmEstimator::load(&model()).unwrap();
    let m = e.metadata();
    assert!(m.parameters <= 100_000, "{} parameters", m.parameters);
    assert!(
        std::fs::metadata(model()).unwrap().len() < 4 << 20,
        "model file over 4 MB"
    );
    assert_eq!(m.dataset["format"], "adaptigrip-dataset-v2");
}

/// Copies the model and a modified metadata into a temp dir and loads it.
fn load_with_metadata_edit(
    edit: impl Fn(&mut serde_json::Value),
) -> Result<LstmEstimator, LstmError> {
    let dir = tempfile::tempdir().unwrap();
    let onnx = dir.path().join("lstm.onnx");
    std::fs::copy(model(), &onnx).unwrap();
    let mut meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model().with_extension("json")).unwrap())
            .unwrap();
    edit(&mut meta);
    std::fs::write(onnx.with_extension("json"), meta.to_string()).unwrap();
    LstmEstimator::load(&onnx)
}

fn refused(result: Result<LstmEstimator, LstmError>, needle: &str) {
    match result {
        Ok(_) => panic!("loaded a model that should be refused ({needle})"),
        Err(e) => assert!(
            e.to_string().contains(needle),
            "error {e} does not mention {needle}"
        ),
    }
}

#[test]
fn mismatched_metadata_is_refused_at_load() {
    refused(
        load_with_metadata_edit(|m| m["format"] = "other".into()),
        "format",
    );
    refused(
        load_with_metadata_edit(|m| m["feature_version"] = "v0".into()),
        "feature_version",
    );
    refused(
        load_with_metadata_edit(|m| m["features"][1] = "dforce".into()),
        "features",
    );
    refused(
        load_with_metadata_edit(|m| m["feature_std"][2] = 0.0.into()),
        "feature_std",
    );
    refused(
        load_with_metadata_edit(|m| m["feature_mean"] = serde_json::json!([0.0])),
        "feature_mean",
    );
    refused(
        load_with_metadata_edit(|m| {
            // Consistent metadata of another shape: the graph refuses it.
            let h = m["architecture"]["hidden"].as_u64().unwrap();
            m["architecture"]["hidden"] = (h + 1).into();
            let state = serde_json::json!([2, 1, h + 1]);
            for (kind, name) in [
                ("inputs", "h0"),
                ("inputs", "c0"),
                ("outputs", "hn"),
                ("outputs", "cn"),
            ] {
                m[kind][name] = state.clone();
            }
        }),
        "shape",
    );
    refused(
        load_with_metadata_edit(|m| {
            let h = m["architecture"]["hidden"].as_u64().unwrap();
            m["architecture"]["hidden"] = (h + 1).into();
        }),
        "inputs.c0",
    );
    refused(
        load_with_metadata_edit(|m| m["dataset"]["lsm"]["window"] = 1.into()),
        "window",
    );
    refused(
        load_with_metadata_edit(|m| {
            m.as_object_mut().unwrap().remove("architecture");
        }),
        "architecture",
    );
}

fn remove(key: &'static str) -> impl Fn(&mut serde_json::Value) {
    move |m| {
        m.as_object_mut().unwrap().remove(key);
    }
}

/// The metadata names the model file and its hash, the graph's inputs and outputs and a
/// sane standardization: each is checked, and a wrong one is refused naming the field.
#[test]
fn metadata_that_does_not_describe_the_model_is_refused_naming_the_field() {
    let zeros = "0".repeat(64);
    refused(
        load_with_metadata_edit(|m| m["model_sha256"] = zeros.as_str().into()),
        "model_sha256",
    );
    refused(
        load_with_metadata_edit(remove("model_sha256")),
        "model_sha256",
    );
    refused(
        load_with_metadata_edit(|m| m["model_sha256"] = "abc".into()),
        "model_sha256",
    );
    refused(
        load_with_metadata_edit(|m| m["model_file"] = "other.onnx".into()),
        "model_file",
    );
    refused(load_with_metadata_edit(remove("model_file")), "model_file");
    refused(
        load_with_metadata_edit(|m| m["inputs"]["h0"] = serde_json::json!([3, 1, 64])),
        "inputs.h0",
    );
    refused(
        load_with_metadata_edit(|m| m["inputs"]["features"] = serde_json::json!([1, 1, 7])),
        "inputs.features",
    );
    refused(
        load_with_metadata_edit(|m| m["outputs"]["cn"] = serde_json::json!([2, 64])),
        "outputs.cn",
    );
    refused(
        load_with_metadata_edit(|m| {
            m["outputs"].as_object_mut().unwrap().remove("hn");
        }),
        "outputs.hn",
    );
    refused(
        load_with_metadata_edit(|m| m["inputs"]["x"] = serde_json::json!([1])),
        "inputs.x",
    );
    refused(load_with_metadata_edit(remove("inputs")), "inputs");
    refused(load_with_metadata_edit(remove("outputs")), "outputs");
    refused(
        load_with_metadata_edit(|m| m["feature_std"][1] = 1e-308.into()),
        "feature_std[1]",
    );
    refused(
        load_with_metadata_edit(|m| m["feature_mean"][3] = 1e308.into()),
        "feature_mean[3]",
    );
    // The unedited copy loads: the checks refuse only what is wrong.
    assert!(load_with_metadata_edit(|_| {}).is_ok());
}

/// The export to a native blob checks the same metadata against the same file.
#[test]
fn the_export_refuses_metadata_of_another_model() {
    let dir = tempfile::tempdir().unwrap();
    let onnx = dir.path().join("lstm.onnx");
    std::fs::copy(model(), &onnx).unwrap();
    let mut meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model().with_extension("json")).unwrap())
            .unwrap();
    meta["model_sha256"] = "f".repeat(64).into();
    std::fs::write(onnx.with_extension("json"), meta.to_string()).unwrap();
    let e = blob_from_onnx(&onnx, &onnx.with_extension("json")).unwrap_err();
    assert!(e.to_string().contains("model_sha256"), "{e}");
}

/// One corruption of one metadata field and the name the refusal must carry.
fn corruption() -> impl Strategy<Value = (String, serde_json::Value, String)> {
    let io = prop_oneof![
        Just(("inputs", "features", 4i64)),
        Just(("inputs", "lsm_n_per_mm", 1)),
        Just(("inputs", "h0", 64)),
        Just(("inputs", "c0", 64)),
        Just(("outputs", "stiffness_n_per_mm", 1)),
        Just(("outputs", "hn", 64)),
        Just(("outputs", "cn", 64)),
    ];
    let shape = proptest::collection::vec(-3i64..130, 0..5);
    prop_oneof![
        "[0-9a-f]{64}".prop_map(|h| (
            "model_sha256".to_string(),
            serde_json::json!(h),
            "model_sha256".to_string()
        )),
        "[a-z_.]{0,12}".prop_map(|f| (
            "model_file".to_string(),
            serde_json::json!(f),
            "model_file".to_string()
        )),
        (io, shape).prop_filter_map("the right shape", |((kind, name, last), shape)| {
            let right = match name {
                "h0" | "c0" | "hn" | "cn" => vec![2, 1, 64],
                _ => vec![1, 1, last],
            };
            (shape != right).then(|| {
                (
                    format!("{kind}.{name}"),
                    serde_json::json!(shape),
                    format!("{kind}.{name}"),
                )
            })
        }),
        (
            0usize..4,
            prop_oneof![1e3f64..1e308, -1e308f64..-1e3]
                .prop_filter("out of range", |v| v.abs() > 1e3)
        )
            .prop_map(|(i, v)| (
                format!("feature_mean[{i}]"),
                serde_json::json!(v),
                format!("feature_mean[{i}]")
            )),
        (
            0usize..4,
            prop_oneof![-1e308f64..1e-6, Just(1e-308), Just(0.0), 1e3f64..1e308,]
                .prop_filter("out of range", |v| !(1e-6..=1e3).contains(v))
        )
            .prop_map(|(i, v)| (
                format!("feature_std[{i}]"),
                serde_json::json!(v),
                format!("feature_std[{i}]")
            )),
    ]
}

/// Sets `field` (`a`, `a.b` or `a[i]`) of the metadata to `value`.
fn set_field(m: &mut serde_json::Value, field: &str, value: serde_json::Value) {
    if let Some((key, index)) = field.strip_suffix(']').and_then(|f| f.split_once('[')) {
        m[key][index.parse::<usize>().unwrap()] = value;
    } else if let Some((a, b)) = field.split_once('.') {
        m[a][b] = value;
    } else {
        m[field] = value;
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// For every corruption of model_file, model_sha256, a graph input's or output's shape
    /// or the standardization, the model is refused naming the field.
    #[test]
    fn every_corrupted_metadata_field_is_refused_naming_it(
        (field, value, needle) in corruption(),
    ) {
        if field == "model_file" && value == "lstm.onnx" {
            return Ok(());
        }
        match load_with_metadata_edit(|m| set_field(m, &field, value.clone())) {
            Ok(_) => prop_assert!(false, "{field} = {value} was accepted"),
            Err(e) => prop_assert!(
                e.to_string().contains(&needle),
                "{field} = {value}: {e} does not name {needle}"
            ),
        }
    }
}

#[test]
fn a_file_that_is_not_a_model_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let onnx = dir.path().join("m.onnx");
    std::fs::write(&onnx, b"not an onnx graph").unwrap();
    metadata_for(&onnx);
    refused(LstmEstimator::load(&onnx), "not a loadable ONNX model");
    refused(
        LstmEstimator::load(Path::new("/nonexistent/m.onnx")),
        "cannot read",
    );
}

fn reading() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -1.0..12.0f64,
        1 => prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY), Just(1e12), Just(-1e12)],
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    /// The native estimator follows the ONNX Runtime one step by step, on any readings.
    #[test]
    fn native_and_onnx_runtime_agree(
        readings in proptest::collection::vec((reading(), reading()), 1..200),
    ) {
        let mut ort = LstmEstimator::load(&model()).unwrap();
        let bytes = blob();
        let mut native: NativeLstmEstimator = NativeLstmEstimator::from_blob(&bytes).unwrap();
        for (i, (f, x)) in readings.iter().enumerate() {
            let s = Sample::new(i as f64 * 0.01, *f, *x);
            let (a, b) = (ort.update(&s), native.update(&s));
            prop_assert!(((a - b) / a).abs() <= 1e-4, "step {i}: ort {a}, native {b}");
        }
        prop_assert_eq!(native.failures(), ort.runtime_failures());
    }

    #[test]
    fn lstm_estimate_is_always_finite_and_within_bounds(
        readings in proptest::collection::vec((reading(), reading()), 1..200),
    ) {
        let mut e = LstmEstimator::load(&model()).unwrap();
        let [lo, hi] = e.metadata().stiffness_bounds_n_per_mm;
        for (i, (f, x)) in readings.iter().enumerate() {
            let k = e.update(&Sample::new(i as f64 * 0.01, *f, *x));
            prop_assert!(k.is_finite() && k >= lo && k <= hi, "k = {k}");
        }
    }
}

#[test]
fn native_reset_restores_the_initial_state_and_the_period_is_the_training_one() {
    let bytes = blob();
    let mut e: NativeLstmEstimator = NativeLstmEstimator::from_blob(&bytes).unwrap();
    let ort = LstmEstimator::load(&model()).unwrap();
    assert_eq!(e.period_s(), ort.period_s());
    let first = ramp_estimates(&mut e);
    e.reset();
    assert_eq!(first, ramp_estimates(&mut e));
}

#[test]
fn reset_restores_the_initial_state() {
    let mut e = LstmEstimator::load(&model()).unwrap();
    let first = ramp_estimates(&mut e);
    e.reset();
    assert_eq!(first, ramp_estimates(&mut e));
}

/// The estimates over a 1 s force ramp (0.1 N to 2.1 N over 1 mm).
fn ramp_estimates(e: &mut dyn StiffnessEstimator) -> Vec<f64> {
    (0..100)
        .map(|i| {
            e.update(&Sample::new(
                i as f64 * 0.01,
                0.1 + 0.02 * i as f64,
                0.01 * i as f64,
            ))
        })
        .collect()
}
