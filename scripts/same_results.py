"""Same results from two versions of napari-paperstrain: run a fixed set of jobs, then compare.

``run`` runs, with whatever ``napari_paperstrain`` is importable, one ``paperstrain``
command per job (``from napari_paperstrain.cli import main``, in a subprocess of its own),
each into its own folder of OUTDIR: ``--help`` of every command and ``python -m
napari_paperstrain.cli --help``; ``demo``; ``verify`` (and ``verify --image`` of a webcam
photo); ``analyze`` of the demo frames (given and proposed ROI); ``analyze`` of the real
file sets in the shared data: the webcam dot-grid photos (the corner dots of OpenCV's
reference as ``--roi``, the automatic ROI with a lens fitted, a lens from a real
chessboard, the three as one sequence), the asymmetric grid, the painted markers, the
tensile frames and the speckle test (automatic ROI, and ``--roi`` where it finds no grid),
the camera RAW files and the stripped ones; ``analyze`` of the generated rig test of
tests/_rig_lab.py with both plates and its machine log (and with the real Zwick export as
the log); ``run`` of two saved projects (tests/project/test_project.py's demo frames with a
deleted node; the rig test with every rig option). A job's inputs that the package
generates (frames, projects, the rig's log) are written by that package into
``JOB/inputs``, so they are compared too. Each job keeps ``argv.json``, ``stdout.txt``,
``stderr.txt`` and ``exit_status.txt``; a job that fails is recorded so and the others go
on.

``compare`` compares every file of every job byte for byte and prints one line per file:
``same``; ``LEGIT``, different only in what differs between any two runs (absolute paths,
timestamps and files' modification times, elapsed times, the engine version, the commit,
the dates of an ``.npz``'s zip members, a ``done.json`` hash of a file that is itself
``LEGIT``), each named; or ``DIFF`` with what differs: JSON keys, CSV columns and rows,
arrays of ``.npz``, pixels of images, lines of text, and by how much. Its exit status is 0
only when no line is ``DIFF``.

The check of the reorganisation into subpackages (8f0e34a) against the layout before it
(408c2ca), from the root of a worktree of the new layout::

    . /work/venv/bin/activate
    git -C /work/main worktree add /work/wt-old 408c2ca
    PYTHONPATH=/work/wt-old/src python scripts/same_results.py run /tmp/same-old
    PYTHONPATH=$PWD/src python scripts/same_results.py run /tmp/same-new
    python scripts/same_results.py compare /tmp/same-old /tmp/same-new

``run`` takes about 3 minutes on an idle 2-core machine (8 minutes at a load average of
13); ``--data DIR`` names the shared data folder (default ``/work/shared/data``) and
``--only JOB ...`` runs some jobs again into an existing OUTDIR.
"""

from __future__ import annotations

import argparse
import csv
import importlib
import io
import json
import math
import os
import re
import runpy
import shutil
import subprocess
import sys
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

DEFAULT_DATA = Path("/work/shared/data")
WEBCAM = Path("dot_grids") / "circles_7x7_webcam"
TIMEOUT_S = 300  # one job; a hang is recorded as a failure, not waited for

# ---------------------------------------------------------------------------------------
# Jobs: each prepares its inputs (with the importable package) and gives the CLI's argv.
# ---------------------------------------------------------------------------------------


def _import_first(*names: str):
    """The first of the modules ``names`` that imports (the new layout's, then the old's)."""
    for name in names:
        try:
            return importlib.import_module(name)
        except ModuleNotFoundError:
            continue
    raise ModuleNotFoundError(f"none of {names} imports")


def _parameters():
    """``Parameters``: from the engine's package (new layout) or ``engine.params`` (old)."""
    engine = importlib.import_module("napari_paperstrain.engine")
    if hasattr(engine, "Parameters"):
        return engine.Parameters
    return importlib.import_module("napari_paperstrain.engine.params").Parameters


def _write_tiffs(frames, folder: Path, name: str = "IMG_{}.tif") -> Path:
    """Frames in [0, 1] as 16-bit TIFFs, as tests/_frames.py writes them."""
    import numpy as np
    import tifffile

    folder.mkdir(parents=True, exist_ok=True)
    for i, frame in enumerate(frames):
        tifffile.imwrite(folder / name.format(i + 1), np.round(frame * 65535).astype(np.uint16))
    return folder


