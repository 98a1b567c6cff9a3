"""Writes tiny_lstm.onnx and tiny_lstm.json: a 1 x 8 residual LSTM with random weights, built
with onnx.helper in the shape torch.onnx gives the trained models (Slice of h0/c0 per layer, LSTM
nodes with W/R/B initializers in ONNX's gate order, MatMul + Add head, Tanh, the soft clamp), and
the shipped model's metadata with the shapes changed. The tests export it with
`blob_from_onnx` and check the native estimator against ONNX Runtime on another shape than the
shipped one. Run from tests/data: python make_tiny_lstm.py (needs numpy and onnx).
"""
import json, math, numpy as np, onnx
from onnx import helper as h, TensorProto as T, numpy_helper as nh
L, H = 1, 8
g = np.random.default_rng(5)
inits, nodes = [], []
def const(name, v):
    nodes.append(h.make_node("Constant", [], [name], value=nh.from_array(np.array(v, np.float32), name)))
x = "features"
nodes.append(h.make_node("Transpose", [x], ["xt"], perm=[1, 0, 2]))
inp = "xt"
hs, cs = [], []
for l in range(L):
    n = 4 if l == 0 else H
    W = g.normal(0, 0.4, (1, 4*H, n)).astype(np.float32)
    R = g.normal(0, 0.4, (1, 4*H, H)).astype(np.float32)
    B = g.normal(0, 0.2, (1, 8*H)).astype(np.float32)
    for nm, a in [(f"W{l}", W), (f"R{l}", R), (f"B{l}", B)]:
        inits.append(nh.from_array(a, nm))
    for s, st in [("h", "h0"), ("c", "c0")]:
        inits.append(nh.from_array(np.array([l], np.int64), f"st{l}")) if s == "h" else None
        inits.append(nh.from_array(np.array([l+1], np.int64), f"en{l}")) if s == "h" else None
        inits.append(nh.from_array(np.array([0], np.int64), f"ax{l}")) if s == "h" else None
        nodes.append(h.make_node("Slice", [st, f"st{l}", f"en{l}", f"ax{l}"], [f"{s}in{l}"]))
    nodes.append(h.make_node("LSTM", [inp, f"W{l}", f"R{l}", f"B{l}", "", f"hin{l}", f"cin{l}"], [f"Y{l}", f"hn{l}", f"cn{l}"], hidden_size=H))
    inits.append(nh.from_array(np.array([1], np.int64), f"sq{l}"))
    nodes.append(h.make_node("Squeeze", [f"Y{l}", f"sq{l}"], [f"Ys{l}"]))
    inp = f"Ys{l}"; hs.append(f"hn{l}"); cs.append(f"cn{l}")
nodes.append(h.make_node("Transpose", [inp], ["top"], perm=[1, 0, 2]))
nodes.append(h.make_node("Concat", hs, ["hn"], axis=0))
nodes.append(h.make_node("Concat", cs, ["cn"], axis=0))
inits.append(nh.from_array(g.normal(0, 0.5, (H, 1)).astype(np.float32), "fcw"))
inits.append(nh.from_array(np.array([0.05], np.float32), "model.fc.bias"))
nodes.append(h.make_node("MatMul", ["top", "fcw"], ["mm"]))
nodes.append(h.make_node("Add", ["model.fc.bias", "mm"], ["fc"]))
nodes.append(h.make_node("Tanh", ["fc"], ["th"]))
lo, hi, beta = math.log(0.05), math.log(8.0), 8.0
const("R", 4.0); nodes.append(h.make_node("Mul", ["th", "R"], ["r"]))
nodes.append(h.make_node("Log", ["lsm_n_per_mm"], ["lg"]))
nodes.append(h.make_node("Add", ["lg", "r"], ["u"]))
const("lo", lo); const("hi", hi); const("beta", beta)
nodes.append(h.make_node("Sub", ["u", "lo"], ["a1"])); nodes.append(h.make_node("Mul", ["a1", "beta"], ["a2"]))
nodes.append(h.make_node("Softplus", ["a2"], ["a3"])); nodes.append(h.make_node("Div", ["a3", "beta"], ["a4"]))
nodes.append(h.make_node("Add", ["a4", "lo"], ["y"]))
nodes.append(h.make_node("Sub", ["hi", "y"], ["b1"])); nodes.append(h.make_node("Mul", ["b1", "beta"], ["b2"]))
nodes.append(h.make_node("Softplus", ["b2"], ["b3"])); nodes.append(h.make_node("Div", ["b3", "beta"], ["b4"]))
nodes.append(h.make_node("Sub", ["hi", "b4"], ["lk"]))
nodes.append(h.make_node("Exp", ["lk"], ["stiffness_n_per_mm"]))
st = [L, 1, H]
graph = h.make_graph(nodes, "tiny",
    [h.make_tensor_value_info("features", T.FLOAT, [1, 1, 4]), h.make_tensor_value_info("lsm_n_per_mm", T.FLOAT, [1, 1, 1]),
     h.make_tensor_value_info("h0", T.FLOAT, st), h.make_tensor_value_info("c0", T.FLOAT, st)],
    [h.make_tensor_value_info("stiffness_n_per_mm", T.FLOAT, [1, 1, 1]), h.make_tensor_value_info("hn", T.FLOAT, st), h.make_tensor_value_info("cn", T.FLOAT, st)],
    inits)
m = h.make_model(graph, opset_imports=[h.make_opsetid("", 17)]); m.ir_version = 10
onnx.checker.check_model(m)
onnx.save(m, "tiny_lstm.onnx")
meta = json.load(open("../../models/lstm.json"))
meta["architecture"].update(layers=L, hidden=H); meta["parameters"] = 4*H*(4+H+2) + H + 1
meta["inputs"]["h0"] = meta["inputs"]["c0"] = st; meta["outputs"]["hn"] = meta["outputs"]["cn"] = st
import hashlib
meta["model_file"] = "tiny_lstm.onnx"
meta["model_sha256"] = hashlib.sha256(open("tiny_lstm.onnx", "rb").read()).hexdigest()
json.dump(meta, open("tiny_lstm.json", "w"), indent=1)
