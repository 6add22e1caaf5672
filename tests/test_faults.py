"""Faults from outside gonio: paths that cannot be written, signals, incomplete tables, and what quiet means."""

import json
import os
import resource
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

import gonio.output
import gonio.run
from gonio import BRDFTable, Heightfield
from gonio.cli import main

from .conftest import one_line_error
from .test_cli import small_scene


@pytest.fixture
def no_tracing(monkeypatch):
    """Fails a test that builds a tracer: refusals come before any tracing."""

    def refuse(*args, **kwargs):
        raise AssertionError("traced before refusing")

    monkeypatch.setattr(gonio.run, "Tracer", refuse)


def test_outputs_that_cannot_be_written_are_refused_before_tracing(in_tmp, capsys, no_tracing):
    scene = small_scene(in_tmp / "s.toml")
    np.save(in_tmp / "h.npy", Heightfield.gaussian(resolution=32, correlation_length=0.25, alpha=0.4).height)
    (in_tmp / "h.toml").write_text('[surface]\ngenerator = "file"\npath = "h.npy"\n')
    (in_tmp / "out").mkdir()
    (in_tmp / "afile").write_text("")
    cases = [
        (["simulate", str(scene), "-o", "out", "--overwrite"], "is a directory; give a file name"),
        (["simulate", str(scene), "-o", "afile/t.h5"], "'afile' is a file"),
        (["simulate", str(scene), "-o", "s.toml", "--overwrite"], "is the run's scene file"),
        (["simulate", "h.toml", "-o", "h.npy", "--overwrite"], "is the run's surface file"),
    ]
    for argv, message in cases:
        err = one_line_error(capsys, main([*argv, "--quiet"]))
        assert message in err, err
    assert sorted(p.name for p in in_tmp.iterdir()) == ["afile", "h.npy", "h.toml", "out", "s.toml"]
    assert list((in_tmp / "out").iterdir()) == []


