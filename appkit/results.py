"""What a part of a run returns, and how a run writes its parts: summary entries, figures,
arrays and the report, through one `appkit.output.Run`."""

from __future__ import annotations

import dataclasses
import json
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import report


@dataclass
class PartResult:
    """One part of a run.

    key, title: its report section ("solve", "The solve"); summaries: {summary.json key:
    a dataclass}; figures: [(name, matplotlib figure, caption)]; arrays: {file name:
    {array name: array}} written as .npz; settings: what its report section lists;
    lines: what the command prints; warnings: printed as "warning: ..."; errors: what
    makes the command fail (exit 1) once its results are written, "error: ...", and
    marks the part failed (its summary.json entries' "failed", its report section).
    text, tables, discussion: the report section's paragraphs before the figures, its
    tables (`appkit.document.Table`) and its paragraphs after them, as templates quoting
    summary.json; videos: {file name: function(path) that writes it}; position: where
    the section goes in report.pdf (sections in increasing position, then by key);
    references: {key: entry} of the works its text cites as "[@key]"; answers: [(task,
    result)] templates, its rows of the report's Conclusion; parameters: [(symbol,
    meaning, value, unit)] templates, its rows of the parameters' appendix; appendix: the
    section is work beyond the course sheet, placed after the Conclusion as an appendix
    (its answers left out of the Conclusion); limits: templates of what its results do not
    show, listed after the Conclusion's table. Captions are templates too.
    """

    key: str
    title: str
    summaries: dict
    figures: list = field(default_factory=list)
    arrays: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    lines: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    errors: list = field(default_factory=list)
    text: list = field(default_factory=list)
    tables: list = field(default_factory=list)
    discussion: list = field(default_factory=list)
    videos: dict = field(default_factory=dict)
    position: float = 0.0
    references: dict = field(default_factory=dict)
    answers: list = field(default_factory=list)
    parameters: list = field(default_factory=list)
    appendix: bool = False
    limits: list = field(default_factory=list)   # templates: what its results do not show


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
    if isinstance(obj, (list, tuple)):
        return [summary_dict(v) for v in obj]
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


def write(run, results, command: str, settings: dict, remove=(), close_figures=True,
          report_config=None, say=None):
    """Arrays, videos, figures and report sections of `results`, summary.json (their
    entries merged with earlier ones; the keys in `remove` dropped) and report.pdf, into
    `run`; report_config: the run's `appkit.document.ReportConfig` (its set fields kept
    for later runs); say: called with a line per video written.

    Every entry and report section carries run.id; summary.json's "runs" describes each
    run still present: the `command` line, its `settings`, the versions, start and end.
    """
    import matplotlib.pyplot as plt
    entries = {}
    if report_config is not None:
        report.save_report_config(run, report_config)
    for r in results:
        for name, arrays in r.arrays.items():
            np.savez(run.path(name), **arrays)
        for name, make in r.videos.items():
            make(run.path(name))
            if say is not None:
                say(f"wrote the video {run.out / name}")
        failed = [e.replace("{", "{{").replace("}", "}}").replace("$", "")
                  for e in r.errors]                     # quoted as they are, no maths
        report.save_section(run, r.key, r.title, r.figures, r.settings, run.id,
                            [f"This part failed: {e}." for e in failed] + list(r.text),
                            r.tables, r.discussion, list(r.videos), r.position,
                            references=r.references, answers=r.answers,
                            parameters=r.parameters, appendix=r.appendix, limits=r.limits)
        entries.update({k: {**summary_dict(v), "run": run.id,
                            **({"failed": list(r.errors)} if r.errors else {})}
                        for k, v in r.summaries.items()})
        if close_figures:
            for _, fig, _ in r.figures:
                plt.close(fig)
    info = {"command": command, "settings": settings,
            "versions": versions(), "started": _iso(run.started), "ended": _iso(time.time()),
            "parts": [r.key for r in results]}
    report.update_summary(run, entries, remove, run.id, info)
    report.build(run)


def cover_note(out) -> str:
    """The line that says the report's cover still lacks the team (or the course), or ""."""
    data = report.load_json(Path(out) / "report_sections" / "report.json")
    missing = [k for k in ("team", "course") if not data.get(k)]
    if not missing:
        return ""
    return (f"note: the report's cover has no {' and no '.join(missing)} yet: set them under "
            f"[report] in a config file (team = [[\"Name\", \"role\"], ...], course = "
            f"\"...\") and pass --config FILE")