def _roi(corners) -> str:
    # repr: every digit, so the CLI sees the corners the generator made.
    import numpy as np

    return ",".join(repr(float(v)) for v in np.asarray(corners).ravel())


def _opencv_corners(dat: Path):
    """The four corner centres (row, col) of an OpenCV circle-grid .dat (tests' reading)."""
    import numpy as np

    text = dat.read_text()
    numbers = [float(v) for v in re.findall(r"[-+]?\d+\.\d+e[-+]\d+", text.split("data:")[1])]
    ref = np.array(numbers).reshape(7, 7, 2)[..., ::-1]
    return np.array([ref[0, 0], ref[0, -1], ref[-1, -1], ref[-1, 0]])


def _demo_frames(inputs: Path, n_frames: int | None = None):
    synth = importlib.import_module("napari_paperstrain.engine.synth")
    seq = synth.demo_sequence() if n_frames is None else synth.demo_sequence(n_frames=n_frames)
    return seq, _write_tiffs(seq.frames, inputs / "frames")


def _rig_lab(inputs: Path):
    """tests/_rig_lab.py's generated rig test: frames between two plates and a CSV log."""
    import numpy as np

    sp = _import_first(
        "napari_paperstrain.engine.synth._plates", "napari_paperstrain.engine.synth_plates"
    )
    dt, interval, start, speed, stiffness, n_frames = 1.37, 1.0, 3.0, 0.0125, 900.0, 8
    t = np.arange(n_frames) * interval
    seq = sp.rig_sequence(speed * np.maximum(t + dt - start, 0.0) / 7.0)
    _write_tiffs(seq.frames, inputs / "frames", "IMG_{:03d}.tif")
    mt = np.arange(0.0, 12.0, 0.02)
    cross = speed * np.maximum(mt - start, 0.0)
    rows = [f"{a:.2f},{stiffness * c:.5f},{c:.6f}" for a, c in zip(mt, cross, strict=True)]
    (inputs / "machine.csv").write_text("Time [s],Force [N],Crosshead [mm]\n" + "\n".join(rows))
    return seq


def _rig_flags(seq, log: Path) -> list[str]:
    """tests/project/test_project_machine.py's flags: every plate and log option."""
    import numpy as np

    box = ",".join(f"{v:.1f}" for v in seq.fixed_region)
    vertices = np.array(seq.moving_region)[[0, 1, 0, 3, 2, 3, 2, 1]]
    return [
        "--fixed-plate", box, "--moving-plate", ",".join(f"{v:.1f}" for v in vertices),
        "--plate-pattern", "3,7", "--plate-motion", "similarity", "--plate-square-mm", "0.67",
        "--machine-log", str(log), "--log-columns", "Time,1,Crosshead",
        "--frame-interval", "1.0", "--width-mm", "15", "--thickness-mm", "0.1",
        "--clamp-length-mm", "7", "--local-node", "3,4",
    ]  # fmt: skip


def _rig_grid(seq) -> list[str]:
    return [
        "--roi",
        _roi(seq.corners),
        "--res",
        repr(float(seq.spec.res_px_per_mm)),
        "--dot-mm",
        repr(float(seq.spec.dot_mm)),
    ]


def job_demo(job: Path, data: Path) -> list[str]:
    return ["demo", "--out", str(job / "out"), "--quiet"]


def job_verify(job: Path, data: Path) -> list[str]:
    return ["verify", "--out", str(job / "out")]  # verify has no --quiet (no progress bar)


def job_analyze_demo(job: Path, data: Path) -> list[str]:
    seq, frames = _demo_frames(job / "inputs")
    return [
        "analyze",
        str(frames),
        "--roi",
        _roi(seq.corners),
        "--out",
        str(job / "out"),
        "--quiet",
    ]


def job_analyze_demo_proposed_roi(job: Path, data: Path) -> list[str]:
    _, frames = _demo_frames(job / "inputs")
    return [
        "analyze",
        str(frames),
        "--geometry",
        "projective",
        "--out",
        str(job / "out"),
        "--quiet",
    ]


def _webcam_roi(index: int) -> Callable[[Path, Path], list[str]]:
    def job(job: Path, data: Path) -> list[str]:
        photo = data / WEBCAM / f"circles{index}.png"
        roi = _roi(_opencv_corners(data / WEBCAM / f"circles_corners{index}.dat"))
        return [
            "analyze",
            str(photo),
            "--roi",
            roi,
            "--base-m",
            "1",
            "--out",
            str(job / "out"),
            "--quiet",
        ]

    return job


