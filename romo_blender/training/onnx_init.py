"""Start a torch network from a shipped ONNX model's weights (fine-tuning without checkpoints).

The TorchScript exporter keeps biases and norms under their parameter names but stores each
Linear weight transposed, as an anonymous ``onnx::MatMul_N`` initializer. The weight is found
through the graph: the MatMul whose output feeds (directly or through a max-pool) an Add with
the named bias ``X.bias`` holds ``X.weight`` transposed. Every parameter must be found and have the right shape, and the
loaded network must reproduce the ONNX model's outputs, or nothing is loaded.
"""

import numpy as np

from ..errors import RomoError


def _matmul_before(producer, name, steps=3):
    """The MatMul that ``name`` comes from, through ops that only pool or reshape its result
    (the local aggregation adds its bias after the max over neighbours)."""
    node = producer.get(name)
    for _ in range(steps):
        if node is None or node.op_type == "MatMul":
            return node
        if node.op_type not in ("ReduceMax", "Reshape", "Squeeze", "Unsqueeze"):
            return None
        node = producer.get(node.input[0])
    return node if node is not None and node.op_type == "MatMul" else None


def read_onnx(path):
    """(the ONNX model, {initializer name: numpy array}), or a RomoError naming the file."""
    import onnx
    from onnx import numpy_helper
    try:
        model = onnx.load(path)
    except Exception as exc:  # a missing, cut or foreign file: onnx raises its own errors
        raise RomoError(f"cannot read the ONNX model ({exc})", path) from None
    return model, {i.name: numpy_helper.to_array(i) for i in model.graph.initializer}


def onnx_state(path, expected: dict) -> dict:
    """{parameter name: numpy array} for the names and shapes in ``expected`` (a state_dict)."""
    model, inits = read_onnx(path)
    producer = {o: n for n in model.graph.node for o in n.output}
    state = {k: v for k, v in inits.items() if k in expected}
    for node in model.graph.node:  # Add(MatMul(x, W^T), X.bias) -> X.weight
        if node.op_type != "Add":
            continue
        bias = next((i for i in node.input if i.endswith(".bias") and i in inits), None)
        mm = next((m for m in (_matmul_before(producer, i) for i in node.input) if m is not None), None)
        if bias is None or mm is None:
            continue
        w = next((inits[i] for i in mm.input if i in inits and i not in expected), None)
        name = bias[:-len(".bias")] + ".weight"
        if w is not None and name in expected:
            state[name] = w.T
    if "null" in expected and "null" not in state:  # the Sinkhorn null score, reshaped and expanded
        fed = [i for n in model.graph.node if n.op_type == "Expand" for i in n.input
               if i in inits and inits[i].size == 1]
        if len(set(fed)) == 1:
            state["null"] = inits[fed[0]].reshape(tuple(expected["null"].shape))
    missing = [n for n in expected if n not in state]
    wrong = [n for n in expected if n in state and tuple(state[n].shape) != tuple(expected[n].shape)]
    if missing or wrong:
        raise RomoError(f"the ONNX model does not fit this network (missing {missing[:4]}, "
                        f"wrong shape {wrong[:4]})", path)
    return state


def load_onnx_weights(model, path, inputs) -> float:
    """Load ``path``'s weights into the torch ``model`` and check it reproduces the ONNX outputs on
    ``inputs`` (a tuple of numpy arrays named points, mask); returns the largest difference."""
    import onnxruntime as ort
    import torch
    expected = model.state_dict()
    state = onnx_state(path, expected)
    model.load_state_dict({k: torch.as_tensor(np.array(v), dtype=expected[k].dtype)
                           for k, v in state.items()})
    sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    want = sess.run(None, {"points": inputs[0], "mask": inputs[1]})
    model.eval()
    with torch.no_grad():
        got = model(*(torch.as_tensor(x) for x in inputs))
    model.train()
    got = got if isinstance(got, (tuple, list)) else (got,)
    worst = max(float(np.max(np.abs(g.numpy() - w))) for g, w in zip(got, want))
    if not worst < 1e-3:
        raise RomoError(f"the network loaded from the ONNX model differs from it (by {worst:.3g})", path)
    return worst