def check_existing(run, say=print):
    """What the run will merge with, before any work: summary.json, the report's settings
    and every report section, each parsed and checked against its shape (a section also
    against summary.json: every number it quotes must be there). One that fails is set
    aside, kept as NAME.corrupt-<time> when the run commits, with a line saying why."""
    summary_ok = _check_file(run, "summary.json", _summary_shape, say)
    _check_file(run, "report_sections/report.json", _report_config_shape, say)
    summary = report.load_json(run.existing("summary.json")) if summary_ok else {}
    folder = run.existing("report_sections")
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        if path.stem != "report":
            _check_file(run, f"report_sections/{path.name}",
                        lambda d: _section_shape(d, summary), say)


def _check_file(run, name: str, shape, say) -> bool:
    """Whether the committed file `name` is absent or valid; set aside otherwise."""
    path = run.existing(name)
    if not path.exists() and not path.is_symlink():
        return True
    try:
        why = shape(json.loads(path.read_text()))
    except (OSError, ValueError, RecursionError) as exc:   # unreadable, not JSON, a loop
        why = f"not readable JSON ({getattr(exc, 'strerror', None) or exc})"
    if why is None:
        return True
    kept = run.set_aside(name)
    say(f"note: {path} is not valid ({why}); this run writes a new one and keeps the old "
        f"as {kept}")
    return False


def _summary_shape(data) -> str | None:
    if not isinstance(data, dict):
        return f"a JSON object expected, got {type(data).__name__}"
    for key, value in data.items():
        if not isinstance(value, dict):
            return f"its entry {key!r} is not an object"
    if not all(isinstance(v, dict) for v in data.get("runs", {}).values()):
        return "its runs are not objects"
    return None


def _report_config_shape(data) -> str | None:
    if not isinstance(data, dict):
        return f"a JSON object expected, got {type(data).__name__}"
    for key in ("title", "course", "page_size"):
        if not isinstance(data.get(key, ""), str):
            return f"its {key} is not text"
    team = data.get("team", [])
    if not (isinstance(team, list) and all(isinstance(m, list) and len(m) == 2 and
                                           all(isinstance(x, str) for x in m) for m in team)):
        return "its team is not a list of [name, role] pairs"
    return None


def _section_shape(data, summary: dict) -> str | None:
    from .document import quoted_keys
    if not isinstance(data, dict) or not isinstance(data.get("title"), str):
        return "a section object with a title expected"
    lists = {k: data.get(k, []) for k in ("text", "tables", "figures", "discussion", "videos")}
    if not all(isinstance(v, list) for v in lists.values()) or \
            not all(isinstance(t, str) for k in ("text", "discussion") for t in lists[k]) or \
            not all(isinstance(f, dict) and isinstance(f.get("png"), str) and
                    isinstance(f.get("caption"), str) for f in lists["figures"]) or \
            not all(isinstance(t, dict) and isinstance(t.get("caption"), str) and
                    isinstance(t.get("header"), list) and isinstance(t.get("rows"), list)
                    for t in lists["tables"]) or \
            not isinstance(data.get("settings", {}), dict) or \
            not isinstance(data.get("position", 0.0), (int, float)):
        return "its text, tables, figures or settings are not of a report section's shape"
    try:
        templates = lists["text"] + lists["discussion"] + [f["caption"] for f in
                                                           lists["figures"]]
        for t in lists["tables"]:
            templates += [t["caption"], *t["header"], *(c for r in t["rows"] for c in r)]
        quoted_keys([t for t in templates if isinstance(t, str)], summary)
    except (KeyError, ValueError, IndexError, TypeError) as exc:
        return str(exc).strip('"')
    return None


RESULT_EXTRAS = ("fast", "apps")      # the extras whose packages compute or draw results


def versions(distribution: str = "core-ddp") -> dict:
    """Python's version, and those of the project's distribution and of every package it
    requires that is installed, itself or through an extra of RESULT_EXTRAS: what made the
    results (not the test or benchmark tools)."""
    import re
    from importlib import metadata
    out = {"python": platform.python_version()}
    try:
        required = metadata.requires(distribution) or []
    except metadata.PackageNotFoundError:
        required = []
    extras = [re.search(r"""extra\s*==\s*["']([\w-]+)["']""", r) for r in required]
    names = [distribution] + [re.match(r"[A-Za-z0-9_.-]+", r).group(0)
                              for r, e in zip(required, extras)
                              if e is None or e.group(1) in RESULT_EXTRAS]
    for name in dict.fromkeys(names):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def _iso(t: float) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(t))
