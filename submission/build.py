"""Build the Robotarium upload, submission/main.py: one plain, readable Python module.

`build(mode)` flattens what `robotarium_app.testbed.main` needs of the packages
core_ddp and robotarium_app into real code (`submission.flatten`: one section
per source file, no import hooks, nothing held in strings), under a docstring
that says what the file does and how to run it, and a SETTINGS block with the
app's defaults (`robotarium_app.config`, the [experiment], [fleet] and [plan]
sections, with their help texts) that a user edits before uploading. The text is
checked (`flatten.check`) before it is written.
"""

from __future__ import annotations

import json
import os
import textwrap
from pathlib import Path

from appkit.settings import describe
from robotarium_app import config

from .flatten import Flat, Line, check, flatten

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("core_ddp", "appkit", "robotarium_app")
ENTRY = "robotarium_app.testbed"        # its main(SETTINGS) runs the experiments
MODES = config.MODES
SECTIONS = ("experiment", "fleet", "plan")   # not [disturbance]: the testbed has real ones
ENTRY_CODE = 'if __name__ == "__main__":\n    sys.exit(main(SETTINGS))\n'

WHAT = {"ff": "feed-forward only (the planned wheel speeds)",
        "ffb": "feed-forward + feedback (u = u_plan + K (x - x_plan))",
        "both": "feed-forward, a planned drive back, then feed-forward + feedback"}

DOCSTRING = '''"""Robotarium: a unicycle path planned with DDP, run without and with feedback.

{summary}

    pip install numpy scipy matplotlib cvxopt robotarium-python-simulator
    python main.py
"""

from __future__ import annotations

# One robot drives from the start pose of SETTINGS to its goal pose, around the floor
# obstacles, on a path planned with Differential Dynamic Programming (core_ddp, below);
# with fleet.robots > 1, that many robots are planned jointly, kept fleet.margin apart.
# Each experiment is planned from the poses measured at its start, before a robot moves.
# The planned path, start, goal and obstacles are drawn on the figure that the testbed
# projects on the floor. Built by `python -m submission --mode {mode}` from the packages
# core_ddp and robotarium_app: after SETTINGS comes their code, one section per source file
# in one namespace, only what this run needs.
'''

SETTINGS_INTRO = """
# ---- SETTINGS: the experiment ------------------------------------------------------------
# Poses are (x m, y m, theta rad) in the arena x in [-1.6, 1.6] m, y in [-1.0, 1.0] m; one
# step is 0.033 s. Every value is checked when the file starts, with the errors of
# `python -m robotarium_app`, before any robot moves. The defaults are the app's own
# (robotarium_app/config.py).
"""


def _literal(value) -> str:
    """A settings value as Python source: tuples as lists (they read as editable)."""
    if isinstance(value, tuple):
        return "[" + ", ".join(_literal(v) for v in value) + "]"
    if isinstance(value, str):
        return json.dumps(value)
    return repr(value)


def settings_block(mode: str) -> list[str]:
    """SETTINGS = {section: {key: default}}, each key with its help from config.py."""
    lines = SETTINGS_INTRO.strip("\n").splitlines() + ["SETTINGS = {"]
    for section in SECTIONS:
        rows = [(f'        "{d.key}": {_literal(mode if d.key == "mode" else d.default)},', d.help)
                for d in describe(config.AppConfig, [section])]
        width = max(len(code) for code, _ in rows) + 2
        lines.append(f'    "{section}": {{')
        lines += [f"{code:<{width}}# {comment}".rstrip(" #") for code, comment in rows]
        lines.append("    },")
    return lines + ["}"]


def build(mode: str = "both") -> str:
    """The text of main.py for `mode` ("ff", "ffb" or "both")."""
    lines, _ = build_lines(mode)
    return "\n".join(line.text for line in lines) + "\n"


def build_lines(mode: str = "both") -> tuple[list[Line], Flat]:
    """The lines of main.py (each with its origin) and what `flatten` made of the sources."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    flat = flatten(ENTRY, ROOT, PACKAGES, reserved={"SETTINGS": "the SETTINGS block"},
                   entry_code=ENTRY_CODE)
    summary = textwrap.fill(
        f'Mode "{mode}": {WHAT[mode]}. The planned path is drawn on the arena floor; each '
        f"experiment saves robotarium_<name>.npz in the working directory. Edit SETTINGS "
        f"below, then upload this file as it is. To run it locally in the Robotarium "
        f"simulator:", 90)
    head = DOCSTRING.format(mode=mode, summary=summary).splitlines() + [""]
    lines = [Line(t, "docstring") for t in head]
    lines += [Line(t, "SETTINGS") for t in settings_block(mode)] + [Line("", ""), Line("", "")]
    lines += flat.imports
    lines += flat.body + [Line("", ""), Line("", ""), Line("# --- entry point ---", "entry")]
    lines += [Line(t, "entry") for t in ENTRY_CODE.splitlines()]
    check(lines)
    return lines, flat


def write(path: Path, mode: str = "both") -> Flat:
    """Build and write `path` in one step (a temporary file renamed over it)."""
    path = Path(path)
    lines, flat = build_lines(mode)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text("\n".join(line.text for line in lines) + "\n")
    os.replace(tmp, path)
    return flat
