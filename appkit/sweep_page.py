"""The figure page of a sweep (sweep.png and sweep.pdf) and its per-cell table (cells.csv):
the success rate per cell with its 95 % Wilson interval, then one panel of distributions
per cell for each of the task module's PANELS, each series in the colour it names. Each
file is replaced whole (`appkit.output.replace_whole`)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

Z95 = 1.959963984540054          # the standard normal's 97.5 % quantile


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of k successes in n runs (95 % by default)."""
    if n == 0:
        return 0.0, 1.0
    p, z2 = k / n, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def _float(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def cells(spec, rows: list[dict]) -> list[dict]:
    """Per cell: its settings, runs, successes, the rate and its Wilson interval, errors."""
    out = []
    for i, cell in enumerate(spec.cells()):
        mine = [r for r in rows if int(r["cell"]) == i]
        k = sum(r["success"] == "true" for r in mine)
        lo, hi = wilson(k, len(mine))
        out.append({"cell": i, **cell, "runs": len(mine), "successes": k,
                    "rate": k / len(mine) if mine else float("nan"), "wilson_low": lo,
                    "wilson_high": hi, "errors": sum(bool(r["error"]) for r in mine)})
    return out


def label(spec, cell: dict) -> str:
    return "\n".join(f"{k.split('.', 1)[1]}={cell[k]}" for k in spec.grid) or "all"


def write(spec, rows: list[dict], out: Path) -> list[Path]:
    """cells.csv, sweep.png and sweep.pdf in `out` for the `appkit.sweep.Spec` spec; returns
    their paths."""
    import matplotlib.pyplot as plt

    from .output import replace_whole
    per = cells(spec, rows)

    def table(fh):
        w = csv.DictWriter(fh, fieldnames=list(per[0]))
        w.writeheader()
        w.writerows(per)
    replace_whole(out / "cells.csv", table, newline="")
    panels = spec.module.PANELS
    fig, axes = plt.subplots(1 + len(panels), 1,
                             figsize=(max(8.0, 1.1 * len(per) + 3), 3.7 * (1 + len(panels))))
    x = np.arange(len(per))
    names = [label(spec, c) for c in per]
    rate = np.array([c["rate"] for c in per])
    lo, hi = np.array([c["wilson_low"] for c in per]), np.array([c["wilson_high"] for c in per])
    ax = axes[0]
    yerr = np.clip([rate - lo, hi - rate], 0.0, None)      # rounding at k = 0 or n
    ax.errorbar(x, rate, yerr=yerr, fmt="o", color="#006d2c", capsize=4)
    for i, c in enumerate(per):
        ax.annotate(f"{c['successes']}/{c['runs']}", (i, rate[i]), textcoords="offset points",
                    xytext=(8, -3), fontsize=7)
    ax.set_ylim(-0.05, 1.1)
    ax.set_ylabel("success rate")
    crit = ", ".join(f"{k} {'>' if k in spec.module.LOWER_BOUNDS else '<='} {v:g}"
                     for k, v in spec.success.items())
    ax.set_title(f"Success per cell (95 % Wilson intervals; {len(spec.seeds)} seeds per cell)"
                 f"\nsuccess: {crit}", fontsize=9)
    for ax, (title, series) in zip(axes[1:], panels):
        width = 0.6 / len(series)
        for j, (column, scale, ylabel, name, color) in enumerate(series):
            offset = (j - (len(series) - 1) / 2) * width
            _box(ax, rows, per, column, scale, ylabel, color or "#3182bd", offset, name, width)
            if column in spec.success:                         # the success bound
                ax.axhline(scale * spec.success[column], color="k", ls="--", lw=1)
        if len(series) > 1:
            ax.legend(fontsize=8)
        ax.set_title(title, fontsize=9)
    for ax in axes:
        ax.set_xticks(x, names, fontsize=7)
        ax.set_xlim(-0.6, len(per) - 0.4)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    paths = [out / "sweep.png", out / "sweep.pdf"]
    try:
        for p in paths:          # each whole or not at all (an interruption, a full disk)
            replace_whole(p, lambda fh: fig.savefig(fh, dpi=110, format=p.suffix[1:]),
                          "wb")
    finally:
        plt.close(fig)
    return [out / "cells.csv"] + paths


def _box(ax, rows, per, key, scale, ylabel, color, offset=0.0, name=None, width=0.3):
    data = [[scale * _float(r.get(key)) for r in rows
             if int(r["cell"]) == c["cell"] and not r["error"]] for c in per]
    data = [[v for v in d if np.isfinite(v)] or [np.nan] for d in data]
    parts = ax.boxplot(data, positions=np.arange(len(per)) + offset, widths=width,
                       patch_artist=True, showfliers=True)
    for box in parts["boxes"]:
        box.set_facecolor(color)
        box.set_alpha(0.5)
    if name:
        box.set_label(name)
    ax.set_ylabel(ylabel)
    values = np.concatenate([np.asarray(d, dtype=float) for d in data])
    values = values[np.isfinite(values)]
    if values.size and values.min() > 0 and values.max() > 20 * values.min():
        ax.set_yscale("log")           # ff and ffb differ by orders of magnitude
