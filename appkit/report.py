"""One PDF from every part that has run into the same folder.

Each command saves its figures as PNG and a section manifest
(`report_sections/<key>.json`: title, settings, figures with captions); the
PDF is rebuilt from all manifests present, in a fixed order, with the
results page taken from `summary.json`. So `python -m quadrotor all` and
`python -m robotarium_app` writing into one folder give one report. Every
file goes through an `appkit.output.Run`: the new sections of a run, and
the earlier ones it keeps, land together or not at all.
"""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import matplotlib.pyplot as plt
from matplotlib.backends.backend_pdf import PdfPages

ORDER = ("part1", "part2", "part3", "robotarium")


def _text_page(pdf, title, lines, fontsize=8.0):
    per_page = 100
    for i in range(0, max(len(lines), 1), per_page):
        fig = plt.figure(figsize=(8.27, 11.69))
        fig.text(0.06, 0.965, title if i == 0 else f"{title} (continued)", fontsize=14,
                 weight="bold", va="top")
        fig.text(0.06, 0.94, "\n".join(lines[i : i + per_page]), family="monospace",
                 fontsize=fontsize, va="top")
        pdf.savefig(fig)
        plt.close(fig)


def _flatten(prefix, value, out):
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{prefix}.{k}" if prefix else k, v, out)
    elif isinstance(value, (list, tuple)) and len(value) > 4:
        out.append((prefix, "[" + ", ".join(f"{v:.4g}" if isinstance(v, float) else str(v)
                                            for v in value) + "]"))
    else:
        out.append((prefix, f"{value:.6g}" if isinstance(value, float) else str(value)))
    return out


def table(d: dict, width=105) -> list[str]:
    rows = _flatten("", d, [])
    if not rows:
        return []
    key_w = min(max(len(k) for k, _ in rows), 50)
    lines = []
    for k, v in rows:
        wrapped = textwrap.wrap(v, width - key_w - 3) or [""]
        lines.append(f"{k:<{key_w}} : {wrapped[0]}")
        lines += [" " * (key_w + 3) + w for w in wrapped[1:]]
    return lines


def save_section(run, key: str, title: str, figures, settings: dict, run_id: str = "",
                 dpi=110):
    """Write the figures [(name, figure, caption)] as PNG and the section manifest."""
    entries = []
    for name, fig, caption in figures:
        fig.savefig(run.path(f"{name}.png"), dpi=dpi)
        entries.append({"png": f"{name}.png", "caption": caption})
    manifest = {"title": title, "run": run_id, "settings": settings, "figures": entries}
    run.path(f"report_sections/{key}.json").write_text(json.dumps(manifest, indent=1) + "\n")


def _staged_or_committed(run, name) -> Path | None:
    for p in (run.staging / name, run.existing(name)):
        if p.exists():
            return p
    return None


def build(run) -> Path:
    """Write report.pdf from the manifests and summary.json of this run and earlier ones."""
    summary = load_json(_staged_or_committed(run, "summary.json"))
    sections = []
    for key in ORDER:
        path = _staged_or_committed(run, f"report_sections/{key}.json")
        if path is not None:
            sections.append(json.loads(path.read_text()))
    pdf_path = run.path("report.pdf")
    with PdfPages(pdf_path) as pdf:
        _text_page(pdf, "DDP with core_ddp: results",
                   table({k: v for k, v in summary.items() if k != "runs"}))
        for sec in sections:
            run_line = [f"run {sec['run']}", ""] if sec.get("run") else []
            _text_page(pdf, f"{sec['title']}: settings used", run_line + table(sec["settings"]))
            for i, entry in enumerate(sec["figures"], 1):
                png = _staged_or_committed(run, entry["png"])
                if png is None:
                    continue
                img = plt.imread(png)
                h, w = img.shape[:2]
                lines = textwrap.wrap(f"{sec['title']}, figure {i} ({entry['png']}): "
                                      f"{entry['caption']}", 125)
                fig_w = 11.0
                img_h = fig_w * h / w
                text_h = 0.16 * len(lines) + 0.3
                fig = plt.figure(figsize=(fig_w, img_h + text_h))
                ax = fig.add_axes([0, text_h / (img_h + text_h), 1, img_h / (img_h + text_h)])
                ax.imshow(img)
                ax.set_axis_off()
                fig.text(0.02, 0.1 * text_h / (img_h + text_h), "\n".join(lines), fontsize=8,
                         va="bottom")
                pdf.savefig(fig)
                plt.close(fig)
    return pdf_path


def load_json(path) -> dict:
    return json.loads(Path(path).read_text()) if path is not None and Path(path).exists() else {}


def update_summary(run, entries: dict, remove=(), run_id: str = "", info: dict | None = None):
    """Merge `entries` (top-level keys) into summary.json; drop the keys in `remove`; record
    `info` under "runs"[run_id] and keep only the runs an entry still names."""
    data = load_json(_staged_or_committed(run, "summary.json"))
    runs = data.pop("runs", {})
    data.update(entries)
    for key in remove:
        data.pop(key, None)
    if info is not None:
        runs[run_id] = info
    named = {v.get("run") for v in data.values() if isinstance(v, dict)}
    data["runs"] = {k: v for k, v in runs.items() if k in named}
    run.path("summary.json").write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")
