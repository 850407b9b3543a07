"""Dataset generation, the HDF5 format, its readers and the golden fingerprints."""

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from cueball.cli import main
from cueball.dataformat import FORMAT_VERSION, SCHEMA, Sequences, fingerprint, shard_name
from cueball.dataset import BilliardsData, DataFormatError, Shard
from cueball.generate import (
    GenerateConfig,
    generate,
    generate_golden,
    generate_sequences,
    shard_range,
)
from cueball.physics import PhysicsConfig, simulate

CFG = GenerateConfig(family="polygon", balls=2, sequences=30, seed=7, min_frames=20,
                     max_frames=80)
GOLDEN = Path(__file__).parent / "golden" / "datasets.json"


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("data")
    generate(CFG, out, workers=1)
    return out


def arrays(seqs: Sequences) -> dict:
    return {name: getattr(seqs, name) for name in SCHEMA}


def assert_same(a: Sequences, b: Sequences) -> None:
    for name in SCHEMA:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert x.tobytes() == y.tobytes(), f"{name} differs"


def test_contents_follow_the_config(data_dir):
    data = BilliardsData(data_dir)
    shard = data.shards[0]
    assert data.n_sequences == 30 and shard.n_balls == 2
    assert np.all((shard.lengths >= 20) & (shard.lengths <= 80)) and len(set(shard.lengths)) > 5
    attrs = shard.attrs
    assert attrs["family"] == "polygon" and attrs["n_balls"] == 2
    assert attrs["format_version"] == FORMAT_VERSION and attrs["generator_seed"] == 7
    assert attrs["frames_range"] == [20, 80] and attrs["physics"] == PhysicsConfig().to_dict()
    assert shard.sequence_seeds.tolist() == [[7, i] for i in range(30)]
    f = np.linalg.norm(shard.forces, axis=-1)
    assert np.all((f >= 30000) & (f <= 80000))


def test_stored_states_are_the_simulation_of_the_stored_world(data_dir):
    shard = BilliardsData(data_dir).shards[0]
    for s in (0, 7, 29):
        world = shard.world(s)
        length = int(shard.lengths[s])
        r = simulate(world, length - 1)
        assert np.array_equal(r.positions[0], shard.frames(s))
        assert np.array_equal(r.velocities[0], shard.frames(s, field="velocities"))
        assert np.array_equal(r.events[:, 1:], shard.seq_events(s))
        # The initial velocity is exactly the push F / m (balls start at rest).
        assert np.allclose(world.velocities, 0, atol=1e-12)


def test_generation_is_deterministic_whatever_the_workers_or_chunking(tmp_path, data_dir):
    generate(CFG, tmp_path / "w2", workers=2, chunk=7)  # 5 jobs on a pool of 2
    one = Shard(data_dir / shard_name(0, 1)).load()
    two = Shard(tmp_path / "w2" / shard_name(0, 1)).load()
    assert_same(one, two)
    # Any subset of indices gives the same sequences as the full run.
    part = generate_sequences(CFG, np.arange(10, 14))
    whole = BilliardsData(data_dir).shards[0]
    assert np.array_equal(part.positions, np.concatenate([whole.frames(s) for s in range(10, 14)]))


def test_shards_read_as_one_dataset(tmp_path, data_dir):
    for i in range(3):
        generate(CFG, tmp_path, workers=1, shard=(i, 3))
    data = BilliardsData(tmp_path)
    assert [s.n_sequences for s in data.shards] == [10, 10, 10]
    joined = Sequences.concatenate([s.load() for s in data.shards])
    assert_same(joined, Shard(data_dir / shard_name(0, 1)).load())
    shard, local = data.locate(25)
    assert shard is data.shards[2] and local == 5
    assert data.world(25) == BilliardsData(data_dir).world(25)
    assert shard_range(10, 2, 3) == (6, 10)


def test_missing_shards_are_reported(tmp_path):
    generate(CFG, tmp_path, workers=1, shard=(0, 3))
    generate(CFG, tmp_path, workers=1, shard=(2, 3))
    with pytest.raises(DataFormatError, match=r"1 of 3 shards are missing \(\[1\]"):
        BilliardsData(tmp_path)
    assert BilliardsData(tmp_path, allow_partial=True).n_sequences == 20


