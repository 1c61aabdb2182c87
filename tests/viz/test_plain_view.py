"""A user's own scenario is drawn: the README's `Line` (`_readme_line`) has the plain
view (`AbstractScenario.view = "plain"`), and `inverse-games show` draws its dataset
(the episode, the prior samples, the animation). The figures are checked against the
states they were given; an unknown view is refused naming it."""

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from _readme_line import readme_line  # noqa: E402

import inverse_games.viz._episode as episode  # noqa: E402
from inverse_games.cli import main  # noqa: E402
from inverse_games.data import generate_dataset  # noqa: E402


@pytest.fixture
def figures(monkeypatch):
    """The figures the plotting functions make, in order (nothing is written)."""
    made = []

    def keep(fig, path, *args, **kw):
        made.append(fig)
        return path

    monkeypatch.setattr(episode, "_save", keep)
    return made


def test_plain_episode_draws_every_state_component(figures, tmp_path):
    line = readme_line()()
    states = np.cumsum(np.ones((11, 4)), axis=0) * np.array([1.0, 2.0, 3.0, 4.0])
    params = np.array([1.0, -0.4])
    episode.plot_episode(line, states, params, tmp_path / "e.png", title="line: episode 0")
    (ax,) = figures[0].axes
    lines = ax.get_lines()
    assert [ln.get_label() for ln in lines] == [
        "ego x[0]",
        "ego x[1]",
        "opponent x[0]",
        "opponent x[1]",
    ]
    for j, ln in enumerate(lines):  # each line is one component of the states given
        np.testing.assert_array_equal(ln.get_ydata(), states[:, j])
    assert "line: episode 0" in ax.get_title() and "-0.4" in ax.get_title()


def test_plain_prior_is_a_histogram_of_the_samples(figures, tmp_path):
    line = readme_line()()
    samples = np.linspace(-0.9, 0.9, 50)[:, None]
    episode.plot_goal_prior(line, samples, tmp_path / "p.png")
    (ax,) = figures[0].axes
    assert sum(p.get_height() for p in ax.patches) == 50
    # The prior's two mixture means are marked.
    means = sorted(ln.get_xdata()[0] for ln in ax.get_lines())
    assert means == [-0.5, 0.5]


def test_an_unknown_view_is_refused(tmp_path):
    class Odd(readme_line()):
        view = "isometric"

    with pytest.raises(ValueError, match="unknown view 'isometric'"):
        episode.plot_episode(Odd(), np.zeros((3, 4)), np.zeros(2), tmp_path / "e.png")


def test_show_draws_a_line_dataset(tmp_path, capsys):
    data = tmp_path / "data"
    generate_dataset(readme_line()(), data, episodes=2, seed=1, progress=False)
    assert main(["show", str(data)]) == 0, capsys.readouterr().err
    for name in ("episode_0.png", "prior_samples.png", "episode_0.gif"):
        assert (data / "plots" / name).stat().st_size > 0
