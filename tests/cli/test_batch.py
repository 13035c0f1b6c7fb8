"""``paperstrain batch``: many projects on a real dask.distributed cluster, resumably."""

from __future__ import annotations

import logging
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import dask
import pytest

from _frames import write_tiffs
from _results import assert_same_results
from napari_paperstrain.cli import main
from napari_paperstrain.engine import Parameters, synth
from napari_paperstrain.project import new_project, results_dir, run_project, save_project
from napari_paperstrain.workflow import MARKER_FILE, RESULT_FILES, read_done

N_FRAMES = 10
# |nu0 - 0.25| of a project (the first 5 frames): measured 0.0002 (base_m 2) and 0.0014
# (base_m 3) in 2026-12; ~3.5x margin over the worse.
NU0_TOL = 0.005


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    """Ten generated frames as 16-bit TIFFs."""
    seq = synth.demo_sequence(n_frames=N_FRAMES)
    return seq, write_tiffs(seq.frames, tmp_path_factory.mktemp("frames"))


def _projects(sequence, root: Path, n: int, n_frames: int) -> list[Path]:
    """``n`` saved projects, each in its own folder with its frames below it."""
    seq, frames = sequence
    paths = []
    for i in range(n):
        folder = root / f"test{i + 1}"
        (folder / "frames").mkdir(parents=True)
        files = [frames / f"IMG_{k + 1}.tif" for k in range(n_frames)]
        for f in files:
            shutil.copy2(f, folder / "frames")
        params = Parameters(dot_mm=0.25, base_m=2 + i % 2)  # not all alike
        project = new_project(folder / "frames", seq.corners, params, None, folder / "p.json")
        paths.append(save_project(project).path)
    return paths


def _leftovers(paths: list[Path]) -> list[str]:
    """Hidden temporary or old results folders beside any of the projects."""
    return [e.name for p in paths for e in p.parent.iterdir() if e.name.startswith(".")]


def test_batch_reports_a_broken_project_and_finishes_the_others(sequence, tmp_path, capsys):
    paths = _projects(sequence, tmp_path, 4, n_frames=5)
    (paths[2].parent / "frames" / "IMG_3.tif").unlink()
    code = main(["batch", *map(str, paths), "--workers", "2", "--quiet"])
    out = capsys.readouterr().out
    assert code == 1
    lines = out.splitlines()
    assert lines[0].split() == ["project", "frames", "markers", "nu0", "status"]
    rows = {line.split()[0]: line.split(maxsplit=4)[1:] for line in lines[1:5]}
    assert list(rows) == ["test1/p.json", "test2/p.json", "test3/p.json", "test4/p.json"]
    for name in ("test1/p.json", "test2/p.json", "test4/p.json"):
        frames, markers, nu0, status = rows[name]
        assert (frames, markers, status) == ("5", "180", "ok")
        assert abs(float(nu0) - 0.25) < NU0_TOL, nu0
    assert rows["test3/p.json"][:3] == ["-", "-", "-"]
    assert rows["test3/p.json"][3].startswith("FAILED: frame IMG_3.tif listed in p.json not found")
    assert lines[5].startswith("3 of 4 projects done, 1 failed (")
    for p in (paths[0], paths[1], paths[3]):
        clean = p.parent / "clean"
        run_project(p, clean)
        assert_same_results(results_dir(p), clean)
    assert not results_dir(paths[2]).exists() and _leftovers(paths) == []
    # Again: the finished ones are current and skipped, the broken one fails again.
    assert main(["batch", *map(str, paths), "--workers", "2", "--quiet"]) == 1
    out = capsys.readouterr().out
    assert out.count("results up to date, not rerun") == 3 and out.count("FAILED") == 1


def test_batch_on_a_local_cluster_of_two_workers(sequence, tmp_path, capsys):
    """Six projects on an existing scheduler (``--scheduler``) with two worker processes."""
    from dask.distributed import Client, LocalCluster, get_task_stream

    paths = _projects(sequence, tmp_path, 6, n_frames=5)
    with (
        LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.CRITICAL,
        ) as cluster,
        Client(cluster) as client,
    ):
        client.wait_for_workers(2, timeout=60)
        workers = set(client.scheduler_info()["workers"])
        assert len(workers) == 2, workers
        t0 = time.perf_counter()
        with get_task_stream(client) as stream:
            code = main(["batch", *map(str, paths), "--scheduler", cluster.scheduler_address])
        seconds = time.perf_counter() - t0
    out, err = capsys.readouterr()
    assert code == 0, out + err
    # Each project was one task; both workers took some of them.
    tasks = [t for t in stream.data if str(t["key"]).startswith("paperstrain-")]
    assert len(tasks) == 6, tasks
    assert {t["worker"] for t in tasks} == workers, tasks
    assert "batch: 100%" in err and "6/6" in err, err  # the progress bar, on stderr
    lines = out.splitlines()
    assert lines[0].split() == ["project", "frames", "markers", "nu0", "status"]
    for line, path in zip(lines[1:7], paths, strict=True):
        name, frames, markers, nu0, status = line.split()
        assert name == f"{path.parent.name}/p.json" and status == "ok"
        assert (frames, markers) == ("5", "180") and abs(float(nu0) - 0.25) < NU0_TOL, nu0
    assert lines[7].startswith("6 of 6 projects done, 0 failed (")
    print(f"batch of 6 projects x 5 frames on 2 workers: {seconds:.1f} s")
    for p in paths:
        clean = tmp_path / "clean" / p.parent.name
        run_project(p, clean)
        assert_same_results(results_dir(p), clean)