def test_existing_output_is_refused_unless_overwrite(tmp_path):
    small = GenerateConfig(sequences=3, min_frames=5, max_frames=10)
    path = generate(small, tmp_path, workers=1)
    with pytest.raises(FileExistsError, match="--overwrite"):
        generate(small, tmp_path, workers=1)
    assert generate(small, tmp_path, workers=1, overwrite=True) == path
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary files left


def test_interrupted_write_leaves_no_file(tmp_path, monkeypatch):
    import cueball.dataformat as ds

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(ds, "SCHEMA", {**ds.SCHEMA, "boom": None})
    monkeypatch.setattr(ds.Sequences, "boom", property(boom), raising=False)
    with pytest.raises(KeyboardInterrupt):
        generate(GenerateConfig(sequences=3, min_frames=5, max_frames=10), tmp_path, workers=1)
    assert list(tmp_path.iterdir()) == []


def test_physics_options_are_recorded_and_used(tmp_path):
    cfg = GenerateConfig(sequences=4, min_frames=30, max_frames=40,
                         physics=PhysicsConfig(friction=0.01, restitution=0.8,
                                               wall_restitution=0.9))
    shard = Shard(generate(cfg, tmp_path, workers=1))
    assert shard.attrs["physics"]["friction"] == 0.01
    assert shard.attrs["physics"]["wall_restitution"] == 0.9
    assert shard.attrs["config"]["physics"]["restitution"] == 0.8
    # Used, not only recorded: the stored sequence is the world simulated with these options,
    # and not with the defaults (friction decays the speed by exactly 0.99 a frame between
    # collisions).
    world = shard.world(0)
    n = int(shard.lengths[0])
    with_options = simulate(world, n - 1, cfg.physics)
    default = simulate(world, n - 1)
    assert np.allclose(shard.frames(0), with_options.positions[0], atol=1e-9)
    assert not np.allclose(shard.frames(0), default.positions[0], atol=1e-3)
    v = np.linalg.norm(shard.frames(0, field="velocities")[:, 0], axis=-1)
    quiet = [t for t in range(1, n) if not shard.seq_events(0)[:, 0].tolist().count(t)]
    assert np.allclose(v[quiet], v[np.array(quiet) - 1] * 0.99, rtol=1e-9)


def test_sequence_i_of_seed_s_is_the_world_of_rng_s_i():
    """The seeding contract, directly: sequence i of seed s is the world drawn from
    ``default_rng([s, i])`` (then its length from the same generator), simulated; and the
    standard training sets (seeds 0, 1, 2) and test sets share no (seed, index) and no world."""
    from cueball.evaluate import TEST_SETS
    from cueball.families import sample_world

    cfg = GenerateConfig(family="polygon", balls=2, sequences=3, seed=11, min_frames=20,
                         max_frames=40)
    seqs = generate_sequences(cfg, np.array([0, 2]))
    for k, i in enumerate((0, 2)):
        rng = np.random.default_rng([11, i])
        w = sample_world("polygon", 2, rng, radius=cfg.radius, force_range=cfg.force_range)
        n = int(rng.integers(20, 41))
        assert seqs.lengths[k] == n and seqs.sequence_seeds[k].tolist() == [11, i]
        lo = seqs.frame_offsets[k]
        assert np.array_equal(seqs.positions[lo: lo + n], simulate(w, n - 1).positions[0])
    # seed s + i is not seed s's sequence i (the bug the [s, i] key prevents)
    a = generate_sequences(GenerateConfig(sequences=2, seed=0), np.array([1]))
    b = generate_sequences(GenerateConfig(sequences=2, seed=1), np.array([0]))
    assert not np.array_equal(a.table_vertices, b.table_vertices)
    # The standard sets: training seeds 0, 1, 2 (10 000 sequences each) and the test seeds
    # (>= 10 000). Where an additive key would make them meet (train seed s, sequence t - s is
    # test seed t's sequence 0), the worlds differ.
    train_seeds = (0, 1, 2)
    test_seeds = sorted({t.seed for t in TEST_SETS.values()})
    assert not set(train_seeds) & set(test_seeds) and min(test_seeds) >= 10_000
    for t in test_seeds[:3]:
        test0 = generate_sequences(GenerateConfig(sequences=1, seed=t), np.array([0]))
        for s in train_seeds:
            if t - s < 10_000:
                train = generate_sequences(GenerateConfig(sequences=10_000, seed=s),
                                           np.array([t - s]))
                assert not np.array_equal(train.table_vertices, test0.table_vertices), (s, t)


