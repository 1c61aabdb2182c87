"""What the figures say: legends that match the marks, titles that name the steps asked
for and fit in their figure, box plots of a few trials that show the trials, plural and
singular, one-epoch learning curves, and hypothesis colours that follow the hypothesis.
Each figure is captured before it is saved (`_save` patched)."""

import numpy as np
import pytest
from matplotlib.collections import PathCollection
from matplotlib.colors import to_hex

import inverse_games.evaluation._plots as plots
import inverse_games.viz._belief as belief
import inverse_games.viz._episode as episode
import inverse_games.viz._multimodal as multimodal
import inverse_games.viz._planning as planning
from inverse_games.scenarios import Intersection


@pytest.fixture
def figures(monkeypatch):
    """The figures the plotting functions make, in order (nothing is written)."""
    made = []

    def keep(fig, path, *args, **kw):
        made.append(fig)
        return path

    for module in (plots, belief, episode, multimodal, planning):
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
    assert to_hex(lines["hypothesis #1"].get_color()) == colours[0]
    assert to_hex(lines["hypothesis #2"].get_color()) == colours[1]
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


def _epochs(n):
    keys = ("loss", "reconstruction", "kl", "failed_fraction")
    return [
        {"epoch": e, **{f"{s}_{k}": 1.0 + 0.1 * e + 0.01 * i for i, s in enumerate(("train", "val"))
                        for k in keys}}
        for e in range(1, n + 1)
    ]  # fmt: skip


def _shown_ticks(ax):
    lo, hi = ax.get_xlim()
    return [t for t in ax.get_xticks() if lo <= t <= hi]


@pytest.mark.parametrize("n", [1, 3, 40])
def test_learning_curve_legend_entries_have_points_and_epoch_ticks_are_whole(figures, tmp_path, n):
    belief.plot_learning_curve(_epochs(n), tmp_path / "c.png")
    fig = figures[0]
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        # Each legend entry is a line with a marker: one epoch draws it as a point, where
        # a line without markers would draw nothing.
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        lines = {line.get_label(): line for line in ax.get_lines()}
        assert labels and set(labels) <= set(lines)
        for label in labels:
            assert lines[label].get_marker() not in ("None", "", " ", None), label
            assert len(lines[label].get_xdata()) == n
        ticks = _shown_ticks(ax)
        assert ticks and all(float(t).is_integer() and 1 <= t <= n for t in ticks)
        if n <= 8:
            assert ticks == list(range(1, n + 1))  # every epoch, and only epochs
        lo, hi = ax.get_xlim()
        shown = [t for t in ax.xaxis.get_major_ticks() if lo <= t.get_loc() <= hi]
        boxes = sorted((t.label1.get_window_extent(renderer) for t in shown), key=lambda b: b.x0)
        assert len(boxes) == len(ticks)
        assert all(a.x1 < b.x0 for a, b in zip(boxes, boxes[1:], strict=False))  # no overlap


@pytest.mark.parametrize("name", ["intersection", "highway"])
def test_a_long_episode_title_fits_its_figure(figures, tmp_path, name):
    from inverse_games.scenarios import Highway

    scenario = Intersection() if name == "intersection" else Highway()
    states = np.zeros((30, 8 if name == "intersection" else 4))
    params = np.zeros((2, 2)) if name == "intersection" else np.array([20.0, 25.0])
    title = (  # the demo's title of its episode.png, and longer
        "episode 3: opponent goal [ 0.45 -0.15], soft collision avoidance, "
        "drawn from the dataset's first shard"
    )
    episode.plot_episode(scenario, states, params, tmp_path / "e.png", title=title)
    fig = figures[0]
    fig.canvas.draw()
    (text,) = [ax.title for ax in fig.axes if ax.get_title()]
    box, edge = text.get_window_extent(fig.canvas.get_renderer()), fig.bbox
    assert edge.x0 <= box.x0 and box.x1 <= edge.x1 and box.y1 <= edge.y1
    assert text.get_text().split() == title.split()  # wrapped, every word kept
    assert text.get_text().count("\n") >= 1


