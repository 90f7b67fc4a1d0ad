"""The parts a command asks for, in order: each `run` returns an `appkit.results.PartResult`."""

from __future__ import annotations

from . import part1, part2, part3
from .config import Config


def run(config: Config, task: str, verbose=False, say=print) -> list:
    """Part 1 always (the others start from its plan), then part 2 and / or part 3."""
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
