//! A native blob ([`native_lstm`](crate::native_lstm)) from an exported ONNX model and its
//! metadata: the LSTM and output-head weights are read from the graph's initializers, the
//! rest (normalization, bounds, LSM settings, period, head constants) from the metadata.
//!
//! The ONNX file is a protobuf. It is decoded with `prost`'s derive macros over the few
//! messages and fields of `onnx.proto` read here (model → graph → nodes, attributes and
//! initializer tensors): prost is maintained and needs no `protoc` at build time, whereas the
//! ONNX crates on crates.io either generate their code with `protoc` in a build script or are
//! whole inference engines. Unknown fields are skipped, as protobuf requires.
//!
//! The graph `training/export.py` writes (torch.onnx, constant folding) holds one `LSTM` node
//! per layer, with `W` `[1, 4H, n]`, `R` `[1, 4H, H]` and `B` `[1, 8H]` as initializers in ONNX's
//! gate order i, o, f, c; and the head as a `MatMul` by a `[H, m]` initializer (the FC's
//! weight transposed; m = 1 for the residual head, 3 for the gated one) and an `Add` of an
//! m-element initializer (`model.fc.bias`). The import reorders the gates to PyTorch's
//! i, f, g, o and splits `B` into `bias_ih` and `bias_hh`, so the blob holds exactly the
//! PyTorch parameters `export.py` writes from the checkpoint.

