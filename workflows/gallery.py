"""Copy figure PNGs into ``docs/gallery/`` as small files (README gallery; committed, so < 150 kB each).

    python workflows/gallery.py outputs/fig09-medium/fig09_porosity.png [more.png ...] [--width 440]

Each PNG is downscaled to ``--width`` pixels (aspect kept) and quantised to a 256-colour palette;
the name is kept. A file that still exceeds the limit is an error (one line), not silently kept.
"""

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LIMIT = 150_000  # bytes


def shrink(src: Path, dst: Path, width: int) -> int:
    """Write a downscaled palette PNG of ``src`` to ``dst``; return its size in bytes."""
    from PIL import Image

    im = Image.open(src).convert("RGB")
    if im.width > width:
        im = im.resize((width, round(im.height * width / im.width)), Image.LANCZOS)
    im = im.quantize(colors=256, method=Image.Quantize.MEDIANCUT)
    dst.parent.mkdir(parents=True, exist_ok=True)
    im.save(dst, format="PNG", optimize=True)
    return dst.stat().st_size


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("png", nargs="+", type=Path)
    ap.add_argument("--width", type=int, default=440)
    ap.add_argument("--dest", type=Path, default=ROOT / "docs" / "gallery")
    args = ap.parse_args()
    for src in args.png:
        if not src.is_file():
            print(f"error: {src} does not exist: run the figure script first", file=sys.stderr)
            return 2
        size = shrink(src, args.dest / src.name, args.width)
        if size > LIMIT:
            print(f"error: {args.dest / src.name} is {size} bytes > {LIMIT}: give a smaller --width", file=sys.stderr)
            return 1
        print(f"{args.dest / src.name}: {size / 1000:.0f} kB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
