"""bc-sac and iql-sac: the offline policy (nbdi/rl/offline.py) on problems whose answer is known,
and flat SAC that starts from it with a KL penalty to it."""

import json
import math

import numpy as np
import pytest
import torch

from nbdi.data import TrajectoryDataset, save_dataset
from nbdi.rl.offline import OfflineFitConfig, expectile_loss, fit_offline, load_offline_policy

W = np.array([[0.4, -0.3, 0.2]])  # the linear expert a = W s, inside [-1, 1] for |s| <= 1


def _linear_expert_data(path, episodes=40, steps=25, seed=0):
    rng = np.random.default_rng(seed)
    eps = []
    for _ in range(episodes):
        s = rng.uniform(-1, 1, (steps, 3)).astype(np.float32)
        eps.append({"observations": s, "actions": (s @ W.T).astype(np.float32)})
    return save_dataset(TrajectoryDataset.from_episodes(eps), path)


def _mean_action(actor, s):
    with torch.no_grad():
        mu, _ = actor(torch.as_tensor(s, dtype=torch.float32))
    return torch.tanh(mu).numpy()


def test_expectile_loss_by_hand():
    out = expectile_loss(torch.tensor([-2.0, 1.0, 0.0]), 0.7)
    assert out.tolist() == pytest.approx([0.3 * 4.0, 0.7 * 1.0, 0.0])


def test_bc_recovers_a_linear_expert(tmp_path):
    data = _linear_expert_data(tmp_path / "lin.h5")
    out = fit_offline(OfflineFitConfig(data=str(data), steps=1500, eval_every=500), tmp_path / "bc", progress=False)
    actor, meta = load_offline_policy(tmp_path / "bc")
    assert meta["algo"] == "bc" and meta["image_shape"] is None and meta["state_dim"] == 3
    s = np.random.default_rng(9).uniform(-1, 1, (500, 3))
    assert np.abs(_mean_action(actor, s) - s @ W.T).max() < 0.08
    # the policy kept is the candidate with the lowest held-out NLL (BC: unweighted), as logged
    from nbdi.runs import metric_float, read_metrics

    rows = read_metrics(tmp_path / "bc")
    nll = [metric_float(r["val_nll"]) for r in rows]
    assert [int(metric_float(r["step"])) for r in rows] == [500, 1000, 1500]
    assert out["kept_step"] == int(metric_float(rows[int(np.argmin(nll))]["step"]))
    assert out["kept_val_score"] == pytest.approx(min(nll), rel=1e-5)


def test_iql_prefers_the_action_that_ends_the_demonstration(tmp_path):
    """From state 0, half the demonstrations take +0.5 and end at once (IQL's terminal reward);
    the other half take -0.5 and wander 20 more steps. BC's mean sits between the two; IQL's
    advantage weights pull it toward +0.5 (an inverse temperature of 3 instead of the paper's 0.5,
    so that the pull is large next to the optimisation's noise; 64-unit networks, which a 1-d
    problem does not need wider)."""
    eps, final = [], []
    for i in range(40):
        if i % 2:
            eps.append({"observations": np.zeros((1, 1), np.float32), "actions": np.full((1, 1), 0.5, np.float32)})
            final.append({"observations": np.full(1, -1.0, np.float32)})
        else:
            s = np.arange(21, dtype=np.float32)[:, None] / 20.0
            a = np.zeros((21, 1), np.float32)
            a[0] = -0.5
            eps.append({"observations": s, "actions": a})
            final.append({"observations": np.full(1, 2.0, np.float32)})
    data = save_dataset(TrajectoryDataset.from_episodes(eps, final=final), tmp_path / "fork.h5")
    means = {}
    for algo in ("bc", "iql"):
        fit_offline(OfflineFitConfig(data=str(data), algo=algo, steps=2000, eval_every=1000, gamma=0.9,
                                     inverse_temperature=3.0, val_fraction=0.0, hidden=64), tmp_path / algo,
                    progress=False)
        means[algo] = float(_mean_action(load_offline_policy(tmp_path / algo)[0], np.zeros((1, 1)))[0, 0])
    print(means)
    assert abs(means["bc"]) < 0.15
    assert means["iql"] > means["bc"] + 0.2