def job_webcam5_projective_lens(job: Path, data: Path) -> list[str]:
    photo = data / WEBCAM / "circles5.png"
    return [
        "analyze",
        str(photo),
        "--geometry",
        "projective",
        "--lens-distortion",
        "--base-m",
        "1",
        "--out",
        str(job / "out"),
        "--quiet",
    ]


def job_webcam5_lens_from_chessboard(job: Path, data: Path) -> list[str]:
    """The webcam photo with the lens calibrated on a real 640 x 480 chessboard photo."""
    photo = data / WEBCAM / "circles5.png"
    board = data / "chessboards" / "chess_9x6" / "left12.jpg"
    return [
        "analyze", str(photo), "--geometry", "projective", "--lens-from", str(board),
        "--base-m", "1", "--out", str(job / "out"), "--quiet",
    ]  # fmt: skip


def job_verify_image(job: Path, data: Path) -> list[str]:
    """``verify --image``: a real dot-grid photo moved instead of a generated paper."""
    photo = data / WEBCAM / "circles1.png"
    roi = _roi(_opencv_corners(data / WEBCAM / "circles_corners1.dat"))
    return [
        "verify", "--image", str(photo), "--roi", roi, "--frames", "2", "--out", str(job / "out"),
    ]  # fmt: skip


def _analyze_files(*parts: str, extra: tuple[str, ...] = ()) -> Callable[[Path, Path], list[str]]:
    """``analyze`` of real files (a glob below the data folder), automatic ROI."""

    def job(job: Path, data: Path) -> list[str]:
        folder = data / Path(*parts[:-1])
        files = sorted(str(p) for p in folder.glob(parts[-1]))
        if not files:
            raise FileNotFoundError(f"no {parts[-1]} in {folder}")
        return ["analyze", *files, *extra, "--out", str(job / "out"), "--quiet"]

    return job


def job_rig_lab(job: Path, data: Path) -> list[str]:
    inputs = job / "inputs"
    seq = _rig_lab(inputs)
    flags = _rig_flags(seq, inputs / "machine.csv")
    return [
        "analyze",
        str(inputs / "frames"),
        *_rig_grid(seq),
        *flags,
        "--out",
        str(job / "out"),
        "--quiet",
    ]


def job_rig_lab_zwick_log(job: Path, data: Path) -> list[str]:
    """The rig test's frames and plates with a real testXpert export as the machine log."""
    seq = _rig_lab(job / "inputs")
    zwick = data / "testing_machine" / "zwick_mts_instron" / "example_zwick_testxpert_film.csv"
    box = ",".join(f"{v:.1f}" for v in seq.fixed_region)
    moving = ",".join(f"{v:.1f}" for v in seq.moving_region)
    flags = ["--fixed-plate", box, "--moving-plate", moving, "--plate-pattern", "3,7"]
    flags += ["--machine-log", str(zwick), "--frame-interval", "1.0"]
    return [
        "analyze",
        str(job / "inputs" / "frames"),
        *_rig_grid(seq),
        *flags,
        "--out",
        str(job / "out"),
        "--quiet",
    ]


def job_project_run(job: Path, data: Path) -> list[str]:
    """tests/project/test_project.py's project: 5 demo frames, one node deleted."""
    grid = importlib.import_module("napari_paperstrain.engine.grid")
    project = importlib.import_module("napari_paperstrain.project")
    inputs = job / "inputs"
    seq, frames = _demo_frames(inputs, n_frames=5)
    params = _parameters()(dot_mm=0.25, base_m=2, min_strain_fraction=0.25)
    corrections = grid.Corrections(deleted=((3, 4),))
    p = project.new_project(frames, seq.corners, params, corrections, inputs / "test.json")
    path = project.save_project(p).path
    return ["run", str(path), "--quiet"]


