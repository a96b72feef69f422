"""One verdict over the seed sets (verdicts.py): the common one, or "not robust"."""

import pytest

from mhd_repro.analysis.verdicts import NOT_ROBUST, agreement


@pytest.mark.parametrize("per_set, verdict", [
    ({"development": "inside", "held-out": "inside", "all": "inside"}, "inside"),
    ({"development": "no", "all": "no"}, "no"),                   # no held-out seeds
    ({"development": "inside", "held-out": "outside", "all": "inside"}, NOT_ROBUST),
    ({"development": "yes", "held-out": "yes", "all": "no"}, NOT_ROBUST),  # any one differing
])
def test_agreement_is_the_common_verdict_or_not_robust(per_set, verdict):
    assert agreement(per_set) == verdict


def test_a_set_without_a_verdict_has_no_say():
    """A set too small to judge (None) neither breaks nor makes an agreement; with no
    verdict anywhere there is nothing to agree on."""
    assert agreement({"development": "inside", "held-out": None, "all": "inside"}) == "inside"
    assert agreement({"development": None, "held-out": "no", "all": "yes"}) == NOT_ROBUST
    assert agreement({"development": None, "all": None}) is None


def test_agreement_compares_any_verdict_such_as_a_ranking():
    same = {"development": ("spsa", "model_based"), "all": ("spsa", "model_based")}
    assert agreement(same) == ("spsa", "model_based")
    assert agreement({**same, "held-out": ("model_based", "spsa")}) == NOT_ROBUST