# -- corrupt files ------------------------------------------------------------------------------
def _copy(src: Path, dst: Path) -> Path:
    dst.write_bytes(src.read_bytes())
    return dst


def test_truncated_file(tmp_path, data_dir):
    src = data_dir / shard_name(0, 1)
    bad = tmp_path / "bad.h5"
    bad.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    with pytest.raises(DataFormatError, match="truncated"):
        Shard(bad)


def test_not_hdf5_and_missing_path(tmp_path):
    (tmp_path / "x.h5").write_text("hello")
    with pytest.raises(DataFormatError, match="not a readable HDF5"):
        Shard(tmp_path / "x.h5")
    with pytest.raises(DataFormatError, match="no such"):
        BilliardsData(tmp_path / "nope")
    with pytest.raises(DataFormatError, match="no dataset shards"):
        BilliardsData(tmp_path)


def test_other_format_version(tmp_path, data_dir):
    bad = _copy(data_dir / shard_name(0, 1), tmp_path / "v.h5")
    with h5py.File(bad, "a") as f:
        f.attrs["format_version"] = FORMAT_VERSION + 1
    with pytest.raises(DataFormatError, match=f"format version {FORMAT_VERSION + 1}"):
        Shard(bad)
    with h5py.File(bad, "a") as f:
        f.attrs["format"] = "something-else"
    with pytest.raises(DataFormatError, match="not a cueball dataset"):
        Shard(bad)


def test_version_1_shards_read_with_their_old_field_name(tmp_path, data_dir):
    """Version 1 stored ``wall_color`` as ``wall_colors`` (its checksum under that name too):
    such a shard reads as the same data, and a flipped byte there still fails the checksum."""
    old = _copy(data_dir / shard_name(0, 1), tmp_path / "v1.h5")
    with h5py.File(old, "a") as f:
        f.move("wall_color", "wall_colors")
        f.attrs["format_version"] = 1
        sums = json.loads(f.attrs["checksums"])
        sums["wall_colors"] = sums.pop("wall_color")
        f.attrs["checksums"] = json.dumps(sums)
    assert_same(Shard(old).load(), Shard(data_dir / shard_name(0, 1)).load())
    with h5py.File(old, "a") as f:
        f["wall_colors"][0, 0] += 0.25
    with pytest.raises(DataFormatError, match="checksum"):
        Shard(old)


@pytest.mark.parametrize("field", ["events", "positions", "table_offsets"])
def test_missing_field(tmp_path, data_dir, field):
    bad = _copy(data_dir / shard_name(0, 1), tmp_path / "m.h5")
    with h5py.File(bad, "a") as f:
        del f[field]
    with pytest.raises(DataFormatError, match=f"missing field '{field}'"):
        Shard(bad)


def test_inconsistent_shapes_and_offsets(tmp_path, data_dir):
    bad = _copy(data_dir / shard_name(0, 1), tmp_path / "s.h5")
    with h5py.File(bad, "a") as f:
        radii = f["radii"][:]
        del f["radii"]
        f["radii"] = radii[:, :1]
    with pytest.raises(DataFormatError, match="radii"):
        Shard(bad)
    bad = _copy(data_dir / shard_name(0, 1), tmp_path / "o.h5")
    with h5py.File(bad, "a") as f:
        f["frame_offsets"][-1] = 5
    with pytest.raises(DataFormatError, match="frame_offsets"):
        Shard(bad)


def test_lazy_reading_matches_in_memory(data_dir):
    lazy = Shard(data_dir / shard_name(0, 1), in_memory=False)
    eager = Shard(data_dir / shard_name(0, 1))
    assert np.array_equal(lazy.frames(3, 2, 9), eager.frames(3, 2, 9))
    import pickle

    clone = pickle.loads(pickle.dumps(lazy))  # what a DataLoader worker receives
    assert np.array_equal(clone.frames(3), eager.frames(3))


