"""Copy the demos of one mask of a robomimic file into a new file, renumbered, with a ``train`` mask.

For datasets made of one skill group, e.g. the worse operators of an ``mh`` collection (then annotate it
with ``phirl annotate``; ``--filter-key`` cannot be used with annotations of the whole file):

    phirl collect --env pointlift --preset mh --n-demos 120 --seed 0 --out mh120.hdf5
    python experiments/extract_mask.py mh120.hdf5 worse worse40.hdf5
    phirl annotate --dataset worse40.hdf5 --out worse40_annotations.json --fraction 0.1
"""

from __future__ import annotations

import argparse

import h5py
import numpy as np


def main() -> None:
    """Write the mask's demos to a new file (refused if it exists)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source")
    parser.add_argument("mask")
    parser.add_argument("out")
    args = parser.parse_args()
    try:
        src = h5py.File(args.source, "r")
    except OSError as err:
        raise SystemExit(f"{args.source}: cannot be read as HDF5: {err}") from None
    with src:
        if f"mask/{args.mask}" not in src:
            known = sorted(src.get("mask", {}))
            raise SystemExit(f"{args.source}: mask/{args.mask}: no such mask (has {known})")
        names = [n.decode() for n in src[f"mask/{args.mask}"][()]]
        try:
            dst = h5py.File(args.out, "w-")
        except (OSError, FileExistsError) as err:
            raise SystemExit(f"{args.out}: cannot be created (it must not exist yet): {err}") from None
        with dst:
            data = dst.create_group("data")
            data.attrs.update(dict(src["data"].attrs))
            for i, name in enumerate(names):
                src.copy(src[f"data/{name}"], data, name=f"demo_{i}")
            demos = [data[f"demo_{i}"] for i in range(len(names))]
            data.attrs["total"] = sum(int(d.attrs["num_samples"]) for d in demos)
            dst.create_dataset("mask/train", data=np.array([f"demo_{i}".encode() for i in range(len(names))]))
            won = sum(bool(d.attrs.get("success", True)) for d in demos)
    print(f"wrote {args.out}: {len(names)} demos of mask {args.mask!r}, {won} successful")


if __name__ == "__main__":
    main()
