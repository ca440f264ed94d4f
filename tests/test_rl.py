"""Downstream RL: the SMDP bookkeeping, the critic target by hand, divergences, flat SAC on
Pendulum, skill SAC end to end on the maze, and resume after SIGKILL."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml

from nbdi.rl.collector import EnvBatch, SMDPCollector
from nbdi.rl.replay import ReplayBuffer
from nbdi.rl.sac import SAC, SACConfig, critic_target, squashed_log_prob
from nbdi.runs import read_metrics
from nbdi.tensorboard import read_scalars

from conftest import random_batch, tiny_pipeline

# what a test of the run's mechanics (resume, kill, config) needs of SAC: small networks on the eager
# analytic update, so that no process compiles a graph or spends its time on 256-unit products
SMALL_SAC = ["--set", "sac.update=analytic", "--set", "sac.critic_hidden=64", "--set", "sac.actor_hidden=64"]


class CounterEnv(gym.Env):
    """State = the step counter t; reward t + 1 at each step; terminal at t = ``terminal_at``;
    truncated at ``limit`` steps."""

    def __init__(self, limit=7, terminal_at=None):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.limit, self.terminal_at, self.t = limit, terminal_at, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0], np.float32), {}

    def step(self, action):
        r = float(self.t + 1)
        self.t += 1
        term = self.terminal_at is not None and self.t == self.terminal_at
        return np.array([self.t], np.float32), r, term, (not term) and self.t >= self.limit, {"success": term}


def scripted_executor(end_states):
    """A decoder stand-in whose termination fires on the step taken *at* states in ``end_states``."""
    def run(z, state, view):
        return np.zeros((len(z), 1), np.float32), np.isin(state[:, 0], end_states).astype(np.float32)
    return run


def test_smdp_transitions_record_choice_state_and_redecide_at_once():
    g = 0.9
    envs = EnvBatch(lambda i: CounterEnv(limit=7), 1, seed=0)
    col = SMDPCollector(envs, scripted_executor([2.0, 5.0]), horizon=30, gamma=g, choice_dim=1)
    col.reset()
    transitions, choice_states = [], []
    for _ in range(9):
        if col.need_choice.any():
            choice_states.append(float(col.state[0, 0]))
            col.set_choices(np.array([0]), np.array([[len(choice_states)]], np.float32))
        tr = col.step()
        if len(tr["reward"]):
            transitions.append({k: v[0] for k, v in tr.items()})
    # skills: chosen at 0 (ends after acting at 2), at 3 at once (ends at 5), at 6 (truncated at 7),
    # then a new episode at 0
    assert choice_states == [0.0, 3.0, 6.0, 0.0]
    t0, t1, t2 = transitions[:3]
    assert t0["state"][0] == 0 and t0["k"] == 3 and t0["next_state"][0] == 3 and t0["done"] == 0
    assert t0["reward"] == pytest.approx(1 + 2 * g + 3 * g * g)
    assert t0["action"][0] == 1 and t1["action"][0] == 2  # the z chosen there
    assert t1["state"][0] == 3 and t1["k"] == 3 and t1["reward"] == pytest.approx(4 + 5 * g + 6 * g * g)
    # the time limit cuts the third skill after one step: not a terminal, s' is the last observation
    assert t2["state"][0] == 6 and t2["k"] == 1 and t2["done"] == 0 and t2["next_state"][0] == 7
    assert col.stats.returns == [sum(range(1, 8))] and col.stats.lengths == [7]


def test_min_skill_length_holds_the_termination_head_back():
    """A head that fires at every step gives one-step skills; with min_skill_length 3 every skill
    runs 3 steps, except where the time limit cuts one (at 10: skills 0-2, 3-5, 6-8, 9)."""
    fires_always = scripted_executor(np.arange(100.0))
    for m, lengths in ((1, [1] * 10), (3, [3, 3, 3, 1])):
        envs = EnvBatch(lambda i: CounterEnv(limit=10), 1, seed=0)
        col = SMDPCollector(envs, fires_always, horizon=30, gamma=1.0, choice_dim=1, min_skill_length=m)
        col.reset()
        ks = []
        while not col.stats.returns:
            if col.need_choice.any():
                col.set_choices(np.array([0]), np.zeros((1, 1), np.float32))
            ks += col.step()["k"].astype(int).tolist()
        assert ks == lengths, m
    with pytest.raises(ValueError, match="min_skill_length must be in"):
        SMDPCollector(envs, fires_always, horizon=5, gamma=1.0, choice_dim=1, min_skill_length=6)


def test_horizon_and_true_terminals():
    envs = EnvBatch(lambda i: CounterEnv(limit=50, terminal_at=5 + i), 2, seed=0)
    col = SMDPCollector(envs, scripted_executor([]), horizon=3, gamma=1.0, choice_dim=1)
    col.reset()
    out = []
    for _ in range(6):
        idx = np.flatnonzero(col.need_choice)
        col.set_choices(idx, np.zeros((len(idx), 1), np.float32))
        tr = col.step()
        out += [(int(e), float(s[0]), float(k), float(d)) for e, s, k, d in
                zip(tr["env"], tr["state"], tr["k"], tr["done"])]
    # env 0: skills of H = 3 from 0, then from 3 until the terminal at 5 (k = 2, done = 1)
    assert (0, 0.0, 3.0, 0.0) in out and (0, 3.0, 2.0, 1.0) in out
    assert (1, 3.0, 3.0, 1.0) in out  # env 1 terminates at 6 exactly at the horizon: done wins
    assert col.stats.successes == [1.0, 1.0]


def test_critic_target_by_hand():
    gamma = 0.99 ** 0.1
    reward = torch.tensor([1.0, 0.5, 0.0])
    k = torch.tensor([3.0, 10.0, 1.0])
    done = torch.tensor([0.0, 0.0, 1.0])  # row 1: a truncation (bootstrapped); row 2: a terminal
    q_min = torch.tensor([2.0, -1.0, 5.0])
    div = torch.tensor([0.5, 2.0, 1.0])
    omega = torch.tensor(0.1)
    y = critic_target(reward, k, done, gamma, q_min, div, omega)
    expect = [1.0 + gamma ** 3 * (2.0 - 0.05), 0.5 + gamma ** 10 * (-1.0 - 0.2), 0.0]
    assert y.tolist() == pytest.approx(expect, rel=1e-6)


@pytest.mark.parametrize("update", ["reference", "analytic"])
def test_critic_learns_the_known_values_of_a_semi_mdp_of_short_and_long_skills(update):
    """A chain of 12 states to a terminal that pays 1; each stored choice runs 1 step or H = 4 (cut
    at the terminal), with rewards discounted inside the skill as the collector sums them. The
    action changes nothing, so Q(s, u) = V(s) = gamma^(steps to the terminal - 1) whatever the
    policy; the critic, trained on the mixed transitions, reaches those values and never the
    largest return (1) by more than its fitting error, and its logged largest Q says so."""
    from nbdi.rl.sac_updates import make_update

    gamma, n, h = 0.9, 12, 4
    rows = []
    for s in range(n):
        for k in (1, h):
            steps = min(k, n - s)  # the skill stops at the terminal
            done = s + steps == n
            rows.append((s, steps, gamma ** (steps - 1) if done else 0.0, float(done), min(s + steps, n - 1)))
    s0, k, r, d, s1 = (np.array(c, np.float32) for c in zip(*rows))
    onehot = np.eye(n, dtype=np.float32)
    torch.manual_seed(0)
    sac = SAC(SACConfig(gamma=gamma, critic_hidden=32, actor_hidden=32, omega_init=1e-6, tune_omega=False, tau=0.05,
                        update=update, precision="fp32", lr=3e-3), n, 1)
    step = make_update(sac)
    rng = np.random.default_rng(0)
    q_max = []
    for _ in range(1200):
        i = rng.integers(len(rows), size=128)
        b = {"state": torch.from_numpy(onehot[s0[i].astype(int)]), "action": torch.rand(128, 1) * 2 - 1,
             "reward": torch.from_numpy(r[i]), "k": torch.from_numpy(k[i]), "done": torch.from_numpy(d[i]),
             "next_state": torch.from_numpy(onehot[s1[i].astype(int)])}
        q_max.append(step(b)["q_max"])
    true = gamma ** (n - np.arange(n) - 1.0)
    with torch.no_grad():
        for a in (-0.9, 0.0, 0.9):
            q = sac.critic(torch.from_numpy(onehot), None, torch.full((n, 1), a)).min(0).values.numpy()
            assert np.abs(q - true).max() < 0.05, (a, q.round(3).tolist(), true.round(3).tolist())
    assert max(q_max[-200:]) < 1.05


def test_update_uses_that_target():
    """One update's critic loss equals the loss against the hand-made target."""
    torch.manual_seed(0)
    sac = SAC(SACConfig(batch_size=4, gamma=0.9), 3, 2)
    b = {"state": torch.randn(4, 3), "action": torch.rand(4, 2) * 2 - 1, "reward": torch.tensor([0., 1., 0., 2.]),
         "k": torch.ones(4), "done": torch.tensor([0., 0., 1., 0.]), "next_state": torch.randn(4, 3)}
    torch.manual_seed(1)
    with torch.no_grad():
        u, mu, ls, x = sac.sample(b["next_state"])
        d = squashed_log_prob(mu, ls, x)
        qn = sac.critic_target(b["next_state"], None, u).min(0).values
        y = b["reward"] + 0.9 * (1 - b["done"]) * (qn - 0.1 * d)
        q = sac.critic(b["state"], None, b["action"])
        expect = 0.5 * ((q - y) ** 2).mean(-1).sum()
    torch.manual_seed(1)
    assert sac.update(b)["critic_loss"] == pytest.approx(float(expect), rel=1e-5)


