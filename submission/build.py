"""Build the single-file upload for the Robotarium: submission/main.py.

The file carries the source of core_ddp and of the app's robot-side modules
as strings and serves them to `import` through a small in-memory module
finder, so the code that runs on the testbed is exactly the tested package
code; it needs only the standard library, numpy, scipy, matplotlib and rps.
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODULES = [  # (module name, file) carried into main.py
    ("core_ddp", "core_ddp/__init__.py"),
    ("core_ddp._checks", "core_ddp/_checks.py"),
    ("core_ddp.backward", "core_ddp/backward.py"),
    ("core_ddp.barrier", "core_ddp/barrier.py"),
    ("core_ddp.boxqp", "core_ddp/boxqp.py"),
    ("core_ddp.derivcheck", "core_ddp/derivcheck.py"),
    ("core_ddp.models", "core_ddp/models.py"),
    ("core_ddp.options", "core_ddp/options.py"),
    ("core_ddp.rollout", "core_ddp/rollout.py"),
    ("core_ddp.solver", "core_ddp/solver.py"),
    ("robotarium_app", "robotarium_app/__init__.py"),
    ("robotarium_app.adapter", "robotarium_app/adapter.py"),
    ("robotarium_app.config", "robotarium_app/config.py"),
    ("robotarium_app.experiment", "robotarium_app/experiment.py"),
    ("robotarium_app.model", "robotarium_app/model.py"),
    ("robotarium_app.planner", "robotarium_app/planner.py"),
    ("robotarium_app.testbed", "robotarium_app/testbed.py"),
]
PACKAGES = ("core_ddp", "robotarium_app")
MODES = ("ff", "ffb", "both")

HEADER = '''"""Robotarium upload: a DDP-planned unicycle path, feed-forward vs feed-forward + feedback.

Built by `python -m submission --mode {mode}` from the project's core_ddp and
robotarium_app packages; do not edit by hand. Mode "{mode}": {what}.
The planned path, start, goal and obstacle are drawn on the figure (projected
on the arena floor); data files robotarium_<experiment>.npz are saved in the
working directory.
"""

import importlib.abc
import importlib.util
import sys

MODE = "{mode}"

'''

FOOTER = '''

class _InlineModules(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Serves the modules carried in _SOURCES to `import`."""

    def find_spec(self, name, path=None, target=None):
        if name in _SOURCES:
            return importlib.util.spec_from_loader(name, self, is_package=name in _PACKAGES)
        return None

    def create_module(self, spec):
        return None

    def exec_module(self, module):
        name = module.__name__
        if name in _PACKAGES:
            module.__path__ = []
        exec(compile(_SOURCES[name], f"<main.py: {name}>", "exec"), module.__dict__)


if __name__ == "__main__":
    sys.meta_path.insert(0, _InlineModules())
    from robotarium_app.testbed import run
    sys.exit(run(MODE))
'''

WHAT = {"ff": "the feed-forward experiment", "ffb": "the feed-forward + feedback experiment",
        "both": "feed-forward, a planned drive back to the start, then feed-forward + feedback"}


def build(mode: str = "both") -> str:
    """The text of main.py for `mode`."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    parts = [HEADER.format(mode=mode, what=WHAT[mode]), "_SOURCES = {\n"]
    for name, rel in MODULES:
        src = (ROOT / rel).read_text()
        parts.append(f"    {name!r}: {src!r},\n")
    parts.append("}\n")
    parts.append(f"_PACKAGES = {PACKAGES!r}\n")
    parts.append(FOOTER)
    return "".join(parts)


def write(path: Path, mode: str = "both") -> Path:
    path = Path(path)
    path.write_text(build(mode))
    return path
