"""python -m appkit.pages REPORT.pdf FOLDER: PNG images of the report's cover, part 3 and
Robotarium pages (the README's look from outside), rendered with pypdfium2.

The pages are found by their section titles, on the first page after the contents
that holds them.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

PAGES = {"report_cover.png": None, "report_part3.png": "Part 3: obstacle avoidance",
         "report_robotarium.png": "Robotarium: a unicycle"}


def page_texts(pdf) -> list[str]:
    return [pdf[i].get_textpage().get_text_bounded() for i in range(len(pdf))]


def find(texts: list[str], title: str) -> int:
    """The first page after the contents that holds `title`."""
    after = next((i for i, t in enumerate(texts) if "Contents" in t), 0) + 1
    for i in range(after, len(texts)):
        if title in texts[i]:
            return i
    raise ValueError(f"no page after the contents holds {title!r}")


def render(report: Path, folder: Path, scale: float = 1.0) -> list[Path]:
    import pypdfium2 as pdfium
    pdf = pdfium.PdfDocument(str(report))
    texts = page_texts(pdf)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name, title in PAGES.items():
        i = 0 if title is None else find(texts, title)
        pdf[i].render(scale=scale).to_pil().save(folder / name)
        out.append(folder / name)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m appkit.pages", description=__doc__)
    ap.add_argument("report", type=Path)
    ap.add_argument("folder", type=Path)
    ap.add_argument("--scale", type=float, default=1.0, help="pixels per point (default 1)")
    args = ap.parse_args(argv)
    try:
        for path in render(args.report, args.folder, args.scale):
            print(f"wrote {path}")
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