def test_critic_reads_the_state_on_the_maze_and_the_views_on_stacking():
    """``sac.critic_obs``: on the maze family (auto) the critic, and flat SAC's own policy, read the
    state alone, as SPiRL's maze agents: flat SAC then reads no views at all (its update is the
    vector one, and views in a batch change nothing), while a skill policy keeps its prior's conv
    encoder; on stacking, whose state lacks the blocks, and with ``views``, the critic reads them."""
    from nbdi.rl.sac_updates import resolve_update
    from nbdi.skills.model import SkillModel, SkillModelConfig

    shape = (16, 16, 6)
    torch.manual_seed(0)
    flat = SAC(SACConfig(), 4, 2, shape, family="maze")
    assert flat.critic.obs.conv is None and flat.actor.obs.conv is None and not flat.reads_views
    assert resolve_update(flat) in ("analytic", "compiled")
    b = random_batch(256, 4, 2, False, shape)
    plain = {k: v for k, v in b.items() if k not in ("image", "next_image")}
    results = []
    for batch in (b, plain):
        torch.manual_seed(0)
        sac = SAC(SACConfig(update="reference"), 4, 2, shape, family="maze")
        torch.manual_seed(1)
        results.append(sac.update(batch))
    assert results[0] == results[1]
    model = SkillModel(SkillModelConfig(conv_channels=[4, 8]), 4, 2, image_shape=shape)
    skill = SAC(SACConfig(), 4, 10, shape, skill_model=model, family="maze")
    assert skill.critic.obs.conv is None and skill.actor.obs.conv is not None and skill.reads_views
    assert resolve_update(skill) == "reference"
    for sac in (SAC(SACConfig(), 4, 2, shape, family="stacking"),
                SAC(SACConfig(critic_obs="views"), 4, 2, shape, family="maze"),
                SAC(SACConfig(critic_obs="views"), 4, 10, shape, skill_model=model, family="maze")):
        assert sac.critic.obs.conv is not None and sac.actor.obs.conv is not None
    assert SAC(SACConfig(critic_obs="state"), 4, 2, shape, family="stacking").critic.obs.conv is None
    with pytest.raises(ValueError, match="critic_obs"):
        SACConfig(critic_obs="image")
    # `nbdi rl`'s default by env id: the family's on this project's environments, the views elsewhere
    from nbdi.envs import sac_reads_views

    assert [sac_reads_views(e) for e in ("nbdi/Maze40-v0", "nbdi/MazeRandom-v0", "nbdi/StackingSparse-v0",
                                         "MyPointMaze-v0")] == [False, False, True, True]


def test_divergences_against_monte_carlo():
    torch.manual_seed(0)
    mu_q, ls_q = torch.randn(5), torch.randn(5) * 0.3
    mu_p, ls_p = torch.randn(5), torch.randn(5) * 0.3
    from nbdi.nets import gaussian_kl

    q = torch.distributions.Normal(mu_q, ls_q.exp())
    p = torch.distributions.Normal(mu_p, ls_p.exp())
    x = q.sample((400_000,))
    mc = (q.log_prob(x) - p.log_prob(x)).sum(-1).mean()
    assert float(gaussian_kl(mu_q, ls_q, mu_p, ls_p)) == pytest.approx(float(mc), abs=0.02)
    # the squashed log-density against torch's transformed distribution
    tanh = torch.distributions.TransformedDistribution(q, [torch.distributions.TanhTransform()])
    pre = q.sample((7,)).clamp(-3, 3)
    expect = tanh.log_prob(torch.tanh(pre)).sum(-1)
    assert squashed_log_prob(mu_q, ls_q, pre).tolist() == pytest.approx(expect.tolist(), abs=1e-3)


def test_replay_save_load_keeps_order(tmp_path):
    buf = ReplayBuffer(5, 2, 1)
    for i in range(7):  # wraps around
        buf.add({"state": np.full((1, 2), i), "next_state": np.zeros((1, 2)), "action": np.zeros((1, 1)),
                 "reward": np.array([i]), "k": np.ones(1), "done": np.zeros(1)})
    buf.save(tmp_path / "r.npz")
    other = ReplayBuffer(5, 2, 1)
    other.load(tmp_path / "r.npz")
    assert len(other) == 5 and other.data["reward"].tolist() == [2, 3, 4, 5, 6]
    with pytest.raises(KeyError, match="missing"):
        buf.add({"state": np.zeros((1, 2))})


