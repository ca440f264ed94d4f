"""SAC's update with hand-derived backward passes, for vector observations.

The networks here are plain ReLU MLPs and the losses have short closed-form derivatives, so
this module writes the forward passes keeping just the activations the backward needs, and the
backward passes as a few matrix products each: no autograd graph, no weight gradients of the
critic in the actor's pass, no gradient of the inputs where none is needed. It computes the same
update as ``SAC.update``'s autograd path (tested to float precision, with the same random draws)
and fills ``p.grad`` for the same optimisers, so checkpoints, ``SAC.act`` and the rest are
unchanged. On this machine it is about 1.2x autograd's speed; the fp32 matrix products
themselves take most of the remaining time (benchmarks/bench_rl.py).

Derivatives used (per sample, ``B`` the batch size, ``w`` = omega):

* critic: ``L = 1/2 sum_j mean_b (Q_j - y)^2``, so ``dL/dQ_j = (Q_j - y) / B``;
* actor: ``L = mean_b (w D - min_j Q_j(s, u))``, ``u = m + e exp(l)`` (reparameterised);
  the gradient reaches ``u`` through the critic (its weights are not trained by this loss) and
  ``(m, l)`` through ``u`` and ``D``;
* flat SAC, ``u = tanh(x)``: ``D = log pi(u)``, ``dD/dx = 2 tanh(x)`` (the squashing term),
  ``dD/dl = -1`` (the Gaussian's ``-l``; the ``e^2`` term is constant under reparameterisation);
* skill SAC: ``D = KL(N(m, s) || N(m_p, s_p))``, ``dD/dm = (m - m_p) / s_p^2``,
  ``dD/dl = s^2 / s_p^2 - 1``;
* the actor's ``l`` is ``clamp(raw, -10, 2)``: no gradient where the clamp is active.
"""

from __future__ import annotations

import torch
from torch import nn

from ..skills.model import gaussian_kl
from .sac import critic_target, squashed_log_prob

_relu_backward = torch.ops.aten.threshold_backward
LOGSTD_MIN, LOGSTD_MAX = -10.0, 2.0  # GaussianActor's clamp


def supported(sac) -> bool:
    """Vector observations only (the image encoders keep the autograd path)."""
    return sac.actor.obs.conv is None and sac.critic.obs.conv is None


def _linears(seq: nn.Sequential) -> list[nn.Linear]:
    mods = list(seq)
    lin = [m for m in mods if isinstance(m, nn.Linear)]
    relu = [m for m in mods if isinstance(m, nn.ReLU)]
    if len(lin) != len(relu) + 1 or len(lin) + len(relu) != len(mods):
        raise ValueError("the fused SAC update needs an MLP of Linear/ReLU pairs and a final Linear")
    return lin


