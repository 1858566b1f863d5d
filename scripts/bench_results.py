#!/usr/bin/env python3
"""Result files of the benchmarks: every `make bench*` run leaves one record in bench/results/.

    from bench_results import write_result
    write_result("bench-eigs", rows, markdown="| mesh | ... |")

writes bench/results/YYYY-MM-DD-<target>-<n>.json (n = 1, 2, ... the first free number of that
day) and, when markdown is given, the .md file of the same name. The JSON holds the date and UTC
time, the git commit, the command line, the machine's core count and load average, and `results`
(whatever the script measured). BENCH_RESULTS=DIR writes elsewhere (e.g. for a quick check).

Command line (used by bench.mk): bench_results.py TARGET [--json FILE] [--md FILE]
copies an existing summary into a new record.
"""
import datetime
import json
import os
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent


def results_dir():
    return pathlib.Path(os.environ.get("BENCH_RESULTS", ROOT / "bench" / "results"))


def _git_commit():
    try:
        r = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True).stdout.strip()
        return r.stdout.strip() + ("-dirty" if dirty else "") if r.returncode == 0 else None
    except OSError:
        return None


def next_stem(target, when=None, folder=None):
    """The first free `YYYY-MM-DD-<target>-<n>` in the results folder."""
    folder = folder or results_dir()
    day = (when or datetime.datetime.now(datetime.timezone.utc)).strftime("%Y-%m-%d")
    n = 1
    while any((folder / f"{day}-{target}-{n}{ext}").exists() for ext in (".json", ".md")):
        n += 1
    return folder / f"{day}-{target}-{n}"


def write_result(target, results, markdown=None, argv=None):
    """Write the record of one run; returns the .json path. Prints where it went on stderr."""
    folder = results_dir()
    folder.mkdir(parents=True, exist_ok=True)
    now = datetime.datetime.now(datetime.timezone.utc)
    stem = next_stem(target, now, folder)
    meta = {
        "target": target,
        "date": now.strftime("%Y-%m-%d"),
        "time_utc": now.strftime("%H:%M:%S"),
        "commit": _git_commit(),
        "command": " ".join(argv if argv is not None else sys.argv),
        "cores": os.cpu_count(),
        "load_average": round(os.getloadavg()[0], 2),
        "results": results,
    }
    js = stem.with_suffix(".json")
    js.write_text(json.dumps(meta, indent=1) + "\n")
    if markdown is not None:
        head = (f"# {target}, {meta['date']} {meta['time_utc']} UTC\n\n"
                f"Commit {meta['commit']}, `{meta['command']}`, {meta['cores']} cores, "
                f"load average {meta['load_average']}.\n\n")
        stem.with_suffix(".md").write_text(head + markdown.rstrip() + "\n")
    print(f"results: {js}", file=sys.stderr)
    return js


def main():
    import argparse

    ap = argparse.ArgumentParser(description="Record an existing benchmark summary in bench/results/.")
    ap.add_argument("target")
    ap.add_argument("--json", help="a JSON summary to store as `results`")
    ap.add_argument("--md", help="a markdown summary to store next to it")
    a = ap.parse_args()
    results = json.loads(pathlib.Path(a.json).read_text()) if a.json else None
    md = pathlib.Path(a.md).read_text() if a.md else None
    write_result(a.target, results, md)


if __name__ == "__main__":
    main()