def job_project_rig_run(job: Path, data: Path) -> list[str]:
    """tests/project/test_project_machine.py's rig project: plates, log, sizes."""
    cli = importlib.import_module("napari_paperstrain.cli")
    project = importlib.import_module("napari_paperstrain.project")
    flags_module = cli if hasattr(cli, "rig_options") else "napari_paperstrain._machine_flags"
    if isinstance(flags_module, str):
        flags_module = importlib.import_module(flags_module)
    inputs = job / "inputs"
    seq = _rig_lab(inputs)
    flags = _rig_flags(seq, inputs / "machine.csv")[:-2]  # a project holds no --local-node
    args = cli.build_parser().parse_args(["analyze", "x", "--out", "x", *flags])
    record = project.rig_record(flags_module.rig_options(args), inputs)
    params = _parameters()(res_px_per_mm=seq.spec.res_px_per_mm, dot_mm=seq.spec.dot_mm)
    p = project.new_project(
        inputs / "frames", seq.corners, params, None, inputs / "p.json", rig=record
    )
    return ["run", str(project.save_project(p).path), "--quiet"]


DOGBONE_ROI = "600,320,600,520,1500,520,1500,320"  # ut_*.tif are 2050 x 871
OHT_ROI = "100,40,100,240,800,240,800,40"  # oht_cfrp_*.bmp are 900 x 280
RAW_BROKEN = ("CanonRaw.cr2", "CanonRaw.cr3", "CanonRaw.crw", "DNG.dng", "Nikon.nef")


def _help(*command: str) -> Callable[[Path, Path], list[str]]:
    """A command's ``--help``: its flags and their defaults, the CLI's contract."""
    return lambda job, data: [*command, "--help"]


JOBS: dict[str, Callable[[Path, Path], list[str]]] = {
    **{f"help_{c}": _help(c) for c in ("analyze", "demo", "verify", "run", "batch")},
    # The package run as a program, as ``python -m napari_paperstrain.cli --help``.
    "python_m_cli_help": lambda job, data: ["-m", "napari_paperstrain.cli", "--help"],
    "demo": job_demo,
    "verify": job_verify,
    "analyze_demo": job_analyze_demo,
    "analyze_demo_proposed_roi": job_analyze_demo_proposed_roi,
    **{f"webcam_circles{i}_roi": _webcam_roi(i) for i in (1, 5, 13)},
    "webcam_circles5_projective_lens": job_webcam5_projective_lens,
    "webcam_circles5_lens_from_chessboard": job_webcam5_lens_from_chessboard,
    "verify_image_circles1": job_verify_image,
    "webcam_sequence_1_5_13": _analyze_files(
        *WEBCAM.parts, "circles*.png", extra=("--base-m", "1")
    ),
    "asymmetric_4x11_left": _analyze_files("dot_grids", "asymmetric_4x11", "left*.jpg"),
    "painted_markers": _analyze_files("dot_grids", "painted_markers", "ve_markers.tif"),
    "tensile_gfrp_canon_dslr": _analyze_files("tensile", "gfrp_canon_dslr", "IMG_*.JPG"),
    "tensile_dogbone_speckle": _analyze_files("tensile", "dogbone_speckle", "ut_*.tif"),
    # The gauge section by hand where no grid is found (row, col of four corners).
    "tensile_dogbone_speckle_roi": _analyze_files(
        "tensile", "dogbone_speckle", "ut_*.tif", extra=("--roi", DOGBONE_ROI)
    ),
    "speckle_oht_cfrp": _analyze_files("speckle", "oht_cfrp_*.bmp"),
    "speckle_oht_cfrp_roi": _analyze_files("speckle", "oht_cfrp_*.bmp", extra=("--roi", OHT_ROI)),
    "raw_kodak_dc50": _analyze_files("raw", "RAW_KODAK_DC50.KDC"),
    "raw_canon_d30": _analyze_files("raw", "RAW_CANON_D30_SRGB.CRW"),
    "raw_blackmagic_dng": _analyze_files("raw", "imageio_Blackmagic.dng"),
    **{
        f"raw_broken_{n.replace('.', '_')}": _analyze_files("raw", "broken", n) for n in RAW_BROKEN
    },
    "rig_lab": job_rig_lab,
    "rig_lab_zwick_log": job_rig_lab_zwick_log,
    "project_run": job_project_run,
    "project_rig_run": job_project_rig_run,
}


def _worker(name: str, job: Path, data: Path) -> int:
    """One job, in its own process: prepare, then the CLI in-process (``main(argv)``)."""
    argv = JOBS[name](job, data)
    (job / "argv.json").write_text(json.dumps(argv, indent=1) + "\n")
    try:
        if argv[0] == "-m":
            sys.argv = [argv[1], *argv[2:]]
            runpy.run_module(argv[1], run_name="__main__", alter_sys=True)
            return 0
        from napari_paperstrain.cli import main

        return main(argv)
    except SystemExit as stop:  # --help, and argparse's errors
        return stop.code if isinstance(stop.code, int) else 1


