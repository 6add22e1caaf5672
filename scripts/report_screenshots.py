"""Screenshots of a gonio report in headless Chromium, at a phone's width and a desktop's.

    python scripts/report_screenshots.py REPORT.html [--out DIR]

Needs Debian's ``chromium`` package (``apt-get install chromium``). Writes
``DIR/<report>_phone.png`` (390 px wide) and ``_desktop.png`` (1280 px).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
from pathlib import Path

WIDTHS = {"phone": 390, "desktop": 1280}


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
        subprocess.run(
            [
                browser,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--hide-scrollbars",
                f"--screenshot={shot}",
                f"--window-size={width},{args.height}",
                args.report.resolve().as_uri(),
            ],
            check=True,
            capture_output=True,
            timeout=120,
        )
        print(f"wrote {shot}")


if __name__ == "__main__":
    main()
