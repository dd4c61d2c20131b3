"""Output files: checked paths, atomic writes, all-or-nothing groups (``stability.io``)."""

from __future__ import annotations

import errno
import os
import stat

import numpy as np
import pytest

from stability.io import atomic_output, atomic_outputs, atomic_write, check_output_path


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


# -- check_output_path ------------------------------------------------------------------------
def test_check_accepts_a_new_or_regular_file(tmp_path):
    assert check_output_path(tmp_path / "run.npz", (".npz",)) == tmp_path / "run.npz"
    (tmp_path / "old.NPZ").write_bytes(b"x")
    assert check_output_path(tmp_path / "old.NPZ", (".npz",)).name == "old.NPZ"  # any case
    assert check_output_path(tmp_path / "notes.txt", None).name == "notes.txt"


@pytest.mark.parametrize("make, match", [
    (lambda d: "", "output path is empty"),
    (lambda d: "   ", "output path is empty"),
    (lambda d: d, "is a folder"),
    (lambda d: d / "missing" / "run.npz", r"folder '.*missing' does not exist"),
    (lambda d: d / "run.txt", "expected a file name ending in .npz"),
    (lambda d: d / "run.txt.npz.txt", "expected a file name ending in .npz"),
    (lambda d: d / ".npz", "expected a file name ending in .npz"),
])
def test_check_refuses(tmp_path, make, match):
    with pytest.raises(ValueError, match=match):
        check_output_path(make(tmp_path), (".npz",))


def test_check_refuses_what_is_not_a_regular_file(tmp_path):
    fifo = tmp_path / "pipe.npz"
    os.mkfifo(fifo)
    link = tmp_path / "link.npz"
    link.symlink_to(fifo)
    broken = tmp_path / "broken.npz"
    broken.symlink_to(tmp_path / "nowhere.npz")
    afile = tmp_path / "file"
    afile.write_text("")
    cases = [(fifo, "is a FIFO"), (link, "is a FIFO"), (broken, "broken symbolic link"),
             ("/dev/null", "is a character device"), (afile / "run.npz", "is not a folder")]
    for path, match in cases:
        with pytest.raises(ValueError, match=match) as err:
            check_output_path(path, (".npz",))
        assert str(path) in str(err.value) and "\n" not in str(err.value)


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_check_refuses_an_unwritable_folder(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(ValueError, match="is not writable"):
            check_output_path(ro / "run.npz", (".npz",))
    finally:
        ro.chmod(0o700)


# -- atomic_output ----------------------------------------------------------------------------
def test_atomic_output_writes_exactly_the_target(tmp_path):
    target = tmp_path / "x.txt"
    with atomic_output(target, suffix_check=(".txt",)) as tmp:
        assert tmp.parent == tmp_path and tmp != target and tmp.exists()
        tmp.write_text("done")
        assert not target.exists()  # nothing at the target until the block ends
    assert target.read_text() == "done"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.txt"]


def test_npz_is_written_at_the_name_given(tmp_path):
    target = tmp_path / "data.npz"
    with atomic_output(target, suffix_check=(".npz",)) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, a=np.arange(4))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.npz"]
    assert np.load(target)["a"].tolist() == [0, 1, 2, 3]


@pytest.mark.parametrize("exc", [RuntimeError("writer failed"), KeyboardInterrupt(),
                                 OSError(errno.ENOSPC, "No space left on device")])
def test_a_failing_writer_leaves_neither_target_nor_temporary_file(tmp_path, exc):
    target = tmp_path / "out.nc"
    with pytest.raises(type(exc)):
        with atomic_output(target) as tmp:
            tmp.write_bytes(b"partial")
            raise exc
    assert list(tmp_path.iterdir()) == []


def test_an_existing_target_survives_a_failed_write(tmp_path):
    target = tmp_path / "out.nc"
    target.write_bytes(b"the previous result")
    before = target.stat()
    with pytest.raises(RuntimeError):
        with atomic_output(target) as tmp:
            tmp.write_bytes(b"half of the new")
            raise RuntimeError
    assert target.read_bytes() == b"the previous result"
    assert target.stat().st_ino == before.st_ino and _leftovers(tmp_path) == []


