import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
_SAMPLE_CANDIDATES = [REPO.parent / "shared" / "data" / "spirl_maze_sample",
                      Path("/work/shared/data/spirl_maze_sample")]
SPIRL_SAMPLE = Path(os.environ["NBDI_SPIRL_SAMPLE"]) if "NBDI_SPIRL_SAMPLE" in os.environ else next(
    (p for p in _SAMPLE_CANDIDATES if p.exists()), _SAMPLE_CANDIDATES[0])


def make_episodes(n=5, seed=0, obs_dim=3, act_dim=2, images=False, min_len=5, max_len=12):
    rng = np.random.default_rng(seed)
    eps = []
    for _ in range(n):
        t = int(rng.integers(min_len, max_len + 1))
        ep = {
            "observations": rng.standard_normal((t, obs_dim)).astype(np.float32),
            "actions": rng.uniform(-1, 1, (t, act_dim)).astype(np.float32),
            "rewards": rng.standard_normal(t).astype(np.float32),
            "terminals": np.zeros(t, dtype=bool),
            "truncations": np.eye(1, t, t - 1, dtype=bool)[0],
        }
        if images:
            ep["images"] = rng.integers(0, 256, (t, 8, 8, 3), dtype=np.uint8)
        eps.append(ep)
    return eps


@pytest.fixture
def episodes():
    return make_episodes()


def random_batch(n: int, obs_dim: int, act_dim: int, skills: bool, image_shape=None) -> dict:
    """A SAC batch of ``n`` random transitions (skills: with the prior's outputs; views: uint8)."""
    import torch

    g = torch.Generator().manual_seed(3)
    b = {"state": torch.randn(n, obs_dim, generator=g), "next_state": torch.randn(n, obs_dim, generator=g),
         "action": torch.rand(n, act_dim, generator=g) * 2 - 1, "reward": torch.randn(n, generator=g),
         "k": torch.randint(1, 11, (n,), generator=g).float(), "done": (torch.rand(n, generator=g) < 0.2).float()}
    if skills:
        for key in ("prior_mu", "next_prior_mu"):
            b[key] = torch.randn(n, act_dim, generator=g)
        for key in ("prior_logstd", "next_prior_logstd"):
            b[key] = torch.randn(n, act_dim, generator=g) * 0.3
    if image_shape is not None:
        for key in ("image", "next_image"):
            b[key] = torch.randint(0, 256, (n, *image_shape), generator=g, dtype=torch.uint8)
    return b


def tiny_pipeline(out, methods=("nbdi", "spirl", "sac"), seeds=(0,)):
    """A maze pipeline small enough for a test: 12 episodes, 100 novelty steps, one skills
    epoch of 15 batches of 32, 1,200 env steps per agent on 4 environments."""
    from nbdi.experiments.pipeline import PipelineConfig

    return PipelineConfig(
        out=str(out), collect={"episodes": 12, "episodes_per_maze": 6, "max_episode_steps": 200},
        novelty={"steps": 100, "eval_every": 50, "val_transitions": 256, "state_novelty_steps": 0},
        skills={"epochs": 1, "steps_per_epoch": 15, "batch_size": 32, "val_segments": 64},
        envs=["nbdi/MazeRandom-v0"],
        rl={"steps": 1200, "envs": 4, "sac": {"batch_size": 32}, "learning_starts": 400, "log_interval": 400,
            "eval_interval": 1200,
            "eval_episodes": 2, "checkpoint_interval": 1200, "env_kwargs": {"max_episode_steps": 150,
                                                                             "max_goal_distance": 4}},
        # flat SAC on the maze reads the state alone: the analytic update (no compile in a test)
        rl_sac={"updates_per_choice": 0.25, "sac": {"update": "analytic"}}, methods=list(methods),
        seeds=list(seeds), parallel=2)


def pytest_configure(config):
    # under pytest-xdist each worker is one of two processes sharing the cores: one torch thread
    # each, or their thread pools would oversubscribe them (CLAUDE.md: "two torch-heavy processes")
    if os.environ.get("PYTEST_XDIST_WORKER"):
        import torch  # (local: only the xdist workers pay for it at configure time)

        torch.set_num_threads(1)
