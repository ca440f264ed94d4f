"""Networks run by ONNX Runtime, for the rollouts' small batches (one call per lock-step).

At the rollouts' batch of 8 PyTorch's eager ops cost far more in dispatch than in arithmetic (a
small conv's fixed cost exceeds its work), and the frozen skill decoder (three convs, a
projection, seven linear layers) is ~13 such calls. ONNX Runtime runs the whole graph in one
call, with a small cost per node and its own conv and GEMM kernels (docs/rl.md gives the speed).
The graphs are built directly from the layers (no exporter):
Linear -> Gemm, Conv2d -> Conv, ReLU -> Relu, Flatten -> Flatten, and the views' scaling of
:func:`nbdi.images.image_to_nchw` (uint8 NHWC -> float NCHW in [-0.5, 0.5]).

The numbers are those of PyTorch up to float rounding (different kernels sum in a different
order, and the first conv takes the views' scaling into its weights: differences of ~1e-6 in
the actions, tested), not bit-identical; ``executor: torch`` keeps PyTorch's exact path.

``weights``: ``"constant"`` bakes the current weights into the graph (a frozen network: ONNX
Runtime may pre-pack them); ``"inputs"`` makes every weight a graph input, bound once to the
live parameters' memory (IOBinding over zero-copy NumPy views, rebound only when a parameter
tensor is replaced), for a network that training keeps changing (the policy).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Optional

import numpy as np
import torch
from torch import nn

from ..nets import LOGSTD_MAX, LOGSTD_MIN

if TYPE_CHECKING:
    from ..nets import ObsEncoder
    from ..skills.model import SkillModel


def available() -> bool:
    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


class _Graph:
    """An ONNX graph under construction: nodes, and weights as constants or named inputs."""

    def __init__(self, weights: str):
        if weights not in ("constant", "inputs"):
            raise ValueError(f"weights must be 'constant' or 'inputs', got '{weights}'")
        self.weights = weights
        self.nodes, self.constants, self.inputs = [], [], []
        # weight inputs: (name, layer, attribute), read from the layer at every call
        self.params: list[tuple[str, nn.Module, str]] = []

    def input(self, name: str, dtype, shape) -> str:
        from onnx import helper

        self.inputs.append(helper.make_tensor_value_info(name, dtype, shape))
        return name

    def constant(self, name: str, value) -> str:
        from onnx import numpy_helper

        self.constants.append(numpy_helper.from_array(np.asarray(value, np.float32), name))
        return name

    def weight(self, layer: nn.Module, attr: str, name: str) -> str:
        t = getattr(layer, attr)
        if self.weights == "constant":
            return self.constant(name, t.detach().numpy())
        from onnx import TensorProto

        self.params.append((name, layer, attr))
        return self.input(name, TensorProto.FLOAT, list(t.shape))

    def node(self, op: str, inputs: list[str], **attrs) -> str:
        from onnx import helper

        out = f"{op.lower()}{len(self.nodes)}"
        self.nodes.append(helper.make_node(op, inputs, [out], **attrs))
        return out

    # ------------------------------------------------------------------ layers
    def image(self, x: str) -> str:
        """uint8 ``(B, H, W, C)`` -> float ``(B, C, H, W)`` in [-0.5, 0.5], as image_to_nchw."""
        from onnx import TensorProto

        x = self.node("Cast", [x], to=TensorProto.FLOAT)
        x = self.node("Div", [x, self.constant("c255", 255.0)])
        x = self.node("Sub", [x, self.constant("c0_5", 0.5)])
        return self.node("Transpose", [x], perm=[0, 3, 1, 2])

    def scaled_image_conv(self, view: str, conv: nn.Conv2d, image_shape, name: str) -> str:
        """``conv(image(view))`` for constant weights, with the scaling folded into the conv:
        ``conv(x / 255 - 0.5) = conv_{W / 255, no bias}(x) + (b - 0.5 conv_{W, no bias}(1))``,
        where ``1`` is an image of ones, zero-padded as the scaled image is, so the second term is
        a constant map. It saves two passes over the float image."""
        from onnx import TensorProto

        self._check_conv(conv, name)
        h, w, c = image_shape
        weight = conv.weight.detach()
        with torch.no_grad():
            ones = torch.ones(1, c, h, w)
            offset = conv.bias.detach().view(-1, 1, 1) - 0.5 * torch.nn.functional.conv2d(
                ones, weight, None, conv.stride, conv.padding)[0]
        x = self.node("Cast", [view], to=TensorProto.FLOAT)
        x = self.node("Transpose", [x], perm=[0, 3, 1, 2])
        x = self._conv(x, conv, self.constant(name + ".weight_scaled", (weight / 255.0).numpy()), None)
        return self.node("Add", [x, self.constant(name + ".offset", offset.numpy())])

    @staticmethod
    def _check_conv(layer: nn.Conv2d, name: str) -> None:
        if (layer.groups != 1 or tuple(layer.dilation) != (1, 1) or layer.padding_mode != "zeros"
                or isinstance(layer.padding, str) or layer.bias is None):
            raise ValueError(f"{name}: only plain zero-padded Conv2d layers with a bias are supported")

    def _conv(self, x: str, layer: nn.Conv2d, weight: str, bias: Optional[str]) -> str:
        ph, pw = layer.padding
        return self.node("Conv", [x, weight] + ([bias] if bias is not None else []),
                         kernel_shape=list(layer.kernel_size), strides=list(layer.stride), pads=[ph, pw, ph, pw])

    def sequential(self, seq: nn.Sequential, x: str, prefix: str, start: int = 0) -> str:
        for i, layer in enumerate(seq, start):
            name = f"{prefix}.{i}"
            kind = type(layer)
            if kind is nn.Linear:
                x = self.node("Gemm", [x, self.weight(layer, "weight", name + ".weight"),
                                       self.weight(layer, "bias", name + ".bias")], transB=1)
            elif kind is nn.Conv2d:
                self._check_conv(layer, name)
                x = self._conv(x, layer, self.weight(layer, "weight", name + ".weight"),
                               self.weight(layer, "bias", name + ".bias"))
            elif kind is nn.ReLU:
                x = self.node("Relu", [x])
            elif kind is nn.Flatten and layer.start_dim == 1 and layer.end_dim == -1:
                x = self.node("Flatten", [x], axis=1)
            else:
                raise ValueError(f"{name}: layer {kind.__name__} has no ONNX translation here")
        return x

    def obs_features(self, enc, state: str, view: Optional[str], image_shape, prefix: str) -> str:
        """:class:`~nbdi.skills.model.ObsEncoder`: the state, joined by the view's conv features."""
        if enc.conv is None:
            return state
        if self.weights == "constant" and type(enc.conv[0]) is nn.Conv2d:
            first = self.scaled_image_conv(view, enc.conv[0], image_shape, prefix + ".conv.0")
            feats = self.sequential(enc.conv[1:], first, prefix + ".conv", start=1)
        else:
            feats = self.sequential(enc.conv, self.image(view), prefix + ".conv")
        feats = self.sequential(enc.proj, feats, prefix + ".proj")
        return self.node("Concat", [state, feats], axis=1)

    def session(self, outputs: list[tuple[str, int]]):
        """An ONNX Runtime session of the graph; ``outputs``: ``(tensor, width)`` pairs."""
        import onnxruntime as ort
        from onnx import TensorProto, helper

        renamed = []
        for j, (name, width) in enumerate(outputs):
            self.nodes.append(helper.make_node("Identity", [name], [f"out{j}"]))
            renamed.append(helper.make_tensor_value_info(f"out{j}", TensorProto.FLOAT, ["B", width]))
        graph = helper.make_graph(self.nodes, "nbdi", self.inputs, renamed, self.constants)
        model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
        opts = ort.SessionOptions()
        # one thread: at a batch of 8 a thread pool's hand-offs cost more than they save, and the
        # rollouts' other work (physics, PyTorch) runs on the same cores
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.log_severity_level = 3
        return ort.InferenceSession(model.SerializeToString(), opts, providers=["CPUExecutionProvider"])