@pytest.mark.slow
def test_flat_sac_learns_pendulum(tmp_path):
    """The default update (compiled, bf16 where native, when a C++ compiler is installed) learns
    Pendulum. The other implementations are not trained here too: tests/test_sac_updates.py pins
    them to the reference update by update, and over 2,000 kitchen updates they drift from it no
    further than a 1e-6 perturbation of the reference does (benchmarks/sac_drift.py)."""
    from nbdi.rl.train import RLConfig, train_rl

    # 64-unit networks: Pendulum needs no more, and the run takes ~0.4 of its time with the default
    # 256-unit ones (the same update code runs at either width)
    sac = SACConfig(omega_init=1.0, critic_hidden=64, actor_hidden=64)
    cfg = RLConfig(env="Pendulum-v1", method="sac", steps=10_000, envs=1, seed=0, learning_starts=1000,
                   log_interval=2000, eval_interval=5000, eval_episodes=5, checkpoint_interval=5000, sac=sac)
    s = train_rl(cfg, tmp_path / "pend", progress=False)
    assert s["env_steps"] == 10_000 and s["final_eval_return"] > -300
    rows = read_metrics(tmp_path / "pend")
    assert float(rows[0]["return"]) < -600  # it starts bad: the test measures learning
    tb = read_scalars(next((tmp_path / "pend" / "tb").glob("events.out.tfevents.*")))
    assert {"return", "omega", "critic_loss"} <= {tag for _, tag, _ in tb}
    assert (tmp_path / "pend" / "plots" / "return.png").exists()


def test_evaluation_policy_mean_or_sample():
    """The mean policy repeats itself on the same episodes; the sampled one does not."""
    from nbdi.rl.train import Learner, RLConfig

    def returns(policy):
        learner = Learner(RLConfig(env="Pendulum-v1", method="sac", steps=2, envs=1, eval_episodes=2,
                                   eval_policy=policy))
        return [learner.evaluate()["eval_return"] for _ in range(2)]  # same env seeds (env_steps 0)

    a, b = returns("mean")
    assert a == b
    a, b = returns("sample")
    assert a != b
    with pytest.raises(ValueError, match="eval_policy: expected one of mean, sample, both"):
        Learner(RLConfig(env="Pendulum-v1", method="sac", steps=2, envs=1, eval_policy="best"))


def test_sampled_evaluation_samples_the_termination_where_training_does(tmp_path):
    """A head pinned at p = 0.38 never fires at p > 0.5: the mean policy runs 7 skills per 200-step
    Pendulum episode (6 of H = 30, one of 20). With sample_termination the sampled evaluation draws
    the end as training does (a skill of ~1 / 0.38 steps); without it, it thresholds as the mean's."""
    from nbdi.rl.train import Learner, RLConfig
    from tests.test_skills import _skill_run_for_pendulum

    run = _skill_run_for_pendulum(tmp_path / "sk", float(np.log(0.38 / 0.62)))

    def choices(sample_termination: bool, deterministic: bool) -> int:
        learner = Learner(RLConfig(env="Pendulum-v1", method="nbdi", skills=str(run), steps=2, envs=1,
                                   eval_episodes=2, sample_termination=sample_termination))
        n = [0]
        choose = learner.choose

        def counting(idx, *a, **kw):
            n[0] += len(idx)
            return choose(idx, *a, **kw)

        learner.choose = counting
        learner._evaluate(deterministic=deterministic)
        return n[0]

    assert choices(False, True) == choices(True, True) == choices(False, False) == 14
    assert 2 * 200 * 0.3 < choices(True, False) < 2 * 200 * 0.5


def test_evaluation_both_trains_as_mean(tmp_path):
    """eval_policy both (the default): the mean policy's figures as with ``mean`` plus the sampled
    policy's on the same episodes, and training exactly as with ``mean`` (the sampled episodes
    draw from a stream of their own)."""
    from nbdi.rl.train import RLConfig, train_rl

    rows = {}
    for policy in ("mean", "both"):
        # the analytic update at 64 units: what is tested is the evaluation's random streams, which
        # no update implementation touches, so the two runs need not compile one each
        cfg = RLConfig(env="Pendulum-v1", method="sac", steps=1200, envs=2, learning_starts=400,
                       log_interval=200, eval_interval=400, eval_episodes=2, checkpoint_interval=0,
                       eval_policy=policy, sac=SACConfig(update="analytic", critic_hidden=64, actor_hidden=64))
        train_rl(cfg, tmp_path / policy, progress=False)
        rows[policy] = read_metrics(tmp_path / policy)
    assert RLConfig().eval_policy == "both"
    for m, b in zip(rows["mean"], rows["both"]):
        for k in ("return", "critic_loss", "actor_loss", "eval_return"):
            assert m[k] == b[k], (k, m[k], b[k])
    sampled = [float(r["eval_sample_return"]) for r in rows["both"] if r["eval_sample_return"] not in ("", "nan")]
    assert len(sampled) >= 3 and all(np.isfinite(sampled))
    assert "eval_sample_return" not in rows["mean"][0]


@pytest.mark.slow
def test_resume_after_sigkill(tmp_path):
    run = tmp_path / "killed"
    cmd = [sys.executable, "-m", "nbdi", "rl", "--env", "Pendulum-v1", "--method", "sac", "--out", str(run),
           "--steps", "3000", "--envs", "2", "--set", "learning_starts=200", "--set", "log_interval=400",
           "--set", "eval_interval=1000", "--set", "eval_episodes=1", "--set", "checkpoint_interval=1000",
           "--set", "threads=1", *SMALL_SAC]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while not (run / "checkpoints" / "last.pt").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(0.3)
    assert proc.poll() is None, "the run ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = read_metrics(run)
    steps = [int(r["env_steps"]) for r in rows]
    # the uninterrupted run's rows, no duplicates: a checkpoint (1000, 2000) between two rows (800 and
    # 1200) does not shift the rows after the resume
    assert steps == list(range(400, 3000, 400)) + [3000], steps
    episodes = [int(r["episodes"]) for r in rows]
    # the episode count carries on across the resume (Pendulum: 200 steps x 2 envs per 200 steps)
    assert episodes == sorted(episodes) and episodes[-1] >= 12
    assert "resumed at" in (run / "log.txt").read_text()
    # a finished run keeps no replay buffer (keep_replay=false); --resume of it changes nothing
    assert list((run / "checkpoints").glob("replay_*.npz")) == []
    again = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and read_metrics(run) == rows, again.stderr[-2000:]
    longer = [a if a != "3000" else "4000" for a in cmd] + ["--resume"]
    more = subprocess.run(longer, capture_output=True, text=True, timeout=300)
    assert more.returncode == 2 and "without keeping its replay buffer" in more.stderr, more.stderr[-800:]
    # rows between evaluations carry the last one on, across the resume too
    evals = [r["eval_return"] for r in rows]
    assert all((e == "nan") == (s < 1000) for e, s in zip(evals, steps)), evals


