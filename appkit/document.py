"""What a part puts in the report besides figures: text and tables whose numbers are
quoted from summary.json, and the report's own settings (the [report] section).

Text and table cells are templates: "{solve.iterations} iterations" quotes the entry
solve.iterations of summary.json; after a colon comes a format ("{solve.cost:.6g}") or
a unit: "m", "cm" and "mm" (a value in m), "s" and "ms" (a value in s), "pct" (a fraction), each
optionally after a number of decimals (".1cm"); "length" (a value in m, in the unit that
suits its size, ".3length" to 3 significant figures: 9.90 m, 2.60 cm, 1.95 nm);
"#word" quotes a count with its noun,
singular or plural ("{solve.iterations:#iteration}", "{n:#index|indices}"). A list is
formatted entry by entry, a truth value as yes or no; a missing key is an error naming
it, so the report never quotes what summary.json does not hold. Maths between dollar
signs (matplotlib's mathtext) is left to the report to typeset and quotes nothing.

Every displayed equation is numbered in reading order; one that ends with a label,
"$$...$$ #cost", is cited in any text as "[#cost]", printed "(3)"; a figure as
"[#fig:part1_gains]" (its PNG's name), printed "Figure 5", a table with a label as
"[#tab:ablations]", printed "Table 4". A work is cited as
"[@tassa2012]", printed "[2]" in the order of first citation, from the `references` a
section gives ({key: the entry as the References list prints it}); `Numbering` does both.
"""

from __future__ import annotations

import math
import re
import string
from dataclasses import dataclass, field

from .fields import setting

PAGE_SIZES = ("A4", "Letter")
LABELLED = re.compile(r"^\s*(\$\$.*\$\$)\s*#([A-Za-z][\w-]*)\s*$", re.S)   # "$$...$$ #name"
DISPLAYED = re.compile(r"^\$\$(.*)\$\$(?:\((\d+)\))?$", re.S)   # "$$...$$(n)", numbered
CITATION = re.compile(r"\[([#@])([A-Za-z][\w:-]*)\]")   # "[#name]", "[#fig:stem]", "[@key]"
MATHS = re.compile(r"(\$[^$]+\$)")      # inline maths; a text entry "$$...$$" is displayed
UNITS = {"cm": (100.0, " cm", ".2f"), "mm": (1000.0, " mm", ".1f"), "ms": (1000.0, " ms", ".1f"),
         "pct": (100.0, " %", ".1f"), "m": (1.0, " m", ".2f"), "s": (1.0, " s", ".2f")}


def _team(value) -> tuple:
    if not isinstance(value, (list, tuple)) or not all(
            isinstance(m, (list, tuple)) and len(m) == 2 and all(isinstance(s, str) for s in m)
            for m in value):
        raise ValueError('must be a list of ["name", "role"] pairs')
    return tuple((name, role) for name, role in value)


def _text(value) -> str:
    if not isinstance(value, str):
        raise ValueError("must be a string")
    return value


def _page(value) -> str:
    if value not in PAGE_SIZES:
        raise ValueError(f"must be one of {PAGE_SIZES}")
    return value


@dataclass(frozen=True)
class ReportConfig:
    """The cover page and the page size of report.pdf. Unset (empty) fields keep what an
    earlier run into the same folder set; the cover leaves the ones still missing blank, to
    fill in by hand, and the command's closing note says how to set them."""

    title: str = setting("", "the report's title (default: the project's)", check=_text)
    course: str = setting("", "course name and term, under the title", check=_text)
    team: tuple = setting((), 'the team: [["name", "role"], ...]', check=_team)
    page_size: str = setting("", '"A4" (default) or "Letter"', check=_page)


@dataclass
class Table:
    """A table of the report: its caption, header and rows of cell templates."""

    caption: str
    header: list
    rows: list = field(default_factory=list)
    label: str = ""              # cited as "[#tab:label]"


class Quoting(string.Formatter):
    """Fills templates from a summary dict; `quoted` collects every key it used."""

    def __init__(self, summary: dict):
        self.summary, self.quoted = summary, set()

    def get_field(self, field_name, args, kwargs):
        value = self.summary
        for part in field_name.split("."):
            if isinstance(value, list) and part.isdigit() and int(part) < len(value):
                value = value[int(part)]             # "solve.variants.0.cost"
            elif isinstance(value, dict) and part in value:
                value = value[part]
            else:
                raise KeyError(f"the report quotes {field_name}, which summary.json does not "
                               f"hold")
        self.quoted.add(field_name)
        return value, field_name

    def format(self, format_string, /, *args, **kwargs):
        """The template filled in; $...$ (maths, typeset by the report) is left as it is."""
        parts = MATHS.split(format_string)
        return "".join(p if i % 2 else super(Quoting, self).format(p, *args, **kwargs)
                       for i, p in enumerate(parts))

    def format_field(self, value, spec):
        if spec.startswith("#"):           # "{n:#iteration}": "1 iteration", "10 iterations";
            one, _, rest = spec[1:].partition("|")     # "#one|many|none": none for 0
            many, _, none = rest.partition("|")
            if value == 0 and none:
                return none
            return f"{value} {one if value == 1 else many or one + 's'}"
        if spec == "errors" and isinstance(value, dict):   # counts by kind: "no errors",
            named = [f"{c} {kind}" for kind, c in value.items() if c]   # "2 boundary errors"
            return "no errors" if not named else (
                " and ".join([", ".join(named[:-1]), named[-1]] if len(named) > 1 else named)
                + (" error" if sum(value.values()) == 1 else " errors"))
        if isinstance(value, (list, tuple)):
            return ", ".join(self.format_field(v, spec) for v in value)
        if value is None:
            return "–"                     # a dash: not applicable, never happened
        if isinstance(value, bool):
            return "yes" if value else "no"
        if spec.endswith("sig") and isinstance(value, (int, float)):   # ".3sig": 3 figures,
            return format(value, f"#{spec[:-3]}g").rstrip(".")       # 0.450, 13.0, 257
        if spec.endswith("length") and isinstance(value, (int, float)):   # ".3length": m
            return length(value, int(spec[1:-6] or 3))      # in the unit that suits its size
        for unit, (scale, suffix, default) in UNITS.items():
            if spec.endswith(unit) and isinstance(value, (int, float)):
                num = spec[: -len(unit)] or default
                num += "f" if num[-1].isdigit() else ""            # ".3cm": 3 decimals
                return format(value * scale, num) + suffix
        if isinstance(value, float) and not spec:
            return f"{value:.4g}" if math.isfinite(value) else str(value)
        return format(value, spec)


