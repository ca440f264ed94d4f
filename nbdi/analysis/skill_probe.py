"""``nbdi skills probe``: a trained skill model in closed loop, before any RL.

The downstream agent's policy starts as a copy of the prior, so how the skills behave when the
prior alone picks them is where every skill-space SAC run begins. This runs episodes in which
``z ~ p(z | s)`` (or its mean) is chosen at every decision, the frozen decoder acts until its
termination head fires or ``H`` steps pass, and the next skill is chosen at once. It reports

- the episode returns and successes (what the skills reach without learning);
- the executed skill lengths, in the paper's bins (compare with the labelled data's lengths);
- how often the termination head fires along the episode, per bin of episode step. On the
  demonstrations' own states the head fires at about the labelled decision-point rate; a rate
  that climbs with the episode step says the closed-loop states drift off the data, where the
  head's output is an extrapolation.

Writes ``OUT/probe.json``, ``OUT/metrics.csv`` (one row per episode), ``OUT/plots/probe.png``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..config import require_choice

Z_MODES = ("sample", "mean")
TERMINATION_MODES = ("threshold", "sample", "never")


@dataclass
class ProbeConfig:
    skills: str = ""  # skill run folder from `nbdi skills fit`
    env: str = "nbdi/Maze40-v0"
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    episodes: int = 32
    envs: int = 8
    z: str = "sample"  # sample: z ~ p(z|s); mean: the prior's mean
    termination: str = "threshold"  # threshold: p > 0.5 (RL's default); sample: Bernoulli; never: H steps
    min_skill_length: int = 1  # the head is ignored until a skill has run this many steps (as `nbdi rl`'s)
    time_bins: int = 8  # bins of episode step for the termination rate
    seed: int = 0


def _labelled_reference(meta: dict) -> dict:
    """The labelled data's skill statistics (from ``nbdi novelty label``), when its summary is there."""
    labels = meta.get("labels")
    if not labels or labels in ("", "None"):
        return {}
    summary = Path(labels).with_suffix(".json")
    if not summary.exists():
        return {}
    s = json.loads(summary.read_text())
    return {k: s[k] for k in ("decision_point_fraction", "skills_shorter_than_H", "mean_skill_length",
                              "skill_length_bins") if k in s}


