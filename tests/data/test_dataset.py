"""Datasets: layout of the windows, split by episode, bit-for-bit reproducibility, resuming
an interrupted run, settings checks, detection of damaged folders and observation noise.

Most tests use one tiny highway dataset (6 episodes in 3 shards of 2, 20 steps; chunks of
2 episodes share the compiled highway solve with the other test files), built once per
module and copied where a test modifies it; one test builds a 4-episode
intersection dataset.
"""

import json
import re
import shutil
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import inverse_games.data._format as fmt  # noqa: E402
import inverse_games.data._generate as gen  # noqa: E402
import inverse_games.data._shards as shards  # noqa: E402
from inverse_games.data import (  # noqa: E402
    DatasetError,
    episode_keys,  # noqa: E402
    generate_dataset,
    load_dataset,
)
from inverse_games.scenarios import Highway, Intersection  # noqa: E402

# The reference is noise-free (an explicit 0.0) so that noise tests can subtract it.
SETTINGS = dict(
    episodes=6,
    chunk=2,
    steps=20,
    window=5,
    stride=1,
    val_fraction=1 / 3,
    seed=0,
    observation_noise=0.0,
    progress=False,
)
WINDOWS_PER_EPISODE = SETTINGS["steps"] - SETTINGS["window"] + 1


def make(folder, scenario=None, **overrides) -> Path:
    return generate_dataset(scenario or Highway(), folder, **{**SETTINGS, **overrides})


def contents(folder: Path) -> dict[str, bytes]:
    """Every file of a folder (hidden ones included) by name."""
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def manifest_of(folder: Path) -> dict:
    return json.loads((folder / "manifest.json").read_text())


def rewrite_manifest(folder: Path, **changes) -> None:
    m = manifest_of(folder)
    m.update(changes)
    (folder / "manifest.json").write_text(json.dumps(m))


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    return make(tmp_path_factory.mktemp("data") / "reference")


@pytest.fixture
def copy(reference, tmp_path) -> Path:
    """A modifiable copy of the reference dataset."""
    return Path(shutil.copytree(reference, tmp_path / "copy"))


def count_chunks(monkeypatch) -> list:
    """Patch `simulate_chunk` to record the `(start, stop)` of every chunk simulated."""
    calls, real = [], shards.simulate_chunk

    def counting(scenario, settings, start, stop, progress=None):
        calls.append((start, stop))
        return real(scenario, settings, start, stop, progress=progress)

    monkeypatch.setattr(shards, "simulate_chunk", counting)
    return calls


# ---- layout ----------------------------------------------------------------------------------
def test_files_manifest_and_summary(reference):
    assert sorted(contents(reference)) == [
        "manifest.json",
        "shard-00000.npz",
        "shard-00001.npz",
        "shard-00002.npz",
    ]
    m = manifest_of(reference)
    assert m["format"] == "inverse-games-dataset" and m["version"] == 1 and m["complete"]
    assert [s["episodes"] for s in m["shards"]] == [[0, 2], [2, 4], [4, 6]]
    assert all(s["sha256"] == fmt.sha256(reference / s["file"]) for s in m["shards"])
    s = load_dataset(reference).summary()
    expected = {
        "scenario": "highway",
        "episodes": 6,
        "windows": 6 * WINDOWS_PER_EPISODE,
        "val_episodes": 2,
        "steps": 20,
        "window": 5,
        "stride": 1,
        "observation_noise": 0.0,
        "seed": 0,
        "shards": 3,
        "format_version": 1,
    }
    assert {k: s[k] for k in expected} == expected
    assert s["folder"] == str(reference) and s["solve_failures"] == 0


