"""What the experiments that change a kitchen dataset share (:mod:`.tool_features`,
:mod:`.hold_actions`): their command line ``make-data SRC DST``, and the atomic copy that
``rewrite`` changes in place."""

from __future__ import annotations

import argparse
from typing import Any, Callable, Optional


def derive_kitchen_dataset(description: str, what: str, rewrite: Callable[[Any, dict], None],
                           argv: Optional[list[str]] = None) -> None:
    """The command line ``make-data SRC DST`` of the experiments that change a kitchen dataset
    (``tool_features``, ``hold_actions``): DST is a copy of SRC that
    ``rewrite(h5 file, attrs)`` has changed in place (``attrs``: the dataset's attributes, written
    back after), written atomically."""
    import json
    import shutil

    import h5py

    from ....io import atomic_path

    ap = argparse.ArgumentParser(description=description)
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("make-data", help=f"copy a kitchen dataset with {what}")
    p.add_argument("src")
    p.add_argument("dst")
    args = ap.parse_args(argv)
    with atomic_path(args.dst, suffix=".h5") as tmp:
        shutil.copyfile(args.src, tmp)
        with h5py.File(tmp, "r+") as f:
            attrs = json.loads(f.attrs["attrs_json"])
            rewrite(f, attrs)
            f.attrs["attrs_json"] = json.dumps(attrs)
    print(f"{args.dst}: {what}")