# -- golden -------------------------------------------------------------------------------------
def test_golden_fingerprints():
    """Fails when sampling or physics changes. If the change is intended, run
    ``python scripts/make_golden.py`` and commit tests/golden/datasets.json."""
    expected = json.loads(GOLDEN.read_text())
    for family, seqs in generate_golden().items():
        got, want = fingerprint(seqs), expected[family]
        hint = (f"golden {family!r} dataset changed: sampling or physics no longer gives the "
                "committed data; if intended, run `python scripts/make_golden.py`")
        assert got["integers_sha256"] == want["integers_sha256"], hint + " (lengths/events)"
        for name, values in want["sums"].items():
            assert np.allclose(got["sums"][name], values, rtol=1e-9, atol=1e-9), f"{hint} ({name})"


# -- the command --------------------------------------------------------------------------------
def test_generate_command(tmp_path, capsys):
    args = ["generate", "--family", "rect", "--balls", "3", "--sequences", "12", "--seed", "1",
            "--out", str(tmp_path), "--min-frames", "10", "--max-frames", "30", "--workers", "1"]
    assert main(args) == 0
    assert "sequences 0..11 of 12" in capsys.readouterr().err  # a log line (cueball.logs)
    data = BilliardsData(tmp_path)
    assert data.n_sequences == 12 and data.shards[0].n_balls == 3
    assert main(args) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main([*args, "--overwrite", "--shard", "1/2"]) == 0
    assert (tmp_path / shard_name(1, 2)).exists()


@pytest.mark.parametrize("extra, message", [
    (["--shard", "3/2"], "0 <= i < k"),
    (["--shard", "x"], "i/k"),
    (["--min-frames", "50", "--max-frames", "30"], "min_frames"),
])
def test_generate_bad_arguments(tmp_path, capsys, extra, message):
    code = None
    try:
        code = main(["generate", "--sequences", "2", "--out", str(tmp_path), *extra])
    except SystemExit as exc:
        code = exc.code
    assert code == 2 and message in capsys.readouterr().err


# -- a dataset is a whole ----------------------------------------------------------------------
SMALL = GenerateConfig(family="rect", balls=2, sequences=6, seed=3, min_frames=20, max_frames=30)


def test_shards_of_two_generations_in_one_folder_are_refused(tmp_path):
    import dataclasses
    import shutil

    generate(dataclasses.replace(SMALL, seed=10_001), tmp_path / "a", workers=1, shard=(0, 2))
    generate(SMALL, tmp_path / "b", workers=1, shard=(1, 2))
    mix = tmp_path / "mix"
    mix.mkdir()
    for f in [*(tmp_path / "a").glob("*.h5"), *(tmp_path / "b").glob("*.h5")]:
        shutil.copy(f, mix / f.name)
    with pytest.raises(DataFormatError, match="different generations.*generator_seed"):
        BilliardsData(mix)
    # the same shard twice, once under another shard's name
    twice = tmp_path / "twice"
    twice.mkdir()
    src = next((tmp_path / "a").glob("*.h5"))
    shutil.copy(src, twice / shard_name(0, 2))
    shutil.copy(src, twice / shard_name(1, 2))
    with pytest.raises(DataFormatError, match="both shard 0"):
        BilliardsData(twice)
    with pytest.raises(DataFormatError, match="appears more than once"):
        BilliardsData([src, twice / shard_name(1, 2)])  # a list: the same sequences twice


def test_the_leak_guard_reads_every_shard(tmp_path):
    """A list whose second file is the model's own training data is refused, not just a first
    file that is."""
    import dataclasses

    from cueball.evaluate import check_disjoint
    from cueball.models import DisplacementNet
    from cueball.train import resolve, save_checkpoint

    generate(SMALL, tmp_path / "train", workers=1)
    generate(dataclasses.replace(SMALL, seed=10_003), tmp_path / "test", workers=1)
    run = resolve("oc", "debug", tmp_path / "train")
    model = save_checkpoint(tmp_path / "m.safetensors", DisplacementNet(run.model), run, 0)
    test = next((tmp_path / "test").glob("*.h5"))
    check_disjoint(model, BilliardsData(test))  # other worlds: fine
    train = next((tmp_path / "train").glob("*.h5"))
    with pytest.raises(ValueError, match="same family, ball count and seed"):
        check_disjoint(model, BilliardsData([test, train]))
    # A model trained on several datasets: testing on any of them is refused.
    generate(dataclasses.replace(SMALL, seed=77), tmp_path / "more", workers=1)
    joined = resolve("oc", "debug", [tmp_path / "train", tmp_path / "more"])
    model2 = save_checkpoint(tmp_path / "m2.safetensors", DisplacementNet(joined.model),
                             joined, 0)
    check_disjoint(model2, BilliardsData(test))
    with pytest.raises(ValueError, match="same family, ball count and seed"):
        check_disjoint(model2, BilliardsData(tmp_path / "more"))