def test_sigterm_stops_like_ctrl_c_and_a_running_output_is_not_taken(in_tmp, capsys):
    """A real SIGTERM to a running gonio: exit 143, the finished cells kept, how to resume said; meanwhile a
    second gonio asked for the same output is told that another one is writing it."""
    scene = small_scene(in_tmp / "s.toml", rays=400_000)
    partial = in_tmp / "t.h5.partial"
    run = subprocess.Popen(
        [sys.executable, "-m", "gonio", "simulate", "s.toml", "-o", "t.h5", "--quiet", "--threads", "1"],
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (partial.exists() and gonio.output.held(partial)):
        time.sleep(0.05)
    err = one_line_error(capsys, main(["simulate", str(scene), "-o", "t.h5", "--overwrite", "--quiet"]))
    assert "is being written by another running gonio" in err
    while time.monotonic() < deadline and _done(partial) == 0:  # a cell finished: there is something to keep
        time.sleep(0.05)
    run.send_signal(signal.SIGTERM)
    _, err = run.communicate(timeout=60)
    assert run.returncode == 143
    assert "Traceback" not in err
    said = [line for line in err.strip().splitlines() if not line.startswith("gonio: warning:")]
    assert len(said) == 1
    assert "finished incident cells kept in t.h5.partial (rerun with --resume)" in said[0]
    kept = BRDFTable.load(partial)
    assert not kept.complete
    assert 0 < kept.stats["done"].sum() < 9
    assert not (in_tmp / "t.h5").exists()


def _done(partial) -> int:
    """Cells a running gonio has finished in its partial file (read past the writer's lock)."""
    try:
        with h5py.File(partial, "r", locking=False) as f:
            return int(f["stats/done"][()].sum())
    except OSError:  # caught mid-write: look again
        return 0


def test_lookup_in_a_cell_an_interrupted_run_has_not_reached_says_so(in_tmp, capsys, monkeypatch):
    scene = small_scene(in_tmp / "s.toml")
    real_store, stored = BRDFTable.store, []

    def store_then_interrupt(table, cell, estimates, moments):
        real_store(table, cell, estimates, moments)
        stored.append(cell)
        if len(stored) == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(BRDFTable, "store", store_then_interrupt)
    assert main(["simulate", str(scene), "-o", "p.h5", "--quiet", "--threads", "1"]) == 130
    capsys.readouterr()
    table = BRDFTable.load(in_tmp / "p.h5.partial")
    missing = int(np.flatnonzero(~table.stats["done"])[0])
    theta, phi = np.degrees(table.incident.theta_center[missing]), np.degrees(table.incident.phi_center[missing])
    argv = ["lookup", str(in_tmp / "p.h5.partial"), "--wi", f"{theta},{phi}", "--wo", "30,180"]
    err = one_line_error(capsys, main(argv))
    assert f"incident cell {missing}" in err
    assert f"holds {int(table.stats['done'].sum())} of 9 incident cells (an interrupted run: resume it)" in err
    wi = table.incident.centers[missing]
    assert np.isnan(table.eval(wi, np.array([0.0, 0.0, 1.0]))).all()  # the API keeps its documented nan


def test_quiet_prints_nothing_but_warnings_and_errors(in_tmp, capsys):
    scene = small_scene(in_tmp / "s.toml")
    assert main(["simulate", str(scene), "-o", "t.h5", "--quiet"]) == 0
    out, err = capsys.readouterr()
    assert out == ""
    assert all(line.startswith("gonio: warning:") for line in err.splitlines())
    assert main(["simulate", str(scene), "-o", "u.h5"]) == 0
    out, _ = capsys.readouterr()
    assert "accuracy: largest relative standard error" in out
    assert not any(line.startswith("error") for line in out.splitlines())  # only errors say error
    assert main(["simulate", str(scene), "-o", "v.h5", "--json", "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["output"] == "v.h5"
    assert summary["complete"]
    assert summary["cells_done"] == 9


# -- the file system fails mid-run ---------------------------------------------------------------


def _gonio(args, cwd, limit_bytes=None):
    """gonio in a process of its own; with ``limit_bytes``, under RLIMIT_FSIZE (SIGXFSZ ignored: writes fail EFBIG)."""

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return subprocess.run(
        [sys.executable, "-m", "gonio", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        preexec_fn=limit if limit_bytes else None,
        timeout=120,
    )


def _said(err: str) -> list[str]:
    return [line for line in err.strip().splitlines() if not line.startswith("gonio: warning:")]


def test_a_file_size_limit_ends_the_run_in_one_line_with_nothing_half_written(tmp_path):
    """A real EFBIG: the default table's partial file is larger than the process may write."""
    done = _gonio(["simulate", "-o", "t.h5", "--rays", "200", "--quiet"], tmp_path, limit_bytes=1_000_000)
    assert done.returncode == 3, done.stderr
    said = _said(done.stderr)
    assert len(said) == 1, done.stderr
    assert "cannot write 't.h5.partial'" in said[0]
    assert "files may hold 0.95 MiB; nothing was written" in said[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.fixture
def small_disk(tmp_path):
    """A tmpfs of 80 KiB (room for a small run's partial file, not for its final copy too), where allowed."""
    mount = tmp_path / "disk"
    mount.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=80k", "tmpfs", str(mount)], capture_output=True).returncode:
        pytest.skip("this machine does not let tests mount a tmpfs")
    yield mount
    subprocess.run(["umount", str(mount)], check=True)


def test_a_full_disk_keeps_the_checkpoint_and_resume_finishes_it(small_disk, tmp_path):
    """No space for the final copy: exit 3, one line, every cell kept; with room made, --resume completes it,
    and the table is the one an undisturbed run writes."""
    small_scene(small_disk / "s.toml")
    done = _gonio(["simulate", "s.toml", "-o", "t.h5", "--quiet"], small_disk)
    assert done.returncode == 3, done.stderr
    said = _said(done.stderr)
    assert len(said) == 1, done.stderr
    assert "No space" not in said[0] or "errno" in said[0]
    assert "every cell is kept in 't.h5.partial': make room and rerun with --resume" in said[0]
    assert sorted(p.name for p in small_disk.iterdir()) == ["s.toml", "t.h5.partial"]
    subprocess.run(["mount", "-o", "remount,size=400k", str(small_disk)], check=True)
    assert _gonio(["simulate", "s.toml", "-o", "t.h5", "--quiet", "--resume"], small_disk).returncode == 0
    small_scene(tmp_path / "s.toml")
    assert _gonio(["simulate", "s.toml", "-o", "u.h5", "--quiet"], tmp_path).returncode == 0
    resumed, undisturbed = BRDFTable.load(small_disk / "t.h5"), BRDFTable.load(tmp_path / "u.h5")
    assert resumed.complete
    np.testing.assert_array_equal(resumed.brdf, undisturbed.brdf)
    np.testing.assert_array_equal(resumed.stderr, undisturbed.stderr)


# -- lost Dask workers ------------------------------------------------------------------------


def _workers(proc) -> list:
    """The worker processes of the local cluster a gonio process started."""
    psutil = pytest.importorskip("psutil")
    return [p for p in psutil.Process(proc.pid).children(recursive=True) if "spawn_main" in " ".join(p.cmdline())]


def _dask_run(tmp_path, no_workers: float | None = None):
    """``gonio simulate --scheduler local:2`` in a process of its own (``NO_WORKERS`` set first if given)."""
    small_scene(tmp_path / "s.toml", rays=250_000)
    setup = "" if no_workers is None else f"import gonio.cluster as c; c.NO_WORKERS = {no_workers}; "
    code = setup + "import sys; from gonio.cli import main; sys.exit(main(sys.argv[1:]))"
    argv = ["simulate", "s.toml", "-o", "t.h5", "--quiet", "--scheduler", "local:2"]
    return subprocess.Popen([sys.executable, "-c", code, *argv], cwd=tmp_path, stderr=subprocess.PIPE, text=True)


def _when_a_cell_is_done(proc, partial, timeout=90):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not (partial.exists() and _done(partial) > 0):
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.05)
    workers = _workers(proc)
    assert len(workers) == 2
    return workers


def test_a_lost_dask_worker_costs_its_cells_again_and_the_table_is_the_same(tmp_path, figure):
    pytest.importorskip("distributed")
    proc = _dask_run(tmp_path)
    workers = _when_a_cell_is_done(proc, tmp_path / "t.h5.partial")
    workers[0].kill()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    lost = [line for line in err.splitlines() if "Dask lost a worker" in line]
    assert len(lost) == 1
    assert "cell(s) were traced again on the others" in lost[0]
    figure("lost Dask worker", lost[0])
    small_scene(tmp_path / "r.toml", rays=250_000)
    assert _gonio(["simulate", "r.toml", "-o", "r.h5", "--quiet"], tmp_path).returncode == 0
    traced, undisturbed = BRDFTable.load(tmp_path / "t.h5"), BRDFTable.load(tmp_path / "r.h5")
    np.testing.assert_array_equal(traced.brdf, undisturbed.brdf)
    np.testing.assert_array_equal(traced.stderr, undisturbed.stderr)


def test_when_every_dask_worker_is_lost_the_run_stops_resumably_in_one_line(tmp_path):
    """A scheduler and one worker without a nanny (a local cluster's nannies restart killed workers): the worker
    killed, gonio waits NO_WORKERS seconds for another, then stops with its finished cells kept."""
    pytest.importorskip("distributed")
    port = 8700 + os.getpid() % 200
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "distributed.cli"]
    scheduler = subprocess.Popen(
        [*dask[:2], "distributed.cli.dask_scheduler", "--port", str(port), "--no-dashboard"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    worker = subprocess.Popen(
        [*dask[:2], "distributed.cli.dask_worker", address, "--no-nanny", "--nthreads", "1", "--no-dashboard"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        small_scene(tmp_path / "s.toml", rays=250_000)
        code = "import gonio.cluster as c; c.NO_WORKERS = 1.0; import sys; from gonio.cli import main; "
        code += "sys.exit(main(sys.argv[1:]))"
        argv = ["simulate", "s.toml", "-o", "t.h5", "--quiet", "--scheduler", address]
        proc = subprocess.Popen([sys.executable, "-c", code, *argv], cwd=tmp_path, stderr=subprocess.PIPE, text=True)
        partial, deadline = tmp_path / "t.h5.partial", time.monotonic() + 90
        while time.monotonic() < deadline and not (partial.exists() and _done(partial) > 0):
            assert proc.poll() is None, proc.stderr.read()
            time.sleep(0.05)
        worker.kill()
        _, err = proc.communicate(timeout=120)
    finally:
        for helper in (worker, scheduler):
            helper.kill()
            helper.wait()
    assert proc.returncode == 3, err
    said = _said(err)
    assert len(said) == 1, err
    assert "every Dask worker is lost" in said[0]
    assert "rerun with --resume" in said[0]
    kept = BRDFTable.load(partial)
    assert 0 < kept.stats["done"].sum() < 9
    assert _gonio(["simulate", "s.toml", "-o", "t.h5", "--quiet", "--resume"], tmp_path).returncode == 0
