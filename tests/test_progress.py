"""Progress bars restart their clock at the first update: the compilation of the first
step does not enter the rate or the ETA."""

import time

from inverse_games._progress import COMPILING, progress_bar


def test_the_bar_says_compiling_until_the_first_update_then_restarts_its_clock():
    bar = progress_bar(10, "work", unit="step", disable=False)
    assert COMPILING in bar.bar.desc
    time.sleep(0.3)  # the "compilation"
    bar.update(1)
    assert bar.bar.desc == "work"
    assert bar.n == 1
    # The clock started at the first update, not at the bar's creation.
    assert time.time() - bar.bar.start_t < 0.2
    bar.update(2)
    assert bar.n == 3
    bar.close()


def test_a_resumed_bar_keeps_its_initial_count():
    bar = progress_bar(10, "work", initial=4)
    bar.update(1)
    assert bar.n == 5 and bar.total == 10
    bar.close()


def test_no_bar_when_disabled_or_empty():
    assert progress_bar(10, "x", enabled=False) is None
    assert progress_bar(0, "x") is None