LENGTHS = ((1.0, "m"), (1e-2, "cm"), (1e-3, "mm"), (1e-6, "µm"), (1e-9, "nm"))


def length(metres: float, figures: int = 3) -> str:
    """A length in the unit of LENGTHS that puts its leading digit at or above 1, with
    `figures` significant figures: 9.90 m, 2.60 cm, 1.95 nm (0 as "0 m")."""
    if not math.isfinite(metres) or metres == 0:
        return f"{metres:g} m"
    scale, unit = next(((s, u) for s, u in LENGTHS if abs(metres) >= s), LENGTHS[-1])
    return format(metres / scale, f"#.{figures}g").rstrip(".") + " " + unit


def fill(template: str, summary: dict) -> str:
    """`template` with its quotes of summary.json filled in."""
    return Quoting(summary).format(template)


def quoted_keys(templates, summary: dict) -> set:
    """The summary.json keys the templates quote (KeyError for one it lacks)."""
    q = Quoting(summary)
    for t in templates:
        q.format(t)
    return q.quoted


class Numbering:
    """The equation and citation numbers of report sections (manifests with "text",
    "tables", "discussion", "figures" and "references"), in reading order: the order of
    the sections, then in each its text, its tables, its discussion and its figures'
    captions. `sections` gives them back with every citation replaced by its number and
    each displayed equation as "$$...$$(n)"; `works` lists the cited works [(n, entry)].
    An unknown or repeated label, or a work no section lists, is a ValueError naming it."""

    def __init__(self, sections: list, has_figure=lambda fig: True):
        known = {}
        for sec in sections:
            known.update(sec.get("references") or {})
        labels, self._cited, self._known, count = {}, {}, known, 0
        tables = [t for sec in sections for t in sec.get("tables", [])]
        figures = [f for sec in sections for f in sec.get("figures", []) if has_figure(f)]
        labels.update((f"tab:{t['label']}", f"Table {i}")
                      for i, t in enumerate(tables, 1) if t.get("label"))
        labels.update((f"fig:{f['png'].rsplit('.', 1)[0]}", f"Figure {i}")
                      for i, f in enumerate(figures, 1))
        for text in self._strings(sections):
            if text.strip().startswith("$$"):
                count += 1
                m = LABELLED.match(text)
                if m:
                    if m.group(2) in labels:
                        raise ValueError(f"the report labels two equations #{m.group(2)}")
                    labels[m.group(2)] = f"({count})"
            for kind, name in CITATION.findall(text):
                if kind == "@" and name not in self._cited:
                    if name not in known:
                        raise ValueError(f"the report cites [@{name}], which no section's "
                                         f"references list")
                    self._cited[name] = len(self._cited) + 1
        self._labels = labels
        count = 0

        def resolve(text: str) -> str:
            nonlocal count
            def number(m):
                kind, name = m.groups()
                if kind == "@":
                    return f"[{self._cited[name]}]"
                if name not in labels:
                    what = {"fig": "figure", "tab": "table"}.get(name.split(":")[0], "equation")
                    raise ValueError(f"the report refers to {what} [#{name}], which no "
                                     f"{'displayed equation' if what == 'equation' else what} "
                                     f"is labelled")
                return labels[name]
            out = CITATION.sub(number, text)
            if out.strip().startswith("$$"):
                count += 1
                m = LABELLED.match(out)
                out = f"{(m.group(1) if m else out.strip())}({count})"
            return out

        self.sections = [self._mapped(sec, resolve) for sec in sections]

    @property
    def works(self) -> list:
        """[(n, entry)] of the cited works, in the order of first citation."""
        return [(n, self._known[key]) for key, n in self._cited.items()]

    @staticmethod
    def _strings(sections):
        for sec in sections:
            yield from sec.get("text", [])
            for table in sec.get("tables", []):
                yield table.get("caption", "")
                for row in table.get("rows", []):
                    yield from (c for c in row if isinstance(c, str))
            yield from sec.get("discussion", [])
            for fig in sec.get("figures", []):
                yield fig.get("caption", "")

    @staticmethod
    def _mapped(sec, resolve) -> dict:
        out = dict(sec)
        out["text"] = [resolve(t) for t in sec.get("text", [])]
        out["tables"] = [{**t, "caption": resolve(t.get("caption", "")), "rows": [
            [resolve(c) if isinstance(c, str) else c for c in row]
            for row in t.get("rows", [])]} for t in sec.get("tables", [])]
        out["discussion"] = [resolve(t) for t in sec.get("discussion", [])]
        out["figures"] = [{**f, "caption": resolve(f.get("caption", ""))}
                          for f in sec.get("figures", [])]
        return out
