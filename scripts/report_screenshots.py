"""Screenshots of a gonio report in headless Chromium, at a phone's width and a desktop's.

    python scripts/report_screenshots.py REPORT.html [--out DIR] [--height PX]

Needs Debian's ``chromium`` package (``apt-get install chromium``). Writes
``DIR/<report>_phone.png`` (390 px wide) and ``_desktop.png`` (1280 px), the
top ``--height`` px of the page. Headless Chromium lays a page out at least
500 px wide whatever the window, so the phone's page is shown in a 390 px
frame of a wider window, and the shot cut to the frame.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import tempfile
from pathlib import Path

from PIL import Image

WIDTHS = {"phone": 390, "desktop": 1280}
SMALLEST_WINDOW = 500  # px: headless Chromium's narrowest layout


def shoot(browser: str, page: Path, shot: Path, width: int, height: int) -> None:
    """``page`` laid out ``width`` px wide, its top ``height`` px saved to ``shot``."""
    with tempfile.TemporaryDirectory() as tmp:
        target = page.resolve().as_uri()
        if width < SMALLEST_WINDOW:  # a frame of the width asked
            host = Path(tmp) / "frame.html"
            host.write_text(
                "<!DOCTYPE html><html><body style='margin:0'>"
                f"<iframe src='{target}' style='border:0;width:{width}px;height:{height}px'></iframe></body></html>"
            )
            target = host.as_uri()
        subprocess.run(
            [
                browser,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--hide-scrollbars",
                "--allow-file-access-from-files",
                f"--screenshot={shot}",
                f"--window-size={max(width, SMALLEST_WINDOW)},{height}",
                target,
            ],
            check=True,
            capture_output=True,
            timeout=120,
        )
    if width < SMALLEST_WINDOW:
        Image.open(shot).crop((0, 0, width, height)).save(shot)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("report", type=Path)
    parser.add_argument("--out", type=Path, default=Path("outputs/studies"))
    parser.add_argument("--height", type=int, default=2400, help="window height in px: what of the page is shot")
    args = parser.parse_args()
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        raise SystemExit("no chromium on this machine: apt-get install chromium")
    args.out.mkdir(parents=True, exist_ok=True)
    for name, width in WIDTHS.items():
        shot = args.out / f"{args.report.stem}_{name}.png"
        shoot(browser, args.report, shot, width, args.height)
        print(f"wrote {shot}")


if __name__ == "__main__":
    main()