def probe_skills(cfg: ProbeConfig, out: str | Path | None = None, *, progress: bool = True) -> dict:
    from ..defaults import SKILL_LENGTH_TABLE
    from ..progress import progress_bar
    from ..rl.collector import EnvBatch, SMDPCollector, split_obs
    from ..rl.executor import SkillExecutor
    from ..rl.train import RLConfig, check_skills_fit_env, make_env_fn
    from ..seeding import derive_seed
    from ..skills.train import LoadedSkills

    require_choice(cfg.z, "z", Z_MODES)
    require_choice(cfg.termination, "termination", TERMINATION_MODES)
    if cfg.episodes < 1 or cfg.envs < 1:
        raise ValueError(f"episodes and envs must be >= 1, got {cfg.episodes} and {cfg.envs}")
    if not cfg.skills:
        raise ValueError("probe needs --skills RUN (a run of `nbdi skills fit`)")
    if out is not None and Path(out).resolve() == Path(cfg.skills).resolve():  # the probe replaces checkpoints/
        raise ValueError(f"--out {out} is the skill model's own run folder; give the probe a folder of its own")
    sk = LoadedSkills.load(cfg.skills)
    model, h = sk.model, sk.horizon
    envs = EnvBatch(make_env_fn(RLConfig(env=cfg.env, env_kwargs=cfg.env_kwargs)), cfg.envs,
                    derive_seed(cfg.seed, "probe-env"))
    state0, view0 = split_obs(envs.first_observation(), cfg.env)
    check_skills_fit_env(sk, f"{cfg.skills} on {cfg.env}", state0, view0, envs.action_low.shape[0])
    meta = sk.meta
    rng = np.random.default_rng(derive_seed(cfg.seed, "probe"))
    gen = torch.Generator().manual_seed(derive_seed(cfg.seed, "probe-z"))
    decoder = SkillExecutor(model)
    fired_at: list[tuple[np.ndarray, np.ndarray]] = []  # (episode step, fired) of counted steps

    # exactly cfg.episodes episodes, spread over the environments
    per_env = cfg.episodes // cfg.envs + (np.arange(cfg.envs) < cfg.episodes % cfg.envs)
    finished = np.zeros(cfg.envs, int)

    def executor(z, state, view):
        """The decoder; it decides termination itself and records what it decided (the collector
        reads its 0 / 1 answer)."""
        a, p = decoder(z, state, view)
        if cfg.termination == "never":
            fire = np.zeros(len(p), bool)
        elif cfg.termination == "sample":
            fire = rng.random(len(p)) < p
        else:
            fire = p > 0.5
        fire &= col.k + 1 >= cfg.min_skill_length  # col.k: the steps the skill ran before this one
        active = finished < per_env
        fired_at.append((col.ep_length[active].copy(), fire[active]))
        return a, fire.astype(np.float32)

    # the executor applies min_skill_length itself, so that the decisions it records are the ones made
    col = SMDPCollector(envs, executor, horizon=h, gamma=1.0, choice_dim=sk.latent_dim, preprocess=sk.normaliser)
    col.reset()
    bar = progress_bar(total=cfg.episodes, desc="probe", unit="ep", disable=not progress)
    skill_lengths: list[int] = []
    episodes: list[dict] = []
    with torch.inference_mode():
        while (finished < per_env).any():
            idx = np.flatnonzero(col.need_choice)
            if len(idx):
                s = torch.from_numpy(np.ascontiguousarray(col.state[idx], np.float32))
                v = torch.from_numpy(col.view[idx]) if sk.uses_images else None
                mu, ls = model.prior_dist(s, v)
                z = mu if cfg.z == "mean" else mu + ls.exp() * torch.randn(mu.shape, generator=gen)
                col.set_choices(idx, z.numpy())
            active = finished < per_env
            n_before = len(col.stats.returns)
            tr = col.step()
            keep = active[tr["env"]]
            skill_lengths.extend(tr["k"][keep].astype(int).tolist())
            for j in range(n_before, len(col.stats.returns)):
                i = col.stats.envs[j]
                if finished[i] < per_env[i]:
                    finished[i] += 1
                    bar.update(1)
                    episodes.append({"episode": len(episodes), "env": i, "return": col.stats.returns[j],
                                     "success": col.stats.successes[j], "score": col.stats.scores[j],
                                     "length": col.stats.lengths[j]})
    bar.close()
    envs.close()
    lengths = np.asarray(skill_lengths)
    steps = np.concatenate([t for t, _ in fired_at])
    fired = np.concatenate([f for _, f in fired_at])
    edges = np.linspace(0, max(1, int(steps.max()) + 1), cfg.time_bins + 1)
    which = np.clip(np.searchsorted(edges, steps, side="right") - 1, 0, cfg.time_bins - 1)
    rate = [float(fired[which == b].mean()) if (which == b).any() else math.nan for b in range(cfg.time_bins)]
    rets = np.array([e["return"] for e in episodes])
    succ = np.array([e["success"] for e in episodes], float)
    scores = np.array([e["score"] for e in episodes], float)
    summary = {
        "skills": str(cfg.skills), "mode": meta.get("mode"), "env": cfg.env, "z": cfg.z,
        "termination": cfg.termination, "horizon": h, "episodes": len(episodes),
        "return_mean": float(rets.mean()), "return_max": float(rets.max()),
        "success": float(np.nanmean(succ)) if np.isfinite(succ).any() else math.nan,
        # the environment's episode score (e.g. blocks stacked), NaN where it has none
        "score": float(np.nanmean(scores)) if np.isfinite(scores).any() else math.nan,
        "skills_executed": len(lengths),
        "skill_len_mean": float(lengths.mean()) if len(lengths) else math.nan,
        "skill_frac_short": float((lengths < h).mean()) if len(lengths) else math.nan,
        **{f"skill_len_{lo}_{hi}": float(((lengths >= lo) & (lengths <= hi)).mean()) if len(lengths) else math.nan
           for lo, hi in SKILL_LENGTH_TABLE},
        "termination_rate": float(fired.mean()),
        "termination_rate_by_step": {f"{int(edges[b])}-{int(edges[b + 1]) - 1}": rate[b]
                                     for b in range(cfg.time_bins)},
        "labelled_data": _labelled_reference(meta),
    }
    if out is not None:
        _write(cfg, Path(out), summary, episodes, lengths, edges, rate)
    return summary


def _write(cfg, out: Path, summary: dict, episodes: list[dict], lengths: np.ndarray, edges, rate) -> None:
    from ..io import write_json_atomic
    from ..runs import Run

    with Run(out, cfg, overwrite=True, name="probe") as run:
        for e in episodes:
            run.log_metrics(e)
        run.log(f"probe: {json.dumps(summary)}")
    write_json_atomic(out / "probe.json", summary)
    _plot(summary, lengths, edges, rate, out / "plots" / "probe.png")


def _plot(summary: dict, lengths: np.ndarray, edges, rate, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plots import save_figure

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.4))
    h = summary["horizon"]
    a.hist(lengths, bins=np.arange(1, h + 2) - 0.5, color="tab:blue")
    a.set_xlabel("executed skill length")
    a.set_ylabel("skills")
    a.set_title(f"{summary['mode']} skills, prior z ({summary['z']}): {summary['skill_frac_short']:.0%} < H",
                fontsize=9)
    centres = 0.5 * (np.asarray(edges[:-1]) + np.asarray(edges[1:]))
    b.plot(centres, rate, "o-", color="tab:red", label="closed loop (prior)")
    ref = summary["labelled_data"].get("decision_point_fraction")
    if ref is not None:
        b.axhline(ref, color="0.4", ls="--", label="decision points in the data")
    b.set_xlabel("episode step")
    b.set_ylabel("termination rate per step")
    b.set_ylim(0, max(0.05, np.nanmax(rate) * 1.15 if np.isfinite(rate).any() else 1))
    b.legend(fontsize=8)
    b.set_title(f"{summary['env']}: return {summary['return_mean']:.2f} (max {summary['return_max']:.0f})",
                fontsize=9)
    save_figure(fig, path)
