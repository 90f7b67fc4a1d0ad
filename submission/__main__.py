"""python -m submission [--mode ff|ffb|both] [--out submission/main.py]"""

import argparse
import sys
from pathlib import Path

from .build import MODES, ROOT, write


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m submission",
                                 description="Build the single-file main.py for the Robotarium.")
    ap.add_argument("--mode", choices=MODES, default="both", help="experiments (default both)")
    ap.add_argument("--out", type=Path, default=ROOT / "submission" / "main.py",
                    help="where to write main.py (default submission/main.py)")
    args = ap.parse_args(argv)
    path = write(args.out, args.mode)
    print(f"wrote {path} (mode {args.mode}, {path.stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