use crate::lstm::{lsm_from_manifest, mismatch, read_bytes};
use crate::native_lstm::{encode_blob, floats, BlobError, Head, NativeHeader, NativeWeights};
use crate::{LstmError, LstmMetadata};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Why a blob cannot be made from a model.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OnnxImportError {
    /// The metadata could not be read or does not fit this build, or a file is unreadable.
    #[error(transparent)]
    Model(#[from] LstmError),
    /// The ONNX graph is not the one the export writes.
    #[error("{path}: {message}")]
    Graph {
        /// The ONNX file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// The weights and metadata do not make a valid blob.
    #[error("{path}: the weights and metadata make no valid native blob")]
    Blob {
        /// The ONNX file.
        path: PathBuf,
        /// The blob's check that failed.
        #[source]
        source: BlobError,
    },
}

/// The subset of `onnx.proto` read here.
mod proto {
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct ModelProto {
        #[prost(message, optional, tag = "7")]
        pub graph: Option<GraphProto>,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct GraphProto {
        #[prost(message, repeated, tag = "1")]
        pub node: Vec<NodeProto>,
        #[prost(message, repeated, tag = "5")]
        pub initializer: Vec<TensorProto>,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct NodeProto {
        #[prost(string, repeated, tag = "1")]
        pub input: Vec<String>,
        #[prost(string, repeated, tag = "2")]
        pub output: Vec<String>,
        #[prost(string, tag = "4")]
        pub op_type: String,
        #[prost(message, repeated, tag = "5")]
        pub attribute: Vec<AttributeProto>,
        #[prost(string, tag = "7")]
        pub domain: String,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct AttributeProto {
        #[prost(string, tag = "1")]
        pub name: String,
        #[prost(int64, tag = "3")]
        pub i: i64,
        #[prost(bytes = "vec", tag = "4")]
        pub s: Vec<u8>,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct TensorProto {
        #[prost(int64, repeated, tag = "1")]
        pub dims: Vec<i64>,
        #[prost(int32, tag = "2")]
        pub data_type: i32,
        #[prost(float, repeated, tag = "4")]
        pub float_data: Vec<f32>,
        #[prost(string, tag = "8")]
        pub name: String,
        #[prost(bytes = "vec", tag = "9")]
        pub raw_data: Vec<u8>,
        #[prost(int32, tag = "14")]
        pub data_location: i32,
    }
}

/// `TensorProto.DataType.FLOAT`.
const FLOAT: i32 = 1;

/// An initializer's dims and f32 values.
struct Tensor {
    dims: Vec<i64>,
    values: Vec<f32>,
}

fn tensor(t: &proto::TensorProto) -> Result<Tensor, String> {
    if t.data_type != FLOAT {
        return Err(format!(
            "initializer {} has data type {}, expected float",
            t.name, t.data_type
        ));
    }
    if t.data_location != 0 {
        return Err(format!("initializer {} is stored outside the file", t.name));
    }
    let values = if t.raw_data.is_empty() {
        t.float_data.clone()
    } else {
        if !t.raw_data.len().is_multiple_of(4) {
            return Err(format!("initializer {} has a partial float", t.name));
        }
        floats(&t.raw_data).collect()
    };
    let count = t
        .dims
        .iter()
        .try_fold(1i64, |n, &d| if d >= 0 { n.checked_mul(d) } else { None });
    if count != Some(values.len() as i64) {
        return Err(format!(
            "initializer {} has {} values for dims {:?}",
            t.name,
            values.len(),
            t.dims
        ));
    }
    Ok(Tensor {
        dims: t.dims.clone(),
        values,
    })
}

/// ONNX's gate blocks (i, o, f, c) to PyTorch's (i, f, g, o): PyTorch block b is ONNX block
/// `ONNX_BLOCK[b]`.
const ONNX_BLOCK: [usize; 4] = [0, 2, 3, 1];

/// Reorders the 4 gate blocks of `block` rows × `width` values each.
fn reorder_gates(values: &[f32], rows: usize, width: usize) -> Vec<f32> {
    let block = rows * width;
    ONNX_BLOCK
        .iter()
        .flat_map(|&b| values[b * block..(b + 1) * block].iter().copied())
        .collect()
}

/// The LSTM and head weights of a `layers` × `hidden` model's ONNX graph on `inputs`
/// features with `head`.
fn weights_from_graph(
    graph: &proto::GraphProto,
    inputs: usize,
    layers: usize,
    hidden: usize,
    head: Head,
) -> Result<NativeWeights, String> {
    let initializers: HashMap<&str, &proto::TensorProto> = graph
        .initializer
        .iter()
        .map(|t| (t.name.as_str(), t))
        .collect();
    let init = |name: &str, what: &str| -> Result<Tensor, String> {
        let t = initializers
            .get(name)
            .ok_or_else(|| format!("{what} ({name:?}) is not an initializer"))?;
        tensor(t)
    };
    let h = hidden as i64;
    let lstms: Vec<&proto::NodeProto> = graph
        .node
        .iter()
        .filter(|n| n.op_type == "LSTM" && n.domain.is_empty())
        .collect();
    if lstms.len() != layers {
        return Err(format!(
            "the graph has {} LSTM nodes, the metadata says {layers} layers",
            lstms.len()
        ));
    }
    let mut out = NativeWeights::default();
    for (l, node) in lstms.iter().enumerate() {
        for a in &node.attribute {
            let ok = match a.name.as_str() {
                "hidden_size" => a.i == h,
                "direction" => a.s == b"forward",
                "layout" | "input_forget" => a.i == 0,
                _ => false,
            };
            if !ok {
                return Err(format!(
                    "LSTM node {l}: attribute {} is not what the export writes (a forward, \
                     unclipped LSTM of hidden_size {hidden} with the default activations)",
                    a.name
                ));
            }
        }
        let n = if l == 0 { inputs as i64 } else { h };
        let input = |i: usize| node.input.get(i).map(String::as_str).unwrap_or("");
        if !input(4).is_empty() {
            return Err(format!("LSTM node {l} has sequence lengths"));
        }
        if node.input.len() > 8 || (node.input.len() == 8 && !input(7).is_empty()) {
            return Err(format!("LSTM node {l} has peephole weights"));
        }
        let w = init(input(1), "W")?;
        let r = init(input(2), "R")?;
        let b = init(input(3), "B")?;
        for (name, t, want) in [
            ("W", &w, vec![1, 4 * h, n]),
            ("R", &r, vec![1, 4 * h, h]),
            ("B", &b, vec![1, 8 * h]),
        ] {
            if t.dims != want {
                return Err(format!(
                    "LSTM node {l}: {name} has dims {:?}, expected {want:?}",
                    t.dims
                ));
            }
        }
        let (bw, br) = b.values.split_at(4 * hidden);
        out.layers.push([
            reorder_gates(&w.values, hidden, n as usize),
            reorder_gates(&r.values, hidden, hidden),
            reorder_gates(bw, hidden, 1),
            reorder_gates(br, hidden, 1),
        ]);
    }
    // The head: MatMul(h_top, fc.weightᵀ [H, m]) then Add(fc.bias [m]).
    let m = head.outputs();
    let matmuls: Vec<(&proto::NodeProto, Tensor)> = graph
        .node
        .iter()
        .filter(|n| n.op_type == "MatMul")
        .filter_map(|n| {
            let name = n.input.get(1)?;
            let t = tensor(initializers.get(name.as_str())?).ok()?;
            (t.dims == [h, m as i64]).then_some((n, t))
        })
        .collect();
    let [(matmul, fc_weight)] = <[_; 1]>::try_from(matmuls).map_err(|found| {
        format!(
            "expected one MatMul by a [{hidden}, {m}] initializer (the output head), found {}",
            found.len()
        )
    })?;
    let product = matmul
        .output
        .first()
        .ok_or("the head's MatMul has no output")?;
    let add = graph
        .node
        .iter()
        .find(|n| n.op_type == "Add" && n.input.iter().any(|i| i == product))
        .ok_or("the head's MatMul is not followed by an Add (fc.bias)")?;
    let bias_name = add
        .input
        .iter()
        .find(|i| *i != product)
        .ok_or("the head's Add has no bias")?;
    let bias = init(bias_name, "fc.bias")?;
    if bias.values.len() != m {
        return Err(format!(
            "fc.bias has {} values, expected {m}",
            bias.values.len()
        ));
    }
    let sum = add.output.first().ok_or("the head's Add has no output")?;
    if head == Head::Residual
        && !graph
            .node
            .iter()
            .any(|n| n.op_type == "Tanh" && n.input.first() == Some(sum))
    {
        return Err("the head's FC does not feed a Tanh: not the residual head".into());
    }
    // The initializer is fc.weightᵀ, [H, m] row-major: back to [m, H].
    out.fc_weight = (0..m)
        .flat_map(|o| (0..hidden).map(move |j| (o, j)))
        .map(|(o, j)| fc_weight.values[j * m + o])
        .collect();
    out.fc_bias = bias.values;
    Ok(out)
}

/// The native blob of an ONNX model (`model`) and its metadata (`metadata`, normally the
/// `.json` beside it). The blob's `source_sha256` is the model file's SHA-256.
pub fn blob_from_onnx(model: &Path, metadata: &Path) -> Result<Vec<u8>, OnnxImportError> {
    let graph_error = |message: String| OnnxImportError::Graph {
        path: model.to_path_buf(),
        message,
    };
    let meta = LstmMetadata::read(metadata)?;
    let arch = &meta.architecture;
    let Some(head) = Head::from_arch(&arch.arch) else {
        return Err(mismatch(
            metadata,
            format!(
                "architecture.arch is \"{}\": the native estimator computes the residual and gated heads only",
                arch.arch
            ),
        )
        .into());
    };
    let (Some(residual_bound), Some(clamp_beta)) = (arch.residual_bound, arch.clamp_beta) else {
        return Err(mismatch(
            metadata,
            "architecture.residual_bound and .clamp_beta are needed",
        )
        .into());
    };
    let period_s = meta
        .period_s()
        .ok_or_else(|| mismatch(metadata, "dataset.period_s missing or not a number"))?;
    let lsm = lsm_from_manifest(&meta.dataset, metadata)?;
    let bytes = read_bytes(model)?;
    meta.check_model_file(model, &bytes, metadata)?;
    let decoded = <proto::ModelProto as prost::Message>::decode(bytes.as_slice())
        .map_err(|e| graph_error(format!("not an ONNX model: {e}")))?;
    let graph = decoded
        .graph
        .ok_or_else(|| graph_error("the model has no graph".into()))?;
    let normalization = meta
        .normalization()
        .map_err(|e| mismatch(metadata, e.to_string()))?;
    let weights = weights_from_graph(
        &graph,
        normalization.features().len(),
        arch.layers,
        arch.hidden,
        head,
    )
    .map_err(graph_error)?;
    let header = NativeHeader {
        head,
        layers: arch.layers,
        hidden: arch.hidden,
        normalization,
        stiffness_bounds_n_per_mm: meta.stiffness_bounds_n_per_mm,
        lsm,
        period_s,
        residual_bound: residual_bound as f32,
        clamp_beta: clamp_beta as f32,
        source_sha256: Sha256::digest(&bytes).into(),
    };
    encode_blob(&header, &weights).map_err(|source| OnnxImportError::Blob {
        path: model.to_path_buf(),
        source,
    })
}
