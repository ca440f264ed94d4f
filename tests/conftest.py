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