def test_resume_without_config_continues_the_run_as_recorded(tmp_path):
    """``--resume`` alone takes the run's own config.yaml: only what changes needs a flag."""
    from nbdi.cli import main

    run = tmp_path / "run"
    assert main(["rl", "--env", "Pendulum-v1", "--method", "sac", "--out", str(run), "--steps", "400", "--envs", "1",
                 "--set", "learning_starts=200", "--set", "log_interval=200", "--set", "eval_interval=400",
                 "--set", "eval_episodes=1", "--set", "keep_replay=true", "--set", "sac.batch_size=32",
                 *SMALL_SAC]) == 0
    assert main(["rl", "--out", str(run), "--resume", "--steps", "600"]) == 0
    rows = read_metrics(run)
    assert [int(r["env_steps"]) for r in rows] == [200, 400, 600]
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    assert (cfg["env"], cfg["steps"], cfg["envs"], cfg["sac"]["batch_size"]) == ("Pendulum-v1", 600, 1, 32)


def test_flat_maze_agent_stores_no_views_and_resume_names_its_critic(tmp_path, capsys):
    """Flat SAC on the maze reads the state alone: its replay keeps no views, its config records
    ``critic_obs: state``; resuming it with a critic on the views is refused with the flag to use,
    before its recorded config is touched."""
    from nbdi.cli import main

    run = tmp_path / "run"
    args = ["rl", "--env", "nbdi/Maze20-v0", "--method", "sac", "--out", str(run), "--steps", "96", "--envs", "2",
            "--set", "learning_starts=48", "--set", "log_interval=48", "--set", "eval_interval=96",
            "--set", "eval_episodes=1", "--set", "keep_replay=true", "--set", "sac.batch_size=16", *SMALL_SAC]
    assert main(args) == 0
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    assert cfg["sac"]["critic_obs"] == "state"
    with np.load(next((run / "checkpoints").glob("replay_*.npz"))) as z:
        assert "image" not in z.files and "next_image" not in z.files and len(z["reward"]) == 96
    capsys.readouterr()
    recorded = (run / "config.yaml").read_bytes()
    assert main(["rl", "--out", str(run), "--resume", "--steps", "144", "--set", "sac.critic_obs=views",
                 "--set", "sac.update=reference"]) == 2
    assert "--set sac.critic_obs=state" in capsys.readouterr().err
    assert (run / "config.yaml").read_bytes() == recorded  # refused before anything was written


def test_bad_method_and_skills(tmp_path, capsys):
    from nbdi.cli import main

    assert main(["rl", "--env", "Pendulum-v1", "--method", "nbdi", "--out", str(tmp_path / "x")]) == 2
    assert "needs --skills RUN" in capsys.readouterr().err
    assert main(["rl", "--env", "Pendulum-v1", "--method", "sac", "--out", str(tmp_path / "y"),
                 "--steps", "1001", "--envs", "2"]) == 2
    err = capsys.readouterr().err
    assert "--steps 1001 is not a multiple of --envs 2" in err and "use --steps 1002" in err
    # an unknown environment is reported before any step arithmetic
    assert main(["rl", "--env", "NoSuchEnv-v0", "--steps", "100", "--out", str(tmp_path / "z")]) == 2
    err = capsys.readouterr().err
    assert "NoSuchEnv-v0" in err and "multiple" not in err
    # a budget that ends before learning starts runs, and says so before it starts
    assert main(["rl", "--env", "Pendulum-v1", "--method", "sac", "--steps", "64", "--envs", "2", "--out",
                 str(tmp_path / "w"), "--set", "eval_episodes=1"]) == 0
    assert "ends before learning_starts (5000 env steps): the agent makes no gradient update" in \
        capsys.readouterr().err


@pytest.mark.slow
def test_pipeline_end_to_end_then_reuse(tmp_path):
    """collect -> novelty -> label -> skills (both modes) -> rl (3 methods) -> report on a tiny
    maze problem; a second call reuses every stage."""
    from nbdi.experiments.pipeline import run_pipeline

    cfg = tiny_pipeline(tmp_path / "p")
    s = run_pipeline(cfg, echo=lambda m: None)
    assert set(s["ran"]) == {"collect", "novelty", "label", "skills_nbdi_s0", "skills_spirl_s0",
                             "rl_nbdi_mazerandom_v0_s0", "rl_spirl_mazerandom_v0_s0", "rl_sac_mazerandom_v0_s0"}
    results = (tmp_path / "p" / "report" / "results.md").read_text()
    assert "| SAC | SPiRL | NBDI |" in results and "nbdi/MazeRandom-v0, success" in results
    rows = {m: read_metrics(tmp_path / "p" / "rl" / f"{m}_mazerandom_v0_s0") for m in ("nbdi", "spirl", "sac")}
    for m, r in rows.items():
        assert int(r[-1]["env_steps"]) == 1200, m
    # SPiRL skills run H = 10 steps unless the episode ends; flat SAC choices are single steps
    spirl_k = [float(r["skill_len_mean"]) for r in rows["spirl"] if r["skill_len_mean"] not in ("", "nan")]
    assert all(5 < k <= 10 for k in spirl_k)
    assert all(float(r["skill_len_mean"]) == 1 for r in rows["sac"])
    assert all(float(r["skill_len_mean"]) <= 30 for r in rows["nbdi"])
    assert np.isfinite(float(rows["nbdi"][-1]["divergence"]))  # the KL to the prior was optimised
    again = run_pipeline(cfg, echo=lambda m: None)
    assert again["ran"] == {} and len(again["reused"]) == 8
    # methods on NBDI's labels add their rl stages, and nbdi-notermdistr its skills learnt without
    # termination (SPiRL's at H = 30); the novelty module while acting (nbdi-notermdistr: it ends the
    # skills; sac-novelty: an intrinsic reward)
    cfg.methods = ["nbdi", "spirl", "sac", "nbdi-notermdistr", "sac-novelty"]
    more = run_pipeline(cfg, echo=lambda m: None)
    assert set(more["ran"]) == {"skills_spirl_h30_s0", "rl_nbdi-notermdistr_mazerandom_v0_s0",
                                "rl_sac-novelty_mazerandom_v0_s0"}
    for m in ("nbdi-notermdistr", "sac-novelty"):
        r = read_metrics(tmp_path / "p" / "rl" / f"{m}_mazerandom_v0_s0")
        assert int(r[-1]["env_steps"]) == 1200 and np.isfinite(float(r[-1]["eval_return"])), m
    notermdistr_k = [float(r["skill_len_mean"]) for r in read_metrics(
        tmp_path / "p" / "rl" / "nbdi-notermdistr_mazerandom_v0_s0") if r["skill_len_mean"] not in ("", "nan")]
    assert notermdistr_k and all(1 <= k <= 30 for k in notermdistr_k)  # SPiRL's skills at H = 30
    # a changed stage config re-plans the stages it reaches only (rl_sac: the flat methods)
    cfg.rl_sac = {"updates_per_choice": 0.5}
    plan = run_pipeline(cfg, dry_run=True, echo=lambda m: None)
    assert plan["to_run"] == ["rl_sac_mazerandom_v0_s0", "rl_sac-novelty_mazerandom_v0_s0"]
    # the demo's reading of a pipeline: the novelty pictures and both priors in closed loop
    from nbdi.demo import _summary_text, pictures_and_probes

    found = pictures_and_probes(cfg, tmp_path / "p", probe_episodes=4)
    assert {Path(p).name for p in found["pictures"]} >= {"maze_cells.png", "extremes.png"}
    assert found["probes"]["spirl"]["skill_len_mean"] <= 10 and found["probes"]["nbdi"]["episodes"] == 4
    assert 0.02 < found["labels"]["decision_point_fraction"] < 0.04  # the 97th percentile
    assert "SPiRL prior alone on nbdi/MazeRandom-v0 (4 episodes, before RL)" in _summary_text(found, cfg.envs[0])
    # Figure 5 pictures: every counted step is one visit; skill ends happen inside the maze
    from nbdi.analysis.agent_pictures import sample_behaviour

    res = sample_behaviour(tmp_path / "p" / "rl" / "nbdi_mazerandom_v0_s0", episodes=4, envs=2)
    assert res["episodes"] == 4 and res["visits"].sum() >= 4
    walls = np.array([list(r) for r in res["layout"]]) == "#"
    assert res["visits"][walls].sum() == 0 and res["terminations"][walls].sum() == 0
    assert res["terminations"].sum() > 0
    # progress: in [0, 1] per episode, 1 for an episode that reached the goal, at least the success rate
    prog = np.array(res["episode_progress"])
    assert len(prog) == 4 and ((prog >= 0) & (prog <= 1)).all() and res["progress"] >= res["success"]
    again = sample_behaviour(tmp_path / "p" / "rl" / "nbdi_mazerandom_v0_s0", episodes=4, envs=2)
    assert again["episode_progress"] == res["episode_progress"] and (again["visits"] == res["visits"]).all()