def test_windows_and_episodes_have_the_documented_shapes_and_contents(reference):
    data = load_dataset(reference)
    hw = data.scenario
    assert hw == Highway()  # rebuilt from the manifest
    n_w = 6 * WINDOWS_PER_EPISODE
    w = data.windows("all")
    assert w["window_episode"].shape == (n_w,) and w["window_start"].shape == (n_w,)
    assert w["initial_states"].shape == (n_w, 4)
    assert w["observations"].shape == (n_w, SETTINGS["window"] * 2)  # window * per-step obs
    assert w["window_truth"].shape == (n_w, 1)
    ep = data.episodes("all")
    np.testing.assert_array_equal(ep["episode"], np.arange(6))
    assert ep["states"].shape == (6, 21, 4) and ep["controls"].shape == (6, 20, 2)
    assert ep["params"].shape == (6, 2) and ep["failures"].shape == (6, 20)
    np.testing.assert_array_equal(ep["truth"], ep["params"][:, 1:])  # rear desired speed
    np.testing.assert_array_equal(w["window_truth"], ep["truth"][w["window_episode"]])
    # Each window: initial state x_k, observations of x_{k+1} .. x_{k+window}.
    for e, k, x, obs in zip(
        w["window_episode"], w["window_start"], w["initial_states"], w["observations"], strict=True
    ):
        np.testing.assert_array_equal(x, ep["states"][e, k])
        expected = np.asarray(hw.observe(ep["states"][e, k + 1 : k + 1 + SETTINGS["window"]]))
        np.testing.assert_array_equal(obs, expected.reshape(-1))
    # Episodes start from the states their keys sample (keys depend only on the episode).
    x0, params = hw.sample_episodes(episode_keys(0, 0, 6))
    np.testing.assert_array_equal(ep["states"][:, 0], np.asarray(x0))
    np.testing.assert_array_equal(ep["params"], np.asarray(params))


def test_split_is_by_episode(reference):
    data = load_dataset(reference)
    val_ids = set(manifest_of(reference)["val_episodes"])
    assert len(val_ids) == round(SETTINGS["val_fraction"] * SETTINGS["episodes"]) == 2
    train, val = data.windows("train"), data.windows("val")
    train_eps, val_eps = set(train["window_episode"]), set(val["window_episode"])
    assert train_eps.isdisjoint(val_eps)
    assert val_eps == val_ids
    assert train_eps | val_eps == set(range(6))
    assert len(train["observations"]) + len(val["observations"]) == data.n_windows
    assert len(val["observations"]) == 2 * WINDOWS_PER_EPISODE
    np.testing.assert_array_equal(data.episodes("val")["episode"], sorted(val_ids))
    np.testing.assert_array_equal(
        data.episodes("train")["episode"], sorted(set(range(6)) - val_ids)
    )
    with pytest.raises(ValueError, match="split must be one of"):
        data.windows("test")


def test_intersection_dataset(tmp_path):
    scn = Intersection()
    out = make(tmp_path / "ix", scn, episodes=4, chunk=4, steps=20, window=None, val_fraction=0.25)
    data = load_dataset(out)
    assert data.scenario == scn
    per_episode = 20 - scn.horizon + 1
    w, ep = data.windows("all"), data.episodes("all")
    assert w["observations"].shape == (4 * per_episode, scn.horizon * 4)
    assert w["initial_states"].shape == (4 * per_episode, 8)
    assert ep["params"].shape == (4, 4)  # both goals, flattened
    np.testing.assert_array_equal(ep["truth"], ep["params"][:, 2:])  # the opponent's goal
    np.testing.assert_array_equal(w["window_truth"], ep["truth"][w["window_episode"]])
    np.testing.assert_array_equal(
        w["initial_states"], ep["states"][w["window_episode"], w["window_start"]]
    )
    assert len(data.windows("val")["observations"]) == per_episode  # 1 of 4 episodes
    assert data.summary()["solve_failures"] == int(ep["failures"].sum())


# ---- reproducibility ---------------------------------------------------------------------------
def test_same_seed_gives_identical_files_other_seed_other_data(reference, tmp_path):
    again = make(tmp_path / "again")
    assert contents(again) == contents(reference)  # shards and manifest, bit for bit
    other = load_dataset(make(tmp_path / "other", seed=1)).episodes("all")
    ref = load_dataset(reference).episodes("all")
    assert not np.array_equal(other["params"], ref["params"])
    assert not np.array_equal(other["states"], ref["states"])


