"""One verdict over the seed sets: the verdict every set gives, or "not robust".

A table over seeds judges each seed set on its own (:mod:`mhd_repro.analysis.seed_sets`:
the development seeds, the held-out seeds, all of them) and reports one verdict per row:
the common one when the sets agree, :data:`NOT_ROBUST` when they differ. A verdict that
holds on the seeds the project was tuned on but not on the held-out ones is thereby
printed as such, never picked from the set that suits. The paper check
(:mod:`mhd_repro.analysis.seeds`) and the claims (:mod:`mhd_repro.analysis.claims`) use
it; any other per-set judgement (a ranking of methods) can.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping

NOT_ROBUST = "not robust"
"""The verdict of a row whose seed sets disagree."""


def agreement(per_set: Mapping[str, Hashable | None]) -> Hashable | None:
    """The verdict the seed sets share, or :data:`NOT_ROBUST` if they differ.

    Parameters
    ----------
    per_set : mapping
        Seed set name -> its verdict (any comparable value: ``"inside"``, ``"yes"``, a
        ranking as a tuple). None is a set too small to judge (a prediction interval
        needs two seeds): it has no say, and the others decide.

    Returns
    -------
    The common verdict; :data:`NOT_ROBUST` if two sets give different ones; None if no
    set gives one (nothing was judged, so there is nothing to agree on).
    """
    given = {verdict for verdict in per_set.values() if verdict is not None}
    if len(given) > 1:
        return NOT_ROBUST
    return given.pop() if given else None