def test_demo_counts_goals_reached_from_metrics(tmp_path):
    """The demo's downstream reading, on hand-written metrics: training episodes that reached the
    goal are the per-interval success rates times the episodes finished in each interval; the
    evaluations are averaged over the second half of training only."""
    from nbdi.demo import goals_reached

    header = "env_steps,episodes,success,eval_success,eval_sample_success\n"
    rows = {"nbdi_maze20_v0_s0": ["1000,0,nan,nan,nan", "2000,4,0.5,0.0,0.25", "3000,4,nan,1.0,0.5",
                                  "4000,10,0.5,0.5,0.0"],
            "nbdi_maze20_v0_s1": ["2000,2,0.0,0.0,0.0", "4000,3,1.0,0.0,1.0"],
            "sac_maze20_v0_s0": ["4000,8,0.0,0.0,0.0"],
            "nbdi_maze30_v0_s0": ["4000,8,1.0,1.0,1.0"]}  # another task: not counted
    for name, lines in rows.items():
        (tmp_path / "rl" / name).mkdir(parents=True)
        (tmp_path / "rl" / name / "metrics.csv").write_text(header + "\n".join(lines) + "\n")
    found = goals_reached(tmp_path, ["nbdi/Maze20-v0"])
    assert set(found) == {"nbdi", "sac"}
    nbdi = found["nbdi"]
    # s0: 2 of 4, then 3 of 6; s1: 0 of 2, then 1 of 1
    assert (nbdi["seeds"], nbdi["train_reached"], nbdi["train_episodes"]) == (2, 6, 13)
    # second half: s0 rows at 3000 and 4000 steps, s1 the row at 4000
    assert nbdi["eval_success"] == pytest.approx((1.0 + 0.5 + 0.0) / 3)
    assert nbdi["eval_sample_success"] == pytest.approx((0.5 + 0.0 + 1.0) / 3)
    assert (found["sac"]["train_reached"], found["sac"]["train_episodes"]) == (0, 8)


def test_table_cell_is_the_student_t_interval():
    """A results cell by hand: 0.1, 0.2, 0.3 -> mean 0.2, half-width t(0.975, 2) 0.1 / sqrt(3) =
    4.303 x 0.0577 = 0.248; non-finite values are left out."""
    from nbdi.experiments.report import ci_cell

    assert ci_cell([0.1, 0.2, 0.3, float("nan")]) == "0.20 +- 0.25"
    assert ci_cell([0.5]) == "0.50" and ci_cell([float("nan")]) == "-"
    # the quantile at every degree of freedom, not a table's next entry (11 read 12's 2.179 before)
    from nbdi.experiments.report import t975

    assert [round(t975(d), 3) for d in (1, 2, 4, 11, 25, 200)] == [12.706, 4.303, 2.776, 2.201, 2.060, 1.972]
    assert np.isnan(t975(0))
    assert ci_cell([2.0, 4.0], ".1f") == "3.0 +- 12.7"