class _Critic:
    """The twin critic's tensors: first ``(n H, in)`` Linear, ``(n, H, H)`` hidden layers, ``(n, H, 1)`` out."""

    def __init__(self, critic):
        self.n, self.hidden_size = critic.n, critic.hidden_size
        self.first_w, self.first_b = critic.first.weight, critic.first.bias
        self.hidden = [(layer.weight, layer.bias) for layer in critic.hidden]
        self.out_w, self.out_b = critic.out.weight, critic.out.bias
        self.params = [self.first_w, self.first_b, *[t for wb in self.hidden for t in wb], self.out_w, self.out_b]

    def weights(self):
        """The layers' (weight, bias) pairs as the products use them: the first layer as n batched
        (in -> H) products, so that its output is (n, B, H) and contiguous."""
        n, hidden = self.n, self.hidden_size
        first = (self.first_w.view(n, hidden, -1).transpose(1, 2), self.first_b.view(n, 1, hidden))
        return first, self.hidden

    def forward(self, x: torch.Tensor, weights):
        """``x = [s, u]`` (B, in) -> Q (n, B) and the activations [x, h1 (n, B, H), h2, ...]."""
        (w1, b1), hidden = weights
        h = torch.relu(torch.baddbmm(b1, x.expand(self.n, *x.shape), w1))
        acts = [x, h]
        for w, b in hidden:
            h = torch.relu(torch.baddbmm(b, h, w))
            acts.append(h)
        q = torch.baddbmm(self.out_b, h, self.out_w).squeeze(-1)
        return q, acts

    def backward(self, grad_q: torch.Tensor, acts: list, weights, *, params: bool,
                 input_cols: slice | None = None):
        """Back-propagate ``dL/dQ`` (n, B). ``params``: the parameter gradients (in ``params`` order);
        ``input_cols``: also the gradient of those input columns (the action)."""
        (w1, _), hidden = weights
        grads = []
        g = grad_q.unsqueeze(-1)  # (n, B, 1)
        h = acts[-1]
        if params:
            grads += [g.sum(1, keepdim=True), torch.bmm(h.transpose(1, 2), g)]
        g = _relu_backward(g * self.out_w.transpose(1, 2), h, 0)  # (n, B, H): an outer product
        for i in range(len(hidden) - 1, -1, -1):
            w, _ = hidden[i]
            h_prev = acts[i + 1]
            if params:
                grads += [g.sum(1, keepdim=True), torch.bmm(h_prev.transpose(1, 2), g)]
            g = _relu_backward(torch.bmm(g, w.transpose(1, 2)), h_prev, 0)
        x = acts[0]
        n = g.shape[0]
        if params:
            grad_w1 = torch.bmm(g.transpose(1, 2), x.expand(n, *x.shape)).view_as(self.first_w)
            grads += [g.sum(1).view(-1), grad_w1]
        grad_input = None
        if input_cols is not None:
            grad_input = torch.bmm(g, w1[:, input_cols].transpose(1, 2)).sum(0)
        return grads[::-1], grad_input


class _Actor:
    """The policy MLP (Linear/ReLU pairs, then a Linear to (mean, raw log-std))."""

    def __init__(self, actor):
        self.linears = _linears(actor.net)
        self.params = [t for lin in self.linears for t in (lin.weight, lin.bias)]

    def forward(self, x: torch.Tensor):
        acts = [x]
        for lin in self.linears[:-1]:
            x = torch.relu(torch.addmm(lin.bias, x, lin.weight.t()))
            acts.append(x)
        last = self.linears[-1]
        return torch.addmm(last.bias, x, last.weight.t()), acts

    def backward(self, g: torch.Tensor, acts: list) -> list[torch.Tensor]:
        """``g`` = dL/d(output); the parameter gradients in ``params`` order."""
        grads = []
        for i in range(len(self.linears) - 1, -1, -1):
            h = acts[i]  # layer i's input
            grads += [g.sum(0), torch.mm(g.t(), h)]
            if i > 0:
                g = _relu_backward(torch.mm(g, self.linears[i].weight), h, 0)
        return grads[::-1]


