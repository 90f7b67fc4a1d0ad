"""What a part of a run returns, and how a run writes its parts: summary entries, figures,
arrays and the report, through one `appkit.output.Run`."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from . import report


@dataclass
class PartResult:
    """One part of a run.

    key, title: its report section ("part1", "Part 1"); summaries: {summary.json key:
    a dataclass}; figures: [(name, matplotlib figure, caption)]; arrays: {file name:
    {array name: array}} written as .npz; settings: what its report section lists;
    lines: what the command prints; warnings: printed as "warning: ...".
    """

    key: str
    title: str
    summaries: dict
    figures: list = field(default_factory=list)
    arrays: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    lines: list = field(default_factory=list)
    warnings: list = field(default_factory=list)


def omit_if_none(default=None):
    """A summary field left out of summary.json while it is None (an optional block)."""
    return field(default=default, metadata={"omit_if_none": True})


def inline(default_factory=dict):
    """A summary field {key: value} whose entries summary.json holds beside the other
    fields (one entry per experiment, say, under names that are not identifiers)."""
    return field(default_factory=default_factory, metadata={"inline": True})


def summary_dict(obj):
    """A summary dataclass as the plain dict summary.json holds: nested dataclasses and
    dicts of them converted, optional blocks left out, inline fields merged in."""
    if isinstance(obj, dict):
        return {k: summary_dict(v) for k, v in obj.items()}
    if not dataclasses.is_dataclass(obj):
        return obj
    out = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if value is None and f.metadata.get("omit_if_none"):
            continue
        if f.metadata.get("inline"):
            out.update(summary_dict(value))
        else:
            out[f.name] = summary_dict(value)
    return out


def write(run, results, remove=(), close_figures=True):
    """Arrays, figures and report sections of `results`, summary.json (their entries
    merged with earlier ones; `remove` dropped) and report.pdf, into `run`."""
    import matplotlib.pyplot as plt
    entries = {}
    for r in results:
        for name, arrays in r.arrays.items():
            np.savez(run.path(name), **arrays)
        report.save_section(run, r.key, r.title, r.figures, r.settings)
        entries.update({k: summary_dict(v) for k, v in r.summaries.items()})
        if close_figures:
            for _, fig, _ in r.figures:
                plt.close(fig)
    report.update_summary(run, entries, remove)
    report.build(run)
