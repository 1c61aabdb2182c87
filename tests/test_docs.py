"""The documentation site (mkdocs.yml) builds with `mkdocs build --strict`: every page
of the nav exists, no link or anchor between pages is broken, and the API reference
finds every package. Skipped where the `docs` extra is not installed."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_documentation_site_builds_strictly(tmp_path):
    for module in ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python"):
        pytest.importorskip(module, reason='the docs extra: pip install -e ".[docs]"')
    site = tmp_path / "site"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "mkdocs",
            "build",
            "--strict",
            "--config-file",
            str(ROOT / "mkdocs.yml"),
            "--site-dir",
            str(site),
        ],
        cwd=ROOT,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr + result.stdout
    for page in ("index.html", "reproduction/index.html", "api/games/index.html"):
        assert (site / page).is_file(), page
    assert "inverse_games.games.solve_game" in (site / "api/games/index.html").read_text()
