"""A PNG of an HTML page as Debian's Chromium renders it, small enough for the docs (docs/img, < 200 KB), e.g. the
replay report of docs/replay.md:

    python -m tests.browser.screenshot_page report.html docs/img/replay-report.png --height 1400 --scale 0.6
"""

from __future__ import annotations

import argparse
import io
import sys
import tempfile
from pathlib import Path

from PIL import Image

from .harness import chromium

LIMIT_BYTES = 200_000


def screenshot(html: Path, out: Path, width: int, height: int | None, scale: float) -> int:
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as profile, sync_playwright() as p, chromium(p, Path(profile)) as ctx:
        page = ctx.new_page()
        page.set_viewport_size({"width": width, "height": height or 900})
        page.goto(html.resolve().as_uri())
        page.wait_for_load_state("load")
        png = page.screenshot(full_page=height is None)
    img = Image.open(io.BytesIO(png)).convert("RGB")
    if scale != 1.0:
        img = img.resize((round(img.width * scale), round(img.height * scale)), Image.LANCZOS)
    out.parent.mkdir(parents=True, exist_ok=True)
    img.save(out, optimize=True)
    if out.stat().st_size > LIMIT_BYTES:
        img.quantize(256, method=Image.Quantize.FASTOCTREE).save(out, optimize=True)
    return out.stat().st_size


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("html", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--width", type=int, default=1300, help="viewport width, px (1300)")
    parser.add_argument("--height", type=int, default=None, help="viewport height, px (default: the whole page)")
    parser.add_argument("--scale", type=float, default=1.0, help="scale the PNG by this (1)")
    args = parser.parse_args(argv)
    size = screenshot(args.html, args.out, args.width, args.height, args.scale)
    print(f"{args.out}: {size} bytes" + (" (over the docs' 200 KB)" if size > LIMIT_BYTES else ""))
    return 0 if size <= LIMIT_BYTES else 1


if __name__ == "__main__":
    sys.exit(main())
