"""One PDF with every figure, a caption each, the results and the settings used."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import matplotlib.pyplot as plt
from matplotlib.backends.backend_pdf import PdfPages


def _text_page(pdf, title, lines, fontsize=8.5):
    fig = plt.figure(figsize=(8.27, 11.69))
    fig.text(0.06, 0.96, title, fontsize=14, weight="bold", va="top")
    fig.text(0.06, 0.93, "\n".join(lines), family="monospace", fontsize=fontsize, va="top")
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


def table(d: dict, width=110) -> list[str]:
    rows = _flatten("", d, [])
    key_w = min(max(len(k) for k, _ in rows), 48)
    lines = []
    for k, v in rows:
        wrapped = textwrap.wrap(v, width - key_w - 3) or [""]
        lines.append(f"{k:<{key_w}} : {wrapped[0]}")
        lines += [" " * (key_w + 3) + w for w in wrapped[1:]]
    return lines


def write(path: Path, sections: list, summary: dict, settings: dict, close=True):
    """sections: [(section title, [(name, figure, caption), ...])]."""
    with PdfPages(path) as pdf:
        _text_page(pdf, "DDP for the quadrotor: results", table(summary))
        _text_page(pdf, "Settings used", table(settings))
        for title, figures in sections:
            for i, (name, fig, caption) in enumerate(figures, 1):
                w, h = fig.get_size_inches()
                lines = textwrap.wrap(f"{title}, figure {i} ({name}.png): {caption}", 120)
                extra = 0.2 * len(lines) + 0.3
                fig.set_size_inches(w, h + extra)
                fig.subplots_adjust(bottom=(extra + 0.5) / (h + extra))
                fig.text(0.03, 0.01, "\n".join(lines), fontsize=8, va="bottom")
                pdf.savefig(fig)
                if close:
                    plt.close(fig)
    return path


def save_json(path: Path, data: dict):
    path.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")