class FusedSACUpdate:
    """``__call__(batch)`` does one update of ``sac`` (critic, actor, omega, target) and returns
    the same metrics as ``SAC.update``."""

    def __init__(self, sac):
        if not supported(sac):
            raise ValueError("the fused SAC update supports vector observations only")
        self.sac = sac
        self.critic = _Critic(sac.critic)
        self.target = _Critic(sac.critic_target)
        self.actor = _Actor(sac.actor)
        self.out_dim = self.actor.linears[-1].out_features // 2

    def _policy(self, state: torch.Tensor, keep: bool):
        """A reparameterised sample: (x, mu, logstd, std, noise, raw log-std, activations); ``u`` is
        ``x`` (skills) or ``tanh(x)``."""
        out, acts = self.actor.forward(state)
        mu, raw = out[:, :self.out_dim], out[:, self.out_dim:]
        logstd = raw.clamp(LOGSTD_MIN, LOGSTD_MAX)
        std = logstd.exp()
        noise = torch.randn_like(mu)
        x = torch.addcmul(mu, std, noise)
        return x, mu, logstd, std, noise, raw, (acts if keep else None)

    def _divergence(self, x, mu, logstd, prior_mu, prior_logstd):
        sac = self.sac
        if sac.skills:
            return gaussian_kl(mu, logstd, prior_mu, prior_logstd)
        return squashed_log_prob(mu, logstd, x)

    @torch.no_grad()
    def __call__(self, b: dict) -> dict[str, float]:
        sac = self.sac
        skills = sac.skills
        state, next_state, action = b["state"], b["next_state"], b["action"]
        batch = state.shape[0]
        omega = sac.log_omega.exp()

        # ---- critic: y from the target critic at (s', u' ~ pi(s'))
        x_n, mu_n, ls_n, _, _, _, _ = self._policy(next_state, keep=False)
        d_next = self._divergence(x_n, mu_n, ls_n, b.get("next_prior_mu"), b.get("next_prior_logstd"))
        u_next = x_n if skills else torch.tanh(x_n)
        q_next, _ = self.target.forward(torch.cat([next_state, u_next], dim=-1), self.target.weights())
        y = critic_target(b["reward"], b["k"], b["done"], sac.gamma, q_next.min(0).values, d_next, omega)
        critic_w = self.critic.weights()
        q, acts = self.critic.forward(torch.cat([state, action], dim=-1), critic_w)
        err = q - y
        critic_loss = 0.5 * err.square().mean(-1).sum()
        grads, _ = self.critic.backward(err / batch, acts, critic_w, params=True)
        for p, g in zip(self.critic.params, grads):
            p.grad = g
        sac.critic_opt.step()

        # ---- actor: through the updated critic into u, and through D
        x, mu, logstd, std, noise, raw, actor_acts = self._policy(state, keep=True)
        d = self._divergence(x, mu, logstd, b.get("prior_mu"), b.get("prior_logstd"))
        u = x if skills else torch.tanh(x)
        q_pi, acts = self.critic.forward(torch.cat([state, u], dim=-1), critic_w)
        q_min, j = q_pi.min(0)
        actor_loss = (omega * d - q_min).mean()
        # dL/dQ_j = -1/B on the minimum's member
        grad_q = torch.zeros_like(q_pi).scatter_(0, j.unsqueeze(0), -1.0 / batch)
        _, grad_u = self.critic.backward(grad_q, acts, critic_w, params=False,
                                         input_cols=slice(state.shape[1], None))
        w = omega / batch
        if skills:
            prior_var = (2 * b["prior_logstd"]).exp()
            grad_x = grad_u
            grad_mu = grad_x + w * (mu - b["prior_mu"]) / prior_var
            grad_logstd = grad_x * std * noise + w * (std.square() / prior_var - 1.0)
        else:
            grad_x = grad_u * (1.0 - u.square()) + (2.0 * w) * u
            grad_mu = grad_x
            grad_logstd = grad_x * std * noise - w
        grad_logstd = grad_logstd * ((raw >= LOGSTD_MIN) & (raw <= LOGSTD_MAX))
        grads = self.actor.backward(torch.cat([grad_mu, grad_logstd], dim=-1), actor_acts)
        for p, g in zip(self.actor.params, grads):
            p.grad = g
        sac.actor_opt.step()

        d_mean = d.mean()
        if sac.cfg.tune_omega:
            sac.log_omega.grad = -(d_mean - sac.delta).reshape(())
            sac.omega_opt.step()
        torch._foreach_lerp_(sac._target_params, sac._critic_params, sac.cfg.tau)
        sac.updates += 1
        return {"critic_loss": float(critic_loss), "actor_loss": float(actor_loss),
                "divergence": float(d_mean), "omega": float(omega), "q": float(q.mean())}

