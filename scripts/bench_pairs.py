#!/usr/bin/env python3
"""Pair list of a benchmark dataset in ../shared/data, for bench.mk.

Usage: bench_pairs.py SHARED DATASET PAIRS   -> prints `A__B` words (shape 1 = A, shape 2 = B)

- faust_r_5k, tosca_r_5k_isometric, tosca_r_5k_nonisometric: the dataset's pairs_shared.txt
  (the source repo's test pairs whose shapes are both present), first column = shape 1.
- faust_6890: no pair list of its own; the same tr_reg pairs as faust_r_5k's pairs_shared.txt.

PAIRS=N keeps N pairs evenly spread over the list (indices floor(i * total / N)), so a short run
still covers several classes; PAIRS=all (or 0) keeps every pair. Prints nothing (and a note on
stderr) when the dataset folder is absent.
"""
import pathlib
import sys

LISTS = {
    "faust_r_5k": "faust_r_5k/pairs_shared.txt",
    "faust_6890": "faust_r_5k/pairs_shared.txt",
    "tosca_r_5k_isometric": "tosca_r_5k_isometric/pairs_shared.txt",
    "tosca_r_5k_nonisometric": "tosca_r_5k_nonisometric/pairs_shared.txt",
}


def main():
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    shared, dataset, npairs = pathlib.Path(sys.argv[1]), sys.argv[2], sys.argv[3]
    if dataset not in LISTS:
        sys.exit(f"bench_pairs.py: unknown DATASET '{dataset}' (one of {', '.join(LISTS)})")
    folder = shared / dataset
    lst = shared / LISTS[dataset]
    if not folder.is_dir() or not lst.is_file():
        print(f"bench: {folder} not present, skipping {dataset}", file=sys.stderr)
        return
    pairs = []
    for ln, line in enumerate(lst.read_text().splitlines(), 1):
        t = line.split()
        if not t:
            continue
        if len(t) != 2:
            sys.exit(f"bench_pairs.py: {lst}: line {ln}: expected two shape names")
        if not all((folder / f"{s}.off").is_file() for s in t):
            continue
        pairs.append(f"{t[0]}__{t[1]}")
    n = len(pairs) if npairs in ("all", "0") else int(npairs)
    if 0 < n < len(pairs):
        pairs = [pairs[(i * len(pairs)) // n] for i in range(n)]
    print(" ".join(pairs))


if __name__ == "__main__":
    main()