def cmd_run(out: Path, data: Path, only: list[str] | None) -> int:
    import napari_paperstrain

    names = only or list(JOBS)
    unknown = sorted(set(names) - set(JOBS))
    if unknown:
        print(f"same_results run: no job {', '.join(unknown)}; jobs: {', '.join(JOBS)}")
        return 2
    out = out.absolute()
    out.mkdir(parents=True, exist_ok=True)
    src = Path(napari_paperstrain.__file__).resolve().parents[1]
    meta = {
        "package_file": str(Path(napari_paperstrain.__file__).resolve()),
        "package_root": str(src),
        "outdir": str(out),
        "commit": _git_commit(src),
        "python": sys.version.split()[0],
        "seconds": {},
        "exit_status": {},
    }
    previous = out / "run.json"
    if only and previous.exists():  # some jobs again: the others' records stay
        old = json.loads(previous.read_text())
        meta["seconds"] = old.get("seconds", {})
        meta["exit_status"] = old.get("exit_status", {})
    print(f"napari_paperstrain from {meta['package_file']} ({meta['commit']})")
    for name in names:
        job = out / name
        if job.exists():
            shutil.rmtree(job)
        job.mkdir()
        t0 = time.perf_counter()
        with open(job / "stdout.txt", "wb") as so, open(job / "stderr.txt", "wb") as se:
            try:
                rc = subprocess.run(
                    [
                        sys.executable,
                        str(Path(__file__).resolve()),
                        "_job",
                        name,
                        str(job),
                        str(data),
                    ],
                    stdout=so,
                    stderr=se,
                    cwd=job,
                    env={**os.environ, "COLUMNS": "100"},  # argparse's help width
                    timeout=TIMEOUT_S,
                ).returncode
            except subprocess.TimeoutExpired:
                rc = "timeout"
                se.write(f"same_results: killed after {TIMEOUT_S} s\n".encode())
        seconds = time.perf_counter() - t0
        (job / "exit_status.txt").write_text(f"{rc}\n")
        meta["seconds"][name] = round(seconds, 2)
        meta["exit_status"][name] = rc
        last = (job / "stderr.txt").read_text(errors="replace").strip().splitlines()
        note = f"  {last[-1][:110]}" if rc != 0 and last else ""
        print(f"{name:34s} exit {rc!s:7s} {seconds:6.1f} s{note}", flush=True)
    (out / "run.json").write_text(json.dumps(meta, indent=1) + "\n")
    print(f"total {sum(meta['seconds'].values()):.0f} s; results in {out}")
    return 0


def _git_commit(src: Path) -> str:
    try:
        done = subprocess.run(
            ["git", "-C", str(src), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        )
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return done.stdout.strip()


# ---------------------------------------------------------------------------------------
# Compare
# ---------------------------------------------------------------------------------------

#: JSON keys whose values differ between any two runs, whatever the code.
LEGIT_KEYS = {
    "engine_version": "the engine version",
    "created": "a timestamp",
    "modified": "a timestamp",
    "seconds": "elapsed times",
    "package_file": "where the package is",
    "package_root": "where the package is",
    "outdir": "the output folder",
    "commit": "the package's commit",
    "mtime": "a file's modification time",
    "finished": "a timestamp",
}
ISO_TIME = re.compile(r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d")
ELAPSED = re.compile(r"\b(in|after) \d+(\.\d+)? s\b")


@dataclass
class Roots:
    """The strings that name where each run was: replaced before a comparison."""

    pairs: list[tuple[str, str]]

    def norm(self, text: str, side: int) -> str:
        for pair, tag in zip(self.pairs, ("<OUTDIR>", "<SRC>"), strict=False):
            if pair[side]:
                text = text.replace(pair[side], tag)
        return text


@dataclass
class Verdict:
    kind: str  # "same", "LEGIT" or "DIFF"
    why: str = ""


def _num(text: str) -> float | None:
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def _fmt_delta(a: float, b: float) -> str:
    if math.isnan(a) or math.isnan(b):
        return f"{a!r} vs {b!r}"
    d = abs(b - a)
    scale = max(abs(a), abs(b))
    rel = f", rel {d / scale:.2g}" if scale else ""
    return f"max |d| {d:.3g}{rel}"


def _json_diff(a, b, where: str, roots: Roots, real: list[str], legit: list[str]) -> None:
    """Append to ``real`` and ``legit`` each difference of JSON values ``a`` and ``b``."""
    key = where.rsplit(".", 1)[-1].split("[")[0]
    if a == b:
        return
    if key in LEGIT_KEYS:
        legit.append(f"{where} ({LEGIT_KEYS[key]})")
    elif isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b), key=str):
            w = f"{where}.{k}" if where else str(k)
            if k in a and k in b:
                _json_diff(a[k], b[k], w, roots, real, legit)
            else:
                real.append(f"{w} only in {'A' if k in a else 'B'}")
    elif isinstance(a, list) and isinstance(b, list):
        _json_list_diff(a, b, where, roots, real, legit)
    elif isinstance(a, str) and isinstance(b, str):
        _json_text_diff(a, b, where, roots, real, legit)
    elif _is_number(a) and _is_number(b):
        real.append(f"{where}: {a!r} vs {b!r} ({_fmt_delta(a, b)})")
    else:
        real.append(f"{where}: {str(a)[:60]!r} vs {str(b)[:60]!r}")