def test_a_list_may_join_folders(tmp_path):
    """A list names files or folders; each folder is still one complete generation."""
    import dataclasses

    generate(SMALL, tmp_path / "a", workers=1)
    generate(dataclasses.replace(SMALL, seed=78, balls=3), tmp_path / "b", workers=1)
    d = BilliardsData([tmp_path / "a", next((tmp_path / "b").glob("*.h5"))])
    one, two = BilliardsData(tmp_path / "a"), BilliardsData(tmp_path / "b")
    assert d.n_sequences == one.n_sequences + two.n_sequences
    assert [s.n_balls for s in d.shards] == [s.n_balls for s in one.shards + two.shards]
    np.testing.assert_array_equal(d.world(one.n_sequences).positions, two.world(0).positions)
    with pytest.raises(DataFormatError, match="no dataset files"):
        BilliardsData([])
    with pytest.raises(DataFormatError, match="no such dataset"):
        BilliardsData([tmp_path / "a", tmp_path / "nowhere"])


def _flip_byte(path: Path, field: str, at: int = 100) -> None:
    with h5py.File(path, "r") as f:
        offset = f[field].id.get_offset()
    with path.open("r+b") as fh:
        fh.seek(offset + at)
        b = fh.read(1)
        fh.seek(offset + at)
        fh.write(bytes([b[0] ^ 0x10]))


def test_a_flipped_byte_fails_the_checksum(tmp_path):
    generate(SMALL, tmp_path, workers=1)
    path = next(tmp_path.glob("*.h5"))
    Shard(path)  # intact
    _flip_byte(path, "positions")
    with pytest.raises(DataFormatError, match="'positions' does not match its recorded checksum"):
        BilliardsData(tmp_path)


def _rewritten(tmp_path, change) -> Path:
    """A shard of SMALL with its contents changed by ``change(seqs)`` and written afresh (so its
    checksums are right: the value checks must catch it)."""
    from cueball.dataformat import write_shard

    generate(SMALL, tmp_path / "src", workers=1)
    shard = Shard(next((tmp_path / "src").glob("*.h5")))
    seqs = shard.load()
    change(seqs)
    attrs = {k: v for k, v in shard.attrs.items()
             if k not in ("format", "format_version", "cueball_version", "checksums")}
    return write_shard(tmp_path / "bad" / shard_name(0, 1), seqs, attrs)


@pytest.mark.parametrize(("change", "message"), [
    (lambda s: s.positions.__setitem__((s.frame_offsets[2] + 3, 1, 0), np.nan),
     "sequence 2: positions are not finite"),
    (lambda s: s.velocities.__setitem__((5, 0, 1), np.inf), "sequence 0: velocities are not"),
    (lambda s: s.events.__setitem__((0, 2), 99), "names a frame or ball that does not exist"),
    (lambda s: s.events.__setitem__((0, 1), 10_000), "names a frame or ball"),
    (lambda s: s.positions.__setitem__((s.frame_offsets[4], 0), [-500.0, 20.0]),
     "sequence 4: ball 0 at frame 0 .* is not inside its table"),
    (lambda s: s.radii.__setitem__((1, 0), 0.0), "sequence 1: radii must be > 0"),
    (lambda s: s.masses.__setitem__((3, 1), np.nan), "sequence 3: masses are not finite"),
])
def test_impossible_values_are_refused_naming_file_and_sequence(tmp_path, change, message):
    path = _rewritten(tmp_path, change)
    with pytest.raises(DataFormatError, match=message) as err:
        BilliardsData(path.parent)
    assert str(path) in str(err.value)
    if "positions" in message or "velocities" in message:  # read lazily: still refused
        with pytest.raises(DataFormatError, match="not finite|not inside"):
            data = BilliardsData(path.parent, in_memory=False)
            for i in range(data.n_sequences):
                data.shards[0].frames(i, field="positions")
                data.shards[0].frames(i, field="velocities")