def test_batch_options_are_checked(sequence, tmp_path, capsys):
    (path,) = _projects(sequence, tmp_path, 1, n_frames=5)
    cases = [
        (["--scheduler", "tcp://127.0.0.1:1", "--workers", "2"], "give one of the two"),
        (["--scheduler", "tcp://127.0.0.1:1"], "cannot reach the dask scheduler"),
        (["--scheduler", "nonsense://x"], "unknown address scheme"),
    ]
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        for options, message in cases:
            assert main(["batch", str(path), *options]) == 2
            err = capsys.readouterr().err.strip()
            assert len(err.splitlines()) == 1 and message in err, err
    with pytest.raises(SystemExit):
        main(["batch", str(path), "--workers", "0"])
    assert "must be >= 1" in capsys.readouterr().err
    assert not results_dir(path).exists()


def test_batch_refuses_two_projects_writing_one_results_folder(sequence, tmp_path, capsys):
    """Both projects are p.json: under one --out-root their results would overwrite."""
    paths = _projects(sequence, tmp_path, 2, n_frames=5)
    out_root = tmp_path / "all"
    assert main(["batch", *map(str, paths), "--out-root", str(out_root), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "would write the same results folder" in err
    assert str(paths[0]) in err and str(paths[1]) in err
    assert not out_root.exists() and not any(results_dir(p).exists() for p in paths)


def _count_done(paths: list[Path]) -> int:
    return sum((results_dir(p) / "done.json").is_file() for p in paths)


def _batch(paths: list[Path], log: Path) -> subprocess.Popen:
    args = [sys.executable, "-m", "napari_paperstrain.cli", "batch", *map(str, paths)]
    with open(log, "wb") as f:
        # A session of its own, so that one killpg reaches the scheduler and its workers.
        return subprocess.Popen(
            [*args, "--workers", "1"], stdout=f, stderr=subprocess.STDOUT, start_new_session=True
        )


def test_a_killed_batch_resumes_and_gives_the_same_results(sequence, tmp_path):
    paths = _projects(sequence, tmp_path, 4, n_frames=N_FRAMES)
    proc = _batch(paths, tmp_path / "log1.txt")
    deadline = time.monotonic() + 120
    try:
        # One project at a time (one worker). Kill once one is complete, preferably while
        # another is being written (its temporary folder exists), else before the last.
        while proc.poll() is None and time.monotonic() < deadline:
            done = _count_done(paths)
            if (done >= 1 and _leftovers(paths)) or done >= len(paths) - 1:
                break
            time.sleep(0.01)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    done_at_kill = _count_done(paths)
    log = (tmp_path / "log1.txt").read_text()
    assert 1 <= done_at_kill < len(paths), f"{done_at_kill} done when killed; log: {log}"
    mid_write = [n for n in _leftovers(paths) if n.endswith(".tmp")]
    print(f"killed with {done_at_kill} projects done, being written: {mid_write}")
    clean = {}
    for p in paths:
        clean[p] = tmp_path / "clean" / p.parent.name
        run_project(p, clean[p])
    # Right after the kill: a results folder under its name is whole and equals a clean
    # run's; whatever was half-written sits in a hidden temporary folder beside it.
    finished = [p for p in paths if results_dir(p).exists()]
    assert len(finished) == done_at_kill
    kept = {}
    for p in finished:
        assert sorted(os.listdir(results_dir(p))) == sorted({*RESULT_FILES, MARKER_FILE})
        assert read_done(results_dir(p)) is not None  # every file there at its full size
        assert_same_results(results_dir(p), clean[p])
        kept[p] = (results_dir(p) / "done.json").stat().st_ino
    time.sleep(0.5)  # the worker processes die with the group, give the kernel a moment
    proc = _batch(paths, tmp_path / "log2.txt")
    try:
        assert proc.wait(timeout=180) == 0, (tmp_path / "log2.txt").read_text()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    log = (tmp_path / "log2.txt").read_text()
    assert log.count("results up to date, not rerun") == done_at_kill
    assert "4 of 4 projects done, 0 failed" in log
    for p in paths:
        assert sorted(os.listdir(results_dir(p))) == sorted({*RESULT_FILES, MARKER_FILE})
        assert_same_results(results_dir(p), clean[p])
    # The projects finished before the kill were skipped, not written again.
    assert {p: (results_dir(p) / "done.json").stat().st_ino for p in finished} == kept
    assert _leftovers(paths) == []
