"""What the figures say: legends that match the marks, titles that name the steps asked
for, box plots of a few trials that show the trials, plural and singular, and one-epoch
learning curves. Each figure is captured before it is saved (`_save` patched)."""

import numpy as np
import pytest
from matplotlib.collections import PathCollection
from matplotlib.colors import to_hex

import inverse_games.evaluation._plots as plots
import inverse_games.viz._belief as belief
import inverse_games.viz._planning as planning
from inverse_games.scenarios import Intersection


@pytest.fixture
def figures(monkeypatch):
    """The figures the plotting functions make, in order (nothing is written)."""
    made = []

    def keep(fig, path, *args, **kw):
        made.append(fig)
        return path

    for module in (plots, belief, planning):
        monkeypatch.setattr(module, "_save", keep)
    return made


def test_contingency_legend_uses_the_branch_colours(figures, tmp_path):
    scenario = Intersection()
    states = np.zeros((30, 8))
    branch = np.zeros((2, scenario.horizon + 1, 4))
    snap = dict(t=10, hypotheses=np.zeros((2, 2)), weights=np.array([0.7, 0.3]),
                ego=branch, opponent=branch)  # fmt: skip
    planning.plot_contingency_snapshots(scenario, states, [snap], tmp_path / "b.png")
    (legend,) = figures[0].legends
    texts, handles = legend.get_texts(), legend.legend_handles
    lines = {t.get_text(): h for t, h in zip(texts, handles, strict=True)}
    colours = planning.BRANCH_COLOURS
    assert to_hex(lines["hypothesis 1"].get_color()) == colours[0]
    assert to_hex(lines["hypothesis 2"].get_color()) == colours[1]
    # No black line stands for marks drawn in colour.
    assert all(to_hex(h.get_color()) != "#000000" for h in lines.values())


def _rows(n):
    return [
        {"trial": i, "planner": p, "group": "S1", "min_distance": 0.2 + 0.01 * i,
         "relative_cost": 0.1 * i, "relative_steering": 0.0}
        for i in range(n) for p in ("GT", "B-MAP")
    ]  # fmt: skip


@pytest.mark.parametrize("n, words", [(1, "1 trial ("), (3, "3 trials (")])
def test_study_box_plots_of_few_trials_show_them(figures, tmp_path, n, words):
    from inverse_games.evaluation import summarise

    rows = _rows(n)
    plots.plot_group(rows, summarise(rows), "S1", tmp_path / "g.png")
    title = figures[0]._suptitle.get_text()
    assert words in title and "dots: every trial" in title
    ax = figures[0].axes[0]  # the minimum distances of GT and B-MAP
    dots = [c for c in ax.collections if isinstance(c, PathCollection)]
    assert sorted(len(c.get_offsets()) for c in dots) == [n, n]


def test_posterior_snapshots_are_titled_by_window_start(figures, tmp_path):
    scenario = Intersection()
    T = scenario.horizon
    samples = [np.zeros((10, 2))] * 2
    belief.plot_posterior_snapshots(scenario, np.zeros((80, 8)), [0 + T, 20 + T], samples,
                                    np.zeros(2), tmp_path / "p.png", window=T)  # fmt: skip
    titles = [ax.get_title() for ax in figures[0].axes[:2]]
    assert titles == [f"window start 0: steps 1-{T}", f"window start 20: steps 21-{20 + T}"]


def test_a_one_epoch_learning_curve_says_so(figures, tmp_path):
    keys = ("loss", "reconstruction", "kl", "failed_fraction")
    epoch = {"epoch": 1, **{f"{s}_{k}": 1.0 for s in ("train", "val") for k in keys}}
    belief.plot_learning_curve([epoch], tmp_path / "one.png")
    belief.plot_learning_curve([epoch, {**epoch, "epoch": 2}], tmp_path / "two.png")
    assert "one epoch" in figures[0]._suptitle.get_text()
    assert figures[1]._suptitle is None
