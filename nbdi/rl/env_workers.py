"""Environments stepped in worker processes, for :class:`~nbdi.rl.collector.EnvBatch`.

A lock-step of ``E`` physics-bound environments (the MuJoCo kitchen: ~2 ms per step) runs on one
core when they live in the learner's process. :class:`EnvWorkers` splits them over ``W``
processes (environment ``i`` in worker ``i % W``) and steps them all with one message per worker
and lock-step; resets travel only when an episode has ended. Each environment is built, seeded and
stepped exactly as in-process, so the numbers are the same (tested); only the wall-clock differs
(``benchmarks/bench_env_workers.py``).

Workers are started with ``spawn`` (a fork of a process whose PyTorch / OpenMP threads are
running can deadlock) and receive the environment factory through cloudpickle (Gymnasium's own
dependency), so a closure works as a factory.
"""

from __future__ import annotations

import multiprocessing as mp
from typing import Any, Callable, Optional

import numpy as np


def _serve(conn, make_bytes: bytes, indices: list[int]) -> None:
    import os

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import cloudpickle

    from .. import envs as _registers_nbdi_ids  # noqa: F401  (a spawned worker starts with no registry)

    try:
        make = cloudpickle.loads(make_bytes)
        envs = [make(i) for i in indices]
    except Exception as exc:  # noqa: BLE001  (reported to the learner, which raises it)
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ready", (envs[0].observation_space, envs[0].action_space)))
    try:
        while True:
            cmd, payload = conn.recv()
            if cmd == "step":
                conn.send([env.step(a) for env, a in zip(envs, payload)])
            elif cmd == "reset":  # [(local index, seed), ...]
                conn.send([envs[j].reset(seed=s) for j, s in payload])
            elif cmd == "close":
                for env in envs:
                    env.close()
                conn.send(None)
                return
    except (EOFError, ConnectionError, KeyboardInterrupt):  # the learner went away (its end of the pipe
        # closed or reset as it exited) or was interrupted
        return


class EnvWorkers:
    """``n`` environments from ``make_env(i)`` in ``workers`` processes; the interface that
    :class:`~nbdi.rl.collector.EnvBatch` uses: ``step(actions) -> [(obs, r, te, tr, info)] * n``,
    ``reset([(i, seed), ...]) -> [(obs, info), ...]``, ``observation_space``, ``action_space``."""

    def __init__(self, make_env: Callable[[int], Any], n: int, workers: int):
        import cloudpickle

        if workers < 1:
            raise ValueError(f"env workers must be >= 1, got {workers}")
        self.n, self.workers = int(n), min(int(workers), int(n))
        self.owner = [i % self.workers for i in range(self.n)]  # environment i -> its worker
        self.local = [i // self.workers for i in range(self.n)]  # and its index there
        ctx = mp.get_context("spawn")
        payload = cloudpickle.dumps(make_env)
        self._conns, self._procs = [], []
        for w in range(self.workers):
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_serve, args=(child, payload, list(range(w, self.n, self.workers))),
                               daemon=True, name=f"nbdi-env-worker-{w}")
            proc.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(proc)
        for w in range(self.workers):
            status, info = self._recv(w)
            if status == "error":
                self.close()
                raise ValueError(f"environment worker {w} could not build its environments: {info}")
            self.observation_space, self.action_space = info

    def _recv(self, w: int):
        try:
            return self._conns[w].recv()
        except EOFError:
            raise RuntimeError(f"environment worker {w} died (exit code {self._procs[w].exitcode})") from None

    def step(self, actions: np.ndarray) -> list[tuple]:
        for w, conn in enumerate(self._conns):
            conn.send(("step", [actions[i] for i in range(w, self.n, self.workers)]))
        per_worker = [self._recv(w) for w in range(self.workers)]
        return [per_worker[self.owner[i]][self.local[i]] for i in range(self.n)]

    def reset(self, requests: list[tuple[int, Optional[int]]]) -> list[tuple]:
        """Reset environments ``i`` with ``seed``, in the order given; ``[(obs, info), ...]``."""
        by_worker: dict[int, list[tuple[int, Optional[int]]]] = {}
        for i, seed in requests:
            by_worker.setdefault(self.owner[i], []).append((self.local[i], seed))
        for w, reqs in by_worker.items():
            self._conns[w].send(("reset", reqs))
        answers = {w: iter(self._recv(w)) for w in by_worker}
        return [next(answers[self.owner[i]]) for i, _ in requests]

    def close(self) -> None:
        for conn in self._conns:
            try:
                conn.send(("close", None))
                conn.recv()
            except (EOFError, BrokenPipeError, OSError):
                pass
            conn.close()
        for proc in self._procs:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()
        self._conns, self._procs = [], []
