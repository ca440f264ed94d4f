import random

import numpy as np
import torch

from nbdi.seeding import derive_seed, seed_everything


def _draw(seed):
    rng = seed_everything(seed)
    model = torch.nn.Linear(4, 1)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    x = torch.randn(64, 4)
    losses = []
    for _ in range(20):
        loss = ((model(x) - x.sum(1, keepdim=True)) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    return random.random(), np.random.rand(), rng.random(), losses


def test_one_seed_seeds_python_numpy_torch():
    a, b, c = _draw(5), _draw(5), _draw(6)
    assert a == b
    assert a[0] != c[0] and a[1] != c[1] and a[2] != c[2] and a[3] != c[3]
    assert a[3][-1] < a[3][0]  # the tiny regression actually trains


def test_derived_seeds_are_stable_and_distinct():
    assert derive_seed(0, "env", 1) == derive_seed(0, "env", 1)
    seeds = {derive_seed(0, "env", i) for i in range(100)} | {derive_seed(1, "env", 0)}
    assert len(seeds) == 101