def test_worker_processes_write_the_same_files(reference, tmp_path):
    # three chunks over two spawned processes: the same shards and manifest, bit for bit
    assert contents(make(tmp_path / "parallel", workers=2)) == contents(reference)


def test_episodes_do_not_depend_on_the_episode_count(reference, tmp_path):
    # 5 episodes: the last shard holds 1 episode (simulated padded to the chunk of 2).
    five = load_dataset(make(tmp_path / "five", episodes=5, val_fraction=0.2))
    assert [s["episodes"] for s in five.manifest["shards"]] == [[0, 2], [2, 4], [4, 5]]
    ref = load_dataset(reference).episodes("all")
    for name, value in five.episodes("all").items():
        np.testing.assert_array_equal(value, ref[name][:5], err_msg=name)


@pytest.mark.parametrize(
    "episodes, chunks",
    [(700, [175] * 4), (1000, [200] * 5), (401, [101] * 3 + [98]), (100, [25] * 4), (6, [2] * 3)],
)
def test_default_chunking_is_balanced_and_bounded(episodes, chunks):
    chunk = gen.default_chunk(episodes)
    sizes = [min(chunk, episodes - a) for a in range(0, episodes, chunk)]
    assert sizes == chunks
    assert chunk <= min(gen.MAX_CHUNK, -(-episodes // gen.MIN_CHUNKS))  # the stated bound


def test_episodes_do_not_depend_on_the_chunk_size_beyond_rounding(reference, tmp_path):
    one = load_dataset(make(tmp_path / "one-chunk", chunk=6)).episodes("all")
    ref = load_dataset(reference).episodes("all")
    for name in ("episode", "params", "truth", "failures"):  # samples: bit for bit
        np.testing.assert_array_equal(one[name], ref[name], err_msg=name)
    # Trajectories: 6 episodes in lockstep vs 3 x 2 differ only in XLA's rounding.
    np.testing.assert_allclose(one["states"], ref["states"], rtol=0, atol=1e-11)
    np.testing.assert_allclose(one["controls"], ref["controls"], rtol=0, atol=1e-11)


def test_a_resumed_folder_keeps_its_chunking_by_default(copy, reference, monkeypatch):
    # A folder started with another default chunking (an older version: 2 x 350 for 700
    # episodes) resumes with its own when no chunk is given.
    monkeypatch.setattr(gen, "default_chunk", lambda episodes: 3)
    (copy / "shard-00002.npz").unlink()
    calls = count_chunks(monkeypatch)
    make(copy, chunk=None)
    assert calls == [(4, 6)]
    assert contents(copy) == contents(reference)


def test_out_naming_a_file_is_a_dataset_error(tmp_path):
    path = tmp_path / "a-file"
    path.write_text("not a folder")
    with pytest.raises(DatasetError, match=re.escape(f"{path}: exists and is not a folder")):
        make(path)
    with pytest.raises(DatasetError, match=re.escape(f"{path / 'sub'}: cannot create")):
        make(path / "sub")
    assert path.read_text() == "not a folder"


@pytest.mark.parametrize(
    "overrides, message",
    [
        (dict(episodes=0), "episodes must be >= 1, got 0"),
        (dict(chunk=0), "chunk must be >= 1, got 0"),
        (dict(workers=0), "workers must be >= 1, got 0"),
        (dict(stride=0), "stride must be >= 1, got 0"),
    ],
)
def test_bad_counts_name_the_argument(tmp_path, overrides, message):
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        make(tmp_path / "ds", **overrides)
    assert not (tmp_path / "ds").exists()


# ---- resuming ----------------------------------------------------------------------------------
def test_interrupted_run_leaves_no_partial_file_and_resumes(reference, tmp_path, monkeypatch):
    out = tmp_path / "ds"
    real_sha, seen = fmt.sha256, []

    def interrupt_third_shard(path):
        # Called by `write_shard` on the fully written temporary file, before the rename.
        seen.append((Path(path).name, Path(path).exists()))
        if len(seen) == 3:
            raise KeyboardInterrupt
        return real_sha(path)

    monkeypatch.setattr(fmt, "sha256", interrupt_third_shard)
    with pytest.raises(KeyboardInterrupt):
        make(out)
    monkeypatch.setattr(fmt, "sha256", real_sha)
    assert seen[2][0].startswith(".shard-00002.tmp-") and seen[2][1]
    # The temporary file is gone; the first shard and the manifest are consistent.
    assert sorted(contents(out)) == ["manifest.json", "shard-00000.npz", "shard-00001.npz"]
    m = manifest_of(out)
    assert not m["complete"] and len(m["shards"]) == 2
    with pytest.raises(DatasetError, match="incomplete dataset"):
        load_dataset(out)

    calls = count_chunks(monkeypatch)
    make(out)
    assert calls == [(4, 6)]  # only the missing chunk is simulated
    assert contents(out) == contents(reference)


def test_resume_removes_half_written_temporaries_and_ignores_them(copy, reference, monkeypatch):
    # What a killed worker leaves: a partial shard under its temporary name, and no entry.
    m = manifest_of(copy)
    m["shards"] = m["shards"][:1]
    m["complete"] = False
    (copy / "manifest.json").write_text(json.dumps(m))
    (copy / "shard-00002.npz").unlink()
    partial = copy / ".shard-00002.tmp-k1ll3d.npz"
    partial.write_bytes((reference / "shard-00002.npz").read_bytes()[:50])
    calls = count_chunks(monkeypatch)
    make(copy)
    assert calls == [(2, 4), (4, 6)]  # the chunks without a recorded shard
    assert not partial.exists()
    assert contents(copy) == contents(reference)


@pytest.mark.parametrize("damage", ["deleted", "truncated"])
def test_resume_redoes_missing_or_damaged_shards_only(copy, reference, monkeypatch, damage):
    shard = copy / "shard-00001.npz"
    if damage == "deleted":
        shard.unlink()
    else:
        shard.write_bytes(shard.read_bytes()[:-100])
    rewrite_manifest(copy, complete=False)
    calls = count_chunks(monkeypatch)
    make(copy)
    assert calls == [(2, 4)]
    assert contents(copy) == contents(reference)


def test_rerun_of_a_complete_dataset_simulates_nothing(copy, reference, monkeypatch):
    calls = count_chunks(monkeypatch)
    make(copy)
    assert calls == []
    assert contents(copy) == contents(reference)


@pytest.mark.parametrize(
    "overrides, setting",
    [
        (dict(seed=1), "seed, val_episodes"),  # the split is drawn from the seed
        (dict(chunk=3), "chunk"),
        (dict(steps=21), "steps"),
        (dict(window=6), "window"),
        (dict(observation_noise=0.1), "observation_noise"),
        (dict(val_fraction=0.5), "val_episodes"),
        (dict(scenario=Highway(min_gap=6.0)), "scenario"),
    ],
)
def test_rerun_with_other_settings_is_refused(copy, reference, monkeypatch, overrides, setting):
    calls = count_chunks(monkeypatch)
    with pytest.raises(DatasetError) as info:
        make(copy, **overrides)
    message = str(info.value)
    assert str(copy) in message and "other settings" in message
    assert f"({setting})" in message, message  # names exactly the differing settings
    assert calls == [] and contents(copy) == contents(reference)  # nothing touched


# ---- damaged folders ---------------------------------------------------------------------------
def _missing_shard(folder):
    (folder / "shard-00001.npz").unlink()
    return folder / "shard-00001.npz", "shard is missing; run the same `inverse-games generate`"


def _truncated_shard(folder):
    path = folder / "shard-00001.npz"
    path.write_bytes(path.read_bytes()[:-100])
    # The message says how to repair it (the resume redoes exactly the damaged shards).
    return path, re.escape(
        "checksum mismatch (truncated or modified file); run the same `inverse-games "
        "generate` command (or `generate_dataset` call) again to repair it"
    )


def _other_version(folder):
    rewrite_manifest(folder, version=2)
    return folder / "manifest.json", "format version 2, this library reads version 1"


def _other_format(folder):
    rewrite_manifest(folder, format="something-else")
    return folder / "manifest.json", "not an inverse-games-dataset manifest"


def _corrupt_manifest(folder):
    (folder / "manifest.json").write_text('{"format": "inverse-games-dataset", "vers')
    return folder / "manifest.json", "corrupt manifest"


def _missing_manifest(folder):
    (folder / "manifest.json").unlink()
    return folder / "manifest.json", "missing manifest"


def _nan_observations(folder):
    path = folder / "shard-00001.npz"
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["observations"][4, 3] = np.nan
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    # Fix the checksum so that the NaN check, not the checksum, fires.
    m = manifest_of(folder)
    m["shards"][1]["sha256"] = fmt.sha256(path)
    (folder / "manifest.json").write_text(json.dumps(m))
    return path, r"NaN or inf in 'observations' \(first at row 4\)"


def _incomplete(folder):
    rewrite_manifest(folder, complete=False)
    return folder, "incomplete dataset"


def _wrong_window_count(folder):
    m = manifest_of(folder)
    m["shards"][0]["windows"] += 1
    (folder / "manifest.json").write_text(json.dumps(m))
    return folder / "shard-00000.npz", "windows, manifest says"


def _gap_in_shards(folder):
    m = manifest_of(folder)
    del m["shards"][0]
    (folder / "manifest.json").write_text(json.dumps(m))
    return folder, r"shards do not cover all episodes \(gaps \[\(0, 2\)\]\)"


@pytest.mark.parametrize(
    "damage",
    [
        _missing_shard,
        _truncated_shard,
        _other_version,
        _other_format,
        _corrupt_manifest,
        _missing_manifest,
        _nan_observations,
        _incomplete,
        _wrong_window_count,
        _gap_in_shards,
    ],
    ids=lambda f: f.__name__.strip("_"),
)
def test_damaged_dataset_raises_dataset_error_naming_file_and_problem(copy, damage):
    path, problem = damage(copy)
    with pytest.raises(DatasetError) as info:
        load_dataset(copy).windows("all")  # opening checks the folder, reading the shards
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    assert re.search(problem, message), message
    assert "\n" not in message


def test_missing_folder_raises_dataset_error(tmp_path):
    with pytest.raises(DatasetError, match=re.escape(f"{tmp_path / 'nope'}: no such dataset")):
        load_dataset(tmp_path / "nope")


def test_truncated_shard_without_verification_is_still_a_dataset_error(copy):
    path, _ = _truncated_shard(copy)
    with pytest.raises(DatasetError, match=re.escape(f"{path}: unreadable shard")):
        load_dataset(copy, verify=False).windows("all")


# ---- observation noise ---------------------------------------------------------------------------
def test_observation_noise_has_the_requested_std_and_is_deterministic(reference, tmp_path):
    std = 0.05
    noisy = make(tmp_path / "noisy", observation_noise=std)
    assert contents(make(tmp_path / "noisy-again", observation_noise=std)) == contents(noisy)
    clean_data, noisy_data = load_dataset(reference), load_dataset(noisy)
    assert noisy_data.summary()["observation_noise"] == std
    clean, dirty = clean_data.windows("all"), noisy_data.windows("all")
    # Only the observations are noisy: episodes, initial states and truth are unchanged.
    for name in ("window_episode", "window_start", "initial_states", "window_truth"):
        np.testing.assert_array_equal(dirty[name], clean[name])
    for name, value in noisy_data.episodes("all").items():
        np.testing.assert_array_equal(value, clean_data.episodes("all")[name])
    noise = dirty["observations"] - clean["observations"]
    assert (noise != 0).all()
    assert abs(noise.std() - std) < 0.1 * std  # 960 samples: ~2.3% standard error
    assert abs(noise.mean()) < 0.15 * std


def test_default_observation_noise_is_the_scenarios_sensor_noise(tmp_path):
    scenario = Highway()
    folder = make(tmp_path / "default", scenario, episodes=3, steps=6, observation_noise=None)
    assert load_dataset(folder).summary()["observation_noise"] == scenario.sensor_noise > 0
