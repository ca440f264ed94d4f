"""Data collection: scripted experts that write task-agnostic demonstration datasets."""

from contextlib import contextmanager


@contextmanager
def ordered_map(fn, items, workers: int):
    """``fn`` over ``items`` in order: in ``workers`` spawned processes when more than one (results
    still in input order, so a dataset does not depend on the number of workers), else inline."""
    if workers <= 1:
        yield map(fn, items)
        return
    import multiprocessing as mp

    pool = mp.get_context("spawn").Pool(workers)
    try:
        yield pool.imap(fn, items)
    finally:
        pool.close()
        pool.join()
