"""How a study splits its trials into chunks: every worker gets work, a resumed study
keeps its chunking, and no chunk is larger than asked for."""

import pytest

from inverse_games.evaluation import StudyConfig
from inverse_games.evaluation._study import chunk_size


@pytest.mark.parametrize(
    ("trials", "chunk", "workers", "expected"),
    [
        (12, 50, 2, 6),  # the case: 2 chunks of 6, one per worker
        (12, 50, 1, 12),
        (13, 50, 2, 7),  # 7 + 6
        (1500, 50, 2, 50),  # a large study: the configured chunk
        (100, 50, 2, 50),
        (3, 2, 2, 2),
        (1, 50, 4, 1),
        (5, 50, 8, 1),  # more workers than trials: one trial each
    ],
)
def test_every_worker_gets_a_chunk_of_at_most_the_configured_size(trials, chunk, workers, expected):
    size = chunk_size(StudyConfig(trials=trials, chunk=chunk), workers)
    assert size == expected
    n_chunks = -(-trials // size)
    assert n_chunks >= min(workers, trials) and size <= chunk


def test_a_resumed_study_keeps_its_chunking_within_the_configured_size():
    config = StudyConfig(trials=12, chunk=50)
    assert chunk_size(config, 1, stored=6) == 6  # begun on 2 workers, resumed on 1
    assert chunk_size(config, 2, stored=12) == 12
    assert chunk_size(config, 2, stored=60) == 6  # larger than allowed now: new chunking
    assert chunk_size(config, 2, stored=None) == 6
    assert chunk_size(config, 2, stored=True) == 6  # not a chunk size
