"""report.pdf: one document from every part that has run into the same folder.

Each command saves its figures as PNG and a section manifest per part
(`report_sections/<key>.json`: title, text, tables, figures with captions, videos,
settings); the report's own settings (title, course, team, page size) are kept in
`report_sections/report.json`, merged from every run that set them. The PDF is rebuilt
from all manifests present, in a fixed order: a cover page, the contents, one section
per part (its text, tables and figures, every number quoted from summary.json through
`appkit.document`, the displayed equations numbered and the works cited listed in
References), and an appendix with the runs. Built with
reportlab; every file goes through an `appkit.output.Run`.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path
from xml.sax.saxutils import escape

from reportlab.platypus import Flowable

from .document import DISPLAYED, MATHS, Numbering, Quoting

DEFAULT_TITLE = "Trajectory optimization with Differential Dynamic Programming"


# ---- what a run saves ---------------------------------------------------------------
def save_section(run, key: str, title: str, figures, settings: dict, run_id: str = "",
                 text=(), tables=(), discussion=(), videos=(), position=0.0, dpi=None,
                 references=None, answers=(), parameters=(), appendix=False, limits=()):
    """Write the figures [(name, figure, caption)] as PNG and the section manifest (its
    `position` in the report: sections in increasing position; appendix: after the
    Conclusion, lettered)."""
    entries = []
    for name, fig, caption in figures:
        fig.savefig(run.path(f"{name}.png"), dpi=dpi or FIGURE_DPI)
        entries.append({"png": f"{name}.png", "caption": caption})
    manifest = {"title": title, "run": run_id, "position": position, "text": list(text),
                "tables": [{"caption": t.caption, "header": list(t.header),
                            "rows": [list(r) for r in t.rows], "label": t.label}
                           for t in tables],
                "figures": entries, "discussion": list(discussion), "videos": list(videos),
                "references": dict(references or {}), "answers": [list(a) for a in answers],
                "parameters": [list(p) for p in parameters], "appendix": bool(appendix),
                "limits": list(limits),
                "settings": settings}
    run.path(f"report_sections/{key}.json").write_text(json.dumps(manifest, indent=1) + "\n")


def save_report_config(run, config) -> dict:
    """Merge the set fields of a `ReportConfig` into report_sections/report.json."""
    data = load_json(_staged_or_committed(run, "report_sections/report.json"))
    for name in ("title", "course", "team", "page_size"):
        value = getattr(config, name)
        if value:
            data[name] = [list(m) for m in value] if name == "team" else value
    run.path("report_sections/report.json").write_text(json.dumps(data, indent=1) + "\n")
    return data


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


def load_json(path) -> dict:
    """The JSON object at `path` ({} when there is none); ValueError naming the file when it
    cannot be read or parsed (a folder in its place, a file changed during the run)."""
    if path is None or not Path(path).exists():
        return {}
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path} is a folder where a file goes; move it away or choose "
                         f"another --out")
    try:
        return json.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"cannot read {path}: {exc.strerror or exc}") from None
    except ValueError as exc:                  # not UTF-8, not JSON
        raise ValueError(f"{path} is not readable JSON ({exc}); move it away or choose "
                         f"another --out") from None


def _staged_or_committed(run, name) -> Path | None:
    for p in (run.staging / name, run.existing(name)):
        if p.exists():
            return p
    return None


def sections(run) -> list[dict]:
    """The manifests of this run and earlier ones, in report order (position, then key)."""
    keys = {p.stem for folder in (run.staging, run.existing(".")) for p in
            (Path(folder) / "report_sections").glob("*.json")} - {"report"}
    found = {key: _staged_or_committed(run, f"report_sections/{key}.json") for key in keys}
    out = [{"key": key, **load_json(path)} for key, path in found.items() if path is not None]
    return sorted(out, key=lambda sec: (sec.get("position", 0.0), sec["key"]))


# ---- the document -------------------------------------------------------------------
FIGURE_DPI = 200        # the PNGs' resolution; a figure is placed at its natural size
FIGURE_WIDTH_IN = 6.6   # the text width of an A4 page (170 mm) and a little air: figures
                        # drawn this wide print at 100 %, their fonts as set in PRINT_STYLE
PRINT_STYLE = {"font.size": 9.5, "axes.titlesize": 9.5, "axes.labelsize": 9.5,
               "xtick.labelsize": 8.75, "ytick.labelsize": 8.75, "legend.fontsize": 8.75,
               "figure.titlesize": 10, "lines.linewidth": 1.3}   # in pt, at full size


def legend_under(fig, handles, ncol: int, **legend) -> float:
    """The figure's legend under its panels (legend: more of fig.legend's arguments);
    returns the share of the figure's height it takes (rows of PRINT_STYLE's legend font),
    the bottom of the panels' layout rect."""
    fig.legend(handles=handles, loc="lower center", ncol=ncol, frameon=False, **legend)
    rows = -(-len(handles) // ncol)
    return (0.19 * rows + 0.12) / fig.get_figheight()


MAX_FIGURE_HEIGHT = 0.45  # of the text frame: a figure and its caption fill at most this
                          # share, so two fit on a page and none leaves one half empty


def build(run) -> Path:
    """Write report.pdf from the manifests, report.json and summary.json present."""
    import tempfile

    from reportlab.lib.pagesizes import A4, letter
    from reportlab.lib.units import mm
    from reportlab.platypus import CondPageBreak, PageBreak, Paragraph, Spacer
    from reportlab.platypus.tableofcontents import TableOfContents

    summary = load_json(_staged_or_committed(run, "summary.json"))
    cfg = load_json(_staged_or_committed(run, "report_sections/report.json"))
    ordered = sorted(sections(run), key=lambda sec: bool(sec.get("appendix")))  # then beyond
    numbering = Numbering(ordered,            # equations, figures, tables and citations
                          lambda fig: _staged_or_committed(run, fig["png"]) is not None)
    secs = numbering.sections
    letters = iter("ABCDEFGHIJKLMNOPQRSTUVWXYZ")     # of the appendices, in order
    main = [sec for sec in secs if not sec.get("appendix")]
    for i, sec in enumerate(secs, 1):                 # each section's heading
        sec["heading"] = f"{i}. {sec['title']}" if i <= len(main) else \
            f"Appendix {next(letters)}. {sec['title']}"
    quote = Quoting(summary)
    st = _styles()
    page = letter if cfg.get("page_size") == "Letter" else A4
    width = page[0] - 40 * mm
    frame_h = page[1] - 36 * mm
    with tempfile.TemporaryDirectory(prefix="report-maths-") as tmp:
        maths = _Maths(Path(tmp), width)

        def para(template, style="body"):
            return maths.paragraph(quote.format(template), st[style])

        def paras(templates) -> list:
            """The paragraphs of `templates`, a short lead-in (at most LEAD_IN_CHARS: a
            longer one may break) kept on the page of the displayed equation after it."""
            out = [para(t) for t in templates]
            for p, t, after in zip(out, templates, templates[1:]):
                if after.strip().startswith("$$") and not t.strip().startswith("$$") \
                        and len(t) <= LEAD_IN_CHARS:
                    p.keepWithNext = 1          # the document keeps it with the equation
            return out

        story = _cover(cfg, st, width)
        toc = TableOfContents()
        toc.levelStyles = [st["toc1"], st["toc2"]]
        story += [Spacer(1, 24), Paragraph("Contents", st["h1plain"]), toc, PageBreak()]
        counters = {"figure": 0, "table": 0}
        where = {}                      # section number -> (its tables, its figures)

        def section(number: str, heading, sec):
            nonlocal story
            story += [CondPageBreak(0.3 * frame_h), _heading(heading, st["h1"], 0)]
            story += paras(sec.get("text", []))
            where[number] = ([], [])
            for table in sec.get("tables", []):
                counters["table"] += 1
                where[number][0].append(counters["table"])
                story += _table(table, quote, counters["table"], st, width, maths)
            if sec.get("discussion"):
                story.append(_heading(f"{number}.1 Results", st["h2"], None))   # not listed
                story += paras(sec["discussion"])
            for fig in sec.get("figures", []):
                png = _staged_or_committed(run, fig["png"])
                if png is None:
                    continue
                counters["figure"] += 1
                where[number][1].append(counters["figure"])
                caption = maths.paragraph(f"Figure {counters['figure']}: "
                                          + quote.format(fig["caption"]), st["caption"])
                story.append(_figure(png, caption, width, MAX_FIGURE_HEIGHT * frame_h))

        for i, sec in enumerate(main, 1):
            section(str(i), sec["heading"], sec)
        story += _conclusion(main, where, quote, st, width, frame_h, maths)
        story += _references(numbering.works, st, frame_h)
        for sec in secs[len(main):]:           # the work beyond the sheet, lettered
            section(sec["heading"].split()[1].rstrip("."), sec["heading"], sec)
        story += _parameters(secs, quote, st, width, frame_h, maths, letters)
        story += _appendix(secs, summary, st, width, frame_h, letters)
        story.append(Spacer(1, 1))
        path = run.path("report.pdf")
        doc = _doc(path, page, cfg.get("title") or DEFAULT_TITLE,
                   ", ".join(name for name, _ in cfg.get("team") or []))
        doc.multiBuild(story)
    return path


LEAD_IN_CHARS = 300    # a paragraph this short is kept on the page of the equation it leads into

# A number in e-notation ("4.9e+04", "1e-06"): printed as 4.9×10^4, 10^-6 a superscript.
SCIENTIFIC = re.compile(r"(?<![\w.])(\d+(?:\.\d+)?)e([+-]?)0*(\d+)(?!\w|\.\d)")


def _powers(m) -> str:
    sign = "-" if m.group(2) == "-" else ""
    return f"{m.group(1)}&#215;10<super>{sign}{m.group(3)}</super>"


def maths_cache(tex: str, size: float, dpi: int) -> Path:
    """Where the typeset image of tex is kept between runs: a file under the project's cache
    folder (core_ddp.codegen.CACHE_DIR, $CORE_DDP_CACHE) named by a hash of the formula,
    its size, the resolution, matplotlib's version and its mathtext and font settings."""
    import hashlib

    import matplotlib

    from core_ddp import codegen
    settings = sorted((k, str(v)) for k, v in matplotlib.rcParams.items()
                      if k.startswith(("mathtext.", "font.")))
    key = repr((tex, float(size), dpi, matplotlib.__version__, settings))
    return Path(codegen.CACHE_DIR) / "maths" / f"{hashlib.sha256(key.encode()).hexdigest()}.png"


def _from_cache(cached: Path, png: Path):
    """(width, height, depth) of the cached image, copied to png; None when it is absent or
    cannot be read (a damaged file is typeset again and replaced)."""
    import shutil

    from PIL import Image
    try:
        with Image.open(cached) as im:
            im.load()
            found = (im.size[0], im.size[1], float(im.text["depth"]))
        shutil.copyfile(cached, png)
        return found
    except (OSError, KeyError, ValueError, SyntaxError, AttributeError):
        return None


def _into_cache(png: Path, depth: float, cached: Path):
    """Keep the typeset png with its depth in the cache (written whole, then renamed: two
    runs at once each land a whole file); a cache that cannot be written is skipped.
    Returns (width, height, depth)."""
    import os

    from PIL import Image, PngImagePlugin
    with Image.open(png) as im:
        im.load()
        size = im.size
        try:
            cached.parent.mkdir(parents=True, exist_ok=True)
            info = PngImagePlugin.PngInfo()
            info.add_text("depth", repr(float(depth)))
            part = cached.with_name(f".{cached.stem}-{os.getpid()}.png")
            im.save(part, pnginfo=info)
            os.replace(part, cached)
        except OSError:
            pass
    return size[0], size[1], float(depth)


class _Maths:
    """Maths typeset by matplotlib's mathtext as images in `folder`: "$...$" inline in a
    paragraph, a paragraph "$$...$$" displayed on its own line."""

    DPI = 400

    def __init__(self, folder: Path, width: float):
        self.folder, self.count, self.width = folder, 0, width     # width: of the text, pt

    def _render(self, tex: str, size: float):
        """(the image of tex at size pt, its width and height in pt, its depth below the
        baseline), from the cache (`maths_cache`) or typeset and kept there."""
        from matplotlib import mathtext
        from matplotlib.font_manager import FontProperties
        self.count += 1
        png = self.folder / f"m{self.count}.png"
        cached = maths_cache(tex, size, self.DPI)
        found = _from_cache(cached, png)
        if found is None:
            depth = mathtext.math_to_image(f"${tex}$", png, prop=FontProperties(size=size),
                                           dpi=self.DPI, format="png")
            found = _into_cache(png, depth, cached)
        w, h, depth = found
        return png, w * 72 / self.DPI, h * 72 / self.DPI, depth

    def paragraph(self, text: str, style):
        """A Paragraph (or a displayed equation, "$$...$$(n)" numbered n at the right) of
        `text`, its maths typeset."""
        from reportlab.platypus import Image, Paragraph
        from reportlab.platypus import Table as RLTable
        t = text.strip()
        shown = DISPLAYED.match(t)
        if shown:
            png, w, h, _ = self._render(shown.group(1), style.fontSize + 1)
            side, gap = 0.07 * self.width, 8.0        # the number's column, each side
            scale = min(1.0, (self.width - 2 * side - 2 * gap) / w)   # a long one shrunk
            img = Image(str(png), width=w * scale, height=h * scale)
            number = Paragraph(f"({shown.group(2)})", style) if shown.group(2) else ""
            row = RLTable([["", img, number]], colWidths=[side, self.width - 2 * side, side])
            row.setStyle([("ALIGN", (1, 0), (1, 0), "CENTER"), ("ALIGN", (2, 0), (2, 0), "RIGHT"),
                          ("VALIGN", (0, 0), (-1, -1), "MIDDLE"),
                          ("LEFTPADDING", (0, 0), (-1, -1), 0),
                          ("RIGHTPADDING", (0, 0), (-1, -1), 0)])
            # a flowable of its own, not a KeepTogether (one row never splits), so that a
            # lead-in's keepWithNext can keep it on the lead-in's page
            row.spaceBefore, row.spaceAfter = 2, style.spaceAfter + 2
            return row
        out = []
        for i, part in enumerate(MATHS.split(text)):
            if i % 2 == 0:
                out.append(SCIENTIFIC.sub(_powers, escape(part)))
                continue
            png, w, h, depth = self._render(part[1:-1], style.fontSize)
            out.append(f'<img src="{png}" width="{w:.2f}" height="{h:.2f}" '
                       f'valign="{-depth:.2f}"/>')
        return Paragraph("".join(out), style)


def _styles():
    from reportlab.lib.styles import ParagraphStyle, getSampleStyleSheet
    base = getSampleStyleSheet()
    body = ParagraphStyle("body", parent=base["BodyText"], fontSize=10, leading=13.5,
                          spaceAfter=6)
    return {
        "title": ParagraphStyle("title", parent=base["Title"], fontSize=22, leading=27,
                                spaceAfter=10),
        "subtitle": ParagraphStyle("subtitle", parent=body, fontSize=12, leading=16,
                                   alignment=1),
        "h1": ParagraphStyle("h1", parent=base["Heading1"], fontSize=16, spaceAfter=8,
                             keepWithNext=1),
        "h1plain": ParagraphStyle("h1plain", parent=base["Heading1"], fontSize=16),
        "h2": ParagraphStyle("h2", parent=base["Heading2"], fontSize=12.5, keepWithNext=1),
        "body": body,
        "small": ParagraphStyle("small", parent=body, fontSize=8.5, leading=11,
                                textColor="#555555"),
        "caption": ParagraphStyle("caption", parent=body, fontSize=9, leading=11.5,
                                  spaceBefore=2, spaceAfter=12),
        "cell": ParagraphStyle("cell", parent=body, fontSize=8.5, leading=10.5, spaceAfter=0),
        "cellhead": ParagraphStyle("cellhead", parent=body, fontSize=8.5, leading=10.5,
                                   spaceAfter=0, fontName="Helvetica-Bold"),
        "toc1": ParagraphStyle("toc1", parent=body, fontSize=11, leftIndent=10),
        "toc2": ParagraphStyle("toc2", parent=body, fontSize=9.5, leftIndent=28),
    }


def _heading(text, style, level):
    from reportlab.platypus import Paragraph
    p = Paragraph(escape(text), style)
    p.toc_level = level
    return p


def _doc(path, page, title, author=""):
    from reportlab.lib.units import mm
    from reportlab.platypus import BaseDocTemplate, Frame, PageTemplate

    class Doc(BaseDocTemplate):
        def afterFlowable(self, flowable):
            level = getattr(flowable, "toc_level", None)
            if level is not None:
                self.notify("TOCEntry", (level, flowable.getPlainText(), self.page))

    def footer(canvas, doc):
        canvas.saveState()
        canvas.setFont("Helvetica", 8)
        canvas.setFillGray(0.4)
        canvas.drawString(20 * mm, 10 * mm, title)
        canvas.drawRightString(page[0] - 20 * mm, 10 * mm, f"page {doc.page}")
        canvas.restoreState()

    doc = Doc(str(path), pagesize=page, title=title, author=author,
              leftMargin=20 * mm, rightMargin=20 * mm, topMargin=18 * mm, bottomMargin=18 * mm)
    frame = Frame(doc.leftMargin, doc.bottomMargin, doc.width, doc.height, id="body")
    doc.addPageTemplates([PageTemplate(id="page", frames=[frame], onPage=footer)])
    return doc


BLANK_TEAM_ROWS = 4      # the cover's team table when [report] names no team: rows to fill by hand


def _cover(cfg, st, width):
    """The title, course, date and team, over the contents on the same page; a course or a
    team the config does not give is a blank line or table to fill in by hand (the command
    says how to set them: `results.cover_note`)."""
    from reportlab.platypus import Paragraph, Spacer
    from reportlab.platypus import Table as RLTable
    story = [Spacer(1, 40), Paragraph(escape(cfg.get("title") or DEFAULT_TITLE), st["title"]),
             Spacer(1, 10)]
    story.append(Paragraph(escape(cfg["course"]) if cfg.get("course") else
                           "Course: " + "_" * 40, st["subtitle"]))
    story += [Paragraph(time.strftime("%d %B %Y"), st["subtitle"]), Spacer(1, 20)]
    team = [(escape(n), escape(r)) for n, r in cfg.get("team") or []] or \
        [("", "")] * BLANK_TEAM_ROWS
    rows = [[Paragraph("<b>Name</b>", st["cell"]), Paragraph("<b>Role</b>", st["cell"])]]
    rows += [[Paragraph(n, st["cell"]), Paragraph(r, st["cell"])] for n, r in team]
    blank = not cfg.get("team")
    t = RLTable(rows, colWidths=[0.4 * width, 0.6 * width],
                rowHeights=[None] + [22] * len(team) if blank else None)
    t.setStyle(_grid())
    story.append(t)
    return story


def _grid():
    from reportlab.platypus import TableStyle
    return TableStyle([("GRID", (0, 0), (-1, -1), 0.4, "#999999"),
                       ("BACKGROUND", (0, 0), (-1, 0), "#e8e8e8"),
                       ("VALIGN", (0, 0), (-1, -1), "TOP"),
                       ("TOPPADDING", (0, 0), (-1, -1), 2), ("BOTTOMPADDING", (0, 0), (-1, -1), 2)])


def _table(table, quote, number, st, width, maths):
    from reportlab.platypus import KeepTogether, Spacer
    from reportlab.platypus import Table as RLTable
    header = [maths.paragraph(quote.format(h), st["cellhead"]) for h in table["header"]]
    rows = [[maths.paragraph(quote.format(c), st["cell"]) for c in row]
            for row in table["rows"]]
    t = RLTable([header] + rows, colWidths=_widths([table["header"]] + table["rows"], quote,
                                                   st, width), repeatRows=1)
    t.setStyle(_grid())
    caption = maths.paragraph(f"Table {number}: {quote.format(table['caption'])}",
                              st["caption"])
    return [KeepTogether([caption, t]), Spacer(1, 10)]


def _widths(cells, quote, st, width) -> list:
    """Column widths that fill `width`: each column at least as wide as its longest word
    (no word broken), the rest shared in proportion to how much wider its longest cell is."""
    from reportlab.pdfbase.pdfmetrics import stringWidth
    pad = 12.5       # the cells' left and right padding, 6 each, and a hair

    def size(text, bold):
        style = st["cellhead" if bold else "cell"]
        font = "Helvetica-Bold" if bold else style.fontName
        plain = MATHS.sub("xxxx", quote.format(text))
        return (max((stringWidth(w, font, style.fontSize) for w in plain.split()), default=0),
                stringWidth(plain, font, style.fontSize))

    n = len(cells[0])
    least, most = [pad] * n, [pad] * n
    for r, row in enumerate(cells):
        for j, text in enumerate(row):
            word, whole = size(text, r == 0)
            least[j], most[j] = max(least[j], word + pad), max(most[j], whole + pad)
    spare = width - sum(least)
    want = [m - lo for m, lo in zip(most, least)]
    if spare <= 0 or sum(want) == 0:
        return [width * lo / sum(least) for lo in least]
    if sum(want) <= spare:                           # every cell on one line, and air
        return [lo + w + (spare - sum(want)) / n for lo, w in zip(least, want)]
    return [lo + spare * w / sum(want) for lo, w in zip(least, want)]


def _figure(png, caption, width, max_height):
    """The figure at its natural size (the PNG's pixels at its dpi), scaled down only to fit
    the text width or `max_height` with its caption, or what is left of a page (never
    below MIN_FIGURE_SCALE, where PRINT_STYLE's smallest font still prints at 7 pt), over
    its caption."""
    from PIL import Image as PILImage
    with PILImage.open(png) as im:
        (w, h), dpi = im.size, im.info.get("dpi", (72, 72))[0]
    w_pt, h_pt = w * 72 / dpi, h * 72 / dpi
    room = max_height - caption.wrap(width, max_height)[1] - 4 - _Figure.AFTER
    return _Figure(str(png), w_pt, h_pt,
                   min(1.0, width / w_pt, max(room / h_pt, MIN_FIGURE_SCALE)), caption)


MIN_FIGURE_SCALE = 0.8      # 8.75 pt ticks (PRINT_STYLE) print at 7 pt


class _Figure(Flowable):
    """An image over its caption, shrunk (not below MIN_FIGURE_SCALE of its natural size) to
    what is left of the page rather than leaving the rest of the page empty."""

    AFTER = 12          # pt of space under the caption

    def __init__(self, png, w_pt, h_pt, scale, caption):
        super().__init__()
        self.png, self.w_pt, self.h_pt, self.caption = png, w_pt, h_pt, caption
        self.full = self.scale = scale
        self.cap_h = self.aw = 0.0

    def wrap(self, aw, ah):
        self.aw, self.cap_h = aw, self.caption.wrap(aw, ah)[1]
        fit = (ah - self.cap_h - 4 - self.AFTER) / self.h_pt
        self.scale = self.full if fit >= self.full or fit < min(MIN_FIGURE_SCALE, self.full) \
            else fit
        return aw, self.scale * self.h_pt + self.cap_h + 4 + self.AFTER

    def split(self, aw, ah):
        return []                                  # whole, on this page or the next

    def draw(self):
        w, h = self.scale * self.w_pt, self.scale * self.h_pt
        self.canv.drawImage(self.png, (self.aw - w) / 2, self.AFTER + self.cap_h + 4, w, h)
        self.caption.drawOn(self.canv, 0, self.AFTER)


def _conclusion(secs, where, quote, st, width, frame_h, maths) -> list:
    """The Conclusion: one row per task a section answers (its "answers": [task, result]
    templates), with the section, tables and figures where the answer is shown."""
    from reportlab.platypus import CondPageBreak, Paragraph, Spacer
    from reportlab.platypus import Table as RLTable
    rows = []
    for i, sec in enumerate(secs, 1):
        tables, figures = where[str(i)]
        shown = "; ".join([f"Section {i}"] + [f"{what} {_span(numbers)}" for what, numbers in
                                              (("Tables" if len(tables) > 1 else "Table", tables),
                                               ("Figures" if len(figures) > 1 else "Figure",
                                                figures)) if numbers])
        rows += [[maths.paragraph(quote.format(task), st["cell"]),
                  maths.paragraph(quote.format(result), st["cell"]),
                  Paragraph(escape(shown), st["cell"])] for task, result in sec.get("answers", [])]
    if not rows:
        return []
    head = [Paragraph(f"<b>{h}</b>", st["cell"]) for h in ("task", "result", "shown in")]
    t = RLTable([head] + rows, colWidths=[0.3 * width, 0.45 * width, 0.25 * width],
                repeatRows=1)
    t.setStyle(_grid())
    limits = [maths.paragraph(quote.format(x), st["body"]) for sec in secs
              for x in sec.get("limits", [])]
    return [CondPageBreak(0.3 * frame_h), _heading("Conclusion", st["h1"], 0),
            Paragraph("Each task of the course sheet, what this work found, and where the "
                      "report shows it:", st["body"]), t, Spacer(1, 12)] + (
        [Paragraph("What these results do not show:", st["body"])] + limits
        + [Spacer(1, 12)] if limits else [])


def _span(numbers: list) -> str:
    """[3, 4, 5, 7] as "3 to 5, 7"."""
    runs, start = [], numbers[0]
    for a, b in zip(numbers, numbers[1:] + [None]):
        if b != a + 1:
            runs.append(str(start) if start == a else
                        f"{start} and {a}" if a == start + 1 else f"{start} to {a}")
            start = b
    return ", ".join(runs)


def _references(works, st, frame_h) -> list:
    """The References list: [n] and each cited work, in the order of first citation."""
    from reportlab.platypus import CondPageBreak, Paragraph
    if not works:
        return []
    return [CondPageBreak(0.2 * frame_h), _heading("References", st["h1"], 0)] + [
        Paragraph(escape(entry), st["body"], bulletText=f"[{n}]") for n, entry in works]


def _parameters(secs, quote, st, width, frame_h, maths, letters) -> list:
    """The next appendix of `letters`: every section's parameters ([symbol, meaning, value,
    unit] templates), a row each, under its section's heading."""
    from reportlab.platypus import CondPageBreak, Paragraph
    from reportlab.platypus import Table as RLTable
    rows, groups = [], []
    for sec in secs:
        if sec.get("parameters"):
            groups.append(len(rows) + 1)
            rows.append([Paragraph(f"<b>{escape(sec['heading'])}</b>", st["cell"]), "", "", ""])
            rows += [[maths.paragraph(quote.format(c), st["cell"]) for c in p]
                     for p in sec["parameters"]]
    if not rows:
        return []
    head = [Paragraph(f"<b>{h}</b>", st["cell"]) for h in ("symbol", "meaning", "value",
                                                           "unit")]
    t = RLTable([head] + rows, colWidths=[0.14 * width, 0.44 * width, 0.3 * width,
                                          0.12 * width], repeatRows=1)
    t.setStyle(_grid())
    for g in groups:
        t.setStyle([("SPAN", (0, g), (-1, g)), ("BACKGROUND", (0, g), (-1, g), "#f4f4f4")])
    return [CondPageBreak(0.3 * frame_h), _heading(f"Appendix {next(letters)}. Parameters",
                                                   st["h1"], 0),
            Paragraph("The parameters of the models, the costs and the solver behind the "
                      "results, with their symbols in the text:", st["body"]), t]


def _appendix(secs, summary, st, width, frame_h, letters):
    """The appendix on how to reproduce the results (with the videos), lettered on from
    `letters`."""
    from reportlab.platypus import Paragraph, Spacer
    story = []
    runs = summary.get("runs", {})
    if runs:
        story += [Spacer(1, 12), _heading(f"Appendix {next(letters)}. How to reproduce",
                                          st["h1"], 0),
                  Paragraph("From the project's folder, on a machine with Python 3.11 or "
                            "later, these commands wrote the results of this report. Each ran "
                            "with the apps' default settings except where its options change "
                            "them, and saved the value of every setting with the results.",
                            st["body"])]
        for r in runs.values():
            story.append(Paragraph(f"<font face='Courier'>{escape(r.get('command', '?'))}"
                                   f"</font>", st["body"]))
        story += [Paragraph("One command sets up the environment and runs them all:",
                            st["body"]),
                  Paragraph("<font face='Courier'>make demo</font>", st["body"])]
        versions = {}
        for r in runs.values():
            versions.update(r.get("versions", {}))
        started = sorted(r.get("started", "") for r in runs.values())
        ended = max(r.get("ended", "") or r.get("started", "") for r in runs.values())
        story.append(Paragraph(escape(
            "Run " + (f"on {started[0]}" if len(started) == 1 else
                      f"from {started[0]} to {ended}") + ", with "
            + ", ".join(f"{k} {v}" for k, v in versions.items()) + "."), st["body"]))
    story += _videos(secs, st)
    return story


def _videos(secs, st) -> list:
    """The sections whose videos are saved with the results, once, as a list."""
    from reportlab.platypus import Paragraph
    shown = [(sec["heading"], len(sec["videos"])) for sec in secs if sec.get("videos")]
    if not shown:
        return []
    one_each = all(n == 1 for _, n in shown)
    head = ("Saved with the results, beside this report, is a video of each of these "
            "sections:" if one_each else "Saved with the results, beside this report, are "
            "the videos of these sections:")
    return [Paragraph(head, st["body"])] + [
        Paragraph(escape(heading + ("" if one_each else f" ({n})")), st["body"],
                  bulletText="\u2022") for heading, n in shown]