def test_study_figure_legend_names_the_hollow_circles(figures, tmp_path):
    from inverse_games.evaluation import summarise

    rows = _rows(30)
    rows[0]["min_distance"] = rows[1]["min_distance"] = 0.9  # far beyond the whiskers
    plots.plot_group(rows, summarise(rows), "S1", tmp_path / "g.png")
    ax = figures[0].axes[0]
    fliers = [line for line in ax.get_lines() if len(line.get_xdata()) and line.get_marker() == "o"]
    assert fliers and max(max(f.get_ydata()) for f in fliers) == 0.9
    legend = ax.get_legend()
    entries = dict(zip([t.get_text() for t in legend.get_texts()], legend.legend_handles,
                       strict=True))  # fmt: skip
    (name,) = [k for k in entries if "beyond the whiskers" in k]
    mark = entries[name]
    assert mark.get_marker() == fliers[0].get_marker() == "o"
    assert mark.get_markerfacecolor() == fliers[0].get_markerfacecolor() == "none"  # hollow
    # A panel without points beyond its whiskers names none.
    cost = figures[0].axes[2]  # relative steering, all zero
    assert not any("beyond" in t.get_text() for t in cost.get_legend().get_texts())


def _branch(goal, horizon):
    b = np.zeros((horizon + 1, 4))
    b[:, 0] = np.linspace(0.0, goal[0], horizon + 1)
    b[:, 1] = np.linspace(0.5, goal[1], horizon + 1)
    return b


def test_hypothesis_colours_follow_the_goal_when_clusters_swap_order(figures, tmp_path):
    scenario = Intersection()
    T = scenario.horizon
    left, straight = np.array([0.45, -0.15]), np.array([-0.15, -0.45])

    def snap(t, goals, weights):
        branches = np.stack([_branch(g, T) for g in goals])
        return dict(t=t, hypotheses=np.stack(goals), weights=np.array(weights),
                    ego=0.5 * branches, opponent=branches)  # fmt: skip

    snaps = [snap(5, [left, straight], [0.7, 0.3]), snap(10, [straight, left], [0.2, 0.8])]
    planning.plot_contingency_snapshots(scenario, np.zeros((30, 8)), snaps, tmp_path / "b.png")
    fig = figures[0]
    colour_at = []
    for ax in fig.axes:
        stars = [c for c in ax.collections if isinstance(c, PathCollection)]
        colour_at.append({tuple(np.round(c.get_offsets()[0], 3)): to_hex(c.get_facecolor()[0])
                          for c in stars})  # fmt: skip
    key_left, key_straight = tuple(np.round(left, 3)), tuple(np.round(straight, 3))
    assert colour_at[0][key_left] == colour_at[1][key_left]
    assert colour_at[0][key_straight] == colour_at[1][key_straight]
    assert colour_at[0][key_left] != colour_at[0][key_straight]
    # The opponent's plan to each goal keeps its colour too.
    for goal in (left, straight):
        ends = {
            to_hex(line.get_color())
            for ax in fig.axes
            for line in ax.get_lines()
            if line.get_linestyle() == "-" and np.allclose(line.get_xydata()[-1], goal)
        }
        assert len(ends) == 1
    # The weights are listed by hypothesis, not by array slot.
    titles = [ax.get_title() for ax in fig.axes]
    assert titles == ["step 5: weights #1 0.70, #2 0.30", "step 10: weights #1 0.80, #2 0.20"]


def test_hypothesis_identities_survive_a_merge_and_a_split():
    a, b = np.array([0.45, -0.15]), np.array([-0.15, -0.45])
    snaps = [
        dict(hypotheses=np.stack([a, b]), weights=np.ones(2)),
        dict(hypotheses=np.stack([b + 0.01]), weights=np.ones(1)),  # one cluster left
        dict(hypotheses=np.stack([b, a, a + 0.3]), weights=np.ones(3)),  # split, and a new one
    ]
    assert planning.hypothesis_identities(snaps) == [[0, 1], [1], [1, 0, 2]]
