"""Open an HTML report in a real headless browser: screenshot it and check every figure.

    python scripts/report_screenshot.py REPORT.html [--png OUT.png] [--expect N]

Runs Chromium twice (Debian: ``apt-get install -y chromium``): ``--screenshot`` for a PNG of
the page, ``--dump-dom`` for the page as the browser built it. From the DOM it counts the
``<img>`` elements and those whose ``src`` holds non-empty base64 PNG data, and reads the
report's ``data-figures-decoded`` (set by the page's script, once loaded, to the number of
images the browser decoded to a non-zero size). Prints one line per check; the exit status
is 1 when any image is missing, empty or not decoded, or when ``--expect`` is not met.
"""

from __future__ import annotations

import argparse
import base64
import binascii
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

_IMG = re.compile(r"<img\b[^>]*>")
_SRC = re.compile(r'src="data:image/png;base64,([A-Za-z0-9+/=]*)"')
_DECODED = re.compile(r'data-figures-decoded="(\d+)"')


def chromium() -> str:
    """The browser's executable, or exit with the line that installs it."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if path := shutil.which(name):
            return path
    sys.exit("report_screenshot: no chromium found; install it: apt-get install -y chromium")


def _browser(url: str, *flags: str) -> str:
    # --no-sandbox: CI runs as root, where Chromium's sandbox refuses to start. A throwaway
    # profile, so that no state is shared with (or left for) another run.
    with tempfile.TemporaryDirectory() as profile:
        cmd = [
            chromium(),
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            f"--user-data-dir={profile}",
            "--virtual-time-budget=5000",
            *flags,
            url,
        ]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    if done.returncode != 0:
        sys.exit(f"report_screenshot: chromium failed ({done.returncode}): {done.stderr[-300:]}")
    return done.stdout


def _is_png(data: str) -> bool:
    try:
        return base64.b64decode(data, validate=True)[:8] == b"\x89PNG\r\n\x1a\n"
    except binascii.Error:
        return False


def check(report: Path, png: Path | None, expect: int | None) -> list[str]:
    """The problems found (empty: all figures present and decoded)."""
    if not report.is_file():
        sys.exit(f"report_screenshot: {report} not found; give an HTML report")
    url = report.resolve().as_uri()
    problems = []
    if png is not None:
        png.unlink(missing_ok=True)
        _browser(url, f"--screenshot={png.resolve()}", "--window-size=1280,3000")
        if png.is_file():
            print(f"screenshot {png} ({png.stat().st_size} bytes)")
        else:
            problems.append(f"chromium wrote no screenshot {png}")
    dom = _browser(url, "--dump-dom")
    images = _IMG.findall(dom)
    data = [m.group(1) for img in images if (m := _SRC.search(img))]
    png_ok = sum(_is_png(d) for d in data)
    decoded = _DECODED.search(dom)
    n_decoded = int(decoded.group(1)) if decoded else -1
    print(
        f"images {len(images)}, with base64 PNG data {png_ok}, decoded by the browser "
        f"{n_decoded if decoded else 'unknown (no data-figures-decoded)'}"
    )
    if not images:
        problems.append("no <img> in the page")
    if png_ok != len(images):
        problems.append(f"{len(images) - png_ok} images without base64 PNG data")
    if n_decoded != len(images):
        problems.append(f"the browser decoded {n_decoded} of {len(images)} images")
    if expect is not None and len(images) != expect:
        problems.append(f"{len(images)} images, expected {expect}")
    return problems


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("report", type=Path, help="an HTML report (paperstrain report/programme)")
    p.add_argument("--png", type=Path, default=None, help="also save a screenshot here")
    p.add_argument("--expect", type=int, default=None, help="the number of figures expected")
    args = p.parse_args(argv)
    problems = check(args.report, args.png, args.expect)
    for line in problems:
        print(f"report_screenshot: {line}")
    print("ok" if not problems else "FAILED")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