def test_report_mean_and_confidence_interval(tmp_path):
    """Three seeds with known success curves: the table's mean and std, the curve's 95 % CI."""
    import csv

    import yaml

    from nbdi.experiments.report import curves, load_run, write_report

    finals = {0: 0.2, 1: 0.4, 2: 0.9}
    paths = []
    for seed, final in finals.items():
        run = tmp_path / f"nbdi_s{seed}"
        run.mkdir()
        (run / "config.yaml").write_text(yaml.safe_dump({"env": "nbdi/Maze40-v0", "method": "nbdi", "seed": seed,
                                                         "steps": 2000, "eval_interval": 500}))
        with open(run / "metrics.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["env_steps", "success", "eval_success", "choices", "skill_len_1_5", "skill_len_30_30",
                        "skill_frac_short", "eval_sample_success"])
            w.writerow([1000, 0.0, 0.0, 10, 0.5, 0.5, 0.5, 0.0])
            w.writerow([1500, 0.1, 1.0 - final, 20, 0.0, 1.0, 0.0, 0.25])
            w.writerow([2000, final, final, 30, 0.0, 1.0, 0.0, final / 2])
        paths.append(run)
    rep = write_report(paths, tmp_path / "rep")
    row = [ln for ln in rep["results"].splitlines() if ln.startswith("| nbdi/Maze40-v0")][0]
    f = np.array(list(finals.values()))
    assert f"{f.mean():.2f} +- {f.std():.2f}" in row
    # the evaluations after half the steps (1500: 1 - final, 2000: final) average to 0.5 in every seed
    assert "2nd-half evals 0.50 +- 0.00" in row
    # the sampled policy's evaluation (eval_policy both): final and second half
    late = (0.25 + f / 2).mean() / 2
    assert f"sampled policy {(f / 2).mean():.2f} +- {(f / 2).std():.2f}, 2nd half {late:.2f}" in row
    x, mean, half = curves([load_run(p) for p in paths], "eval_success")
    assert x.tolist() == [1000, 1500, 2000] and mean[2] == pytest.approx(f.mean())
    assert half[2] == pytest.approx(4.303 * f.std(ddof=1) / np.sqrt(3), rel=1e-3)
    # a run whose rows sit off the others' grid counts at every step with the row it held there
    shifted = load_run(paths[0])
    shifted["rows"] = [{**r, "env_steps": str(s)} for r, s in zip(shifted["rows"], (1000, 1700, 2000))]
    x, mean, _ = curves([shifted] + [load_run(p) for p in paths[1:]], "eval_success")
    assert x.tolist() == [1000, 1500, 1700, 2000]
    # at 1500 the shifted run still holds its 1000 row (0.0); at 1700 all three hold their 1500 rows
    assert mean[1] == pytest.approx((0.0 + (1 - 0.4) + (1 - 0.9)) / 3)
    assert mean[2] == pytest.approx(((1 - 0.2) + (1 - 0.4) + (1 - 0.9)) / 3) and mean[3] == pytest.approx(f.mean())
    # skill lengths weighted by choices: (10 * 0.5 + 20 * 0 + 30 * 0) / 60 of the skills were 1-5 steps
    assert "8.3 %" in rep["skill_lengths"]
    # the sampled policy's evaluations get their own curve
    assert sorted(Path(p).name for p in rep["plots"]) == ["curves_maze40-v0_eval_sample_success.png",
                                                         "curves_maze40-v0_eval_success.png",
                                                         "curves_maze40-v0_success.png"]
    # rows carry the last evaluation until the next one: with evaluations every 1000 steps, the
    # 1500 row repeats the 1000 one and is not counted again
    from nbdi.experiments.report import fresh_evaluations

    assert fresh_evaluations(np.array([1000, 1500, 2000]), {"eval_interval": 1000, "steps": 2000}).tolist() == \
        [True, False, True]
    assert fresh_evaluations(np.array([500, 1500, 1800]), {"eval_interval": 1000, "steps": 3000}).tolist() == \
        [False, True, False]
    # flat SAC alone, one seed, one evaluation: no skill-length table; the one point drawn with a marker
    sac = tmp_path / "sac_s0"
    sac.mkdir()
    (sac / "config.yaml").write_text(yaml.safe_dump({"env": "nbdi/Maze40-v0", "method": "sac", "seed": 0,
                                                     "steps": 1000, "eval_interval": 1000}))
    (sac / "metrics.csv").write_text("env_steps,success,eval_success,choices\n1000,0.0,0.5,1000\n")
    import matplotlib.pyplot as plt

    drawn = []
    real_plot = plt.Axes.plot
    plt.Axes.plot = lambda ax, *a, **k: drawn.append(k) or real_plot(ax, *a, **k)
    try:
        rep = write_report([sac], tmp_path / "rep_sac")
    finally:
        plt.Axes.plot = real_plot
    assert rep["skill_lengths"] == "" and not (tmp_path / "rep_sac" / "skill_lengths.md").exists()
    assert any(k.get("marker") == "o" and k["label"] == "SAC (1 seed)" for k in drawn)


def test_report_pairs_nbdi_with_each_control_by_seed(tmp_path):
    """NBDI and its control on seeds 0-3, written in another order per method: the paired table
    subtracts seed by seed (differences 0.1, 0.2, 0.3, 0.4 on the headline) and gives the 95 %
    bootstrap interval of their mean; a seed only one method ran is left out of the pairs."""
    import yaml

    from nbdi.experiments.report import bootstrap_interval, write_report

    paths = []
    sampled = {"nbdi": {0: 0.5, 1: 0.6, 2: 0.7, 3: 0.8}, "nbdi-fixed": {3: 0.4, 1: 0.4, 0: 0.4, 2: 0.4, 4: 0.9}}
    for method, by_seed in sampled.items():
        for seed, value in by_seed.items():
            run = tmp_path / f"{method}_s{seed}"
            run.mkdir()
            (run / "config.yaml").write_text(yaml.safe_dump({"env": "nbdi/Maze40-v0", "method": method, "seed": seed,
                                                             "steps": 2000, "eval_interval": 1000}))
            (run / "metrics.csv").write_text("env_steps,success,eval_success,eval_sample_success,choices\n"
                                             f"1000,0,0,0,10\n2000,0,{value / 2},{value},10\n")
            paths.append(run)
    rep = write_report(paths, tmp_path / "rep")
    pairs = json.loads((tmp_path / "rep" / "paired.json").read_text())["nbdi/Maze40-v0|nbdi-fixed"]
    assert pairs["seeds"] == [0, 1, 2, 3]
    head = pairs["figures"]["sampled, 2nd half"]
    assert head["differences"] == pytest.approx([0.1, 0.2, 0.3, 0.4])
    assert head["mean"] == pytest.approx(0.25)
    assert (head["low"], head["high"]) == pytest.approx(bootstrap_interval(np.array([0.1, 0.2, 0.3, 0.4])))
    assert 0.1 <= head["low"] < 0.25 < head["high"] <= 0.4
    assert pairs["figures"]["mean choice, 2nd half"]["mean"] == pytest.approx(0.125)
    row = [ln for ln in rep["paired"].splitlines() if "fixed H" in ln][0]
    assert row.startswith("| nbdi/Maze40-v0 | NBDI (head ignored, fixed H) | 4 | +0.25 [")


def test_report_band_stops_at_zero_for_a_nonnegative_metric(tmp_path):
    """Returns of 0, 0 and 3 (subtasks done): the t band (mean 1, half-width 7.2) is drawn from 0,
    not from -6; with one negative return it may go below 0."""
    import matplotlib.pyplot as plt
    import yaml

    from nbdi.experiments.report import load_run, plot_curves

    def runs(finals):
        out = []
        for seed, final in enumerate(finals):
            run = tmp_path / f"r{len(finals)}{min(finals)}_{seed}"
            run.mkdir()
            (run / "config.yaml").write_text(yaml.safe_dump({"env": "E-v0", "method": "spirl", "seed": seed}))
            (run / "metrics.csv").write_text(f"env_steps,eval_return\n1000,0.0\n2000,{final}\n")
            out.append(load_run(run))
        return {("E-v0", "spirl"): out}

    lows = []
    real = plt.Axes.fill_between
    plt.Axes.fill_between = lambda ax, x, lo, hi, **k: lows.append(np.min(lo)) or real(ax, x, lo, hi, **k)
    try:
        plot_curves(runs([0.0, 0.0, 3.0]), "E-v0", "eval_return", tmp_path / "a.png", "return")
        plot_curves(runs([-1.0, 0.0, 3.0]), "E-v0", "eval_return", tmp_path / "b.png", "return")
    finally:
        plt.Axes.fill_between = real
    assert lows[0] == 0.0 and lows[1] < -1.0


