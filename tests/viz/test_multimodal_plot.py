"""The multi-modal posterior figure (one panel for the frame, one per modality subset, a
legend true of every panel) and the strip of an episode's camera frames."""

import matplotlib.image as mpimg
import numpy as np
import pytest

from inverse_games.scenarios import Intersection
from inverse_games.viz import plot_multimodal_posterior


def test_one_panel_per_subset_beside_the_frame(tmp_path):
    scenario = Intersection()
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 255, (96, 96, 3), dtype=np.uint8)
    panels = {
        name: np.array([0.45, -0.15]) + 0.02 * rng.standard_normal((300, 2))
        for name in ("frame only", "window only", "both")
    }
    state = np.asarray(scenario.approach_state())
    two = plot_multimodal_posterior(scenario, frame, state, dict(list(panels.items())[:1]),
                                    np.array([0.45, -0.15]), tmp_path / "two.png")  # fmt: skip
    four = plot_multimodal_posterior(scenario, frame, state, panels, np.array([0.45, -0.15]),
                                     tmp_path / "four.png", title="t")  # fmt: skip
    w2, w4 = mpimg.imread(two).shape[1], mpimg.imread(four).shape[1]
    assert abs(w4 / w2 - 2.0) < 0.05  # 3 inches a panel: 2 panels against 4


def _capture(monkeypatch):
    import inverse_games.viz._multimodal as multimodal

    made = []
    monkeypatch.setattr(multimodal, "_save", lambda fig, path, **kw: made.append(fig) or path)
    return made


def test_a_prior_panel_is_not_labelled_posterior(tmp_path, monkeypatch):
    """The demo's camera figure: the prior and the frame-only belief; the legend names
    what every panel shows (samples), each panel's title of which belief."""
    made = _capture(monkeypatch)
    scenario = Intersection()
    rng = np.random.default_rng(0)
    panels = {"no trajectory: prior": rng.standard_normal((50, 2)),
              "no trajectory: frame only": rng.standard_normal((50, 2))}  # fmt: skip
    plot_multimodal_posterior(scenario, np.zeros((8, 8, 3), np.uint8), np.zeros(8), panels,
                              np.zeros(2), tmp_path / "c.png", title="t")  # fmt: skip
    fig = made[0]
    texts = [
        t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()
    ]
    assert texts and not any("posterior" in t for t in texts)
    assert [ax.get_title() for ax in fig.axes[1:]] == list(panels)


def test_a_frame_strip_draws_each_frame_under_its_step(tmp_path, monkeypatch):
    from inverse_games.viz import plot_frames

    made = _capture(monkeypatch)
    frames = np.random.default_rng(1).integers(0, 255, (3, 16, 16, 3), dtype=np.uint8)
    plot_frames(frames, np.array([0, 5, 10]), tmp_path / "f.png", dt=0.1, title="episode 0")
    fig = made[0]
    images = [ax.get_images() for ax in fig.axes]
    assert [len(i) for i in images] == [1, 1, 1]
    for (image,), frame in zip(images, frames, strict=True):
        assert np.array_equal(np.asarray(image.get_array()), frame)
    titles = [ax.get_title() for ax in fig.axes]
    assert titles == ["step 0 (t = 0.0 s)", "step 5 (t = 0.5 s)", "step 10 (t = 1.0 s)"]
    with pytest.raises(ValueError, match="one step each"):
        plot_frames(frames, np.array([0, 5]), tmp_path / "g.png", dt=0.1)


def test_the_image_fit_figure_draws_the_held_out_curve_and_the_kept_step(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    from inverse_games.viz import plot_image_fit

    entry = {
        "val_losses": [[0, 0.9], [250, 0.4], [500, 0.3], [750, 0.35]],
        "best_step": 500,
        "backbone": "look",
        "train_windows": 120,
        "image_decoder": {"val_nll_per_feature": 0.5, "baseline_nll_per_feature": 1.42},
    }
    figures = []
    monkeypatch.setattr(plt, "close", figures.append)  # keep the figure to read it back
    path = plot_image_fit(entry, tmp_path / "image_path.png")
    assert path.is_file()
    (ax,) = figures[0].axes
    curve, kept = ax.lines
    assert curve.get_xdata().tolist() == [0, 250, 500, 750]
    assert curve.get_ydata().tolist() == [0.9, 0.4, 0.3, 0.35]
    assert list(kept.get_xdata()) == [500, 500]
    assert "step 500" in kept.get_label() and "1.420" in ax.get_title()
