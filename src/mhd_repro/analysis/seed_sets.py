"""The seeds' two sets: the development seeds, on which every setting of the project was
chosen, and the held-out seeds, on which none may be (config ``seeds`` and
``held_out_seeds``).

A table over seeds reports each set and both together (:data:`SETS`), so that a verdict
that holds on the seeds it was tuned on but not on fresh ones shows as such. The stages
take the held-out seeds as ``--held-out SEED ...`` (:func:`add_arguments`); every other
seed of their run list is a development seed.
"""

from __future__ import annotations

import argparse
from typing import Iterable

DEVELOPMENT = "development"
HELD_OUT = "held-out"
ALL = "all"
SETS = (DEVELOPMENT, HELD_OUT, ALL)
"""The seed sets a table reports, in order."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--held-out SEED ...``: which of the run list's seeds are held out."""
    parser.add_argument("--held-out", type=int, nargs="*", default=[], metavar="SEED",
                        help="the held-out seeds among the runs (config held_out_seeds); "
                             "the others are development seeds")


def split(seeds: Iterable[int], held_out: Iterable[int]) -> dict[str, list[int]]:
    """Set name -> its sorted seeds among ``seeds``: the development ones, the held-out
    ones, all. A set with no seed is left out (a run list of development seeds only
    reports those and all). ValueError if a held-out seed has no run: a held-out seed the
    config names but the list lacks means the table would silently judge fewer seeds."""
    seeds = sorted({int(s) for s in seeds})
    held_out = sorted({int(s) for s in held_out})
    missing = sorted(set(held_out) - set(seeds))
    if missing:
        raise ValueError(f"held-out seed(s) {missing} have no run among the seeds {seeds}")
    sets = {DEVELOPMENT: [s for s in seeds if s not in held_out], HELD_OUT: held_out,
            ALL: seeds}
    return {name: members for name, members in sets.items() if members}


def set_of(seed: int, sets: dict[str, list[int]]) -> str:
    """The set a seed belongs to, of :func:`split`'s ``sets``: held-out or development."""
    return HELD_OUT if int(seed) in sets.get(HELD_OUT, []) else DEVELOPMENT


def shown(sets: Iterable[str]) -> list[str]:
    """The sets among ``sets`` (:func:`split`'s names) that a Markdown table shows side by
    side: every one when some seeds are held out; only :data:`ALL` when none is, since
    the development set is then the same seeds and its column would repeat that one."""
    sets = list(sets)
    return sets if HELD_OUT in sets else [s for s in sets if s == ALL]
