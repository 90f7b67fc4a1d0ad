"""The parts a command asks for, in order: each `run` returns an `appkit.results.PartResult`."""

from __future__ import annotations

from . import part1, part2, part3
from .config import Config

TASKS = ("part1", "part2", "part3", "all")


def parts(task: str) -> list:
    """The part modules `task` runs, in order: part 1 always (the others start from its plan)."""
    if task not in TASKS:
        raise ValueError(f"task must be one of {TASKS}, got {task!r}")
    return [part1] + [p for p, name in ((part2, "part2"), (part3, "part3"))
                      if task in (name, "all")]


def check(config: Config, task: str):
    """Every setting of every part `task` runs, refused (ValueError naming the key) before
    any of them starts."""
    for part in parts(task):
        part.check(config)


def run(config: Config, task: str, verbose=False, say=print) -> list:
    """Check, then run the parts of `task`; returns their results."""
    check(config, task)
    results = [part1.run(config, verbose=verbose)]
    _say(results[-1], say)
    if task in ("part2", "all"):
        results.append(part2.run(config, results[0]))
        _say(results[-1], say)
    if task in ("part3", "all"):
        results.append(part3.run(config, results[0], verbose=verbose))
        _say(results[-1], say)
    return results


def _say(result, say):
    for line in result.lines:
        say(line)
    for line in result.warnings:
        say(f"warning: {line}")
