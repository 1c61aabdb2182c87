"""The multi-modal posterior figure: one panel for the frame, one per modality subset."""

import matplotlib.image as mpimg
import numpy as np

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
