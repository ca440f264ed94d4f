"""Every implementation of the SAC update computes the reference update (nbdi.rl.sac), at the
sizes the experiments run (hidden 256, batch 256, kitchen-sized skills), over several updates
with the log-std clamp active on part of the batch; and the numbers are those that the code
before the implementations were separated gave on the same seed (tests/data/sac_golden.json)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from nbdi.rl.sac import SAC, SACConfig
from nbdi.rl.sac_updates import make_update, resolve_update
from nbdi.skills.model import SkillModel, SkillModelConfig

from conftest import random_batch

GOLDEN = json.loads((Path(__file__).parent / "data" / "sac_golden.json").read_text())["cases"]
STEPS = 4


def skill_model_as_recorded(obs_dim: int, image_shape) -> SkillModel:
    """The default NBDI skill model with the prior the recorded numbers were made with: the
    networks drawn from seed 0 in the order the model drew them then (the LSTM's beta column and
    the termination logit among the others; SkillModel now draws them last)."""
    from torch import nn

    from nbdi.nets import ObsEncoder, mlp

    cfg = SkillModelConfig()
    torch.manual_seed(0)
    dec_obs = ObsEncoder(obs_dim, image_shape, list(cfg.conv_channels), cfg.image_features)
    prior_obs = ObsEncoder(obs_dim, image_shape, list(cfg.conv_channels), cfg.image_features)
    nn.LSTM(dec_obs.out_dim + 9 + 1, cfg.lstm_hidden, num_layers=1, batch_first=True)
    nn.Linear(cfg.lstm_hidden, 2 * cfg.latent_dim)
    mlp(cfg.latent_dim + dec_obs.out_dim, cfg.decoder_hidden, cfg.decoder_layers, 9 + 1)
    prior = mlp(prior_obs.out_dim, cfg.prior_hidden, cfg.prior_layers, 2 * cfg.latent_dim)
    model = SkillModel(cfg, obs_dim, 9, image_shape=image_shape)
    model.prior_obs.load_state_dict(prior_obs.state_dict())
    model.prior.load_state_dict(prior.state_dict())
    return model


def build(case: str, **cfg) -> tuple[SAC, dict]:
    """Pendulum shapes (flat: state 3, action 1) or kitchen shapes (skills: state 60, z 10, the
    default skill model), optionally with 16x16x6 views; every network at its default size."""
    torch.manual_seed(0)
    skills = case.startswith("skill")
    image_shape = (16, 16, 6) if case.endswith("image") else None
    obs_dim, act_dim = (60, 10) if skills else (3, 1)
    model = skill_model_as_recorded(obs_dim, image_shape) if skills else None
    torch.manual_seed(1)
    if image_shape is not None:
        cfg.setdefault("critic_obs", "views")  # recorded with critics that read the views
    sac = SAC(SACConfig(**cfg), obs_dim, act_dim, image_shape, skill_model=model)
    # the log-std clamp active on part of the batch: log-std biases next to its bounds
    with torch.no_grad():
        sac.actor.net[-1].bias[act_dim:].copy_(torch.tensor([2.0 if i % 2 == 0 else -10.0 for i in range(act_dim)]))
    return sac, random_batch(256, obs_dim, act_dim, skills, image_shape)


def run(case: str, steps: int = STEPS, **cfg) -> dict:
    sac, b = build(case, **cfg)
    update = make_update(sac)
    metrics = []
    for step in range(steps):
        torch.manual_seed(10 + step)
        metrics.append(update(b))
    sums = {name: [float(sum(p.detach().double().sum() for p in getattr(sac, name).parameters())),
                   float(sum(p.detach().double().square().sum() for p in getattr(sac, name).parameters()))]
            for name in ("actor", "critic", "critic_target")}
    return {"metrics": metrics, "sums": sums, "omega": sac.omega, "sac": sac}


def assert_same(got: dict, want: dict, rel: float) -> None:
    """The same metrics at every update and the same parameters at the end. The sums of ~10^5
    parameters get an absolute tolerance: Adam moves a weight whose gradient is float rounding
    by a full step of either sign, so a few such weights differ by ~lr between implementations."""
    for step, (m_got, m_want) in enumerate(zip(got["metrics"], want["metrics"], strict=True)):
        for key, value in m_want.items():
            # the largest Q is one element, not a mean over the batch: its rounding is not averaged away
            tol = 1e-5 if key == "q_max" else 1e-6
            assert m_got[key] == pytest.approx(value, rel=rel, abs=tol), f"update {step}: {key}"
    for name, (total, squares) in want["sums"].items():
        assert got["sums"][name][0] == pytest.approx(total, rel=rel, abs=5e-3), f"{name}: sum of parameters"
        assert got["sums"][name][1] == pytest.approx(squares, rel=rel), f"{name}: sum of squares"
    assert got["omega"] == pytest.approx(want["omega"], rel=1e-6)


def assert_same_parameters(a: SAC, b: SAC, steps: int = STEPS) -> None:
    """Parameter by parameter: all but a few weights within 1e-5, none further apart
    than the Adam steps taken could move them (lr per step)."""
    for name in ("actor", "critic", "critic_target"):
        for (pn, p), q in zip(getattr(a, name).named_parameters(), getattr(b, name).parameters(), strict=True):
            diff = (p.detach() - q.detach()).abs()
            assert float(diff.max()) <= 2 * a.cfg.lr * steps, f"{name}.{pn}"
            assert float((diff > 1e-5).float().mean()) < 1e-3, f"{name}.{pn}"


@pytest.mark.parametrize("case", ["flat", "skill"])
def test_every_update_computes_the_reference_and_the_recorded_numbers(case):
    reference = run(case, update="reference")
    assert_same(reference, GOLDEN[f"{case}/reference"], rel=1e-5)
    for name in ("analytic", "compiled"):
        fast = run(case, update=name, precision="fp32")
        assert resolve_update(fast["sac"]) == name
        assert_same(fast, reference, rel=1e-4)
        assert_same_parameters(fast["sac"], reference["sac"])
        assert_same(fast, GOLDEN[f"{case}/{name}"], rel=1e-4)


@pytest.mark.parametrize("case", ["flat_image", "skill_image"])
def test_image_agents_run_the_reference(case):
    sac, _ = build(case)
    assert resolve_update(sac) == "reference"
    assert_same(run(case), GOLDEN[f"{case}/reference"], rel=1e-5)
    with pytest.raises(ValueError, match="vector observations"):
        make_update(build(case, update="analytic")[0])


def test_the_policy_clamp_is_active_in_these_batches():
    """The cases above exercise the clamp's zero gradient: some raw log-stds lie outside it."""
    from nbdi.nets import LOGSTD_MAX, LOGSTD_MIN

    for case in ("flat", "skill"):
        sac, b = build(case)
        raw = sac.actor.net(b["state"]).chunk(2, dim=-1)[1]
        outside = (raw > LOGSTD_MAX) | (raw < LOGSTD_MIN)
        assert 0.05 < float(outside.float().mean()) < 0.95, case