def _is_number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _json_text_diff(a: str, b: str, where: str, roots: Roots, real, legit) -> None:
    if roots.norm(a, 0) == roots.norm(b, 1):
        legit.append(f"{where} (an absolute path)")
    elif ISO_TIME.match(a) and ISO_TIME.match(b):
        legit.append(f"{where} (a timestamp)")
    else:
        real.append(f"{where}: {a[:60]!r} vs {b[:60]!r}")


def _json_list_diff(a: list, b: list, where: str, roots: Roots, real, legit) -> None:
    if len(a) != len(b):
        real.append(f"{where}: {len(a)} vs {len(b)} items")
    elif all(_is_number(x) for x in a + b):
        worst = max(range(len(a)), key=lambda i: abs(b[i] - a[i]) if a[i] != b[i] else -1)
        n = sum(x != y for x, y in zip(a, b, strict=True))
        real.append(f"{where}: {n} of {len(a)} values, {_fmt_delta(a[worst], b[worst])}")
    else:
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _json_diff(x, y, f"{where}[{i}]", roots, real, legit)


def _compare_json(pa: Path, pb: Path, roots: Roots) -> Verdict:
    try:
        a, b = (json.loads(p.read_text()) for p in (pa, pb))
    except (ValueError, UnicodeDecodeError) as exc:
        return Verdict("DIFF", f"bytes differ, not JSON ({exc})")
    real: list[str] = []
    legit: list[str] = []
    _json_diff(a, b, "", roots, real, legit)
    real = [x for x in real if not _hash_of_legit_file(x, pa, pb, roots, legit)]
    if real:
        return Verdict("DIFF", "; ".join(real + [f"(legit: {x})" for x in legit]))
    if legit:
        return Verdict("LEGIT", "; ".join(legit))
    return Verdict("LEGIT", "same values, different text (key order or spacing)")


def _hash_of_legit_file(note: str, pa: Path, pb: Path, roots: Roots, legit: list[str]) -> bool:
    """A done.json's hash or size of a file beside it that differs only in run fields."""
    where = note.split(":", 1)[0]
    section, _, name = where.partition(".")
    if section not in ("sha256", "files") or not name:
        return False
    fa, fb = pa.parent / name, pb.parent / name
    if not (fa.is_file() and fb.is_file()) or compare_file(fa, fb, roots).kind != "LEGIT":
        return False
    legit.append(f"{where} (of {name}, which differs only in run fields)")
    return True


def _compare_csv(pa: Path, pb: Path, roots: Roots) -> Verdict:
    def rows(p: Path, side: int):
        text = p.read_bytes().decode("utf-8", errors="replace")
        return list(csv.reader(io.StringIO(roots.norm(text, side))))

    a, b = rows(pa, 0), rows(pb, 1)
    if a == b:
        return Verdict("LEGIT", "only absolute paths differ")
    if not a or not b:
        return Verdict("DIFF", f"{len(a)} vs {len(b)} rows")
    head_a, head_b = a[0], b[0]
    notes: list[str] = []
    if head_a != head_b:
        notes.append(
            f"header: only in A {[c for c in head_a if c not in head_b]}, "
            f"only in B {[c for c in head_b if c not in head_a]}"
            + (", order differs" if set(head_a) == set(head_b) else "")
        )
    if len(a) != len(b):
        notes.append(f"{len(a) - 1} vs {len(b) - 1} data rows")
    for col in [c for c in head_a if c in head_b]:
        note = _column_diff(a, b, head_a.index(col), head_b.index(col))
        if note:
            notes.append(f"column {col}: {note}")
    return Verdict("DIFF", "; ".join(notes) or "bytes differ (quoting or line ends)")