def _twin_sacs(skills: bool, hidden: int, obs_dim: int = 6, act_dim: int = 3, **cfg):
    """``make(**overrides)`` builds SACs with the same initial weights."""
    torch.manual_seed(0)
    sm = None
    if skills:
        from nbdi.skills.model import SkillModel, SkillModelConfig

        sm = SkillModel(SkillModelConfig(latent_dim=act_dim, prior_hidden=hidden, prior_layers=3), obs_dim, 2)

    def make(**overrides):
        torch.manual_seed(1)
        return SAC(SACConfig(critic_hidden=hidden, actor_hidden=hidden, **{**cfg, **overrides}), obs_dim, act_dim,
                   skill_model=sm)

    return make


def _denormals_flushed() -> bool:
    """Whether a denormal (1e-39) survives arithmetic, over a tensor large enough that torch's
    intra-op workers compute parts of it."""
    x = torch.full((1 << 21,), 1e-39)
    return bool(((x * 1.0) == 0).all())


def test_sac_flushes_denormals_in_every_compute_thread():
    """sac.flush_denormals (the default): denormals become zero in the whole product, the worker
    threads' parts included; with it off, a SAC leaves the mode as it was."""
    torch.set_flush_denormal(False)
    try:
        SAC(SACConfig(flush_denormals=False), 3, 1)
        assert not _denormals_flushed()
        SAC(SACConfig(), 3, 1)
        assert _denormals_flushed()
    finally:
        torch.set_flush_denormal(True)


@pytest.mark.slow
def test_compiled_update_takes_batches_of_one_shape():
    from nbdi.rl.sac_updates import make_update

    update = make_update(_twin_sacs(False, hidden=32)(update="compiled"))
    update(random_batch(16, 6, 3, False))
    with pytest.raises(ValueError, match="batch changed"):
        update(random_batch(8, 6, 3, False))


def test_bad_update_names_and_combinations():
    from nbdi.rl.sac_updates import make_update

    make = _twin_sacs(False, hidden=32)
    with pytest.raises(ValueError, match="update: expected one of"):
        make(update="fused")
    with pytest.raises(ValueError, match="float32"):
        make_update(make(update="reference", precision="bf16"))
    with pytest.raises(ValueError, match="precision"):
        make(precision="fp8")


def test_inplace_adam_is_torch_adam():
    """The compiled update's Adam step (_adam_inplace, its scalars from _adam_hyper) gives
    torch.optim.Adam's parameters and moments over several steps, from a fresh state."""
    from nbdi.rl.sac_analytic import _adam_hyper, _adam_inplace, _adam_state

    g = torch.Generator().manual_seed(0)
    ref = [torch.randn(5, 3, generator=g), torch.randn(4, generator=g)]
    ours = [t.clone() for t in ref]
    opt_ref = torch.optim.Adam(ref, lr=1e-2, betas=(0.8, 0.99), eps=1e-6)
    opt = torch.optim.Adam(ours, lr=1e-2, betas=(0.8, 0.99), eps=1e-6)
    for _ in range(4):
        grads = [torch.randn(t.shape, generator=g) for t in ref]
        for t, grad in zip(ref, grads):
            t.grad = grad
        opt_ref.step()
        exp_avgs, exp_avg_sqs, steps = _adam_state(opt)
        hyper = torch.tensor(_adam_hyper(opt, int(steps[0]) + 1))
        _adam_inplace(ours, grads, exp_avgs, exp_avg_sqs, steps, hyper)
    for a, b in zip(ours, ref):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-7)
        for key in ("exp_avg", "exp_avg_sq", "step"):
            torch.testing.assert_close(opt.state[a][key], opt_ref.state[b][key].float())


def test_compiled_update_continues_from_a_loaded_checkpoint():
    """A compiled update of a SAC that loads an earlier checkpoint of itself steps the loaded
    optimiser state (not the replaced tensors): the same parameters after the same updates again."""
    import copy

    from nbdi.rl.sac_updates import make_update

    sac = _twin_sacs(False, hidden=32)(update="compiled")
    update = make_update(sac)
    b = random_batch(16, 6, 3, False)

    def updates(seeds):
        for seed in seeds:
            torch.manual_seed(seed)
            update(b)
        return [p.detach().clone() for p in [*sac.actor.parameters(), *sac.critic.parameters()]]

    updates([1, 2])
    snapshot = copy.deepcopy(sac.state_dict())
    after = updates([3, 4])
    sac.load_state_dict(copy.deepcopy(snapshot))
    again = updates([3, 4])
    for p, q in zip(again, after):
        torch.testing.assert_close(p, q)
    assert int(sac.critic_opt.state[next(sac.critic.parameters())]["step"]) == 4


@pytest.mark.parametrize("skills", [False, True])
def test_bf16_analytic_update_close_to_fp32(skills):
    """precision=bf16 runs the 256 x 256 products in bfloat16 and the thin first and last layers in
    float32; its gradients stay within a few % of the float32 ones (the critic's at the same
    weights; the actor's after critic steps that differ by as much)."""
    from nbdi.rl.sac_updates import make_update

    make = _twin_sacs(skills, hidden=256)
    ref, low = make(update="analytic", precision="fp32"), make(update="analytic", precision="bf16")
    ref_update, low_update = make_update(ref), make_update(low)
    b = random_batch(256, 6, 3, skills)
    torch.manual_seed(10)
    m_ref = ref_update(b)
    torch.manual_seed(10)
    m_low = low_update(b)
    assert [layer.dtype for layer in low_update.critic.layers] == [torch.float32, torch.bfloat16, torch.float32]
    assert [layer.dtype for layer in ref_update.critic.layers] == [torch.float32] * 3
    for key in m_ref:
        assert m_low[key] == pytest.approx(m_ref[key], rel=2e-2, abs=1e-3), key
    for name in ("actor", "critic"):
        for (pn, p), q in zip(getattr(ref, name).named_parameters(), getattr(low, name).parameters()):
            assert q.grad.dtype == torch.float32
            err = float((q.grad - p.grad).norm() / p.grad.norm())
            # bf16 rounds to 0.4 % per element and the batch sums cancel (deeper layers err more);
            # the actor also sees critics stepped from these slightly different gradients
            assert err < 8e-2, f"{name}.{pn}: relative gradient error {err:.3g}"


