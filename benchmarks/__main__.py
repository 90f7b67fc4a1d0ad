"""python -m benchmarks [--quick] [--out FILE] [--page FILE] [--page-from FILE [FILE ...]]
    [--only CASE[,CASE]]

Speed, side by side with IPOPT and Crocoddyl, and the consensus planner of many robots
against the joint one and at swarm scale: writes the numbers to --out
(results/benchmarks.json) and the page docs/performance.md rendered from them
(`benchmarks.page`); --page-from renders the page from an earlier JSON file only.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import sys
import time
from pathlib import Path

from . import cases, page, swarm


def machine() -> dict:
    info = {"python": platform.python_version(), "platform": platform.platform(),
            "cpus": os.cpu_count()}
    try:
        import numpy as np
        info["numpy"] = np.__version__
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return info


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks",
                                 description=__doc__.split("\n\n")[1])
    ap.add_argument("--quick", action="store_true", help="fewer runs and cases (a smoke test)")
    ap.add_argument("--runs", type=int, default=None, help="timed runs per figure (default 9)")
    ap.add_argument("--out", type=Path, default=Path("results/benchmarks.json"))
    ap.add_argument("--page", type=Path, default=Path("docs/performance.md"),
                    help="the Markdown page rendered from the results (default "
                         "docs/performance.md)")
    ap.add_argument("--page-from", type=Path, metavar="JSON", nargs="+",
                    help="only render --page from this benchmarks.json, run nothing; with "
                         "more than one, the page is the first's, headed by every run's "
                         "headline figures side by side")
    ap.add_argument("--only", metavar="CASE[,CASE]",
                    help="run these cases alone and update them in --out (" + ", ".join(CASES)
                    + ")")
    ap.add_argument("--plain-allocator", action="store_true",
                    help="skip core_ddp.allocator.tune_allocator() (which the project's CLIs call)")
    args = ap.parse_args(argv)
    if args.page_from is not None:
        runs = []
        for path in args.page_from:
            try:
                r = json.loads(path.read_text())
            except (OSError, ValueError) as exc:
                print(f"error: --page-from {path}: cannot read it ({exc})", file=sys.stderr)
                return 2
            if not (isinstance(r, dict) and isinstance(r.get("machine"), dict)
                    and isinstance(r.get("part1"), dict)):
                print(f"error: --page-from {path}: not the results of python -m benchmarks "
                      f"(no machine and part1 entries)", file=sys.stderr)
                return 2
            runs.append((r, str(path)))
        try:
            write_page(args.page, page.render(*runs[0], others=tuple(runs[1:])))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            print(f"error: cannot render {args.page_from[0]}: {exc!r}", file=sys.stderr)
            return 2
        print(f"wrote {args.page}")
        return 0
    if args.runs is not None and args.runs < 1:
        print(f"error: --runs must be at least 1, got {args.runs}", file=sys.stderr)
        return 2
    only = None if args.only is None else [c.strip() for c in args.only.split(",")]
    if only is not None:
        unknown = [c for c in only if c not in CASES]
        if unknown or not only:
            print(f"error: --only {args.only}: no case {unknown[0] if unknown else ''!r}; the "
                  f"cases are {', '.join(CASES)}", file=sys.stderr)
            return 2
        try:
            earlier = json.loads(args.out.read_text())
        except (OSError, ValueError) as exc:
            print(f"error: --only updates --out {args.out}, which cannot be read ({exc}): run "
                  f"every case first", file=sys.stderr)
            return 2
    runs = args.runs or (2 if args.quick else 9)
    from core_ddp.allocator import tune_allocator
    tuned = False if args.plain_allocator else tune_allocator()
    r = {"machine": machine(), "date": time.strftime("%Y-%m-%d"), "runs": runs,
         "quick": args.quick, "allocator_tuned": tuned}
    if only is not None:
        r = {**earlier, "updated": {**earlier.get("updated", {}),
                                    **{c: r["date"] for c in only}}}
    for key in CASES if only is None else only:
        print(f"running {key} ...", file=sys.stderr, flush=True)
        gc.collect()
        gc.freeze()   # earlier cases' objects out of the collector's way
        if key == "part3":
            r[key] = cases.part3(runs, args.quick, r["part1"]["hybrid"]["time_s"]["median"])
        else:
            r[key] = CASES[key](runs, args.quick)
    text = page.render(r, str(args.out))
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(r, indent=2) + "\n")
    write_page(args.page, text)
    print(f"wrote {args.out} and {args.page}")
    return 0


# Every case, in the order they run (part 3 last: it is timed against part 1).
CASES = {"part1": cases.quadrotor_part1, "scaling": cases.scaling, "mpc": cases.mpc,
         "unicycle": cases.unicycle, "robotarium": cases.robotarium, "fleet": cases.fleet,
         "planners": swarm.planners, "swarm": swarm.swarm, "sweep": cases.sweep,
         "integrators": cases.integrators, "hand_vs_generated": cases.hand_vs_generated,
         "standard_problems": cases.standard_problems, "part3": None}


def write_page(path: Path, text: str):
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    tmp.replace(path)


if __name__ == "__main__":
    sys.exit(main())
