"""Trajectory folders under kills, extensions, reused folders and umasks.

A kill is simulated by an exception raised inside the writer (``Killed``): the
files on disk are then exactly those a ``kill -9`` at that point leaves, since
every write is a rename of a complete temporary file.
"""

import json
import os
import stat
import tracemalloc

import numpy as np
import pytest

from tfminfer import InputError, spv
from tfminfer._atomic import atomic_savez, atomic_write_bytes, remove_temporaries
from tfminfer.cli import main
from tfminfer.spv import trajectory as trj

P = spv.Params(p0=3.8, v0=0.3, dr=1.0, dt=0.01)
FRAME_KEYS = ("steps", "positions", "displacements", "theta", "areas", "perimeters")


class Killed(Exception):
    pass


@pytest.fixture
def three_per_chunk(monkeypatch):
    """Chunks of three frames of 30 cells, so short runs exercise chunk and tail."""
    monkeypatch.setattr(trj, "_CHUNK_BYTES", 30 * 7 * 8 * 3)


def assert_same_frames(a, b):
    for key in ("steps", "positions", "displacements", "theta", "areas", "perimeters"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)


def assert_same_state(a, b):
    for name in ("positions", "displacements", "theta"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.step == b.step and a.seed == b.seed


def kill_at_write(monkeypatch, k, *, after):
    """Make the ``k``-th file write of the trajectory writer die, before or after its rename."""
    calls = {"n": 0}

    def dying(path, **arrays):
        calls["n"] += 1
        if calls["n"] == k and not after:
            raise Killed
        atomic_savez(path, **arrays)
        if calls["n"] == k:
            raise Killed

    monkeypatch.setattr(trj, "atomic_savez", dying)
    return calls


def test_kill_after_a_chunk_before_its_checkpoint_resumes_without_duplicates(
        tmp_path, monkeypatch, three_per_chunk):
    s0 = spv.init(30, P, rng=5)
    full = spv.simulate(s0, P, 100, out=tmp_path / "full", save_every=10)
    real_save = trj._save_checkpoint

    def dying_save(target, state):
        # The first checkpoint after the second chunk was renamed in.
        if len(list((tmp_path / "part").glob("frames_[0-9]*.npz"))) == 2:
            raise Killed
        real_save(target, state)

    monkeypatch.setattr(trj, "_save_checkpoint", dying_save)
    with pytest.raises(Killed):
        spv.simulate(s0, P, 100, out=tmp_path / "part", save_every=10)
    monkeypatch.setattr(trj, "_save_checkpoint", real_save)
    # Read back before resuming: the run as it was at its last checkpoint (step 40).
    np.testing.assert_array_equal(spv.read_trajectory(tmp_path / "part").steps,
                                  np.arange(0, 41, 10))
    assert_same_state(spv.resume(tmp_path / "part"), full)
    a, b = spv.read_trajectory(tmp_path / "full"), spv.read_trajectory(tmp_path / "part")
    np.testing.assert_array_equal(b.steps, np.arange(0, 101, 10))
    assert_same_frames(a, b)


@pytest.mark.parametrize("after", [False, True])
def test_a_kill_at_any_write_resumes_to_the_uninterrupted_run(tmp_path, monkeypatch,
                                                              three_per_chunk, after):
    # 11 saves in 3-frame chunks: every checkpoint, chunk and the final tail file.
    s0 = spv.init(30, P, rng=2)
    full = spv.simulate(s0, P, 100, out=tmp_path / "full", save_every=10)
    expect = spv.read_trajectory(tmp_path / "full")
    n_writes = kill_at_write(monkeypatch, 0, after=after)
    spv.simulate(s0, P, 100, out=tmp_path / "count", save_every=10)
    total = n_writes["n"]
    assert total == 16  # 11 checkpoints, 3 chunks, the tail file and its checkpoint
    for k in range(1, total + 1):
        out = tmp_path / f"k{k}"
        kill_at_write(monkeypatch, k, after=after)
        with pytest.raises(Killed):
            spv.simulate(s0, P, 100, out=out, save_every=10)
        monkeypatch.setattr(trj, "atomic_savez", atomic_savez)
        if (out / "checkpoint.npz").exists():
            assert_same_state(spv.resume(out), full)
            assert_same_frames(spv.read_trajectory(out), expect)


def test_a_kill_before_a_stale_tail_file_is_removed(tmp_path, monkeypatch, three_per_chunk):
    # A finished run keeps its last frames in frames_tail.npz; the first save of an extension
    # commits them in the checkpoint again, then removes the file, which no longer counts.
    s0 = spv.init(30, P, rng=3)
    spv.simulate(s0, P, 60, out=tmp_path / "full", save_every=10)
    spv.simulate(s0, P, 45, out=tmp_path / "part", save_every=10)
    real_unlink = type(tmp_path).unlink

    def dying_unlink(self, *args, **kwargs):
        if self.name == "frames_tail.npz":
            raise Killed
        real_unlink(self, *args, **kwargs)

    monkeypatch.setattr(type(tmp_path), "unlink", dying_unlink)
    with pytest.raises(Killed):
        spv.resume(tmp_path / "part", n_steps=60)
    monkeypatch.setattr(type(tmp_path), "unlink", real_unlink)
    np.testing.assert_array_equal(spv.read_trajectory(tmp_path / "part").steps,
                                  [0, 10, 20, 30, 40, 50])
    spv.resume(tmp_path / "part")
    assert_same_frames(spv.read_trajectory(tmp_path / "part"),
                       spv.read_trajectory(tmp_path / "full"))


def test_the_final_state_is_saved_when_steps_are_not_a_multiple(tmp_path):
    s0 = spv.init(30, P, rng=4)
    final = spv.simulate(s0, P, 25, out=tmp_path, save_every=10)
    assert_same_state(final, spv.run(s0, P, 25))
    traj = spv.read_trajectory(tmp_path)
    np.testing.assert_array_equal(traj.steps, [0, 10, 20, 25])
    np.testing.assert_array_equal(traj.positions[-1], final.positions)
    # Resuming a finished run neither runs nor writes anything.
    before = {f.name: f.read_bytes() for f in tmp_path.iterdir()}
    assert_same_state(spv.resume(tmp_path), final)
    assert {f.name: f.read_bytes() for f in tmp_path.iterdir()} == before


@pytest.mark.parametrize("first", [25, 20, 3])
def test_an_extended_run_equals_one_run_of_the_total(tmp_path, three_per_chunk, first):
    # Off-grid ends (25, 3) and an end on the grid (20); the old final frame goes away.
    s0 = spv.init(30, P, rng=6)
    full = spv.simulate(s0, P, 65, out=tmp_path / "full", save_every=10)
    spv.simulate(s0, P, first, out=tmp_path / "ext", save_every=10)
    assert_same_state(spv.resume(tmp_path / "ext", n_steps=65), full)
    ext = spv.read_trajectory(tmp_path / "ext")
    np.testing.assert_array_equal(ext.steps, [0, 10, 20, 30, 40, 50, 60, 65])
    assert_same_frames(ext, spv.read_trajectory(tmp_path / "full"))
    assert json.loads((tmp_path / "ext" / "run.json").read_text())["n_steps"] == 65
    with pytest.raises(InputError, match="already at step 65.*cannot be shortened"):
        spv.resume(tmp_path / "ext", n_steps=40)
    with pytest.raises(InputError, match="n_steps must be a non-negative integer"):
        spv.resume(tmp_path / "ext", n_steps=-1)


@pytest.mark.parametrize("after", [False, True])
def test_a_kill_during_an_extension_resumes_to_the_uninterrupted_run(
        tmp_path, monkeypatch, three_per_chunk, after):
    s0 = spv.init(30, P, rng=7)
    full = spv.simulate(s0, P, 65, out=tmp_path / "full", save_every=10)
    expect = spv.read_trajectory(tmp_path / "full")
    spv.simulate(s0, P, 25, out=tmp_path / "count", save_every=10)
    n_writes = kill_at_write(monkeypatch, 0, after=after)
    spv.resume(tmp_path / "count", n_steps=65)
    # Dropping 25, 30, 40, 50 (a chunk), 60, 65, the tail file and its checkpoint.
    assert n_writes["n"] == 9
    for k in range(1, 10):
        out = tmp_path / f"k{k}"
        spv.simulate(s0, P, 25, out=out, save_every=10)
        kill_at_write(monkeypatch, k, after=after)
        with pytest.raises(Killed):
            spv.resume(out, n_steps=65)
        monkeypatch.setattr(trj, "atomic_savez", atomic_savez)
        assert_same_state(spv.resume(out), full)
        assert_same_frames(spv.read_trajectory(out), expect)


def test_cli_resume_extends_and_says_so(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--cells", "20", "--steps", "30", "--save-every", "20",
                 "--out", str(out), "--quiet"]) == 0
    assert "step 30" in capsys.readouterr().out
    assert main(["simulate", "--resume", "--out", str(out), "--steps", "50", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "step 50" in text and "extended to 50 steps" in text
    np.testing.assert_array_equal(spv.read_trajectory(out).steps, [0, 20, 40, 50])
    assert main(["simulate", "--resume", "--out", str(out), "--steps", "10", "--quiet"]) == 2
    assert "cannot be shortened" in capsys.readouterr().err


def test_a_new_run_never_deletes_files_that_are_not_its_own(tmp_path, capsys):
    s0 = spv.init(20, P, rng=1)
    mine = tmp_path / "frames_000000.npz"
    np.savez(mine, data=np.arange(3))
    notes = tmp_path / "frames_notes.npz"
    np.savez(notes, data=np.arange(4))
    with pytest.raises(InputError, match="frames_000000.npz but no run.json"):
        spv.simulate(s0, P, 10, out=tmp_path, save_every=5)
    with pytest.raises(InputError, match="frames_000000.npz but no run.json"):
        spv.simulate(s0, P, 10, out=tmp_path, save_every=5, overwrite=True)
    assert main(["simulate", "--cells", "20", "--steps", "10", "--out", str(tmp_path),
                 "--quiet"]) == 2
    assert "move them or choose another folder" in capsys.readouterr().err
    np.testing.assert_array_equal(np.load(mine)["data"], np.arange(3))
    mine.unlink()
    # A file whose name a trajectory never writes stays through runs and overwrites.
    spv.simulate(s0, P, 10, out=tmp_path, save_every=5)
    spv.simulate(s0, P, 10, out=tmp_path, save_every=5, overwrite=True)
    np.testing.assert_array_equal(np.load(notes)["data"], np.arange(4))
    with pytest.raises(InputError, match="is a file"):
        spv.simulate(s0, P, 10, out=notes, save_every=5)


def test_overwrite_removes_the_old_trajectory_only(tmp_path, three_per_chunk):
    s0 = spv.init(30, P, rng=1)
    spv.simulate(s0, P, 80, out=tmp_path, save_every=10)  # 9 frames: chunks 0..2, no tail
    assert sorted(f.name for f in tmp_path.glob("frames_*.npz")) == [
        "frames_000000.npz", "frames_000001.npz", "frames_000002.npz"]
    foreign = tmp_path / "frames_000007.npz"  # a chunk name, not a chunk's contents
    np.savez(foreign, data=np.arange(2))
    spv.simulate(s0, P, 20, out=tmp_path, save_every=10, overwrite=True)
    names = sorted(f.name for f in tmp_path.iterdir())
    assert names == ["checkpoint.npz", "frames_000000.npz", "frames_000007.npz", "run.json"]
    np.testing.assert_array_equal(spv.read_trajectory(tmp_path).steps, [0, 10, 20])


def test_temporaries_of_a_killed_run_are_removed_on_the_next_run(tmp_path):
    s0 = spv.init(20, P, rng=1)
    out = tmp_path / "run"
    spv.simulate(s0, P, 10, out=out, save_every=5)
    left = [out / ".checkpoint.npz.k2j4x_9a.tmp", out / ".frames_000003.npz.abcd1234.tmp",
            out / ".frames_tail.npz.0123abcd.tmp", out / ".run.json.zzzzzzzz.tmp"]
    kept = [out / ".notes.txt.abcd1234.tmp", out / ".checkpoint.npz.tmp"]
    for f in left + kept:
        f.write_bytes(b"partial")
    spv.resume(out, n_steps=15)
    assert not any(f.exists() for f in left) and all(f.exists() for f in kept)
    left[0].write_bytes(b"partial")
    spv.simulate(s0, P, 10, out=out, save_every=5, overwrite=True)
    assert not left[0].exists() and all(f.exists() for f in kept)


def test_remove_temporaries_matches_only_the_writers_names(tmp_path):
    atomic_write_bytes(tmp_path / "a.bin", b"x")
    (tmp_path / ".a.bin.12345678.tmp").write_bytes(b"")
    (tmp_path / ".b.bin.12345678.tmp").write_bytes(b"")
    (tmp_path / ".a.bin.123.tmp").write_bytes(b"")  # not a writer's 8-character token
    removed = remove_temporaries(tmp_path, lambda name: name == "a.bin")
    assert [f.name for f in removed] == [".a.bin.12345678.tmp"]
    assert sorted(f.name for f in tmp_path.iterdir()) == [
        ".a.bin.123.tmp", ".b.bin.12345678.tmp", "a.bin"]
    assert remove_temporaries(tmp_path / "missing", lambda name: True) == []


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_outputs_respect_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        atomic_write_bytes(tmp_path / "a.bin", b"x")
        spv.simulate(spv.init(20, P, rng=1), P, 10, out=tmp_path / "run", save_every=5)
    finally:
        os.umask(old)
    files = [tmp_path / "a.bin", *(tmp_path / "run").iterdir()]
    assert len(files) == 4  # a.bin, run.json, checkpoint.npz, frames_tail.npz
    for f in files:
        assert stat.S_IMODE(f.stat().st_mode) == 0o666 & ~umask, f.name


def test_reading_costs_the_frames_size_not_a_chunk_per_frame(tmp_path):
    # 120 frames of 200 cells (1.3 MB: two chunks and a tail); each frame used to keep
    # its whole chunk's arrays alive.
    s0 = spv.init(200, P, rng=8)
    spv.simulate(s0, P, 119, out=tmp_path, save_every=1)
    size = sum(f.stat().st_size for f in tmp_path.glob("frames_*.npz"))
    tracemalloc.start()
    try:
        traj = spv.read_trajectory(tmp_path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert len(traj.steps) == 120
    frames = sum(getattr(traj, k).nbytes for k in FRAME_KEYS[1:])
    assert frames <= size < 1.01 * frames  # uncompressed: the file is the frames
    # Output, one array of one file and numpy's 256 KiB read buffers (measured 1.5x).
    assert peak < 2 * size, f"peak {peak / size:.1f}x the file size"
    assert all(getattr(traj, k).base is None for k in FRAME_KEYS[1:])


def test_a_save_writes_a_bounded_amount_whatever_the_run_length(tmp_path, monkeypatch):
    # 400 cells: 22.4 kB per frame. The tail used to grow to 256 frames (5.7 MB per save).
    sizes = []

    def recording(path, **arrays):
        sizes.append(sum(a.nbytes for a in arrays.values()))
        atomic_savez(path, **arrays)

    monkeypatch.setattr(trj, "atomic_savez", recording)
    spv.simulate(spv.init(400, P, rng=9), P, 60, out=tmp_path, save_every=1)
    # A checkpoint per save, 5 chunks of 11, the tail file and its checkpoint.
    assert len(sizes) == 61 + 5 + 2
    # One chunk (256 KiB) plus a frame and the checkpoint's state (58 kB).
    assert max(sizes) <= 2**18 + 400 * 56 + 60_000
    np.testing.assert_array_equal(spv.read_trajectory(tmp_path).steps, np.arange(61))


def test_damaged_or_foreign_folders_are_clear_errors(tmp_path, three_per_chunk):
    s0 = spv.init(30, P, rng=1)
    spv.simulate(s0, P, 40, out=tmp_path, save_every=10)  # chunk [0, 10, 20], tail [30, 40]
    tail = dict(np.load(tmp_path / "frames_tail.npz"))
    np.savez(tmp_path / "frames_tail.npz", **{k: v[:1] for k, v in tail.items()})
    with pytest.raises(InputError, match="frames_tail.npz lacks frames its checkpoint names"):
        spv.read_trajectory(tmp_path)
    np.savez(tmp_path / "checkpoint.npz", positions=s0.positions)  # an older format's
    with pytest.raises(InputError, match="lacks 'manifest': not a checkpoint of this"):
        spv.resume(tmp_path)
    (tmp_path / "checkpoint.npz").unlink()
    with pytest.raises(InputError, match="before its first save.*overwrite=True"):
        spv.read_trajectory(tmp_path)