def test_flat_sac_starts_from_the_offline_policy_and_pays_its_kl(tmp_path, capsys):
    from nbdi.cli import main
    from nbdi.rl.sac import SAC, SACConfig
    from nbdi.rl.sac_updates import resolve_update

    data = _linear_expert_data(tmp_path / "lin.h5")
    assert main(["offline", "fit", "--data", str(data), "--out", str(tmp_path / "bc"), "--steps", "300"]) == 0
    assert json.loads(capsys.readouterr().out)["algo"] == "bc"
    actor, _ = load_offline_policy(tmp_path / "bc")
    s = torch.randn(64, 3)
    unfloored = SAC(SACConfig(prior_min_std=0.0), 3, 1, prior_policy=actor, family="maze")
    mu, ls = unfloored.actor(s)
    pmu, pls = unfloored.prior_dist(s)
    assert torch.equal(mu, pmu) and torch.equal(ls, pls)  # the policy starts as the offline one
    assert float(unfloored.divergence(mu, ls, prior_mu=pmu, prior_logstd=pls).detach().abs().max()) == 0.0
    sac = SAC(SACConfig(), 3, 1, prior_policy=actor, family="maze")
    assert sac.delta == 1.0 and resolve_update(sac) == "reference"  # the maze family's delta; the KL path
    # the default floor (std 0.1) on a prior made as narrow as the head allows (logstd -10): the
    # KL of its own copy is log(0.1 / e^-10) + e^-20 / (2 * 0.01) - 1/2 per dimension, by hand,
    # where without the floor a mean 0.1 away would cost 0.01 / (2 e^-20) = 2.4e6 nats
    with torch.no_grad():
        actor.net[-1].weight[1:].zero_()
        actor.net[-1].bias[1:] = -10.0
    sac = SAC(SACConfig(), 3, 1, prior_policy=actor, family="maze")
    with torch.no_grad():
        mu, ls = sac.actor(s)
        pmu, pls = sac.prior_dist(s)
    assert torch.equal(pmu, mu) and float(ls.max()) == -10.0
    assert torch.allclose(pls, torch.full_like(pls, math.log(0.1)))
    kl = sac.divergence(mu, ls, prior_mu=pmu, prior_logstd=pls).detach()
    assert torch.allclose(kl, torch.full_like(kl, math.log(0.1) + 10 + math.exp(-20) / 0.02 - 0.5))
    kl_moved = sac.divergence(mu + 0.1, ls, prior_mu=pmu, prior_logstd=pls).detach()
    assert torch.allclose(kl_moved - kl, torch.full_like(kl, 0.01 / 0.02))
    # far from the prior the KL is clipped at prior_max_divergence (100 nats), as SPiRL's agent does
    far = sac.divergence(mu + 3.0, ls, prior_mu=pmu, prior_logstd=pls).detach()
    assert torch.equal(far, torch.full_like(far, 100.0))
    unclipped = SAC(SACConfig(prior_max_divergence=None), 3, 1, prior_policy=actor, family="maze")
    assert float(unclipped.divergence(mu + 3.0, ls, prior_mu=pmu, prior_logstd=pls).min()) > 100.0
    # the rollouts' prior outputs (cached in the replay) carry the floor on either backend: the
    # ONNX graph is built from the layers, past PolicyPrior.prior_dist
    from nbdi.rl.executor import RolloutPolicy

    for backend in ("torch", "onnxruntime"):
        _, cached = RolloutPolicy(sac, backend=backend).prior_outputs(s.numpy(), None)
        assert np.allclose(cached, math.log(0.1)), backend
    with pytest.raises(ValueError, match="prior_min_std"):
        SACConfig(prior_min_std=-0.1)
    with pytest.raises(ValueError, match="prior_max_divergence"):
        SACConfig(prior_max_divergence=0.0)
    # end to end on Pendulum (3-d state, 1-d action): the replay caches the prior's outputs
    run = tmp_path / "rl"
    assert main(["rl", "--env", "Pendulum-v1", "--method", "bc-sac", "--offline", str(tmp_path / "bc"),
                 "--steps", "800", "--envs", "2", "--out", str(run), "--set", "learning_starts=400",
                 "--set", "eval_episodes=1", "--set", "log_interval=400", "--set", "sac.batch_size=32"]) == 0
    from nbdi.runs import read_metrics

    last = read_metrics(run)[-1]
    assert int(last["env_steps"]) == 800 and np.isfinite(float(last["divergence"])) and float(last["divergence"]) >= 0
    assert main(["rl", "--env", "Pendulum-v1", "--method", "iql-sac", "--offline", str(tmp_path / "bc"),
                 "--out", str(tmp_path / "x")]) == 2
    assert "a bc policy; method iql-sac needs --algo iql" in capsys.readouterr().err
    assert main(["rl", "--env", "Pendulum-v1", "--method", "bc-sac", "--out", str(tmp_path / "y")]) == 2
    assert "method bc-sac needs --offline RUN" in capsys.readouterr().err
