"""python -m submission [--mode ff|ffb|both] [--out FILE]: build the Robotarium upload."""

import argparse
import sys
from pathlib import Path

from .build import MODES, ROOT, write
from .flatten import BuildError


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m submission",
                                 description="Build main.py, the single plain Python file the "
                                             "Robotarium's upload form takes.")
    ap.add_argument("--mode", choices=MODES, default="both",
                    help="the experiments of its SETTINGS block (default both)")
    ap.add_argument("--out", type=Path, default=ROOT / "submission" / "main.py",
                    help="where to write it (default submission/main.py)")
    args = ap.parse_args(argv)
    try:
        flat = write(args.out, args.mode)
    except BuildError as exc:
        print(f"error: the build refused to write {args.out}: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"error: cannot write {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    lines = args.out.read_text().count("\n")
    print(f"wrote {args.out} (mode {args.mode}, {lines} lines) from {len(flat.modules)} source "
          f"files: {', '.join(flat.modules)}")
    if flat.omitted:
        print(f"nothing needed from: {', '.join(flat.omitted)}")
    if flat.absent:
        print(f"left out (needs a package the testbed lacks): "
              f"{', '.join(sorted(set(v.split(' (')[0] for v in flat.absent.values())))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
