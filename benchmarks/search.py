"""The search's speed and verdicts, whole processes side by side: this code against a revision
before it.

Run from the repository root (after the README's install):

    .venv/bin/python benchmarks/search.py --before REV [--runs 3] [--only NAME ...]

For each problem (the shipped ones in problems/ and the cases of benchmarks/cases/: tight,
fast circles from rest, a fish put beside a circle and turned, a line through an obstacle's
margin) and each command (`fishocp check`, `fishocp solve`), the two codes run in turn,
A B A B ..., ``--runs`` times each, as a user runs them: a fresh process, the search kept
between commands switched off (FISHOCP_CACHE=off) so that each run searches.  The revision
REV is checked out into a temporary git worktree and run with PYTHONPATH pointing at it.
A third row per problem times `check` then `solve` of this code with the search kept
(a fresh cache folder): the solve's time against the check's.

Written to results/benchmark_search.md: per problem and command, each code's verdict and
largest deviation, the medians of their wall-clock and CPU seconds and the ratio of the
medians (before / now).  Medians of a few runs on a shared machine: read the ratios.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "benchmarks" / "cases"
PROBLEMS = ["circle", "line", "tank_wall", "tank_wall_identified", "fast_circle",
            "tight_circle", "s_curve", "envelope", "envelope_free", "paper_inverse", "tracked",
            "corner", "figure_eight"]


def run(code_dir: Path, args: list, env_extra: dict, cwd: Path) -> dict:
    """One whole process of ``fishocp ARGS`` from the code in ``code_dir``: its wall and CPU
    seconds, exit code and verdict line."""
    env = {**os.environ, "PYTHONPATH": str(code_dir), **env_extra}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "fishocp", *map(str, args)], cwd=cwd, env=env,
                       capture_output=True, text=True)
    wall = time.monotonic() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    line = next((ln for ln in p.stdout.splitlines() if ": " in ln), "")
    m = re.search(r": (feasible|infeasible|undecided): ", line)
    dev = re.search(r"max deviation ([0-9.e+-]+) m|smallest worst-case deviation found is "
                    r"([0-9.e+-]+) mm", line)
    d = None
    if dev:
        d = float(dev.group(1)) if dev.group(1) else float(dev.group(2)) / 1e3
    return {"wall_s": wall, "cpu_s": cpu, "code": p.returncode,
            "verdict": m.group(1) if m else f"exit {p.returncode}", "deviation_m": d}


def median(rows, key):
    vals = [r[key] for r in rows if r.get(key) is not None]
    return statistics.median(vals) if vals else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", required=True, help="the git revision to compare against")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--only", nargs="*", default=None, help="these problems only")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "benchmark_search.md")
    args = ap.parse_args(argv)
    cases = [(p, ROOT / "problems" / f"{p}.yaml") for p in PROBLEMS]
    cases += [(f.stem, f) for f in sorted(CASES.glob("*.yaml"))]
    if args.only:
        cases = [c for c in cases if c[0] in args.only]
    rev = subprocess.run(["git", "rev-parse", "--short", args.before], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout.strip()
    now = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout.strip()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        old = tmp / "before"
        subprocess.run(["git", "worktree", "add", "--detach", str(old), args.before], cwd=ROOT,
                       capture_output=True, check=True)
        try:
            for name, file in cases:
                for cmd in ("check", "solve"):
                    got = {"now": [], "before": []}
                    for _ in range(args.runs):
                        for who, code in (("before", old), ("now", ROOT)):
                            out = tmp / f"out-{who}"
                            shutil.rmtree(out, ignore_errors=True)
                            extra = ["--out", out, "--no-plots"] if cmd == "solve" else []
                            # from a folder of its own: `python -m fishocp` run inside
                            # the checkout would import the checkout's package whatever
                            # PYTHONPATH says, and "before" would time the code of now
                            got[who].append(run(code, [cmd, file, *extra],
                                                {"FISHOCP_CACHE": "off"}, tmp))
                    rows.append((name, cmd, got))
                    print(_row(name, cmd, got), flush=True)
                kept = tmp / "kept"
                shutil.rmtree(kept, ignore_errors=True)
                env = {"FISHOCP_CACHE": str(kept)}
                c = run(ROOT, ["check", file], env, tmp)
                s = run(ROOT, ["solve", file, "--out", tmp / "out-kept", "--no-plots"], env,
                        tmp)
                rows.append((name, "check then solve", {"now": [c, s], "before": []}))
                print(f"| {name} | check then solve | check {c['wall_s']:.1f} s, solve "
                      f"{s['wall_s']:.1f} s: {s['wall_s'] / max(c['wall_s'], 1e-9):.2f} |",
                      flush=True)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(old)], cwd=ROOT,
                           capture_output=True)
    write(args.out, rows, rev, now, args.runs)
    return 0


def _fmt(v, unit=""):
    return "-" if v is None else (f"{v * 1e3:.3g} mm" if unit == "mm" else f"{v:.1f}")


def _row(name, cmd, got) -> str:
    a, b = got["before"], got["now"]
    wa, wb = median(a, "wall_s"), median(b, "wall_s")
    ca, cb = median(a, "cpu_s"), median(b, "cpu_s")
    va = "/".join(sorted({r["verdict"] for r in a}))
    vb = "/".join(sorted({r["verdict"] for r in b}))
    ratio = f"{wa / wb:.2f}" if wa and wb else "-"
    return (f"| {name} | {cmd} | {va} {_fmt(median(a, 'deviation_m'), 'mm')} | "
            f"{vb} {_fmt(median(b, 'deviation_m'), 'mm')} | {_fmt(wa)} | {_fmt(wb)} | "
            f"{_fmt(ca)} | {_fmt(cb)} | {ratio} |")


def write(path: Path, rows, rev: str, now: str, runs: int) -> None:
    lines = ["# The search: this code against the one before it, whole processes", "",
             f"Command: `python benchmarks/search.py --before {rev} --runs {runs}`  ",
             f"Code: {now} against {rev}; machine: {platform.system()} {platform.machine()}, "
             f"{os.cpu_count()} CPUs; Python {platform.python_version()}  ",
             f"Date: {time.strftime('%Y-%m-%d')}", "",
             "Medians of the runs, the two codes in turn (A B A B); each run a fresh process "
             "that searches (FISHOCP_CACHE=off). Ratio: before / now, wall-clock.", "",
             "| problem | command | before: verdict, deviation | now: verdict, deviation | "
             "before wall [s] | now wall [s] | before CPU [s] | now CPU [s] | ratio |",
             "|---|---|---|---|---|---|---|---|---|"]
    kept = []
    for name, cmd, got in rows:
        if cmd == "check then solve":
            c, s = got["now"]
            kept.append(f"| {name} | {c['wall_s']:.1f} | {s['wall_s']:.1f} | "
                        f"{s['wall_s'] / max(c['wall_s'], 1e-9):.2f} |")
        else:
            lines.append(_row(name, cmd, got))
    lines += ["", "`check` then `solve` of this code, the search kept between them:", "",
              "| problem | check wall [s] | solve wall [s] | solve / check |", "|---|---|---|---|"]
    lines += kept
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(json.dumps({"written": str(path)}))


if __name__ == "__main__":
    sys.exit(main())