def test_refused_paths_create_nothing(tmp_path):
    fifo = tmp_path / "pipe.txt"
    os.mkfifo(fifo)
    for path, suffixes in [(tmp_path, None), (fifo, None), (tmp_path / "x.txt", (".npz",))]:
        with pytest.raises(ValueError):
            with atomic_output(path, suffix_check=suffixes):
                raise AssertionError("the block must not run")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe.txt"]
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_permissions_follow_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        atomic_write(tmp_path / "a.json", "{}")
        fresh = tmp_path / "fresh.json"
        fresh.write_text("{}")  # how a plain new file comes out
    finally:
        os.umask(old)
    mode = stat.S_IMODE((tmp_path / "a.json").stat().st_mode)
    assert mode == 0o666 & ~umask == stat.S_IMODE(fresh.stat().st_mode)


def test_a_symbolic_link_to_a_file_is_written_through(tmp_path):
    real = tmp_path / "real.txt"
    real.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    atomic_write(link, "new")
    assert link.is_symlink() and real.read_text() == "new"


# -- atomic_outputs ---------------------------------------------------------------------------
def test_a_group_is_written_all_or_nothing(tmp_path):
    a, b = tmp_path / "a.npz", tmp_path / "b.png"
    a.write_bytes(b"old a")
    with pytest.raises(OSError):
        with atomic_outputs([a, b]) as (ta, tb):
            ta.write_bytes(b"new a")
            raise OSError(errno.ENOSPC, "No space left on device")
    assert a.read_bytes() == b"old a" and not b.exists() and _leftovers(tmp_path) == []
    with atomic_outputs([a, b], suffix_checks=[(".npz",), (".png",)]) as (ta, tb):
        ta.write_bytes(b"new a")
        tb.write_bytes(b"new b")
    assert a.read_bytes() == b"new a" and b.read_bytes() == b"new b"
    with pytest.raises(ValueError, match="the same file twice"):
        with atomic_outputs([a, tmp_path / "." / "a.npz"]):
            pass
    with pytest.raises(ValueError, match="ending in .png"):
        with atomic_outputs([a, tmp_path / "c.svg"], suffix_checks=[None, (".png",)]):
            pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz", "b.png"]


# -- the simulator's files --------------------------------------------------------------------
@pytest.fixture(scope="module")
def short_run():
    from simulate import RingConfig, simulate

    return simulate(RingConfig(vehicles=30, L=660.0, T=20.0))


def test_simulation_result_saves_exactly_at_its_path(tmp_path, short_run):
    from simulate import SimulationResult

    assert short_run.save(tmp_path / "run.npz") == tmp_path / "run.npz"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]
    assert SimulationResult.load(tmp_path / "run.npz").x.shape == short_run.x.shape
    fifo = tmp_path / "pipe.npz"
    os.mkfifo(fifo)
    for bad, match in [(tmp_path / "run.txt", "ending in .npz"), (tmp_path, "is a folder"),
                       (tmp_path / "no" / "r.npz", "does not exist"), (fifo, "FIFO")]:
        with pytest.raises(ValueError, match=match):
            short_run.save(bad)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe.npz", "run.npz"]


def test_figures_are_all_or_nothing(tmp_path, short_run, monkeypatch):
    import simulate.plot as plot

    paths = plot.save_figures(short_run, tmp_path / "run", "svg")
    assert [p.name for p in paths] == ["run-headways.svg", "run-speeds.svg", "run-spacetime.svg"]
    before = {p.name: p.read_bytes() for p in paths}

    def broken(result, ax, **kw):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(plot, "plot_space_time", broken)
    with pytest.raises(OSError):
        plot.save_figures(short_run, tmp_path / "run", "svg")
    assert {p.name: p.read_bytes() for p in paths} == before and _leftovers(tmp_path) == []
    with pytest.raises(ValueError, match="figure format 'jpg'"):
        plot.save_figures(short_run, tmp_path / "other", "jpg")
    with pytest.raises(ValueError, match="does not exist"):
        plot.save_figures(short_run, tmp_path / "missing" / "run")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(before)