@pytest.mark.parametrize("skills", [True, False])
def test_onnx_rollout_policy_follows_the_live_weights(skills):
    """The rollouts' policy on ONNX Runtime gives the torch backend's choices (the same random
    draws, outputs up to float rounding), also after training changed the weights, and the
    frozen prior's outputs."""
    from nbdi.rl.executor import RolloutPolicy
    from nbdi.skills.model import SkillModel, SkillModelConfig

    torch.manual_seed(0)
    shape = (16, 16, 6)
    model = SkillModel(SkillModelConfig(conv_channels=[4, 8]), 4, 2, image_shape=shape) if skills else None
    sac = SAC(SACConfig(critic_obs="views"), 4, 10 if skills else 2, shape, skill_model=model)  # a policy on views
    fast, ref = RolloutPolicy(sac, shape, "onnxruntime"), RolloutPolicy(sac, shape, "torch")
    assert fast.policy is not None and ref.policy is None
    rng = np.random.default_rng(0)
    state = rng.standard_normal((5, 4)).astype(np.float32)
    view = rng.integers(0, 256, (5, *shape), dtype=np.uint8)

    def same_choices():
        for deterministic in (True, False):
            for n in (5, 1, 3):  # batches of any size, one after the other (as the rollouts')
                torch.manual_seed(1)
                a = fast.choose(state[:n], view[:n], deterministic=deterministic)
                torch.manual_seed(1)
                b = ref.choose(state[:n], view[:n], deterministic=deterministic)
                assert a.shape == b.shape == (n, sac.action_dim)
                np.testing.assert_allclose(a, b, rtol=0, atol=1e-5)
        return b

    before = same_choices()
    with torch.no_grad():  # training moves the weights in place
        for p in sac.actor.parameters():
            p.add_(0.05 * torch.randn_like(p))
    after = same_choices()
    assert np.abs(after - before).max() > 1e-3
    # a parameter replaced by a new tensor (not in place) is read too
    last = sac.actor.net[-1]
    last.bias = torch.nn.Parameter(last.bias.detach() + 0.5)
    assert np.abs(same_choices() - after).max() > 1e-3
    if skills:
        for x, y in zip(fast.prior_outputs(state, view), ref.prior_outputs(state, view)):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-5)


def test_auto_falls_back_to_the_analytic_update_when_compiling_fails():
    """sac.update=auto picks the compiled update where a compiler is found; if the graph cannot be
    built, the first update warns and the eager analytic update runs (the same numbers). Asked
    for by name, the compiled update raises instead."""
    from nbdi.rl.sac_updates import make_update

    def broken(*args, **kwargs):
        raise RuntimeError("no working C++ compiler")

    make = _twin_sacs(False, hidden=32)
    b = random_batch(16, 6, 3, False)
    ref_sac = make(update="analytic", precision="fp32")
    ref = make_update(ref_sac)
    auto_sac = make(update="auto", precision="fp32")
    auto = make_update(auto_sac)
    if auto.name != "compiled":
        pytest.skip("no C++ compiler here: auto is the analytic update already")
    auto._step_fn = broken
    with pytest.warns(UserWarning, match="could not be built"):
        torch.manual_seed(5)
        got = auto(b)
    torch.manual_seed(5)
    want = ref(b)
    assert got == pytest.approx(want, rel=1e-5) and auto.fell_back
    named = make_update(make(update="compiled", precision="fp32"))
    named._step_fn = broken
    with pytest.raises(RuntimeError, match="C\\+\\+"):
        named(b)


@pytest.mark.parametrize("bad, key", [(["--envs", "0"], "envs"), (["--steps", "0"], "steps"),
                                      (["--set", "sac.batch_size=0"], "sac.batch_size"),
                                      (["--set", "buffer_size=0"], "buffer_size"),
                                      (["--set", "sac.gamma=5"], "sac.gamma"),
                                      (["--set", "sac.lr=nan"], "sac.lr"),
                                      (["--set", "updates_per_choice=-1"], "updates_per_choice")])
def test_rl_config_out_of_range_is_one_line_and_writes_nothing(tmp_path, capsys, bad, key):
    from nbdi.cli import main

    out = tmp_path / "run"
    assert main(["rl", "--env", "Pendulum-v1", "--method", "sac", "--out", str(out), *bad]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"nbdi: error: {key}: expected") and not out.exists()


@pytest.mark.parametrize("text, message", [("", "empty pipeline config"), ("methods: []\n", "'methods' is empty"),
                                           ("rl:\n  stepz: 10\n", "unknown key"),
                                           ("rl_sac:\n  sac: {gamma: 5}\n", "sac.gamma: expected")])
def test_bad_pipeline_configs_fail_before_any_stage(tmp_path, capsys, text, message):
    """An empty or stage-less pipeline config, or a stage section that does not build its typed
    config, is one error line before anything runs (the dry run included)."""
    from nbdi.cli import main

    config = tmp_path / "pipeline.yaml"
    config.write_text(text + f"out: {tmp_path / 'out'}\n" if text else "")
    assert main(["pipeline", str(config), "--dry-run"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and not (tmp_path / "out").exists()


def test_pipeline_overrides_reach_keys_its_file_does_not_set(tmp_path, capsys):
    """`--set rl.threads=1` works on a config whose rl section lacks the key (or is absent); a
    misspelt key is still one error line before anything runs."""
    from nbdi.cli import main
    from nbdi.config import load_config
    from nbdi.experiments.pipeline import PipelineConfig

    config = tmp_path / "pipeline.yaml"
    config.write_text(f"rl:\n  steps: 100\nout: {tmp_path / 'out'}\n")
    cfg = load_config(PipelineConfig, config, ["rl.threads=1", "rl_nbdi.sac.update=reference"])
    assert cfg.rl == {"steps": 100, "threads": 1} and cfg.rl_nbdi == {"sac": {"update": "reference"}}
    assert main(["pipeline", str(config), "--dry-run", "--set", "rl.threads=1"]) == 0
    capsys.readouterr()
    assert main(["pipeline", str(config), "--dry-run", "--set", "rl.thredas=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown key" in err[0] and "thredas" in err[0] and not (tmp_path / "out").exists()


def _pendulum_batch(workers: int, n: int = 5):
    import gymnasium as gym

    return EnvBatch(lambda i: gym.make("Pendulum-v1", max_episode_steps=13 + i), n, seed=3, workers=workers)


def test_env_workers_step_exactly_as_in_process():
    """EnvBatch over worker processes (env i in worker i % W): the same observations, rewards,
    ends, final observations and reset seeds as in-process, across several auto-resets; a
    factory that fails in a worker is an error naming it."""
    rng = np.random.default_rng(0)
    actions = rng.uniform(-2, 2, (40, 5, 1)).astype(np.float32)
    runs = []
    for workers in (0, 2):
        envs = _pendulum_batch(workers)
        first = envs.first_observation()
        out = [envs.reset(episode_offset=4)[0].copy()]
        for a in actions:
            reward, term, trunc, final_state, _, _ = envs.step(a)
            out += [reward, term, trunc, final_state, envs.state.copy()]
        runs.append((first, out, envs._episode))
        envs.close()
    (first0, out0, ep0), (first2, out2, ep2) = runs
    np.testing.assert_array_equal(first0, first2)
    assert ep0 == ep2 > 4 + 5 + 5  # every environment reset at least twice
    for x, y in zip(out0, out2):
        np.testing.assert_array_equal(x, y)
    assert sum(int(t.sum()) for t in out0[3::5]) >= 10  # truncations happened

    # a spawned worker starts with an empty registry: our own ids must build there too
    import gymnasium as gym

    mazes = EnvBatch(lambda i: gym.make("nbdi/Maze30-v0"), 2, seed=0, workers=1)
    assert set(mazes.first_observation()) == {"state", "view"}
    mazes.close()

    def broken(i):
        raise RuntimeError("no such robot")
    with pytest.raises(ValueError, match="environment worker 0 could not build its environments: "
                                         "RuntimeError: no such robot"):
        EnvBatch(broken, 2, seed=0, workers=1)
