"""The skill model: known answers on synthetic primitives, padding invariance, modes, runtime API."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from nbdi.cli import main
from nbdi.data import TrajectoryDataset, load_dataset, save_dataset
from nbdi.nets import gaussian_kl
from nbdi.novelty.io import write_labels
from nbdi.novelty.labels import segment, segment_episode, summarise
from nbdi.precision import bf16_lstm_runs
from nbdi.runs import read_metrics
from nbdi.skills.data import SkillData, cumsum_segments, fixed_segments, nbdi_segments
from nbdi.skills.model import SkillModel, SkillModelConfig
from nbdi.skills.train import LoadedSkills, SkillFitConfig, fit_skills, split_segments

from conftest import make_episodes

DIRS = np.array([[1, 0], [0, 1], [-1, 0], [0, -1]], float)


def primitives_dataset(n_episodes=300, seed=0, noise=0.05):
    """Episodes of 2-3 straight motions of random length 5-15 along a corridor; the observation is
    the previous action and the distance to the wall ahead, where the agent turns. The decision
    points are the first steps of every motion after the first. Episodes end 1-4 steps before
    the last wall (at a goal, not at a turn), so every turn is a labelled decision point."""
    rng = np.random.default_rng(seed)
    eps, dps = [], []
    for _ in range(n_episodes):
        prev_a, d_prev = np.zeros(2), -1
        obs, acts, dp = [], [], []
        n_prim = int(rng.integers(2, 4))
        for p in range(n_prim):
            d = int(rng.choice([i for i in range(4) if i != d_prev]))
            d_prev = d
            length = int(rng.integers(5, 16))
            stop = length - int(rng.integers(1, 5)) if p == n_prim - 1 else length
            for j in range(stop):
                a = DIRS[d] + noise * rng.standard_normal(2)
                obs.append(np.r_[prev_a, 0.1 * (length - j)])
                acts.append(a)
                dp.append(j == 0 and p > 0)
                prev_a = a
        eps.append({"observations": np.asarray(obs, np.float32), "actions": np.asarray(acts, np.float32)})
        dps.append(np.asarray(dp))
    return TrajectoryDataset.from_episodes(eps), np.concatenate(dps)


@pytest.fixture(scope="module")
def primitives(tmp_path_factory):
    root = tmp_path_factory.mktemp("prim")
    ds, dp = primitives_dataset()
    data = save_dataset(ds, root / "prim.h5")
    novelty = dp.astype(float)  # a perfect novelty signal: 1 at the switches
    seg = segment(novelty, ds.starts, ds.lengths, 0.5, 30)
    labels = write_labels(root / "labels.h5", novelty, ds.starts, ds.lengths, seg,
                          summarise(seg, 0.5, None, 30, "state_action", "threshold"))
    return data, labels, root


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_termination_at_switches_and_action_reconstruction(primitives, precision):
    data, labels, root = primitives
    # vector data: the kitchen preset, alpha = 5e-4; bf16 autocast must learn as well as fp32
    cfg = SkillFitConfig(data=str(data), labels=str(labels), epochs=5, steps_per_epoch=150,
                         model=SkillModelConfig(precision=precision))
    if precision == "bf16" and not bf16_lstm_runs():  # an AVX2-only CPU: a clear error instead
        with pytest.raises(ValueError, match="precision=bf16: this CPU's oneDNN cannot run the skill model's LSTM"):
            fit_skills(cfg, root / f"nbdi_{precision}", progress=False)
        pytest.skip("this CPU's oneDNN has no bf16 LSTM (no AVX-512)")
    s = fit_skills(cfg, root / f"nbdi_{precision}", progress=False)
    assert s["val_termination_f1"] >= 0.8
    # per-dimension MSE; the action noise alone is 0.0025, predicting from the state alone ~0.027
    assert s["val_action_mse"] < 0.01
    # the runtime API: closed-loop decoding, batched over "environments"
    skills = LoadedSkills.load(root / f"nbdi_{precision}")
    assert skills.model.cfg.precision == precision
    ds = TrajectoryDataset.from_episodes([primitives_dataset(1, seed=5)[0].episode(0)])
    obs = ds["observations"]
    mu, logstd = skills.prior(obs[:4])
    assert mu.shape == (4, skills.latent_dim) and logstd.shape == (4, skills.latent_dim)
    a, p = skills.act(mu, obs[:4])
    assert a.shape == (4, 2) and p.shape == (4,) and ((p >= 0) & (p <= 1)).all()


def test_spirl_mode_ignores_labels(primitives, tmp_path):
    data, labels, root = primitives
    base = dict(data=str(data), mode="spirl", epochs=1, steps_per_epoch=20, preset="none")
    a = fit_skills(SkillFitConfig(labels=str(labels), **base), tmp_path / "a", progress=False)
    b = fit_skills(SkillFitConfig(labels="", **base), tmp_path / "b", progress=False)
    assert a["best_val_loss"] == b["best_val_loss"] and a["horizon"] == 10
    assert "val_termination_f1" not in a
    sk = LoadedSkills.load(tmp_path / "a")
    assert sk.horizon == 10 and not sk.model.termination
    _, p = sk.act(np.zeros((3, sk.latent_dim)), np.zeros((3, 3)))
    assert (p == 0).all()


def test_alpha_from_preset_unless_set(primitives, tmp_path):
    """The KL weight comes from the preset (vector data: kitchen, 5e-4) unless the user sets one,
    even a value equal to another preset's (the maze's 1e-2)."""
    data = primitives[0]
    base = {"data": str(data), "mode": "spirl", "epochs": 1, "steps_per_epoch": 2}
    for name, kw, alpha in [("auto", {}, 5e-4), ("set", {"model": SkillModelConfig(alpha=1e-2)}, 1e-2),
                            ("none", {"preset": "none"}, 1e-2), ("stack", {"preset": "stacking"}, 1e-4)]:
        fit_skills(SkillFitConfig(**base, **kw), tmp_path / name, progress=False)
        assert LoadedSkills.load(tmp_path / name).model.cfg.alpha == alpha, name
    with pytest.raises(ValueError, match="preset"):
        fit_skills(SkillFitConfig(**base, preset="lab"), tmp_path / "bad", progress=False)
    from nbdi.cli import main

    assert main(["skills", "fit", "--data", str(data), "--mode", "spirl", "--out", str(tmp_path / "cli"),
                 "--set", "epochs=1", "--set", "steps_per_epoch=2", "--set", "model.alpha=0.01"]) == 0
    assert LoadedSkills.load(tmp_path / "cli").model.cfg.alpha == 0.01


def _batch(lengths, h, state_dim=3, action_dim=2, seed=0, pad_value=0.0):
    g = torch.Generator().manual_seed(seed)
    b = len(lengths)
    lengths = torch.as_tensor(lengths)
    mask = torch.arange(h)[None] < lengths[:, None]
    state = torch.randn(b, h, state_dim, generator=g)
    action = torch.randn(b, h, action_dim, generator=g)
    beta = (torch.rand(b, h, generator=g) > 0.8).float()
    for x in (state, action):
        x[~mask] = pad_value
    beta[~mask] = pad_value
    return {"state": state, "action": action, "beta": beta * mask, "mask": mask, "lengths": lengths}


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_padding_never_changes_the_loss(precision):
    if precision == "bf16" and not bf16_lstm_runs():
        pytest.skip("this CPU's oneDNN has no bf16 LSTM (no AVX-512)")
    torch.manual_seed(0)
    model = SkillModel(SkillModelConfig(precision=precision), 3, 2, termination=True)
    short = _batch([3, 5, 2], 5)
    longer = {k: v.clone() for k, v in short.items()}
    # pad to H = 9 with garbage in the padding
    for k in ("state", "action", "beta"):
        v = short[k]
        pad = torch.full((v.shape[0], 4, *v.shape[2:]), 123.0)
        longer[k] = torch.cat([v, pad], dim=1)
    longer["mask"] = torch.cat([short["mask"], torch.zeros(3, 4, dtype=torch.bool)], dim=1)
    a, b = model.losses(short, sample=False), model.losses(longer, sample=False)
    for k in ("loss", "rec", "kl", "prior", "termination"):
        assert torch.allclose(a[k], b[k], atol=1e-6), k


def test_precision_names():
    from nbdi.precision import resolve_precision

    assert resolve_precision("fp32") == "fp32" and resolve_precision("auto") in ("fp32", "bf16")
    with pytest.raises(ValueError, match="precision: expected one of auto, fp32, bf16, found 'fp16'"):
        resolve_precision("fp16")


def test_segments_by_hand():
    dp = np.array([0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0], bool)
    rows, k, ended = nbdi_segments(dp, np.array([0, 10]), np.array([10, 4]), 3)
    assert k.tolist() == [2, 1, 3, 3, 2, 1, 3, 3, 2, 1, 1, 3, 2, 1]
    assert ended.astype(int).tolist() == [1, 1, 0, 0, 1, 1, 0, 0, 0, 0, 1, 0, 0, 0]
    # without the segments the episode's end cuts short (rows 8, 9, 12, 13)
    rows, k, ended = nbdi_segments(dp, np.array([0, 10]), np.array([10, 4]), 3, end_cut=False)
    assert rows.tolist() == [0, 1, 2, 3, 4, 5, 6, 7, 10, 11] and k.tolist() == [2, 1, 3, 3, 2, 1, 3, 3, 1, 3]
    rows, k, ended = fixed_segments(np.array([0, 10]), np.array([10, 4]), 5)
    assert rows.tolist() == [0, 1, 2, 3, 4, 5] and (k == 5).all() and not ended.any()


def test_cumsum_segments_start_at_every_row():
    # one episode of 7 unit novelties, threshold 2.5: from every row the sum reaches it on the 3rd step,
    # unless fewer steps are left; the sum ending on the episode's last step is no label (as segment_episode)
    rows, k, ended = cumsum_segments(np.ones(7), np.array([0]), np.array([7]), 2.5, 30)
    assert rows.tolist() == list(range(7)) and k.tolist() == [3, 3, 3, 3, 3, 2, 1]
    assert ended.astype(int).tolist() == [1, 1, 1, 1, 0, 0, 0]
    rows, k, ended = cumsum_segments(np.ones(7), np.array([0]), np.array([7]), 2.5, 30, end_cut=False)
    assert rows.tolist() == [0, 1, 2, 3]
    # against the labelling rule itself, applied from each row: its first skill is that row's segment
    rng = np.random.default_rng(3)
    lengths = rng.integers(5, 80, size=12)
    starts = np.r_[0, np.cumsum(lengths)[:-1]]
    nov = rng.lognormal(-1.0, 1.0, size=int(lengths.sum()))
    nov[starts + lengths - 1] = np.nan  # the last step of an episode has no successor
    for h in (4, 30):
        rows, k, ended = cumsum_segments(nov, starts, lengths, 1.3, h)
        for s, n in zip(starts, lengths):
            for r in range(s, s + n):
                _, ln, _, _, by_rule = segment_episode(nov[r:s + n], 1.3, h, "cumsum")
                assert (k[r], ended[r]) == (ln[0], by_rule[0])


def test_a_cumsum_fit_trains_on_a_segment_per_start(primitives):
    data, _, root = primitives
    ds = load_dataset(data)
    novelty = np.abs(np.random.default_rng(0).standard_normal(ds.num_transitions))
    seg = segment(novelty, ds.starts, ds.lengths, 2.0, 30, "cumsum")
    labels = write_labels(root / "labels_cumsum.h5", novelty, ds.starts, ds.lengths, seg,
                          summarise(seg, 2.0, None, 30, "state_action", "cumsum"))
    cfg = SkillFitConfig(data=str(data), labels=str(labels))
    (train_rows, train_k, train_ended), _ = split_segments(cfg, ds, 30, np.arange(ds.num_episodes))
    assert len(train_rows) == ds.num_transitions  # not only the labelled skills' starts
    at = ds.starts[np.concatenate([np.full(len(st), e) for e, st in enumerate(seg.skill_starts)])]
    at = at + np.concatenate(seg.skill_starts)
    assert len(at) < ds.num_transitions / 2
    assert train_k[at].tolist() == np.concatenate(seg.skill_lengths).tolist()
    assert train_ended[at].tolist() == np.concatenate(seg.ended_by_rule).tolist()


def test_gaussian_kl_against_monte_carlo():
    g = torch.Generator().manual_seed(1)
    mu_q, ls_q = torch.randn(4, generator=g), 0.3 * torch.randn(4, generator=g)
    mu_p, ls_p = torch.randn(4, generator=g), 0.3 * torch.randn(4, generator=g)
    x = mu_q + ls_q.exp() * torch.randn(200_000, 4, generator=g)
    logq = (-0.5 * ((x - mu_q) / ls_q.exp()) ** 2 - ls_q).sum(-1)
    logp = (-0.5 * ((x - mu_p) / ls_p.exp()) ** 2 - ls_p).sum(-1)
    assert float(gaussian_kl(mu_q, ls_q, mu_p, ls_p)) == pytest.approx(float((logq - logp).mean()), rel=0.02)


def test_fit_command_and_errors(primitives, tmp_path, capsys):
    data, labels, root = primitives
    assert main(["skills", "fit", "--data", str(data), "--labels", str(labels), "--out", str(tmp_path / "r"),
                 "--epochs", "1", "--set", "steps_per_epoch=10"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["mode"] == "nbdi" and s["horizon"] == 30 and s["epochs"] == 1
    assert (tmp_path / "r" / "plots" / "loss.png").exists()
    # resume with more epochs continues where it stopped
    assert main(["skills", "fit", "--data", str(data), "--labels", str(labels), "--out", str(tmp_path / "r"),
                 "--epochs", "2", "--set", "steps_per_epoch=10", "--resume"]) == 0
    assert json.loads(capsys.readouterr().out)["epochs"] == 2
    from nbdi.runs import read_metrics

    assert [r["epoch"] for r in read_metrics(tmp_path / "r")] == ["1", "2"]
    assert main(["skills", "fit", "--data", str(data), "--out", str(tmp_path / "q")]) == 2
    assert "nbdi mode needs --labels" in capsys.readouterr().err
    other = save_dataset(TrajectoryDataset.from_episodes([{"observations": np.zeros((5, 3), np.float32),
                                                          "actions": np.zeros((5, 2), np.float32)}]),
                         tmp_path / "o.h5")
    assert main(["skills", "fit", "--data", str(other), "--labels", str(labels), "--out", str(tmp_path / "w")]) == 2
    assert "labels made from another dataset" in capsys.readouterr().err


def _skill_run_for_pendulum(path, termination_bias: float, mode: str = "nbdi"):
    """A skill run folder as `nbdi skills fit` writes it, for Pendulum-v1 (3-d state, 1-d action),
    whose termination head's output is pinned by its last bias (weights zeroed)."""
    from nbdi.data.preprocess import Normaliser

    h = 30 if mode == "nbdi" else 10
    model = SkillModel(SkillModelConfig(), 3, 1, termination=mode == "nbdi")
    if mode == "nbdi":
        last = model.termination_net[-1]
        with torch.no_grad():
            last.weight[-1].zero_()
            last.bias[-1] = termination_bias
    meta = {"state_dim": 3, "action_dim": 1, "termination": mode == "nbdi", "image_shape": None,
            "uses_images": False, "frame_stack": 2, "horizon": h, "mode": mode, "data": "", "labels": ""}
    (path / "checkpoints").mkdir(parents=True)
    torch.save({"model": model.state_dict(), "model_cfg": dataclasses.asdict(SkillModelConfig()),
                "normaliser": Normaliser(np.zeros(3, np.float32), np.ones(3, np.float32)).state_dict(),
                "meta": meta}, path / "checkpoints" / "best.pt")
    return path