def _column_diff(a: list[list[str]], b: list[list[str]], ia: int, ib: int) -> str:
    """How column ``ia`` of rows ``a`` differs from column ``ib`` of ``b`` ('' if not)."""
    n, worst, first = 0, None, None
    for r, (ra, rb) in enumerate(zip(a[1:], b[1:], strict=False)):
        va = ra[ia] if ia < len(ra) else None
        vb = rb[ib] if ib < len(rb) else None
        if va == vb:
            continue
        n += 1
        first = r if first is None else first
        fa, fb = _num(va), _num(vb)
        if fa is not None and fb is not None and not (math.isnan(fa) and math.isnan(fb)):
            if worst is None or abs(fb - fa) > abs(worst[1] - worst[0]):
                worst = (fa, fb)
    if not n:
        return ""
    how = f", {_fmt_delta(*worst)}" if worst else ""
    return f"{n} rows (first data row {first}){how}"


def _compare_text(pa: Path, pb: Path, roots: Roots) -> Verdict:
    a = pa.read_text(errors="replace").splitlines()
    b = pb.read_text(errors="replace").splitlines()
    na = [ELAPSED.sub(r"\1 <T> s", roots.norm(x, 0)) for x in a]
    nb = [ELAPSED.sub(r"\1 <T> s", roots.norm(x, 1)) for x in b]
    if na == nb:
        kinds = set()
        for x, y in zip(a, b, strict=True):
            if x != y:
                same_paths = roots.norm(x, 0) == roots.norm(y, 1)
                kinds.add("absolute paths" if same_paths else "elapsed times")
        return Verdict("LEGIT", " and ".join(sorted(kinds)) or "line ends")
    lines = [i for i in range(max(len(na), len(nb))) if i >= len(na) or i >= len(nb)]
    lines += [i for i, (x, y) in enumerate(zip(na, nb, strict=False)) if x != y]
    i = min(lines)
    show_a = na[i][:100] if i < len(na) else "<none>"
    show_b = nb[i][:100] if i < len(nb) else "<none>"
    return Verdict(
        "DIFF",
        f"{len(set(lines))} lines differ ({len(a)} vs {len(b)} lines); first, line "
        f"{i + 1}: A {show_a!r} | B {show_b!r}",
    )


def _compare_npz(pa: Path, pb: Path) -> Verdict:
    import numpy as np

    with np.load(pa, allow_pickle=False) as a, np.load(pb, allow_pickle=False) as b:
        notes = []
        if set(a.files) != set(b.files):
            notes.append(
                f"arrays only in A {sorted(set(a.files) - set(b.files))}, "
                f"only in B {sorted(set(b.files) - set(a.files))}"
            )
        for k in sorted(set(a.files) & set(b.files)):
            x, y = a[k], b[k]
            if x.shape != y.shape or x.dtype != y.dtype:
                notes.append(f"{k}: {x.dtype}{x.shape} vs {y.dtype}{y.shape}")
            elif not np.array_equal(x, y, equal_nan=x.dtype.kind in "fc"):
                if x.dtype.kind in "fciu":
                    d = np.abs(x.astype(float) - y.astype(float))
                    d = d[np.isfinite(d)]
                    n = int((x != y).sum() - (np.isnan(x) & np.isnan(y)).sum())
                    worst = f", max |d| {d.max():.3g}" if d.size else ""
                    notes.append(f"{k}: {n} of {x.size} values{worst}")
                else:
                    notes.append(f"{k}: {int((x != y).sum())} of {x.size} values")
    if notes:
        return Verdict("DIFF", "; ".join(notes))
    with zipfile.ZipFile(pa) as za, zipfile.ZipFile(pb) as zb:
        ia, ib = za.infolist(), zb.infolist()
        # Equal but for the members' dates: the moment of writing, not what was written.
        layout = [[(i.filename, i.compress_type, i.CRC, i.file_size) for i in z] for z in (ia, ib)]
    if layout[0] == layout[1]:
        return Verdict("LEGIT", "every array equal; the zip members' dates (a timestamp)")
    return Verdict("DIFF", "every array equal, but the container differs (compression or order)")


