"""Data collection: scripted experts that write task-agnostic demonstration datasets."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable, Iterator

if TYPE_CHECKING:
    from ..data.native import NativeWriter
    from ..runs import Run


@contextmanager
def ordered_map(fn: Callable, items: Iterable, workers: int) -> Iterator[Iterator]:
    """``fn`` over ``items`` in order: in ``workers`` spawned processes when more than one (results
    still in input order, so a dataset does not depend on the number of workers), else inline."""
    if workers <= 1:
        yield map(fn, items)
        return
    import multiprocessing as mp

    pool = mp.get_context("spawn").Pool(workers)
    try:
        yield pool.imap(fn, items)
    except BaseException:
        # an error or an interrupt: the queued work is not wanted (close() would run all of it first)
        pool.terminate()
        raise
    else:
        pool.close()
    finally:
        pool.join()


def write_chunks(results: Iterable[list], writer: NativeWriter, run: Run, bar: Any,
                 row: Callable[[int, dict], dict]) -> tuple[list[int], int]:
    """Append every chunk's ``(steps, metadata, final)`` episodes to ``writer`` in order, log
    ``row(index, metadata)`` (plus the elapsed seconds) as one metrics row per episode and move
    ``bar`` a chunk at a time. Returns the episode lengths and the number of successes."""
    import time

    t0 = time.perf_counter()
    lengths: list[int] = []
    n_success = 0
    for episodes in results:
        for steps, meta, final in episodes:
            writer.append(steps, meta, final)
            n_success += bool(meta["success"])
            run.log_metrics({**row(len(lengths), meta), "elapsed_s": time.perf_counter() - t0})
            lengths.append(meta["length"])
        bar.update(len(episodes))
        bar.set_postfix(success=f"{n_success / len(lengths):.3f}")
    bar.close()
    return lengths, n_success


def finish_collection(run: Run, path: str | Path, run_dir: str | Path, lengths: list[int], n_success: int,
                      seconds: float,
                      extra: dict) -> dict:
    """The collection summary (counts, success, episode lengths, speed, size; ``extra`` after the
    failures), logged and written to ``run_dir/summary.json``."""
    import json
    from pathlib import Path

    import numpy as np

    from ..io import write_json_atomic

    n_episodes, n_transitions = len(lengths), int(sum(lengths))
    summary = {"path": str(path), "episodes": n_episodes, "transitions": n_transitions,
               "success_rate": n_success / max(1, n_episodes), "failures": n_episodes - n_success, **extra,
               "episode_length": {"min": int(min(lengths)), "mean": float(np.mean(lengths)), "max": int(max(lengths))},
               "seconds": seconds, "transitions_per_second": n_transitions / seconds,
               "bytes": Path(path).stat().st_size, "run_folder": str(run_dir)}
    run.log(f"done: {json.dumps(summary)}")
    write_json_atomic(Path(run_dir) / "summary.json", summary)
    return summary