@pytest.mark.parametrize("bias,termination,mean_len", [(20.0, "threshold", 1.0), (-20.0, "threshold", 200 / 7),
                                                        (20.0, "never", 200 / 7)])
def test_probe_counts_skill_lengths_and_termination_rate(tmp_path, bias, termination, mean_len):
    """Pendulum episodes are 200 steps: a head that always fires gives 200 one-step skills per
    episode; one that never fires (or is switched off) gives 6 skills of H = 30 and one of 20."""
    from nbdi.analysis.skill_probe import ProbeConfig, probe_skills

    run = _skill_run_for_pendulum(tmp_path / "sk", bias)
    cfg = ProbeConfig(skills=str(run), env="Pendulum-v1", episodes=3, envs=2, termination=termination)
    s = probe_skills(cfg, tmp_path / "probe", progress=False)
    assert s["episodes"] == 3
    assert s["skill_len_mean"] == pytest.approx(mean_len)
    assert s["skills_executed"] == (600 if mean_len == 1 else 21)
    assert s["termination_rate"] == (1.0 if mean_len == 1 else 0.0)
    assert s["skill_frac_short"] == pytest.approx(1.0 if mean_len == 1 else 1 / 7)
    assert all(v == s["termination_rate"] for v in s["termination_rate_by_step"].values())
    assert np.isfinite(s["return_mean"]) and s["return_mean"] < 0  # Pendulum costs
    assert len(read_metrics(tmp_path / "probe")) == 3
    assert (tmp_path / "probe" / "plots" / "probe.png").stat().st_size > 0
    assert json.loads((tmp_path / "probe" / "probe.json").read_text())["episodes"] == 3


