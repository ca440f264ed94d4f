"""The frozen skill decoder as the rollouts' executor: actions and termination probabilities for
all environments of a lock-step in one batched call (SPEC stage 5).

At the rollouts' batch of 8 every call is overhead-bound (a small conv's fixed setup costs more
than its arithmetic). Two backends:

- ``torch``: the decoder's layers as plain calls on their weights (``DirectSequential.frozen``:
  no module dispatch, ReLUs in place), with one concatenation of ``[z, state, view features]``
  where :meth:`SkillModel.decode` makes two. Exactly ``decode``'s numbers (the same kernels on
  the same weights, in the same order; tested).
- ``onnxruntime``: the whole decoder as one ONNX Runtime graph (:mod:`nbdi.rl.onnx_nets`),
  faster per call (docs/rl.md); ``decode``'s numbers up to float rounding (~1e-6 in the actions,
  tested).

``make_skill_executor(model, "auto")`` takes onnxruntime when it is installed.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Optional

import numpy as np
import torch

from ..images import image_to_nchw
from ..nets import gaussian_sample

if TYPE_CHECKING:
    from ..skills.model import SkillModel
    from .sac import SAC

BACKENDS = ("auto", "torch", "onnxruntime")


class SkillExecutor:
    """``executor(z, state, view) -> (actions, p_terminate)`` for
    :class:`~nbdi.rl.collector.SMDPCollector`, from a trained (frozen) skill model.

    ``z (E, nz)``, ``state (E, d)`` float32 and ``view (E, H, W, C)`` uint8 (ignored when the
    decoder reads no views) as NumPy arrays; the termination probability is 0 for a model
    without a termination head (SPiRL), so its skills run for ``H`` steps.
    """

    backend = "torch"

    def __init__(self, model: SkillModel):
        self.model = model.eval()
        self.uses_images = model.dec_obs.conv is not None
        if self.uses_images:
            self.conv, self.proj = model.dec_obs.conv.frozen(), model.dec_obs.proj.frozen()
        self.mlp = model.decoder.frozen()
        self.termination_mlp = model.termination_net.frozen() if model.termination_net is not None else None

    def decode(self, z: torch.Tensor, state: torch.Tensor, image: Optional[torch.Tensor]) -> tuple[torch.Tensor,
               Optional[torch.Tensor]]:
        """Tensors in, ``(actions, termination logits or None)`` out."""
        model = self.model
        parts = [z, state]
        if self.uses_images:
            parts.append(self.proj(self.conv(image_to_nchw(image))))
        x = torch.cat(parts, dim=-1)
        out = self.mlp(x)
        if self.termination_mlp is not None:
            return out, self.termination_mlp(x)[:, 0]
        if model.termination:
            return out[:, :model.action_dim], out[:, model.action_dim]
        return out, None

    @torch.inference_mode()
    def __call__(self, z: np.ndarray, state: np.ndarray, view: Optional[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        img = torch.from_numpy(view) if self.uses_images else None
        a, logit = self.decode(torch.from_numpy(z), torch.from_numpy(state), img)
        p = torch.sigmoid(logit).numpy() if logit is not None else np.zeros(len(z), np.float32)
        return a.numpy(), p


class OnnxSkillExecutor:
    """:class:`SkillExecutor`'s interface, with the decoder run by ONNX Runtime."""

    backend = "onnxruntime"

    def __init__(self, model: SkillModel):
        from .onnx_nets import OnnxDecoder

        self.model = model.eval()
        self.decoder = OnnxDecoder(model)
        self.action_dim, self.termination = model.action_dim, model.termination

    def __call__(self, z: np.ndarray, state: np.ndarray, view: Optional[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        out = self.decoder(z, state, view)
        if not self.termination:
            return out, np.zeros(len(out), np.float32)
        # sigmoid in float32, as torch.sigmoid
        return out[:, :self.action_dim], 1.0 / (1.0 + np.exp(-out[:, self.action_dim]))


def check_backend(backend: str) -> None:
    if backend not in BACKENDS:
        raise ValueError(f"executor must be one of {', '.join(BACKENDS)}, got '{backend}'")


def _onnx(backend: str, what) -> bool:
    """Whether ``what`` runs on ONNX Runtime for ``backend`` (an error for a bad name, or for
    ``onnxruntime`` without the packages)."""
    check_backend(backend)
    if backend == "torch":
        return False
    from .onnx_nets import available

    if not available():
        if backend == "onnxruntime":
            raise ValueError(f"executor onnxruntime ({what}): the onnxruntime and onnx packages are not "
                             "installed (pip install onnxruntime onnx)")
        return False
    return True


def make_skill_executor(model: SkillModel, backend: str = "auto") -> SkillExecutor | OnnxSkillExecutor:
    """The executor of ``model`` on ``backend``: ``torch``, ``onnxruntime`` or ``auto``
    (onnxruntime if it is installed and can express the decoder, else torch)."""
    if not _onnx(backend, "the skill decoder"):
        return SkillExecutor(model)
    try:
        return OnnxSkillExecutor(model)
    except ValueError:
        if backend == "onnxruntime":
            raise
        return SkillExecutor(model)  # a decoder layer without an ONNX translation


class RolloutPolicy:
    """The SAC policy's choices and the frozen skill prior's outputs during rollouts, for
    :class:`~nbdi.rl.train.Learner`. On ``onnxruntime`` the networks' forward passes run as
    ONNX Runtime graphs, the policy's on its live weights (training changes them after every
    update); the random draws are PyTorch's (:meth:`SAC.sample`), so the random draws are
    those of the torch backend. Gradients never flow through here: training uses the modules."""

    def __init__(self, sac: SAC, image_shape: Optional[tuple[int, int, int]] = None, backend: str = "auto"):
        self.sac = sac
        if not sac.reads_views:
            image_shape = None  # the policy and the prior read the state alone (sac.critic_obs)
        self.uses_images = image_shape is not None
        self.policy = self.prior = None
        if _onnx(backend, "the policy"):
            from .onnx_nets import OnnxGaussian

            try:
                self.policy = OnnxGaussian(sac.actor.obs, sac.actor.net, image_shape, weights="inputs")
                if sac.prior is not None:
                    # a flat prior policy's std floor (PolicyPrior.min_logstd) goes into the graph's head
                    self.prior = OnnxGaussian(sac.prior.prior_obs, sac.prior.prior, image_shape,
                                              logstd_min=getattr(sac.prior, "min_logstd", None))
            except ValueError:
                if backend == "onnxruntime":
                    raise
                self.policy = self.prior = None

    def _tensors(self, state, view):
        s = torch.from_numpy(np.ascontiguousarray(state, np.float32))
        v = torch.from_numpy(view) if (self.uses_images and view is not None) else None
        return s, v

    @torch.no_grad()
    def choose(self, state: np.ndarray, view: Optional[np.ndarray], *, deterministic: bool = False) -> np.ndarray:
        """Choices ``u`` for these observations (sampled, or the mean)."""
        if self.policy is None:
            return self.sac.sample(*self._tensors(state, view), deterministic=deterministic)[0].numpy()
        mu, logstd = self.policy(state, view)
        # SAC.sample in NumPy (torch calls on a few numbers cost more than the arithmetic), on
        # PyTorch's noise: the same random draws as the torch backend
        x = mu if deterministic else gaussian_sample(mu, logstd, torch.randn(mu.shape).numpy())
        return x if self.sac.skills else np.tanh(x)

    @torch.no_grad()
    def prior_outputs(self, state: np.ndarray, view: Optional[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """The frozen prior's ``(mu, logstd)``: the skill prior, or a flat prior policy's."""
        if self.prior is None:
            mu, logstd = self.sac.prior_dist(*self._tensors(state, view))
            return mu.numpy(), logstd.numpy()
        return self.prior(state, view)
