"""Two demo_gen output directories hold the same datasets: every HDF5 array and attribute, every JSON value.

    python scripts/compare_datasets.py DIR_A DIR_B

Walks both trees (``trajectory.h5``, ``*.json``, ``*.jsonl``), prints one line per difference and exits 1
on any (0 when equal). Provenance and timing are not compared: the git commit, versions, machine and every
wall-clock field (``timing``, keys ending in ``_s`` or ``_ms``) differ between any two runs. Arrays must
match bit for bit (NaN equal to NaN), with the same dtype and shape.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import h5py
import numpy as np

IGNORED_KEYS = {"provenance", "timing", "git_commit"}
IGNORED_SUFFIXES = ("_s", "_ms")


def ignored(key: str) -> bool:
    return key in IGNORED_KEYS or key.endswith(IGNORED_SUFFIXES)


def json_differences(a, b, where: str) -> list[str]:
    """Differences between two parsed JSON values, ignoring provenance and timing keys."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{where}: key {k!r} only in {'A' if k in a else 'B'}"
               for k in sorted(set(a) ^ set(b)) if not ignored(k)]
        for key in sorted(set(a) & set(b)):
            if not ignored(key):
                out += json_differences(a[key], b[key], f"{where}.{key}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{where}: length {len(a)} != {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in json_differences(x, y, f"{where}[{i}]")]
    return [] if a == b else [f"{where}: {a!r} != {b!r}"]


def read_json(path: Path):
    if path.suffix == ".jsonl":
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return json.loads(path.read_text())


def attr_differences(a, b, where: str) -> list[str]:
    out = [f"{where}: attribute {k!r} only in {'A' if k in a.attrs else 'B'}"
           for k in sorted(set(a.attrs) ^ set(b.attrs))]
    for key in sorted(set(a.attrs) & set(b.attrs)):
        x, y = a.attrs[key], b.attrs[key]
        if not (type(x) is type(y) and np.array_equal(x, y)):
            out.append(f"{where}: attribute {key!r}: {x!r} != {y!r}")
    return out


def h5_differences(path_a: Path, path_b: Path, where: str) -> list[str]:
    out = []
    with h5py.File(path_a, "r") as fa, h5py.File(path_b, "r") as fb:
        names_a, names_b = set(), set()
        fa.visit(names_a.add)
        fb.visit(names_b.add)
        out += [f"{where}/{n}: only in {'A' if n in names_a else 'B'}" for n in sorted(names_a ^ names_b)]
        out += attr_differences(fa, fb, where)
        for name in sorted(names_a & names_b):
            a, b = fa[name], fb[name]
            out += attr_differences(a, b, f"{where}/{name}")
            if isinstance(a, h5py.Group) != isinstance(b, h5py.Group):
                out.append(f"{where}/{name}: a group in one file, a dataset in the other")
            elif isinstance(a, h5py.Dataset):
                x, y = a[()], b[()]
                if (x.dtype, x.shape) != (y.dtype, y.shape):
                    out.append(f"{where}/{name}: {x.dtype}{x.shape} != {y.dtype}{y.shape}")
                elif not np.array_equal(x, y, equal_nan=x.dtype.kind in "fc"):
                    out.append(f"{where}/{name}: values differ (max |a-b| = {np.max(np.abs(x - y.astype(x.dtype)))})")
    return out


def differences(dir_a: Path, dir_b: Path) -> list[str]:
    def files(root: Path) -> set[Path]:
        return {p.relative_to(root) for p in root.rglob("*") if p.suffix in (".h5", ".json", ".jsonl")}

    files_a, files_b = files(dir_a), files(dir_b)
    out = [f"{p}: only in {'A' if p in files_a else 'B'}" for p in sorted(files_a ^ files_b)]
    for rel in sorted(files_a & files_b):
        if rel.suffix == ".h5":
            out += h5_differences(dir_a / rel, dir_b / rel, str(rel))
        else:
            out += json_differences(read_json(dir_a / rel), read_json(dir_b / rel), str(rel))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dir_a", type=Path)
    parser.add_argument("dir_b", type=Path)
    args = parser.parse_args(argv)
    found = differences(args.dir_a, args.dir_b)
    for line in found:
        print(line)
    print(f"{len(found)} difference(s)" if found else "no differences")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