def test_probe_min_skill_length(tmp_path):
    """A head that always fires, held back for 3 steps: 66 skills of 3 steps and one of 2 (the
    time limit) per 200-step Pendulum episode."""
    from nbdi.analysis.skill_probe import ProbeConfig, probe_skills

    run = _skill_run_for_pendulum(tmp_path / "sk", 20.0)
    s = probe_skills(ProbeConfig(skills=str(run), env="Pendulum-v1", episodes=1, envs=1, min_skill_length=3),
                     tmp_path / "probe", progress=False)
    assert s["skills_executed"] == 67 and s["skill_len_mean"] == pytest.approx(200 / 67)


def test_probe_command_and_errors(tmp_path, capsys):
    run = _skill_run_for_pendulum(tmp_path / "sk", -20.0, mode="spirl")
    assert main(["skills", "probe", "--skills", str(run), "--env", "Pendulum-v1", "--episodes", "2",
                 "--envs", "2", "--out", str(tmp_path / "p")]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["mode"] == "spirl" and out["skill_len_mean"] == pytest.approx(10.0)  # 200 = 20 x H
    # every mode name survives the command line's YAML parsing of --set values
    firing = _skill_run_for_pendulum(tmp_path / "fires", 20.0)
    for mode, mean_len in (("never", 200 / 7), ("sample", 1.0), ("threshold", 1.0)):
        assert main(["skills", "probe", "--skills", str(firing), "--env", "Pendulum-v1", "--episodes", "1",
                     "--envs", "1", "--termination", mode]) == 0
        assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["skill_len_mean"] == \
            pytest.approx(mean_len), mode
    assert main(["skills", "probe", "--skills", str(run), "--env", "MountainCarContinuous-v0",
                 "--out", str(tmp_path / "q")]) == 2
    assert "reads states of size 3, the environment gives 2" in capsys.readouterr().err


@pytest.mark.parametrize("backend", ["torch", "onnxruntime"])
@pytest.mark.parametrize("termination, image_shape, head", [
    (True, (16, 16, 6), "separate"), (False, (16, 16, 6), "separate"), (True, None, "separate"),
    (True, None, "shared"), (True, (16, 16, 6), "shared")])
def test_skill_executor_equals_decode(termination, image_shape, head, backend):
    """The rollouts' frozen executor gives the model's decode (actions and termination
    probabilities), with and without views and a termination head: exactly on torch, up to float
    rounding on ONNX Runtime (other kernels)."""
    from nbdi.rl.executor import make_skill_executor

    torch.manual_seed(0)
    model = SkillModel(SkillModelConfig(conv_channels=[4, 8], termination_head=head), 4, 2,
                       termination=termination, image_shape=image_shape).eval()
    rng = np.random.default_rng(0)
    z = rng.standard_normal((8, model.cfg.latent_dim)).astype(np.float32)
    state = rng.standard_normal((8, 4)).astype(np.float32)
    view = rng.integers(0, 256, (8, *image_shape), dtype=np.uint8) if image_shape else None
    executor = make_skill_executor(model, backend)
    assert executor.backend == backend
    actions, p_end = executor(z, state, view)
    with torch.no_grad():
        ref_a, ref_logit = model.decode(torch.from_numpy(z), torch.from_numpy(state),
                                        torch.from_numpy(view) if image_shape else None)
    same = np.testing.assert_array_equal if backend == "torch" else \
        (lambda x, y: np.testing.assert_allclose(x, y, rtol=0, atol=1e-5))
    assert actions.shape == (8, 2) and actions.dtype == np.float32 and p_end.dtype == np.float32
    same(actions, ref_a.numpy())
    if termination:
        same(p_end, torch.sigmoid(ref_logit).numpy())
    else:
        np.testing.assert_array_equal(p_end, np.zeros(8, np.float32))
    # a one-row batch too (the ONNX graph's batch dimension is free)
    a1, _ = executor(z[:1], state[:1], view[:1] if image_shape else None)
    np.testing.assert_allclose(a1, ref_a.numpy()[:1], rtol=0, atol=1e-5)


def test_make_skill_executor_backends():
    from torch import nn

    from nbdi.rl.executor import OnnxSkillExecutor, SkillExecutor, make_skill_executor

    model = SkillModel(SkillModelConfig(conv_channels=[4, 8]), 4, 2, image_shape=(16, 16, 3)).eval()
    assert type(make_skill_executor(model, "torch")) is SkillExecutor
    assert type(make_skill_executor(model, "auto")) is OnnxSkillExecutor
    assert type(make_skill_executor(model, "onnxruntime")) is OnnxSkillExecutor
    with pytest.raises(ValueError, match="executor must be one of"):
        make_skill_executor(model, "tensorrt")
    # a layer without an ONNX translation: auto falls back to torch, onnxruntime says which layer
    model.decoder[1] = nn.Tanh()
    assert type(make_skill_executor(model, "auto")) is SkillExecutor
    with pytest.raises(ValueError, match="decoder.1: layer Tanh"):
        make_skill_executor(model, "onnxruntime")


def test_direct_sequential_equals_modules():
    """DirectSequential (module-free forward) gives nn.Sequential's outputs and gradients."""
    from torch import nn

    from nbdi.nets import DirectSequential

    torch.manual_seed(0)
    layers = [nn.Conv2d(3, 4, 4, stride=2, padding=1), nn.ReLU(), nn.Flatten(), nn.Linear(64, 5), nn.Tanh()]
    direct, plain = DirectSequential(*layers), nn.Sequential(*layers)
    x = torch.randn(2, 3, 8, 8, requires_grad=True)
    out = direct(x)
    g_direct = torch.autograd.grad(out.square().sum(), [x, *direct.parameters()])
    ref = plain(x)
    g_plain = torch.autograd.grad(ref.square().sum(), [x, *plain.parameters()])
    assert torch.equal(out, ref)
    assert all(torch.equal(a, b) for a, b in zip(g_direct, g_plain))
    assert list(direct.state_dict()) == list(plain.state_dict())
    with torch.no_grad():  # in-place ReLUs without autograd, and the frozen form: the same numbers
        assert torch.equal(direct(x), ref) and torch.equal(direct.frozen()(x), ref)
        leading = DirectSequential(nn.ReLU(), nn.Linear(3, 2))
        y = torch.randn(4, 3)
        y0 = y.clone()
        leading.frozen()(y)
        assert torch.equal(y, y0)  # a leading ReLU never writes into the caller's input
        DirectSequential(nn.Flatten(), nn.ReLU()).frozen()(y)
        assert torch.equal(y, y0)  # nor into a view of it


def _segment_batch(rng: np.random.Generator, state_dim: int, action_dim: int, beta_rate: float) -> dict:
    """A padded batch of 6 segments of 1-10 steps (as skills.data builds them)."""
    lengths = torch.as_tensor([10, 1, 4, 10, 7, 2])
    mask = torch.arange(10)[None] < lengths[:, None]
    beta = torch.from_numpy(rng.random((6, 10)) < beta_rate) & mask
    return {"state": torch.from_numpy(rng.standard_normal((6, 10, state_dim)).astype(np.float32)),
            "action": torch.from_numpy(rng.standard_normal((6, 10, action_dim)).astype(np.float32)),
            "beta": beta, "mask": mask, "lengths": lengths}


def test_nbdi_model_without_decision_points_trains_as_spirl():
    """The kitchen ladder's rung 2 against rung 1 (docs/skills.md): with every label 0, NBDI's
    model (default, separate termination head) is SPiRL's up to the termination input, so from
    the same weights its reconstruction, KLs and the gradients of the posterior, the action
    decoder and the prior equal SPiRL's. With decision points the termination loss still gives
    none of them any gradient. A termination logit on the decoder's trunk (``shared``, the
    reference code's choice that cost the kitchen's subtasks) fails both."""
    torch.manual_seed(0)
    cfg = SkillModelConfig(prior_layers=2, decoder_layers=2, precision="fp32")
    spirl = SkillModel(cfg, 4, 3, termination=False)
    batch = _segment_batch(np.random.default_rng(0), 4, 3, beta_rate=0.0)

    def grads(model: SkillModel, batch: dict, term_only: bool = False) -> dict:
        model.zero_grad()
        torch.manual_seed(1)  # the posterior sample
        out = model.losses(batch)
        (out["termination"] if term_only else out["loss"]).backward()
        named = {n: p.grad.clone() if p.grad is not None else torch.zeros_like(p)
                 for n, p in model.named_parameters() if not n.startswith("termination_net")}
        return out, named

    ref, ref_grads = grads(spirl, batch)
    for head in ("separate", "shared"):
        nbdi = SkillModel(dataclasses.replace(cfg, termination_head=head), 4, 3, termination=True)
        with torch.no_grad():  # SPiRL's weights; the beta input column of the LSTM is extra
            for n, p in spirl.named_parameters():
                q = nbdi.get_parameter(n)
                if n.startswith("lstm.weight_ih"):
                    q[:, :-1] = p
                else:
                    q[tuple(slice(0, k) for k in p.shape)] = p
        out, got = grads(nbdi, batch)
        same = all(torch.allclose(out[k], ref[k], atol=1e-6) for k in ("rec", "kl", "prior"))
        same_grads = all(torch.allclose(got[n][tuple(slice(0, k) for k in g.shape)], g, atol=1e-6)
                         for n, g in ref_grads.items() if not n.startswith("lstm.weight_ih"))
        assert (same and same_grads) == (head == "separate"), head
        # with decision points, the termination loss alone trains its own head and nothing else
        _, term = grads(nbdi, _segment_batch(np.random.default_rng(1), 4, 3, beta_rate=0.2), term_only=True)
        reach = sum(float(g.abs().sum()) for g in term.values())
        assert (reach == 0) == (head == "separate"), (head, reach)
        if head == "separate":
            assert float(nbdi.termination_net[0].weight.grad.abs().sum()) > 0


def test_rung_two_fits_exactly_as_spirl(primitives, tmp_path):
    """The kitchen ladder's rung 2 end to end: `nbdi skills fit --mode nbdi` with no decision point
    (every label 0) and SPiRL's segments (``end_cut_segments: false``) trains exactly as
    ``--mode spirl`` from the same seed: the same held-out numbers every epoch and the same
    posterior, decoder and prior weights at the end. Only the termination head is extra."""
    from nbdi.novelty.labels import segment, summarise
    from nbdi.skills.train import LoadedSkills

    data, _, root = primitives
    from nbdi.data import load_dataset

    d = load_dataset(data)
    none = np.zeros(int(d.lengths.sum()))
    seg = segment(none, d.starts, d.lengths, 0.5, 10)
    labels = write_labels(tmp_path / "none.h5", none, d.starts, d.lengths, seg,
                          summarise(seg, 0.5, None, 10, "state_action", "threshold"))
    common = dict(data=str(data), epochs=2, steps_per_epoch=20, max_skill_length=10, seed=5,
                  model=SkillModelConfig(precision="fp32"))
    fit_skills(SkillFitConfig(mode="spirl", **common), tmp_path / "spirl", progress=False)
    fit_skills(SkillFitConfig(mode="nbdi", labels=str(labels), end_cut_segments=False, **common),
               tmp_path / "nbdi", progress=False)
    from nbdi.runs import read_metrics

    for a, b in zip(read_metrics(tmp_path / "spirl"), read_metrics(tmp_path / "nbdi")):
        for k in ("train_rec", "train_kl", "train_prior", "val_rec", "val_kl", "val_prior", "val_action_mse"):
            assert a[k] == b[k], (k, a[k], b[k])
    spirl, nbdi = LoadedSkills.load(tmp_path / "spirl").model, LoadedSkills.load(tmp_path / "nbdi").model
    theirs = dict(nbdi.named_parameters())
    for name, p in spirl.named_parameters():
        q = theirs[name][:, :-1] if name == "lstm.weight_ih_l0" else theirs[name]
        assert torch.equal(p, q), name


def test_termination_heads_and_old_checkpoints():
    """``detached``: the logit on the decoder's last layer, trained on its own row only; the
    outputs are the decoder's either way. Checkpoints saved before ``termination_head`` load with
    the head they were trained with; a bad name is an error that lists the choices."""
    torch.manual_seed(0)
    model = SkillModel(SkillModelConfig(termination_head="detached", prior_layers=2, decoder_layers=2), 4, 3)
    x = torch.randn(7, model.cfg.latent_dim + 4)
    torch.testing.assert_close(model._decode_flat(x), model.decoder(x))
    model._decode_flat(x)[:, 3].sum().backward()  # the termination logit alone
    last = model.decoder[-1]
    trunk = sum(float(p.grad.abs().sum()) for layer in list(model.decoder)[:-1] for p in layer.parameters())
    assert float(last.weight.grad[3].abs().sum()) > 0 and float(last.weight.grad[:3].abs().sum()) == 0
    assert trunk == 0
    old = dataclasses.asdict(SkillModelConfig())
    del old["termination_head"], old["termination_hidden"], old["termination_layers"]
    assert SkillModelConfig.from_saved(old).termination_head == "shared"
    assert SkillModelConfig.from_saved({**old, "termination_detached": True}).termination_head == "detached"
    with pytest.raises(ValueError, match="model.termination_head: expected one of separate, shared, detached"):
        SkillModelConfig(termination_head="both")


def test_action_gain_recovers_a_known_shrinkage():
    """Decoded = 0.9 x recorded (+ independent noise) gives gain 1/0.9; a dimension that never
    moves, or one the decoder ignores (slope ~0), keeps gain 1."""
    from nbdi.skills.calibration import action_gain

    rng = np.random.default_rng(0)
    rec = rng.standard_normal((20000, 4))
    rec[:, 2] = 0.0
    dec = 0.9 * rec + 0.05 * rng.standard_normal(rec.shape)
    dec[:, 3] = 0.01 * rng.standard_normal(len(rec))
    gain, slope = action_gain(dec, rec)
    assert gain[:2] == pytest.approx([1 / 0.9, 1 / 0.9], rel=2e-3)
    assert slope[:2] == pytest.approx([0.9, 0.9], rel=2e-3)
    assert gain[2] == 1.0 and gain[3] == 1.0
    with pytest.raises(ValueError, match="both be"):
        action_gain(dec[:, :3], rec)


@pytest.mark.parametrize("head", ["separate", "shared"])
def test_folded_gain_scales_actions_only(head):
    from nbdi.skills.calibration import fold_action_gain

    model = SkillModel(SkillModelConfig(termination_head=head), 5, 3, termination=True).eval()
    z, s = torch.randn(7, 10), torch.randn(7, 5)
    with torch.no_grad():
        a0, l0 = model.decode(z, s)
        fold_action_gain(model, np.array([1.1, 0.5, 1.0]))
        a1, l1 = model.decode(z, s)
    assert torch.allclose(a1, a0 * torch.tensor([1.1, 0.5, 1.0]), atol=1e-6)
    assert torch.equal(l1, l0)  # the termination logit is not an action
    with pytest.raises(ValueError, match="3 action dimensions"):
        fold_action_gain(model, np.ones(2))


def test_calibrate_command_finds_a_shrunk_decoder(primitives, tmp_path, capsys):
    """A fitted model, and the same model with its decoder's actions scaled by 0.8: the second's
    calibrated gain is the first's / 0.8, and both load to the same calibrated actions."""
    import shutil

    from nbdi.skills.calibration import fold_action_gain

    data = primitives[0]
    fit_skills(SkillFitConfig(data=str(data), mode="spirl", epochs=1, steps_per_epoch=150), tmp_path / "a",
               progress=False)
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    ck = torch.load(tmp_path / "b" / "checkpoints" / "best.pt", weights_only=False)
    shrunk = LoadedSkills.load(tmp_path / "a").model
    fold_action_gain(shrunk, np.full(2, 0.8))
    ck["model"] = shrunk.state_dict()
    torch.save(ck, tmp_path / "b" / "checkpoints" / "best.pt")
    gains = []
    for name in ("a", "b"):
        assert main(["skills", "calibrate", str(tmp_path / name)]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["held_out_steps"] > 0 and out["action_mse_raw"] > 0
        gains.append(np.array(out["action_gain"]))
    # 0.8 apart up to float rounding: the folded gain changes the decoder's float32 sums, and on an
    # AVX-512 machine (oneDNN's wider kernels) the two fits' gains differ from the exact ratio by 4e-4
    assert gains[1] == pytest.approx(gains[0] / 0.8, rel=2e-3)
    z, obs = np.random.default_rng(1).standard_normal((6, 10)), np.random.default_rng(2).standard_normal((6, 3))
    act = {name: LoadedSkills.load(tmp_path / name).act(z, obs)[0] for name in ("a", "b")}
    raw = LoadedSkills.load(tmp_path / "a", calibrated=False).act(z, obs)[0]
    assert act["a"] == pytest.approx(act["b"], rel=2e-3, abs=1e-5)  # (the gains' rounding, above)
    assert act["a"] == pytest.approx(raw * gains[0], abs=1e-5)
    assert LoadedSkills.load(tmp_path / "a").meta["action_gain"] == pytest.approx(gains[0].tolist())
    # --remove restores the raw decoder; a broken file is named in the error
    assert main(["skills", "calibrate", str(tmp_path / "a"), "--remove"]) == 0
    assert LoadedSkills.load(tmp_path / "a").act(z, obs)[0] == pytest.approx(raw, abs=1e-6)
    (tmp_path / "b" / "calibration.json").write_text('{"action_gain": [1.0]}')
    with pytest.raises(ValueError, match="calibration.json: action_gain must be 2 finite numbers"):
        LoadedSkills.load(tmp_path / "b")
    # a calibration belongs to its checkpoint: another best.pt is refused, a fit that writes a
    # new best.pt drops the old calibration, and `calibrate: true` fits one at the end
    assert main(["skills", "calibrate", str(tmp_path / "b")]) == 0
    torch.save(dict(ck, note="resaved"), tmp_path / "b" / "checkpoints" / "best.pt")  # another file
    with pytest.raises(ValueError, match="fitted on another checkpoint"):
        LoadedSkills.load(tmp_path / "b")
    assert main(["skills", "calibrate", str(tmp_path / "a")]) == 0
    capsys.readouterr()
    s = fit_skills(SkillFitConfig(data=str(data), mode="spirl", epochs=1, steps_per_epoch=150), tmp_path / "a",
                   overwrite=True, progress=False)
    assert not (tmp_path / "a" / "calibration.json").exists() and "action_gain" not in s
    s = fit_skills(SkillFitConfig(data=str(data), mode="spirl", epochs=1, steps_per_epoch=150, calibrate=True),
                   tmp_path / "c", progress=False)
    assert s["action_gain"] == pytest.approx(gains[0], abs=1e-4)  # the same fit as "a"
    assert LoadedSkills.load(tmp_path / "c").meta["action_gain"] == pytest.approx(gains[0], abs=1e-4)


def test_kept_checkpoint_and_its_held_out_figures(primitives, tmp_path):
    """``checkpoint: last`` keeps the final epoch in best.pt (the model RL loads), ``checkpoint:
    loss`` the epoch of the lowest held-out loss; either way the summary's held-out figures are the
    kept epoch's, so a table of them describes the model that is run."""
    data, labels, _ = primitives
    base = dict(data=str(data), labels=str(labels), epochs=4, steps_per_epoch=10, max_skill_length=10,
                model=SkillModelConfig(termination_head="shared"))
    for rule in ("last", "loss"):
        s = fit_skills(SkillFitConfig(**base, checkpoint=rule), tmp_path / rule, progress=False)
        rows = read_metrics(tmp_path / rule)
        losses = [float(r["val_loss"]) for r in rows]
        want = len(rows) if rule == "last" else int(np.argmin(losses)) + 1
        assert s["checkpoint"] == rule and s["kept_epoch"] == want
        kept = rows[want - 1]
        assert s["best_val_loss"] == pytest.approx(float(kept["val_loss"]))
        for k in ("val_action_mse", "val_termination_f1", "val_prior_nll"):
            assert s[k] == pytest.approx(float(kept[k])), k
        best = torch.load(tmp_path / rule / "checkpoints" / "best.pt", weights_only=False)["model"]
        last = torch.load(tmp_path / rule / "checkpoints" / "last.pt", weights_only=False)["model"]
        same = all(torch.equal(best[k], last[k]) for k in best)
        assert same == (want == len(rows)), rule
    with pytest.raises(ValueError, match="checkpoint: expected one of last, loss, found .best."):
        SkillFitConfig(checkpoint="best")


def test_resume_continues_exactly(primitives, tmp_path):
    """A skill fit stopped after an epoch and resumed trains exactly as one that never stopped: the
    same metrics every epoch and the same weights at the end (the optimiser, the batch sampler's and
    the posterior noise's generators all travel in checkpoints/last.pt)."""
    from nbdi.runs import read_metrics

    data, labels, _ = primitives
    common = dict(data=str(data), labels=str(labels), steps_per_epoch=20, max_skill_length=10, seed=3,
                  model=SkillModelConfig(precision="fp32"))
    fit_skills(SkillFitConfig(epochs=3, **common), tmp_path / "full", progress=False)
    fit_skills(SkillFitConfig(epochs=1, **common), tmp_path / "part", progress=False)
    fit_skills(SkillFitConfig(epochs=3, **common), tmp_path / "part", resume=True, progress=False)
    full, part = read_metrics(tmp_path / "full"), read_metrics(tmp_path / "part")
    assert [r["epoch"] for r in part] == ["1", "2", "3"]
    for a, b in zip(full, part):
        for k in ("train_loss", "val_loss", "val_termination_f1"):
            assert a[k] == b[k], (a["epoch"], k, a[k], b[k])
    theirs = dict(LoadedSkills.load(tmp_path / "part").model.named_parameters())
    for name, p in LoadedSkills.load(tmp_path / "full").model.named_parameters():
        assert torch.equal(p, theirs[name]), name


@pytest.mark.parametrize("head", ["shared", "separate"])
def test_cached_conv_outputs_equal_the_views(head):
    """With its conv stacks frozen, the model's losses and gradients from cached per-step conv
    outputs equal those from the views themselves, at the maze's sizes (two stacked 32x32 views,
    batch 128 of H = 30 with NBDI-like lengths); the projections still get their gradients."""
    torch.manual_seed(0)
    model = SkillModel(SkillModelConfig(termination_head=head, precision="fp32"), 4, 2, termination=True,
                       image_shape=(32, 32, 6))
    model.freeze_convs()
    assert model.convs_frozen and not any(p.requires_grad for p in model.dec_obs.conv.parameters())
    g = torch.Generator().manual_seed(1)
    lengths = torch.randint(1, 31, (128,), generator=g)
    b = _batch(lengths.tolist(), 30, state_dim=4, action_dim=2)
    b["image"] = torch.randint(0, 256, (128, 30, 32, 32, 6), dtype=torch.uint8, generator=g)
    dec, prior = model.conv_features(b["image"].reshape(-1, 32, 32, 6))
    cached = {k: v for k, v in b.items() if k != "image"}
    cached["dec_conv"] = dec.reshape(128, 30, -1)[b["mask"]]
    cached["prior_conv"] = prior.reshape(128, 30, -1)[:, 0]
    results = []
    for batch in (b, cached):
        model.zero_grad(set_to_none=True)
        out = model.losses(batch, sample=False)
        out["loss"].backward()
        results.append((out, {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}))
    (a, ga), (c, gc) = results
    for k in ("loss", "rec", "kl", "prior", "termination"):
        assert torch.allclose(a[k], c[k], rtol=1e-5, atol=1e-6), k
    assert ga.keys() == gc.keys() and {"dec_obs.proj.0.weight", "prior_obs.proj.0.weight"} <= ga.keys()
    assert not any(n.startswith(("dec_obs.conv", "prior_obs.conv")) for n in ga)
    for n in ga:
        assert torch.allclose(ga[n], gc[n], rtol=1e-4, atol=1e-6), n


def _views_dataset(path, n_episodes=24, seed=0):
    """Episodes whose 16x16 views show a bright column at the position the action heads for."""
    rng = np.random.default_rng(seed)
    eps = []
    for _ in range(n_episodes):
        t = int(rng.integers(12, 20))
        col = rng.integers(0, 16, t)
        img = np.zeros((t, 16, 16, 3), np.uint8)
        img[np.arange(t), :, col] = 255
        act = np.stack([col / 8.0 - 1, np.sin(np.arange(t) / 3)], 1).astype(np.float32)
        eps.append({"observations": rng.standard_normal((t, 3)).astype(np.float32), "actions": act, "images": img})
    return save_dataset(TrajectoryDataset.from_episodes(eps), path)


VIEWS_MODEL = SkillModelConfig(precision="fp32", conv_channels=[4, 8], image_features=16)


def test_convs_freeze_after_encoder_steps_and_resume_across(tmp_path):
    """``encoder_steps``: the conv stacks train for that many steps, then stay exactly as they were
    while the rest (their projections included) trains on cached outputs; a fit stopped before the
    freeze and resumed after it ends as one that never stopped."""
    data = _views_dataset(tmp_path / "views.h5")
    common = dict(data=str(data), mode="spirl", max_skill_length=6, steps_per_epoch=10, batch_size=16, seed=2,
                  val_segments=32, model=VIEWS_MODEL)
    fit_skills(SkillFitConfig(epochs=3, encoder_steps=15, **common), tmp_path / "frozen", progress=False)
    fit_skills(SkillFitConfig(epochs=1, encoder_steps=15, **common), tmp_path / "part", progress=False)
    fit_skills(SkillFitConfig(epochs=3, encoder_steps=15, **common), tmp_path / "part", resume=True, progress=False)
    # a joint fit of exactly 15 steps: the frozen fit's convolutions must be its
    fit_skills(SkillFitConfig(epochs=1, **dict(common, steps_per_epoch=15)), tmp_path / "j15", progress=False)
    assert "step 15: convolutions frozen" in (tmp_path / "frozen" / "log.txt").read_text()
    frozen, part, j15 = (dict(LoadedSkills.load(tmp_path / r).model.named_parameters())
                         for r in ("frozen", "part", "j15"))
    convs = [n for n in frozen if n.startswith(("dec_obs.conv", "prior_obs.conv"))]
    assert convs
    for n in convs:
        assert torch.equal(frozen[n], j15[n]), n
    for n in ("dec_obs.proj.0.weight", "prior_obs.proj.0.weight", "decoder.0.weight"):
        assert not torch.equal(frozen[n], j15[n]), n  # trained on after the freeze
    for n, p in frozen.items():
        assert torch.equal(p, part[n]), n
    full, resumed = read_metrics(tmp_path / "frozen"), read_metrics(tmp_path / "part")
    assert [r["train_loss"] for r in full] == [r["train_loss"] for r in resumed]
    assert [r["val_loss"] for r in full] == [r["val_loss"] for r in resumed]


def test_view_convs_from_the_novelty_module(tmp_path):
    """``view_convs``: both view encoders start from the ICM's conv stack and keep it, frozen, from
    the first step; a novelty model that reads no views, or other ones, is refused clearly."""
    from nbdi.novelty.icm import ICMConfig
    from nbdi.novelty.train import NoveltyFitConfig, NoveltyModel, fit_novelty

    data = _views_dataset(tmp_path / "views.h5")
    fit_novelty(NoveltyFitConfig(data=str(data), steps=20, eval_every=10, state_novelty_steps=0,
                                 icm=ICMConfig(conv_channels=[4, 8])), tmp_path / "icm", progress=False)
    icm_conv = NoveltyModel.load(tmp_path / "icm").icm.encoder.conv.state_dict()
    cfg = SkillFitConfig(data=str(data), mode="spirl", max_skill_length=6, epochs=1, steps_per_epoch=8,
                         batch_size=16, val_segments=32, model=VIEWS_MODEL, view_convs=str(tmp_path / "icm"))
    fit_skills(cfg, tmp_path / "skills", progress=False)
    model = LoadedSkills.load(tmp_path / "skills").model
    for enc in (model.dec_obs, model.prior_obs):
        for k, v in enc.conv.state_dict().items():
            assert torch.equal(v, icm_conv[k]), k
    assert "step 0: convolutions frozen" in (tmp_path / "skills" / "log.txt").read_text()
    with pytest.raises(ValueError, match=r"encoder_steps: expected unset or 0 with view_convs .*, found 5"):
        dataclasses.replace(cfg, encoder_steps=5)
    with pytest.raises(ValueError, match="differs from this model's"):
        fit_skills(dataclasses.replace(cfg, model=dataclasses.replace(VIEWS_MODEL, conv_channels=[8, 8])),
                   tmp_path / "other", progress=False)
    fit_novelty(NoveltyFitConfig(data=str(data), steps=10, eval_every=10, state_novelty_steps=0,
                                 icm=ICMConfig(obs="state")), tmp_path / "icm_state", progress=False)
    with pytest.raises(ValueError, match="reads no views"):
        fit_skills(dataclasses.replace(cfg, view_convs=str(tmp_path / "icm_state")), tmp_path / "o2", progress=False)


def test_views_made_in_the_batch_equal_the_uint8_path():
    """``SkillData.batch`` hands the conv stacks their float inputs, made frame by frame
    (``frames_to_nchw``): bit for bit the views ``image_to_nchw`` makes from the stacked uint8 views,
    and the same losses and gradients, at the maze's sizes (32x32 views, 2 frames, batch 128, H 30)."""
    from nbdi.data.preprocess import Normaliser
    from nbdi.images import frames_to_nchw, image_to_nchw
    from nbdi.skills.data import SkillData

    rng = np.random.default_rng(0)
    eps = [{"observations": rng.standard_normal((t, 4)).astype(np.float32),
            "actions": rng.uniform(-1, 1, (t, 2)).astype(np.float32),
            "images": rng.integers(0, 256, (t, 32, 32, 3), dtype=np.uint8)} for t in rng.integers(20, 60, 40)]
    ds = TrajectoryDataset.from_episodes(eps)
    data = SkillData(ds, normaliser=Normaliser(np.zeros(4, np.float32), np.ones(4, np.float32)), use_images=True)
    rows = rng.integers(0, ds.num_transitions, 500)
    assert torch.equal(frames_to_nchw(data.frames(rows)), image_to_nchw(torch.from_numpy(data.stacked(rows))))
    start = rng.choice(np.flatnonzero(data.step == 0), 128)  # every row counts: windows from episode starts
    length = rng.integers(1, 21, 128)
    b = data.batch(start, length, length < 20, 30)
    assert "image" not in b and b["views"].shape == (int(b["mask"].sum()), 6, 32, 32)
    mask = b["mask"].numpy()
    idx = np.where(mask, start[:, None] + np.arange(30)[None], start[:, None])
    uint8 = {k: v for k, v in b.items() if k not in ("views", "first_views")}
    uint8["image"] = torch.from_numpy(data.stacked(idx))
    torch.manual_seed(0)
    model = SkillModel(SkillModelConfig(termination_head="shared", precision="fp32"), 4, 2, termination=True,
                       image_shape=(32, 32, 6))
    results = []
    for batch in (b, uint8):
        model.zero_grad(set_to_none=True)
        out = model.losses(batch, sample=False)
        out["loss"].backward()
        results.append((out, {n: p.grad.clone() for n, p in model.named_parameters()}))
    (x, gx), (y, gy) = results
    for k in ("loss", "rec", "kl", "prior", "termination"):
        assert torch.equal(x[k], y[k]), k
    for n in gx:
        assert torch.equal(gx[n], gy[n]), n


def test_a_demonstrations_posterior_skill_is_the_fits_posterior(tmp_path):
    """LoadedSkills.posterior_skill on one segment (the replays' encoder) gives the posterior mean
    the fit's loss computes for that segment, and the held-out episodes are those it did not train on."""
    ds = TrajectoryDataset.from_episodes(make_episodes(6, obs_dim=3, act_dim=2, min_len=8, max_len=12))
    cfg = SkillFitConfig(data=str(save_dataset(ds, tmp_path / "d.h5")), mode="spirl", max_skill_length=5, epochs=1,
                         steps_per_epoch=3, batch_size=8, val_segments=8, val_fraction=0.34)
    fit_skills(cfg, tmp_path / "sk", progress=False)
    sk = LoadedSkills.load(tmp_path / "sk")
    held = sk.held_out_episodes(ds.num_episodes)
    assert held and set(held).isdisjoint(sk.meta["train_episodes"])
    assert sorted(held + sk.meta["train_episodes"]) == list(range(ds.num_episodes))
    data = SkillData(load_dataset(cfg.data), normaliser=sk.normaliser, use_images=False)
    first = int(ds.starts[held[0]])
    batch = data.batch(np.array([first]), np.array([5]), np.array([False]), 5)
    expected = sk.model.losses(batch, sample=False)["mu_q"][0].numpy()
    rows = slice(first, first + 5)
    states = np.asarray(load_dataset(cfg.data)["observations"][rows], np.float32)
    actions = np.asarray(load_dataset(cfg.data)["actions"][rows], np.float32)
    np.testing.assert_allclose(sk.posterior_skill(states, actions), expected, rtol=1e-5, atol=1e-6)
