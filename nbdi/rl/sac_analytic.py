"""SAC's update with hand-derived backward passes, for vector observations: two
implementations of :meth:`nbdi.rl.sac.SAC.update` that compute the same numbers faster.

The networks are plain ReLU MLPs and the losses have short closed-form derivatives, so the
forward passes keep just the activations the backward needs, and the backward passes are a few
matrix products each: no autograd graph, no weight gradients of the critic in the actor's pass,
no gradient of the inputs where none is needed.

* :class:`AnalyticUpdate` (``sac.update: analytic``): eager; fills ``p.grad`` and steps the SAC's
  own optimisers.
* :class:`CompiledUpdate` (``sac.update: compiled``): the whole update (critic, its Adam step,
  the target critic, actor, omega) as one ``torch.compile``'d graph that steps the optimisers'
  own state tensors in place, so checkpoints are those of ``torch.optim.Adam``. Its random draws
  are made eagerly and passed in, so they are the reference's.

``precision``: in float32 both compute the reference update (tested to float precision, with
the same random draws). In bfloat16 (``"auto"`` picks it on CPUs that compute it natively, see
``nbdi.precision``) the wide products (both sides >= 128: the 256 x 256 hidden layers, forward
and backward) take bfloat16 copies of their inputs and weights; the thin first and last layers,
Q, the losses, every gradient handed to Adam and the weights themselves stay float32: mixed
precision, as in the skill model's training (tested: gradients within a few % of float32's).

Derivatives used (per sample, ``B`` the batch size, ``w`` = omega):

* critic: ``L = 1/2 sum_j mean_b (Q_j - y)^2``, so ``dL/dQ_j = (Q_j - y) / B``;
* actor: ``L = mean_b (w D - min_j Q_j(s, u))``, ``u = m + e exp(l)`` (reparameterised);
  the gradient reaches ``u`` through the critic (its weights are not trained by this loss) and
  ``(m, l)`` through ``u`` and ``D``;
* flat SAC, ``u = tanh(x)``: ``D = log pi(u)``, ``dD/dx = 2 tanh(x)`` (the squashing term),
  ``dD/dl = -1`` (the Gaussian's ``-l``; the ``e^2`` term is constant under reparameterisation);
* skill SAC: ``D = KL(N(m, s) || N(m_p, s_p))``, ``dD/dm = (m - m_p) / s_p^2``,
  ``dD/dl = s^2 / s_p^2 - 1``;
* the actor's ``l`` is ``clamp(raw, LOGSTD_MIN, LOGSTD_MAX)``: no gradient where the clamp is active.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from torch import nn

from ..nets import LOGSTD_MAX, LOGSTD_MIN, gaussian_kl
from .sac import critic_target, squashed_log_prob
from .torch_private import fused_adam_step, relu_backward

if TYPE_CHECKING:
    from .sac import SAC

# a product runs in the low precision only if both its weight's sides are at least this wide:
# bf16 pays off on the 256 x 256 layers, while thin products (a 4-wide input, a 1-wide Q) are
# slower in bf16 than in float32 here and carry the precision that matters (Q, the actions)
WIDE = 128


def supported(sac: SAC) -> bool:
    """Vector observations only (the image encoders keep the reference update), and not flat SAC
    with a prior policy (its KL to the prior is the reference update's alone)."""
    return sac.actor.obs.conv is None and sac.critic.obs.conv is None and sac.skills == sac.kl_to_prior


def _linears(seq: nn.Sequential) -> list[nn.Linear]:
    mods = list(seq)
    lin = [m for m in mods if isinstance(m, nn.Linear)]
    relu = [m for m in mods if isinstance(m, nn.ReLU)]
    if len(lin) != len(relu) + 1 or len(lin) + len(relu) != len(mods):
        raise ValueError("the fused SAC update needs an MLP of Linear/ReLU pairs and a final Linear")
    return lin


@dataclass
class _Layer:
    """One affine layer of ``n`` parallel networks, viewed as ``(n, in, out)`` weights and
    ``(n, 1, out)`` biases. ``stored_out_in``: the parameter is laid out ``(.., out, in)`` (an
    ``nn.Linear``), so its gradient is the product ``g^T x`` rather than ``x^T g``."""

    n: int
    out: int
    stored_out_in: bool
    dtype: torch.dtype

    def view(self, w: torch.Tensor, b: torch.Tensor):
        n = self.n
        wv = w.view(n, self.out, -1).transpose(1, 2) if self.stored_out_in else w
        if self.dtype != torch.float32:
            # the copy is laid out (in, out): oneDNN's bf16 products are slower on transposed views
            wv = wv.to(self.dtype, memory_format=torch.contiguous_format)
        return wv, b.view(n, 1, self.out).to(self.dtype)


class _Chain:
    """Affine layers with ReLUs between them, as batched products over ``n`` members (2 for the
    twin critic, 1 for the actor). The methods take the parameters as arguments (``params``: the
    flat list ``[w0, b0, w1, b1, ...]``), so that a compiled update guards on tensors only.
    ``weights(params)`` gives the tensors the products use (copies in bf16 layers);
    ``forward`` keeps each layer's input; ``backward`` gives the parameter gradients (float32)
    and optionally an input gradient."""

    def __init__(self, layers: list[_Layer], params: list[nn.Parameter]):
        self.layers = layers
        self.n = layers[0].n
        self.params = params
        self.compiled = False

    @staticmethod
    def _dtype(inp: int, out: int, dtype: torch.dtype) -> torch.dtype:
        return dtype if min(inp, out) >= WIDE else torch.float32

    @classmethod
    def critic(cls, critic, dtype) -> _Chain:
        n, hidden = critic.n, critic.hidden_size
        first = critic.first  # one (in, n H) nn.Linear for both members
        layers = [_Layer(n, hidden, True, cls._dtype(first.in_features, hidden, dtype))]
        params = [first.weight, first.bias]
        for lin in [*critic.hidden, critic.out]:  # EnsembleLinear: (n, in, out)
            inp, out = lin.weight.shape[1:]
            layers.append(_Layer(n, out, False, cls._dtype(inp, out, dtype)))
            params += [lin.weight, lin.bias]
        return cls(layers, params)

    @classmethod
    def actor(cls, actor, dtype) -> _Chain:
        lins = _linears(actor.net)
        return cls([_Layer(1, lin.out_features, True, cls._dtype(lin.in_features, lin.out_features, dtype))
                    for lin in lins], [t for lin in lins for t in (lin.weight, lin.bias)])

    def weights(self, params: list[torch.Tensor]):
        return [layer.view(params[2 * i], params[2 * i + 1]) for i, layer in enumerate(self.layers)]

    def forward(self, x: torch.Tensor, weights):
        """``x`` (B, in) -> the last layer's output (n, B, out), float32, and the layers' inputs."""
        h = x.expand(self.n, *x.shape)
        inputs, last = [], len(weights) - 1
        for i, (w, b) in enumerate(weights):
            h = h.to(w.dtype)
            inputs.append(h)
            # compiled, a separate bias add fuses with the ReLU and the next cast into one pass
            # (baddbmm's own bias add is a slow extra pass in bf16)
            h = torch.bmm(h, w) + b if self.compiled else torch.baddbmm(b, h, w)
            if i < last:
                h = h.relu_()
        return h.float(), inputs

    def backward(self, g: torch.Tensor, inputs: list, weights, params: list[torch.Tensor] | None = None,
                 input_cols: slice | None = None):
        """Back-propagate ``g`` = dL/d(output) (n, B, out). ``params`` given: their gradients (in
        that order); ``input_cols``: also the gradient of those input columns, summed over the
        members (the critic's action)."""
        f32 = torch.float32
        grads = []
        for i in range(len(self.layers) - 1, -1, -1):
            layer, (w, _), x = self.layers[i], weights[i], inputs[i]
            g = g.to(w.dtype)
            if params is not None:
                grad_w = torch.bmm(g.transpose(1, 2), x) if layer.stored_out_in else torch.bmm(x.transpose(1, 2), g)
                grads += [grad_w.to(f32).view_as(params[2 * i]), g.sum(1, dtype=f32).view_as(params[2 * i + 1])]
            if i > 0:
                # a 1-wide output (Q): the input gradient is an outer product
                grad_x = g * w.transpose(1, 2) if w.shape[-1] == 1 else torch.bmm(g, w.transpose(1, 2))
                g = relu_backward(grad_x, x)  # x = relu(previous output): its mask
        grad_input = None
        if input_cols is not None:
            w = weights[0][0]
            grad_input = torch.bmm(g, w[:, input_cols].transpose(1, 2)).sum(0, dtype=f32)
        # grads were collected last layer first, weight before bias: reverse the pairs
        pairs = [grads[j:j + 2] for j in range(0, len(grads), 2)][::-1]
        return [t for pair in pairs for t in pair], grad_input


def _adam_state(opt: torch.optim.Adam) -> tuple[list, list, list]:
    """The Adam state of ``opt``'s one parameter group, ``(exp_avgs, exp_avg_sqs, steps)``,
    created as ``Adam`` creates it at its first step (zero moments, a float32 step of 0 as for a
    fused Adam) where it does not exist yet, so that checkpoints stay ``Adam``'s."""
    group = opt.param_groups[0]
    if len(opt.param_groups) != 1 or group["amsgrad"] or group["maximize"] or group["weight_decay"] \
            or group.get("decoupled_weight_decay"):
        raise ValueError("the compiled SAC update steps a plain Adam with one parameter group")
    states = []
    for p in group["params"]:
        state = opt.state[p]
        if not state:
            state["step"] = torch.zeros((), dtype=torch.float32)
            state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
            state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        states.append(state)
    return [s["exp_avg"] for s in states], [s["exp_avg_sq"] for s in states], [s["step"] for s in states]


def _adam_hyper(opt: torch.optim.Adam, step: int) -> list[float]:
    """``(beta1, beta2, eps, lr / (1 - beta1^t), sqrt(1 - beta2^t))`` for Adam's step ``t``: the
    scalars of :func:`_adam_inplace`, computed in Python once per update (a compiled kernel would
    evaluate the powers once per vector of 16 elements)."""
    group = opt.param_groups[0]
    beta1, beta2 = group["betas"]
    return [beta1, beta2, group["eps"], float(group["lr"]) / (1.0 - beta1 ** step), math.sqrt(1.0 - beta2 ** step)]


def _adam_inplace(params, grads, exp_avgs, exp_avg_sqs, steps, hyper: torch.Tensor) -> None:
    """One Adam step, in place, as ``torch.optim.Adam`` computes it (no weight decay, no amsgrad):
    ``m <- b1 m + (1 - b1) g``, ``v <- b2 v + (1 - b2) g^2``,
    ``p <- p - lr / (1 - b1^t) m / (sqrt(v) / sqrt(1 - b2^t) + eps)``. ``hyper``: the five
    scalars of :func:`_adam_hyper`, a tensor (so that a compiled caller takes new values without
    recompiling)."""
    beta1, beta2, eps, step_size, bias_correction2_sqrt = hyper.unbind()
    for p, g, m, v, t in zip(params, grads, exp_avgs, exp_avg_sqs, steps):
        m.mul_(beta1).add_(g * (1.0 - beta1))
        v.mul_(beta2).add_(g * g * (1.0 - beta2))
        p.sub_(step_size * m / (v.sqrt() / bias_correction2_sqrt + eps))
        t.add_(1.0)


def _draw_noise(batch: int, dim: int) -> torch.Tensor:
    """The policy's noise at s' then at s, drawn as the reference update draws it (one batch at a
    time), so that every implementation sees the same random numbers."""
    return torch.cat([torch.randn(batch, dim), torch.randn(batch, dim)])


class AnalyticUpdate:
    """``update(batch)`` does one update of ``sac`` (critic, target, actor, omega) and returns the
    metrics of :meth:`SAC.update`, with hand-derived gradients. ``dtype``: float32 or bfloat16 for
    the wide products."""

    name = "analytic"

    def __init__(self, sac: SAC, dtype: torch.dtype = torch.float32):
        if not supported(sac):
            raise ValueError("the analytic SAC update supports vector observations only")
        self.sac = sac
        self.critic = _Chain.critic(sac.critic, dtype)
        self.target = _Chain.critic(sac.critic_target, dtype)
        self.actor = _Chain.actor(sac.actor, dtype)
        self.out_dim = sac.actor.net[-1].out_features // 2
        self.skills = sac.skills
        self.gamma = float(sac.gamma)
        self.tau = float(sac.cfg.tau)
        self.tune_omega = bool(sac.cfg.tune_omega)
        self.delta = float(sac.delta)

    def _policy(self, state: torch.Tensor, actor_w, noise: torch.Tensor):
        """A reparameterised sample: (x, mu, logstd, std, noise, raw log-std, layer inputs); ``u``
        is ``x`` (skills) or ``tanh(x)``."""
        out, inputs = self.actor.forward(state, actor_w)
        out = out.squeeze(0)
        mu, raw = out[:, :self.out_dim], out[:, self.out_dim:]
        logstd = raw.clamp(LOGSTD_MIN, LOGSTD_MAX)
        std = logstd.exp()
        x = torch.addcmul(mu, std, noise)
        return x, mu, logstd, std, noise, raw, inputs

    def _divergence(self, x, mu, logstd, prior_mu, prior_logstd):
        if self.skills:
            return gaussian_kl(mu, logstd, prior_mu, prior_logstd)
        return squashed_log_prob(mu, logstd, x)

    def _critic_grads(self, critic_p, target_p, actor_p, state, action, reward, k, done, next_state,
                      next_prior_mu, next_prior_logstd, omega, noise):
        """The critic's gradients, its loss, mean and largest Q; y from the target critic at (s', u' ~ pi(s')).

        The actor steps last, so its samples at s' (for y) and at s (for its own step) come from
        the same weights: one forward pass over both batches, the s half kept for the actor."""
        batch = state.shape[0]
        pol = self._policy(torch.cat([next_state, state]), self.actor.weights(actor_p), noise)
        x_n, mu_n, ls_n = (t[:batch] for t in pol[:3])
        policy_at_s = ([t[batch:] for t in pol[:6]], [h[:, batch:] for h in pol[6]])
        d_next = self._divergence(x_n, mu_n, ls_n, next_prior_mu, next_prior_logstd)
        u_next = x_n if self.skills else torch.tanh(x_n)
        q_next, _ = self.target.forward(torch.cat([next_state, u_next], dim=-1), self.target.weights(target_p))
        y = critic_target(reward, k, done, self.gamma, q_next.squeeze(-1).min(0).values, d_next, omega)
        critic_w = self.critic.weights(critic_p)
        q, inputs = self.critic.forward(torch.cat([state, action], dim=-1), critic_w)
        q = q.squeeze(-1)
        err = q - y
        critic_loss = 0.5 * err.square().mean(-1).sum()
        grads, _ = self.critic.backward((err / batch).unsqueeze(-1), inputs, critic_w, critic_p)
        return grads, critic_loss, q.mean(), q.max(), policy_at_s

    def _actor_grads(self, critic_p, actor_p, state, prior_mu, prior_logstd, omega, policy_at_s):
        """The actor's gradients, its loss and mean divergence: through the (updated) critic into
        u, and through D. ``policy_at_s``: its sample at s (from ``_critic_grads``)."""
        batch = state.shape[0]
        critic_w = self.critic.weights(critic_p)
        actor_w = self.actor.weights(actor_p)
        (x, mu, logstd, std, noise, raw), actor_inputs = policy_at_s
        d = self._divergence(x, mu, logstd, prior_mu, prior_logstd)
        u = x if self.skills else torch.tanh(x)
        q_pi, inputs = self.critic.forward(torch.cat([state, u], dim=-1), critic_w)
        q_min, j = q_pi.squeeze(-1).min(0)
        actor_loss = (omega * d - q_min).mean()
        # dL/dQ_j = -1/B on the minimum's member
        grad_q = torch.zeros_like(q_pi).scatter_(0, j.view(1, -1, 1), -1.0 / batch)
        _, grad_u = self.critic.backward(grad_q, inputs, critic_w, input_cols=slice(state.shape[1], None))
        w = omega / batch
        if self.skills:
            prior_var = (2 * prior_logstd).exp()
            grad_x = grad_u
            grad_mu = grad_x + w * (mu - prior_mu) / prior_var
            grad_logstd = grad_x * std * noise + w * (std.square() / prior_var - 1.0)
        else:
            grad_x = grad_u * (1.0 - u.square()) + (2.0 * w) * u
            grad_mu = grad_x
            grad_logstd = grad_x * std * noise - w
        grad_logstd = grad_logstd * ((raw >= LOGSTD_MIN) & (raw <= LOGSTD_MAX))
        grads, _ = self.actor.backward(torch.cat([grad_mu, grad_logstd], dim=-1).unsqueeze(0), actor_inputs,
                                       actor_w, actor_p)
        return grads, actor_loss, d.mean()

    @torch.no_grad()
    def __call__(self, b: dict) -> dict[str, float]:
        return self._eager(b, _draw_noise(b["state"].shape[0], self.out_dim))

    def _eager(self, b: dict, noise: torch.Tensor) -> dict[str, float]:
        sac = self.sac
        omega = sac.log_omega.exp()
        grads, critic_loss, q_mean, q_max, policy_at_s = self._critic_grads(
            self.critic.params, self.target.params, self.actor.params, b["state"], b["action"], b["reward"],
            b["k"], b["done"], b["next_state"], b.get("next_prior_mu"), b.get("next_prior_logstd"), omega, noise)
        for p, g in zip(self.critic.params, grads):
            p.grad = g
        fused_adam_step(sac.critic_opt)

        grads, actor_loss, d_mean = self._actor_grads(self.critic.params, self.actor.params, b["state"],
                                                      b.get("prior_mu"), b.get("prior_logstd"), omega, policy_at_s)
        for p, g in zip(self.actor.params, grads):
            p.grad = g
        fused_adam_step(sac.actor_opt)

        if self.tune_omega:
            sac.log_omega.grad = -(d_mean - self.delta).reshape(())
            fused_adam_step(sac.omega_opt)
        for target, source in zip(self.target.params, self.critic.params):
            target.lerp_(source, self.tau)
        sac.updates += 1
        return {"critic_loss": float(critic_loss), "actor_loss": float(actor_loss),
                "divergence": float(d_mean), "omega": float(omega), "q": float(q_mean), "q_max": float(q_max)}


class CompiledUpdate(AnalyticUpdate):
    """:class:`AnalyticUpdate` as one ``torch.compile``'d graph (:meth:`_step`): inductor fuses
    the elementwise passes and the optimisers' arithmetic into the passes that produce the
    gradients. The first update compiles (needs a C++ compiler); every batch must then have the
    first one's shapes."""

    name = "compiled"

    def __init__(self, sac: SAC, dtype: torch.dtype = torch.float32, *, fall_back: bool = False):
        super().__init__(sac, dtype)
        for chain in (self.critic, self.target, self.actor):
            chain.compiled = True
        # fall_back: if the first update cannot be compiled (no working C++ toolchain), warn and
        # run the eager analytic update instead (the same numbers); else the error is raised
        self.fall_back, self.fell_back, self._ran = fall_back, False, False
        self._signature = None
        self._adam = None  # (the optimisers' state dicts, their tensors): see _adam_tensors
        self._step_fn = torch.compile(self._step, dynamic=False)

    def _step(self, critic_p, target_p, actor_p, log_omega, critic_adam, actor_adam, omega_adam, hyper,
              state, action, reward, k, done, next_state, prior_mu, prior_logstd, next_prior_mu,
              next_prior_logstd, noise):
        """The whole update, in place: the critic's gradients and Adam step, the target critic's
        step toward it, the actor's gradients (on the updated critic) and Adam step, omega's.
        ``*_adam``: ``(exp_avgs, exp_avg_sqs, steps)``; ``hyper``: (3, 5), each optimiser's
        :func:`_adam_hyper`. Returns (critic loss, actor loss, mean divergence, omega, mean Q, largest Q),
        omega's before its step."""
        omega = log_omega.exp()
        grads, critic_loss, q_mean, q_max, policy_at_s = self._critic_grads(
            critic_p, target_p, actor_p, state, action, reward, k, done, next_state, next_prior_mu,
            next_prior_logstd, omega, noise)
        _adam_inplace(critic_p, grads, *critic_adam, hyper[0])
        # the target follows the updated critic (the actor's step does not change the critic)
        for t, c in zip(target_p, critic_p):
            t.lerp_(c, self.tau)
        grads, actor_loss, d_mean = self._actor_grads(critic_p, actor_p, state, prior_mu, prior_logstd, omega,
                                                      policy_at_s)
        _adam_inplace(actor_p, grads, *actor_adam, hyper[1])
        if self.tune_omega:
            _adam_inplace([log_omega], [-(d_mean - self.delta)], *omega_adam, hyper[2])
        return torch.stack([critic_loss, actor_loss, d_mean, omega, q_mean, q_max])

    def _adam_tensors(self):
        """The three optimisers' state tensors, cached while their state dicts are the same
        objects (``load_state_dict`` replaces them)."""
        sac = self.sac
        opts = (sac.critic_opt, sac.actor_opt, sac.omega_opt)
        if self._adam is None or any(o.state is not d for o, d in zip(opts, self._adam[0])):
            self._adam = ([o.state for o in opts], [_adam_state(o) for o in opts])
        return self._adam[1]

    def _check_batch(self, b: dict) -> None:
        signature = tuple((k, tuple(t.shape), t.stride(), t.dtype) for k, t in b.items() if t is not None)
        if self._signature is None:
            self._signature = signature
        elif signature != self._signature:
            raise ValueError(f"compiled SAC update: the batch changed from {self._signature} to {signature}; "
                             "the compiled update takes batches of one shape")

    @torch.no_grad()
    def __call__(self, b: dict) -> dict[str, float]:
        noise = _draw_noise(b["state"].shape[0], self.out_dim)
        if self.fell_back:
            return self._eager(b, noise)
        try:
            metrics = self._compiled_call(b, noise)
        except Exception as exc:
            if not self.fall_back or self._ran:
                raise
            import warnings

            warnings.warn(f"the compiled SAC update could not be built ({type(exc).__name__}: {exc}); "
                          "running the eager analytic update, which computes the same numbers", stacklevel=2)
            self.fell_back = True
            for chain in (self.critic, self.target, self.actor):
                chain.compiled = False
            return self._eager(b, noise)
        self._ran = True
        return metrics

    def _compiled_call(self, b: dict, noise: torch.Tensor) -> dict[str, float]:
        sac = self.sac
        self._check_batch(b)
        adam = self._adam_tensors()
        opts = (sac.critic_opt, sac.actor_opt, sac.omega_opt)
        # each optimiser's next step number, from its state (what a checkpoint restores)
        hyper = torch.tensor([_adam_hyper(o, int(a[2][0].item()) + 1) for o, a in zip(opts, adam)])
        metrics = self._step_fn(self.critic.params, self.target.params, self.actor.params, sac.log_omega, *adam,
                                hyper, b["state"], b["action"], b["reward"], b["k"], b["done"], b["next_state"],
                                b.get("prior_mu"), b.get("prior_logstd"), b.get("next_prior_mu"),
                                b.get("next_prior_logstd"), noise).tolist()
        sac.updates += 1
        return dict(zip(("critic_loss", "actor_loss", "divergence", "omega", "q", "q_max"), metrics))
