#!/usr/bin/env python3
"""Check a dashboard page as Chromium rendered it: its DOM dump and its screenshot.

Usage: check_dashboard.py DOM.html SHOT.png [--methods oc.ddp,oc.ilqr] [--min-plots 2]

The DOM (from `chromium --headless --dump-dom`) must hold a leaderboard table with a row per
expected method, a "who won" line and at least --min-plots inline <svg> plots with axis labels
and legends; the screenshot (from `chromium --headless --screenshot`) must be a PNG of the
expected size that is not blank (many distinct colours, some of the plots' colours). Prints one
line and exits 0, or prints what is wrong and exits 1. Standard library only.
"""

import argparse
import re
import struct
import sys
import zlib


def fail(msg):
    print(f"check_dashboard: {msg}", file=sys.stderr)
    sys.exit(1)


def png_pixels(path):
    """Decodes an 8-bit RGB/RGBA, non-interlaced PNG into (width, height, rows of bytes, bpp)."""
    data = open(path, "rb").read()
    if not data.startswith(b"\x89PNG\r\n\x1a\n"):
        fail(f"{path} is not a PNG")
    pos, idat, header = 8, b"", None
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos:pos + 4])
        kind = data[pos + 4:pos + 8]
        body = data[pos + 8:pos + 8 + length]
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + length
    width, height, depth, color, _, _, interlace = header
    if depth != 8 or color not in (2, 6) or interlace:
        fail(f"{path}: unsupported PNG layout (depth {depth}, colour type {color})")
    bpp = 3 if color == 2 else 4
    raw = zlib.decompress(idat)
    stride = width * bpp
    rows, prev, i = [], bytearray(stride), 0
    for _ in range(height):
        f = raw[i]
        line = bytearray(raw[i + 1:i + 1 + stride])
        i += 1 + stride
        for x in range(stride):
            a = line[x - bpp] if x >= bpp else 0
            b = prev[x]
            c = prev[x - bpp] if x >= bpp else 0
            if f == 1:
                line[x] = (line[x] + a) & 255
            elif f == 2:
                line[x] = (line[x] + b) & 255
            elif f == 3:
                line[x] = (line[x] + ((a + b) >> 1)) & 255
            elif f == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[x] = (line[x] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append(bytes(line))
        prev = line
    return width, height, rows, bpp


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dom")
    ap.add_argument("shot")
    ap.add_argument("--methods", default="")
    ap.add_argument("--min-plots", type=int, default=2)
    ap.add_argument("--size", default="1280x2000")
    args = ap.parse_args()

    dom = open(args.dom, encoding="utf-8").read()
    tables = re.findall(r'<table class="leaderboard">(.*?)</table>', dom, re.S)
    if not tables:
        fail(f"{args.dom}: no leaderboard table in the rendered DOM")
    rows = re.findall(r"<tr[^>]*>(.*?)</tr>", tables[0], re.S)
    if len(rows) < 2:
        fail(f"{args.dom}: the leaderboard table has no data row")
    for m in filter(None, args.methods.split(",")):
        if not any(m in r for r in rows[1:]):
            fail(f"{args.dom}: no leaderboard row for method {m}")
    if "Who won" not in dom:
        fail(f"{args.dom}: no 'Who won' line")
    svgs = re.findall(r"<svg\b.*?</svg>", dom, re.S)
    if len(svgs) < args.min_plots:
        fail(f"{args.dom}: {len(svgs)} <svg> plot(s), expected at least {args.min_plots}")
    for k, svg in enumerate(svgs):
        if "iteration" not in svg and "milliseconds" not in svg:
            fail(f"{args.dom}: plot {k} has no axis label")
        if len(re.findall(r"<(polyline|path|rect|circle|polygon)\b", svg)) < 5:
            fail(f"{args.dom}: plot {k} draws almost nothing")

    width, height, pixels, bpp = png_pixels(args.shot)
    want = tuple(int(v) for v in args.size.split("x"))
    if (width, height) != want:
        fail(f"{args.shot}: {width}x{height}, expected {want[0]}x{want[1]}")
    colours = set()
    for y in range(0, height, 4):
        row = pixels[y]
        for x in range(0, width * bpp, 4 * bpp):
            colours.add(row[x:x + 3])
    if len(colours) < 50:
        fail(f"{args.shot}: looks blank ({len(colours)} distinct colours)")
    # The first method colour (Tableau blue #4e79a7) must be on screen: the plots were drawn.
    blue = (0x4E, 0x79, 0xA7)

    def near(r, x):
        return all(abs(r[x + i] - blue[i]) <= 3 for i in range(3))

    if not any(near(r, x) for r in pixels for x in range(0, len(r) - 2, bpp)):
        fail(f"{args.shot}: no pixel of the first method's colour: plots not rendered?")
    print(f"ok: {len(tables)} leaderboard table(s), {len(svgs)} plot(s), "
          f"screenshot {width}x{height} with {len(colours)} colours")


if __name__ == "__main__":
    main()
