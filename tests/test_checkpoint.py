"""Checkpoints survive a real kill: SIGKILL (no chance to clean up) and Ctrl-C (SIGINT), in a child process."""

import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

import gonio
from gonio.mesh import build_tile
from gonio.run import Run
from gonio.table import BRDFTable
from gonio.tracer import Tracer

SCENE = """
[surface]
generator = "gaussian"
resolution = 128
alpha = 0.4
correlation_length = 0.0625
[incident]
resolution = 6
[receiver]
resolution = 12
[simulation]
rays_per_cell = 120000
threads = 1
seed = 77
"""


def start(tmp_path, *extra):
    (tmp_path / "s.toml").write_text(SCENE)
    cmd = [sys.executable, "-m", "gonio", "simulate", "s.toml", "-o", "t.h5", "--quiet", *extra]
    return subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def cells_done(path) -> int:
    """Finished cells in a partial file another process is writing (0 while it cannot be read)."""
    try:
        with h5py.File(path, "r", locking=False) as f:
            return int(f["stats/done"][()].sum())
    except (OSError, KeyError):
        return 0


def wait_for_cells(tmp_path, proc, n, timeout=120.0):
    partial = tmp_path / "t.h5.partial"
    deadline = time.monotonic() + timeout
    while cells_done(partial) < n:
        assert proc.poll() is None, f"the run ended before {n} cells were done: {proc.communicate()}"
        assert time.monotonic() < deadline
        time.sleep(0.05)


def reference(tmp_path) -> BRDFTable:
    return gonio.simulate(gonio.Scene.from_toml(tmp_path / "s.toml"))


def assert_same_table(a: BRDFTable, b: BRDFTable):
    np.testing.assert_array_equal(a.brdf, b.brdf)
    np.testing.assert_array_equal(a.stderr, b.stderr)
    for term in b.energy:
        np.testing.assert_array_equal(a.energy[term], b.energy[term])
    np.testing.assert_array_equal(a.stats["rays"], b.stats["rays"])


@pytest.mark.slow
def test_kill_9_then_resume_gives_the_uninterrupted_table(tmp_path, figure):
    proc = start(tmp_path)
    wait_for_cells(tmp_path, proc, 5)
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    assert not (tmp_path / "t.h5").exists()
    partial = BRDFTable.load(tmp_path / "t.h5.partial")  # readable after a kill at any instant
    kept = int(partial.stats["done"].sum())
    assert 5 <= kept < 36
    assert not partial.complete

    done = subprocess.run(
        [sys.executable, "-m", "gonio", "simulate", "s.toml", "-o", "t.h5", "--resume", "--threads", "2"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert not (tmp_path / "t.h5.partial").exists()
    resumed = BRDFTable.load(tmp_path / "t.h5")
    assert resumed.complete
    assert_same_table(resumed, reference(tmp_path))
    # Its rates count the rays it traced, not those of the cells kept.
    traced = int(resumed.stats["rays"][~partial.stats["done"].astype(bool)].sum())
    assert f"rays: {traced:,} primary" in done.stdout
    assert f"in {36 - kept} cells traced now ({kept} kept from before)" in done.stdout
    figure(
        "SIGKILL, then --resume on 2 threads",
        f"{kept} of 36 cells kept; the resumed table equals an uninterrupted run bit for bit",
    )


@pytest.mark.slow
def test_ctrl_c_exits_130_with_one_line_and_keeps_the_checkpoint(tmp_path):
    proc = start(tmp_path, "--threads", "2")
    wait_for_cells(tmp_path, proc, 3)
    proc.send_signal(signal.SIGINT)
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert "Traceback" not in err
    lines = [line for line in err.strip().splitlines() if not line.startswith("gonio: warning: ")]  # the surface's
    assert len(lines) == 1, err
    assert "--resume" in err
    kept = BRDFTable.load(tmp_path / "t.h5.partial").stats["done"].sum()
    assert f"{kept} finished incident cells" in err
    assert not (tmp_path / "t.h5").exists()


def test_partial_file_metadata_is_fixed_once_created(tmp_path):
    """Adding a cell rewrites raw data in place: the file's size and layout do not change (a kill cannot tear them)."""
    scene = gonio.Scene.from_toml_text(SCENE.replace("120000", "2000"))
    run = Run(scene, tmp_path / "t.h5")
    run.open()
    size = os.path.getsize(run.writer.tmp)
    brdf = run.writer.file["brdf"]
    assert brdf.chunks is None  # contiguous, allocated at creation
    assert brdf.id.get_storage_size() == brdf.nbytes
    tracer = Tracer(build_tile(run.heightfield))
    for job in run.todo()[:3]:
        run.add(job.run(tracer))
        assert os.path.getsize(run.writer.tmp) == size
    run.close()
    assert BRDFTable.load(tmp_path / "t.h5.partial").stats["done"].sum() == 3


def units_folded(path) -> int:
    """Realisations added into the cells' sums of a partial file another process is writing (0 while unreadable)."""
    try:
        with h5py.File(path, "r", locking=False) as f:
            return int(f["accumulated/folded"][()].sum() + f["stats/done"][()].sum())
    except (OSError, KeyError):
        return 0


@pytest.mark.slow
def test_kill_9_with_realisations_then_resume_gives_the_uninterrupted_table(tmp_path, figure):
    """Killed while cells hold the sums of some of their 3 realisations: the resumed table is the same bit for bit."""
    scene = SCENE.replace('generator = "gaussian"\n', 'generator = "gaussian"\nrealisations = 3\n')
    (tmp_path / "s.toml").write_text(scene)
    cmd = [sys.executable, "-m", "gonio", "simulate", "s.toml", "-o", "t.h5", "--quiet"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    partial = tmp_path / "t.h5.partial"
    deadline = time.monotonic() + 120
    while units_folded(partial) < 20:  # of 36 cells x 3 realisations
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    with h5py.File(partial, "r") as f:
        folded, done = f["accumulated/folded"][()], f["stats/done"][()]
    assert folded.max() >= 1
    assert not done.all()
    resumed = subprocess.run(
        [*cmd, "--resume", "--threads", "2"], cwd=tmp_path, capture_output=True, text=True, check=False
    )
    assert resumed.returncode == 0, resumed.stderr
    table, uninterrupted = BRDFTable.load(tmp_path / "t.h5"), reference(tmp_path)
    assert_same_table(table, uninterrupted)
    np.testing.assert_array_equal(table.stderr_surface, uninterrupted.stderr_surface)
    assert "accumulated" not in h5py.File(tmp_path / "t.h5", "r")  # the sums stay in the partial file
    figure(
        "SIGKILL with 3 realisations, then --resume",
        f"killed with {int(done.sum())} cells done and {int((folded > 0).sum())} holding partial sums; "
        "the resumed table equals an uninterrupted run bit for bit",
    )