def _compare_image(pa: Path, pb: Path) -> Verdict:
    import numpy as np

    if pa.suffix.lower() in (".tif", ".tiff"):
        import tifffile

        x, y = tifffile.imread(pa), tifffile.imread(pb)
    else:
        from PIL import Image

        x, y = np.asarray(Image.open(pa)), np.asarray(Image.open(pb))
    if x.shape != y.shape:
        return Verdict("DIFF", f"image {x.shape} vs {y.shape}")
    if not np.array_equal(x, y):
        d = np.abs(x.astype(float) - y.astype(float))
        return Verdict("DIFF", f"pixels: {int((d > 0).sum())} of {d.size} differ, max {d.max()}")
    return Verdict("DIFF", "same pixels, different file (metadata)")


def compare_file(pa: Path, pb: Path, roots: Roots) -> Verdict:
    if pa.read_bytes() == pb.read_bytes():
        return Verdict("same")
    suffix = pa.suffix.lower()
    if suffix == ".json":
        return _compare_json(pa, pb, roots)
    if suffix == ".csv":
        return _compare_csv(pa, pb, roots)
    if suffix == ".npz":
        return _compare_npz(pa, pb)
    if suffix in (".png", ".tif", ".tiff"):
        return _compare_image(pa, pb)
    if suffix in (".txt", ".log", ""):
        return _compare_text(pa, pb, roots)
    return Verdict("DIFF", f"bytes differ ({pa.stat().st_size} vs {pb.stat().st_size} bytes)")


def cmd_compare(a: Path, b: Path) -> int:
    meta = [json.loads((d / "run.json").read_text()) for d in (a, b)]
    roots = Roots(
        [
            (meta[0]["outdir"], meta[1]["outdir"]),
            (meta[0]["package_root"], meta[1]["package_root"]),
        ]
    )
    print(f"A {a}: {meta[0]['package_file']} ({meta[0]['commit']})")
    print(f"B {b}: {meta[1]['package_file']} ({meta[1]['commit']})")
    files = sorted(
        {p.relative_to(d).as_posix() for d in (a, b) for p in d.rglob("*") if p.is_file()}
    )
    counts = {"same": 0, "LEGIT": 0, "DIFF": 0}
    for rel in files:
        pa, pb = a / rel, b / rel
        if not pa.exists() or not pb.exists():
            v = Verdict("DIFF", f"only in {'B' if not pa.exists() else 'A'}")
        elif rel == "run.json" and pa.read_bytes() != pb.read_bytes():
            v = _compare_json(pa, pb, roots)
        else:
            try:
                v = compare_file(pa, pb, roots)
            except Exception as exc:  # a file that cannot be read is a difference itself
                v = Verdict("DIFF", f"bytes differ and unreadable: {type(exc).__name__}: {exc}")
        counts[v.kind] += 1
        print(f"{v.kind:5s} {rel}" + (f": {v.why}" if v.why else ""))
    print(
        f"{len(files)} files: {counts['same']} same, {counts['LEGIT']} differ only in run "
        f"fields, {counts['DIFF']} differ"
    )
    return 0 if counts["DIFF"] == 0 else 1


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True, metavar="{run,compare}")
    r = sub.add_parser("run", help="run every job into OUTDIR/<job>")
    r.add_argument("outdir", type=Path)
    r.add_argument("--data", type=Path, default=DEFAULT_DATA, help=f"({DEFAULT_DATA})")
    r.add_argument("--only", nargs="+", metavar="JOB", help="only these jobs")
    c = sub.add_parser("compare", help="compare two run folders file by file")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    w = sub.add_parser("_job", help=argparse.SUPPRESS)
    w.add_argument("name")
    w.add_argument("job", type=Path)
    w.add_argument("data", type=Path)
    args = p.parse_args(argv)
    if args.command == "run":
        return cmd_run(args.outdir, args.data.absolute(), args.only)
    if args.command == "compare":
        return cmd_compare(args.a, args.b)
    return _worker(args.name, args.job, args.data)


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    sys.exit(main())
