"""Registry entry for nbdi's own HDF5 format (see :mod:`nbdi.data.native`)."""

from ..native import is_native, read_native
from .registry import EpisodeSource, Format, register_format


def _read(path: str) -> EpisodeSource:
    ds = read_native(path, lazy=True)

    def episodes():
        try:
            for e in range(ds.num_episodes):
                yield ds.episode(e), ds.metadata[e], {k: v[e] for k, v in ds.final.items()}
        finally:
            ds.close()

    attrs = {k: v for k, v in ds.attrs.items() if k != "format"}
    return EpisodeSource(attrs=attrs, num_episodes=ds.num_episodes, episodes=episodes())


register_format(Format("native", "nbdi HDF5 trajectories file", is_native, _read))