def _io(graph: _Graph, state_dim: int, image_shape, nz: Optional[int]):
    from onnx import TensorProto

    z = graph.input("z", TensorProto.FLOAT, ["B", nz]) if nz is not None else None
    state = graph.input("state", TensorProto.FLOAT, ["B", state_dim])
    view = graph.input("view", TensorProto.UINT8, ["B", *image_shape]) if image_shape is not None else None
    return z, state, view


class OnnxDecoder:
    """The frozen decoder of a :class:`~nbdi.skills.model.SkillModel`:
    ``decoder(z, state, view) -> (E, action_dim [+ 1 termination logit])`` float32, NumPy in
    and out (``view`` ignored when the model reads none)."""

    def __init__(self, model: SkillModel):
        g = _Graph("constant")
        image_shape = model.image_shape if model.dec_obs.conv is not None else None
        z, state, view = _io(g, model.state_dim, image_shape, model.cfg.latent_dim)
        feats = g.obs_features(model.dec_obs, state, view, image_shape, "dec_obs")
        x = g.node("Concat", [z, feats], axis=1)
        out = g.sequential(model.decoder, x, "decoder")
        self.width = model.decoder[-1].out_features
        if model.termination_net is not None:  # the separate termination head, on the same input
            logit = g.sequential(model.termination_net, x, "termination_net")
            out = g.node("Concat", [out, logit], axis=1)
            self.width += 1
        self.uses_images = image_shape is not None
        self.session = g.session([(out, self.width)])

    def __call__(self, z: np.ndarray, state: np.ndarray, view: Optional[np.ndarray]) -> np.ndarray:
        feeds = {"z": np.ascontiguousarray(z, np.float32), "state": np.ascontiguousarray(state, np.float32)}
        if self.uses_images:
            feeds["view"] = np.ascontiguousarray(view, np.uint8)
        return self.session.run(None, feeds)[0]