# -- edited attributes (issue 30, item 5) -------------------------------------------------------
def _edited(tmp_path, data_dir, **attrs) -> Path:
    bad = _copy(data_dir / shard_name(0, 1), tmp_path / f"e-{len(list(tmp_path.iterdir()))}.h5")
    with h5py.File(bad, "a") as f:
        for k, v in attrs.items():
            if v is None:
                del f.attrs[k]
            else:
                f.attrs[k] = v
    return bad


@pytest.mark.parametrize("sums", ["{}", "[]", '"abc"', "5", "null"])
def test_checksums_cannot_be_switched_off_by_editing_them(tmp_path, data_dir, sums):
    with pytest.raises(DataFormatError, match="'checksums' must map every field"):
        Shard(_edited(tmp_path, data_dir, checksums=sums))


def test_checksums_must_name_every_field_with_a_digest(tmp_path, data_dir):
    with h5py.File(data_dir / shard_name(0, 1), "r") as f:
        sums = json.loads(f.attrs["checksums"])
    fewer = {k: v for k, v in sums.items() if k != "velocities"}
    with pytest.raises(DataFormatError, match="must map every field"):
        Shard(_edited(tmp_path, data_dir, checksums=json.dumps(fewer)))
    with pytest.raises(DataFormatError, match="must map every field"):
        Shard(_edited(tmp_path, data_dir, checksums=json.dumps({**sums, "radii": "5"})))
    negated = _edited(tmp_path, data_dir, checksums=json.dumps(fewer))
    with h5py.File(negated, "a") as f:  # the attack the edit was for: changed data, scored
        f["velocities"][...] = -f["velocities"][...]
    with pytest.raises(DataFormatError):
        Shard(negated)


def test_a_shard_without_checksums_is_read_with_a_warning_naming_it(tmp_path, data_dir):
    old = _edited(tmp_path, data_dir, checksums=None)
    with pytest.warns(UserWarning, match=f"{old.name}: no checksums recorded"):
        shard = Shard(old)
    assert_same(shard.load(), Shard(data_dir / shard_name(0, 1)).load())


@pytest.mark.parametrize(("attrs", "message"), [
    ({"n_balls": 9}, "n_balls = 9 for this shard, but its arrays hold"),
    ({"n_sequences": 97}, "n_sequences = 97 for this shard"),
    ({"n_sequences": "many"}, "are not a shard's counts"),
    ({"shard_index": 3}, "are not a shard's counts"),
    ({"physics": "[1, 2]"}, "attribute 'physics' is not a JSON object"),
    ({"physics": "[" * 100_000}, "attribute 'physics' is not JSON"),
])
def test_counts_in_the_attributes_are_cross_checked(tmp_path, data_dir, attrs, message):
    with pytest.raises(DataFormatError, match=message):
        Shard(_edited(tmp_path, data_dir, **attrs))


def test_a_shard_name_announcing_a_huge_split_is_cheap_to_refuse(tmp_path, data_dir):
    """``-of-300000000`` once built a set of 3e8 indices (4.8 GB); now it counts."""
    import time

    _copy(data_dir / shard_name(0, 1), tmp_path / "shard-00000-of-300000000.h5")
    t0 = time.perf_counter()
    with pytest.raises(DataFormatError, match=r"299999999 of 300000000 shards are missing "
                                              r"\(\[1, 2, 3, 4, 5\] \.\.\."):
        BilliardsData(tmp_path)
    assert time.perf_counter() - t0 < 1.0
    _copy(data_dir / shard_name(0, 1), tmp_path / "shard-00007-of-300000000.h5")
    (tmp_path / "shard-00000-of-300000000.h5").rename(tmp_path / "shard-00009-of-00003.h5")
    with pytest.raises(DataFormatError, match="mixed"):
        BilliardsData(tmp_path)


@pytest.mark.parametrize("shape", [(200_000_000, 1, 2), (10**12, 1, 2)])
def test_a_field_declaring_more_than_the_file_holds_is_refused(tmp_path, data_dir, shape):
    import time

    bad = _copy(data_dir / shard_name(0, 1), tmp_path / "big.h5")
    with h5py.File(bad, "a") as f:
        n = f["positions"].shape[1]
        del f["positions"]
        f.create_dataset("positions", shape=(shape[0], n, 2), dtype="f8", chunks=(1024, n, 2))
    t0 = time.perf_counter()
    with pytest.raises(DataFormatError, match="field 'positions' declares shape"):
        Shard(bad)
    assert time.perf_counter() - t0 < 1.0
