"""The skill model (SPEC stage 4): a SPiRL-style closed-loop skill VAE with a termination head.

- posterior ``q(z | s_{i:i+k}, a_{i:i+k}, beta_{i:i+k})``: an LSTM (hidden 128, one layer) over
  the *valid* steps only: its output at each sequence's last valid step (the LSTM is causal, so
  padding after it never reaches it) is mapped to a diagonal Gaussian;
- decoder ``p(a_t, beta_t | z, s_t)``: an MLP (hidden 128) for the actions, run closed-loop on
  the current observation, and a termination logit from a small MLP of its own on the same
  ``[z, s_t]`` with the gradient stopped at its input (``termination_head``), so that its loss
  never shapes the skills (docs/skills.md, the kitchen ladder);
- prior ``p(z | s_i)``: an MLP (hidden 128, 6 layers) on the state, or a conv net plus state on
  image observations; trained with ``KL(sg(q) || p)``.

Loss ``L_rec + alpha * KL(q || N(0, I)) + KL(sg(q) || p) [+ w * BCE(beta)]``, all over valid steps,
each reduced as SPiRL does (a mean over elements: step x action dim, latent dim), so that SPiRL's
``alpha`` values mean the same here.
``termination=False`` (SPiRL) drops the termination head and its loss: the same model otherwise.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Optional

import torch
from torch import nn
from torch.nn import functional as F

from ..config import require_choice
from ..defaults import FAMILIES
from ..nets import ObsEncoder, gaussian_head, gaussian_kl, mlp
from ..precision import resolve_precision

DEFAULT_ALPHA = FAMILIES["maze"].alpha  # a model built without a family's value


@dataclass
class SkillModelConfig:
    latent_dim: int = 10  # reference configs (the paper's table says 32)
    lstm_hidden: int = 128
    lstm_buckets: int = 2  # run the posterior LSTM in this many length buckets (speed only)
    decoder_hidden: int = 128
    decoder_layers: int = 6  # hidden layers of the decoder MLP
    prior_hidden: int = 128
    prior_layers: int = 6
    conv_channels: list[int] = field(default_factory=lambda: [8, 16, 32])  # as the ICM (paper)
    image_features: int = 64  # conv features joined to the state (image observations)
    # KL weight: maze 1e-2, kitchen 5e-4, stacking 1e-4 (SPiRL configs). Unset: `nbdi skills fit`
    # takes its preset's value (the env family), a model built directly the maze's 1e-2
    alpha: float | None = None
    termination_weight: float = 1.0
    # where the termination logit is computed (docs/skills.md, the kitchen ladder):
    # "separate": its own MLP on sg([z, decoder input features]); its loss trains that MLP only,
    #   so posterior, action decoder and prior are trained exactly as SPiRL's;
    # "shared": one more output of the action decoder, its loss reaching the whole decoder and
    #   the posterior (as the reference code); in the kitchen it degrades the action decoder;
    # "detached": one more output of the decoder's last layer, its loss training that row only.
    termination_head: str = "separate"
    termination_hidden: int = 128  # the separate head's MLP
    termination_layers: int = 3
    termination_pos_weight: float = 1.0  # BCE weight of beta = 1 steps (they are rare)
    # "bf16": run the networks' training forward pass under bfloat16 autocast (weights, optimiser
    # state and losses stay float32); faster training on CPUs with AMX / AVX512-BF16 (docs/skills.md).
    # "auto" picks bf16 where the CPU has it natively (see nbdi.precision). Inference is float32.
    precision: str = "auto"

    def __post_init__(self) -> None:
        require_choice(self.termination_head, "model.termination_head", TERMINATION_HEADS)

    @classmethod
    def from_saved(cls, saved: dict) -> "SkillModelConfig":
        """The config stored in a checkpoint. Models saved before ``termination_head`` existed
        had the logit on the decoder: ``shared`` (or ``detached`` under the old boolean)."""
        saved = dict(saved)
        detached = saved.pop("termination_detached", False)
        saved.setdefault("termination_head", "detached" if detached else "shared")
        return cls(**saved)


TERMINATION_HEADS = ("separate", "shared", "detached")


class SkillModel(nn.Module):
    def __init__(self, cfg: SkillModelConfig, state_dim: int, action_dim: int, *, termination: bool = True,
                 image_shape: Optional[tuple[int, int, int]] = None):
        super().__init__()
        if cfg.alpha is None:
            cfg = dataclasses.replace(cfg, alpha=DEFAULT_ALPHA)
        self.cfg, self.termination = cfg, bool(termination)
        self.state_dim, self.action_dim = state_dim, action_dim
        self.image_shape = tuple(image_shape) if image_shape is not None else None
        nz = cfg.latent_dim
        self.dec_obs = ObsEncoder(state_dim, image_shape, list(cfg.conv_channels), cfg.image_features)
        self.prior_obs = ObsEncoder(state_dim, image_shape, list(cfg.conv_channels), cfg.image_features)
        # the posterior reads the same per-step observation features as the decoder (and beta)
        self.lstm = nn.LSTM(self.dec_obs.out_dim + action_dim, cfg.lstm_hidden, num_layers=1, batch_first=True)
        self.post_head = nn.Linear(cfg.lstm_hidden, 2 * nz)
        on_decoder = termination and cfg.termination_head != "separate"
        self.decoder = mlp(nz + self.dec_obs.out_dim, cfg.decoder_hidden, cfg.decoder_layers,
                           action_dim + (1 if on_decoder else 0))
        self.prior = mlp(self.prior_obs.out_dim, cfg.prior_hidden, cfg.prior_layers, 2 * nz)
        # NBDI's own weights are drawn last (the LSTM's beta input column, the termination head), so
        # that every other weight starts as SPiRL's for the same seed: with no decision point (beta
        # all 0) and SPiRL's segments, NBDI's model then trains exactly as SPiRL's (tested)
        if termination:
            self._add_lstm_input()
        self.termination_net = (mlp(nz + self.dec_obs.out_dim, cfg.termination_hidden, cfg.termination_layers, 1)
                                if termination and not on_decoder else None)

    def _add_lstm_input(self) -> None:
        """One more input column of the posterior LSTM, initialised as nn.LSTM initialises it."""
        w = self.lstm.weight_ih_l0
        bound = 1.0 / self.cfg.lstm_hidden ** 0.5
        column = torch.empty(w.shape[0], 1).uniform_(-bound, bound)
        self.lstm.weight_ih_l0 = nn.Parameter(torch.cat([w.detach(), column], dim=1))
        self.lstm.input_size += 1
        self.lstm.flatten_parameters()

    # ------------------------------------------------------------------ pieces
    def posterior(self, obs_feats: torch.Tensor, actions: torch.Tensor, beta: Optional[torch.Tensor],
                  lengths: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        parts = [obs_feats, actions]
        if self.termination:
            parts.append(beta.unsqueeze(-1).float())
        x = torch.cat(parts, dim=-1)
        # The LSTM is causal, so its output at each sequence's last valid step depends on the valid
        # steps only: padding after it cannot leak in (the reference instead read the state after
        # the zero padding). Gathering there is exact and, on a CPU, much faster than packing,
        # whose backward pass re-materialises the whole packed tensor once per time step.
        # Sequences are run in length buckets, each only as far as its longest member: skills that
        # end at decision points are often short, and the recurrence is most of the cost.
        lengths = lengths.to(torch.long)
        h_last = None
        order = torch.argsort(lengths)
        for idx in torch.chunk(order, max(1, min(self.cfg.lstm_buckets, len(order)))):
            steps = int(lengths[idx].max())
            out, _ = self.lstm(x[idx, :steps])
            if h_last is None:
                h_last = out.new_empty(x.shape[0], self.cfg.lstm_hidden)
            h_last[idx] = out[torch.arange(len(idx)), lengths[idx] - 1]
        return gaussian_head(self.post_head(h_last))

    def prior_dist(self, state: torch.Tensor, image: Optional[torch.Tensor] = None) -> tuple[torch.Tensor,
                   torch.Tensor]:
        return gaussian_head(self.prior(self.prior_obs(state, image)))

    def decode(self, z: torch.Tensor, state: torch.Tensor, image: Optional[torch.Tensor] = None,
               obs_feats: Optional[torch.Tensor] = None) -> tuple[torch.Tensor, Optional[torch.Tensor]]:
        """Actions and termination logits for ``z (..., nz)`` and observations ``(..., d)``."""
        feats = self.dec_obs(state, image) if obs_feats is None else obs_feats
        out = self._decode_flat(torch.cat([z.expand(*feats.shape[:-1], z.shape[-1]), feats], dim=-1))
        if self.termination:
            return out[..., :self.action_dim], out[..., self.action_dim]
        return out, None

    def _decode_flat(self, x: torch.Tensor) -> torch.Tensor:
        """``[actions, termination logit]`` (actions alone in SPiRL mode) for the decoder input
        ``x = [z, features]``. The termination loss's gradient reaches the decoder's trunk only
        with ``termination_head: shared``."""
        if not self.termination or self.cfg.termination_head == "shared":
            return self.decoder(x)
        if self.termination_net is not None:
            return torch.cat([self.decoder(x), self.termination_net(x.detach())], dim=-1)
        last = self.decoder[-1]
        hidden = self.decoder[:-1](x)
        a = self.action_dim
        actions = F.linear(hidden, last.weight[:a], last.bias[:a])
        logit = F.linear(hidden.detach(), last.weight[a:], last.bias[a:])
        return torch.cat([actions, logit], dim=-1)

    # ------------------------------------------------------------------ frozen convolutions
    def conv_parameters(self) -> list[nn.Parameter]:
        """The view encoders' conv stacks' parameters (decoder side and prior side; none on state data)."""
        return [*self.dec_obs.conv_parameters(), *self.prior_obs.conv_parameters()]

    def freeze_convs(self) -> None:
        """Stop training the conv stacks: from now on their output for a row never changes, so a fit
        can compute it once per row (:meth:`conv_features`) and train the rest on it; the
        projections to ``image_features`` keep training."""
        for p in self.conv_parameters():
            p.requires_grad_(False)

    @property
    def convs_frozen(self) -> bool:
        params = self.conv_parameters()
        return bool(params) and not any(p.requires_grad for p in params)

    def load_convs(self, conv_state: dict[str, torch.Tensor]) -> None:
        """Both view encoders' conv stacks from one conv stack's ``state_dict`` (e.g. the novelty
        module's image encoder, which has the same layers)."""
        for enc in (self.dec_obs, self.prior_obs):
            enc.conv.load_state_dict(conv_state)

    @torch.no_grad()
    def conv_features(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Both conv stacks' outputs ``(N, n)`` for uint8 views ``(N, H, W, C)``: what ``losses``
        reads from a batch's ``dec_conv`` / ``prior_conv`` instead of its images."""
        return self.dec_obs.conv_features(image), self.prior_obs.conv_features(image)

    def _forward_nets(self, batch, action, mask, lengths, sample):
        """Posterior, decoder on the valid steps, prior: the part that autocast may run in bf16.
        A batch with cached conv outputs (``dec_conv (n_valid, n)`` for the valid steps, in the order
        of ``state[mask]``, and ``prior_conv (B, n)`` for the first steps) reads them instead of
        convolving its images: the same numbers while the convs are frozen. A batch with the convs'
        float inputs already made (``views (n_valid, C, H, W)``, ``first_views (B, C, H, W)``, as
        :func:`nbdi.images.frames_to_nchw` makes them from the frames) convolves those: the same
        numbers as its uint8 ``image`` (``SkillData.batch`` builds them, a third of the copying)."""
        feats = self.step_features(batch)
        mu_q, ls_q = (t.float() for t in self.posterior(feats, action, batch.get("beta"), lengths))
        z = mu_q + ls_q.exp() * torch.randn_like(mu_q) if sample else mu_q  # sampled in float32
        # decode the valid steps only: padding costs nothing and cannot leak into the loss
        valid = mask.reshape(-1)
        flat_feats = feats.reshape(-1, feats.shape[-1])[valid]
        flat_z = z.unsqueeze(1).expand(-1, mask.shape[1], -1).reshape(-1, z.shape[-1])[valid]
        out_flat = self._decode_flat(torch.cat([flat_z.to(flat_feats.dtype), flat_feats], dim=-1))
        mu_p, ls_p = gaussian_head(self.prior(self.first_features(batch)))
        return mu_q, ls_q, out_flat, mu_p, ls_p

    def step_features(self, batch: dict) -> torch.Tensor:
        """The decoder's (and posterior's) observation features ``(B, L, n)`` of a batch's steps, zero
        on padding; from its cached conv outputs, its prepared views or its uint8 ``image``, valid
        steps only (see ``_forward_nets``)."""
        state, mask, image = batch["state"], batch["mask"], batch.get("image")
        if "dec_conv" in batch:
            valid_feats = self.dec_obs.from_conv(state[mask], batch["dec_conv"])
        elif "views" in batch:
            valid_feats = self.dec_obs.from_conv(state[mask], self.dec_obs.conv(batch["views"]))
        elif image is not None:
            valid_feats = self.dec_obs(state[mask], image[mask])
        else:
            return self.dec_obs(state)
        feats = valid_feats.new_zeros(*mask.shape, valid_feats.shape[-1])
        feats[mask] = valid_feats
        return feats

    def first_features(self, batch: dict) -> torch.Tensor:
        """The prior's observation features ``(B, n)`` of each segment's first step."""
        state, image = batch["state"], batch.get("image")
        if "prior_conv" in batch:
            return self.prior_obs.from_conv(state[:, 0], batch["prior_conv"])
        if "first_views" in batch:
            return self.prior_obs.from_conv(state[:, 0], self.prior_obs.conv(batch["first_views"]))
        return self.prior_obs(state[:, 0], image[:, 0] if image is not None else None)

    # ------------------------------------------------------------------ training loss
    def losses(self, batch: dict, *, sample: bool = True) -> dict[str, torch.Tensor]:
        """``batch``: ``state (B, L, d)``, ``action (B, L, a)``, ``beta (B, L)``, ``mask (B, L)``,
        ``lengths (B,)``, optional ``image (B, L, H, W, C)`` (or its cached features, see
        ``_forward_nets``). Every term averages over valid steps
        (or skills), so padding never changes the loss."""
        action, mask, lengths = batch["action"], batch["mask"], batch["lengths"]
        bf16 = resolve_precision(self.cfg.precision) == "bf16"
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            nets = self._forward_nets(batch, action, mask, lengths, sample)
        mu_q, ls_q, out_flat, mu_p, ls_p = (t.float() for t in nets)
        valid = mask.reshape(-1)
        flat_action = action.reshape(-1, action.shape[-1])[valid]
        flat_pred = out_flat[:, :self.action_dim]
        n_valid = max(1, int(valid.sum()))
        # SPiRL's reductions, so that its alpha values carry over: every term is a mean over its
        # elements (valid step x action dim for the reconstruction, latent dim for the KLs)
        rec = 0.5 * ((flat_pred - flat_action) ** 2).mean(-1).sum() / n_valid
        pred_a = torch.zeros_like(action).reshape(-1, action.shape[-1])
        pred_a[valid] = flat_pred.detach()
        pred_a = pred_a.reshape(action.shape)
        nz = mu_q.shape[-1]
        kl = gaussian_kl(mu_q, ls_q, torch.zeros_like(mu_q), torch.zeros_like(ls_q)).mean() / nz
        prior = gaussian_kl(mu_q.detach(), ls_q.detach(), mu_p, ls_p).mean() / nz
        total = rec + self.cfg.alpha * kl + prior
        out = {"rec": rec, "kl": kl, "prior": prior}
        if self.termination:
            beta = batch["beta"].float().reshape(-1)[valid]
            logit = out_flat[:, self.action_dim]
            pos_w = torch.where(beta > 0.5, torch.as_tensor(self.cfg.termination_pos_weight), torch.as_tensor(1.0))
            term = (F.binary_cross_entropy_with_logits(logit, beta, reduction="none") * pos_w).sum() / n_valid
            total = total + self.cfg.termination_weight * term
            out["termination"] = term
            full = torch.zeros(valid.shape[0])
            full[valid] = logit.detach()
            out["termination_logits"] = full.reshape(mask.shape)
        out["loss"] = total
        out["pred_action"] = pred_a.detach()
        out["mu_q"], out["logstd_q"] = mu_q.detach(), ls_q.detach()
        out["mu_p"], out["logstd_p"] = mu_p.detach(), ls_p.detach()
        return out