class OnnxGaussian:
    """A diagonal Gaussian head on an observation encoder: the SAC policy
    (:class:`~nbdi.rl.networks.GaussianActor`) or a skill model's prior. ``net(features)`` gives
    ``[mu, raw log-std]``; ``__call__(state, view) -> (mu, logstd)`` NumPy float32, the log-std
    clamped to [-10, 2] as both modules do (``logstd_min``: a higher floor, as a flat prior
    policy's :class:`~nbdi.rl.networks.PolicyPrior` has). ``weights="inputs"`` (a policy in
    training): every call reads the parameters' current values."""

    def __init__(self, obs_encoder: ObsEncoder, net: nn.Sequential, image_shape: Optional[tuple[int, int, int]] = None,
                 *, weights: str = "constant", logstd_min: Optional[float] = None):
        self.logstd_min = np.float32(LOGSTD_MIN if logstd_min is None else max(LOGSTD_MIN, logstd_min))
        g = _Graph(weights)
        image_shape = image_shape if obs_encoder.conv is not None else None
        _, state, view = _io(g, obs_encoder.state_dim, image_shape, None)
        out = g.sequential(net, g.obs_features(obs_encoder, state, view, image_shape, "obs"), "net")
        width = net[-1].out_features
        self.dim = width // 2
        self.uses_images = image_shape is not None
        self.params = g.params
        self._weights: list = []  # (tensor, NumPy view) of each weight input, as last bound
        self.session = g.session([(out, width)])
        # weight inputs are bound once (IOBinding) as OrtValues over the parameters' memory, so
        # a call hands ONNX Runtime just the state and view: feeding the ~20 weights anew at
        # every run would cost more than the small network itself
        self._binding = self.session.io_binding()

    def _bind_weights(self) -> None:
        """Bind the parameters' current tensors (zero-copy): Adam and load_state_dict update
        them in place, so the binding stays valid while the same tensors are the layers'
        parameters (checked at every call); a replaced tensor is bound anew."""
        import onnxruntime as ort

        current = [getattr(layer, attr) for _, layer, attr in self.params]
        if len(current) == len(self._weights) and all(t is old for t, (old, _) in zip(current, self._weights)):
            return
        self._weights = [(t, t.detach().numpy()) for t in current]
        for (name, _, _), (_, arr) in zip(self.params, self._weights):
            self._binding.bind_ortvalue_input(name, ort.OrtValue.ortvalue_from_numpy(arr))

    def __call__(self, state: np.ndarray, view: Optional[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        self._bind_weights()
        state = np.ascontiguousarray(state, np.float32)
        self._binding.bind_cpu_input("state", state)
        if self.uses_images:
            view = np.ascontiguousarray(view, np.uint8)
            self._binding.bind_cpu_input("view", view)
        # the output anew at each call: a bound output keeps its first run's shape (batch size)
        self._binding.bind_output("out0")
        self.session.run_with_iobinding(self._binding)
        # (state and view are bound by reference; every call binds its own before running)
        out = self._binding.get_outputs()[0].numpy()
        # np.minimum / np.maximum: np.clip's argument handling costs more than the arithmetic here
        return out[:, :self.dim], np.minimum(np.maximum(out[:, self.dim:], self.logstd_min), LOGSTD_MAX)
