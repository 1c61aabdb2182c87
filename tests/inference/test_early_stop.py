"""Early stopping of the image path's fits (`EarlyStopping`): the best model is kept, a
patience stops the fit that many steps after it, and a diverged fit is named."""

import math

import pytest

from inverse_games.inference._early_stop import EarlyStopping


def _losses(values):
    it = iter(values)
    return lambda model: next(it)


def test_the_best_model_is_kept_and_the_patience_counts_from_it():
    stop = EarlyStopping("fit", _losses([3.0, 2.0, 2.5, 2.1, 1.0]), patience=500)
    assert [stop.check(s, m) for s, m in [(0, "a"), (250, "b"), (500, "c")]] == [False] * 3
    assert stop.check(750, "d")  # 500 steps since the lowest (b, at step 250)
    assert stop.best_model == "b" and stop.best[2] == 250
    assert stop.history == [(0, 3.0), (250, 2.0), (500, 2.5), (750, 2.1)]


def test_without_a_patience_it_never_stops_and_ties_keep_the_first():
    stop = EarlyStopping("fit", _losses([1.0, 1.0, 5.0, 6.0]))
    assert not any(stop.check(s, m) for s, m in [(0, "a"), (10, "b"), (20, "c"), (9999, "d")])
    assert stop.best_model == "a"


def test_a_diverged_fit_and_a_bad_patience_are_refused():
    stop = EarlyStopping("fit_multimodal", _losses([math.nan]))
    with pytest.raises(FloatingPointError, match="fit_multimodal: the held-out loss is nan"):
        stop.check(250, "a")
    with pytest.raises(ValueError, match="patience must be an integer >= 1"):
        EarlyStopping("fit", _losses([]), patience=0)
