#!/usr/bin/env python3
"""Check an oclab rerun recording (run.rrd) or blueprint (.rbl) with the official rerun CLI.

Usage: check_rrd.py FILE [--expect /world,/run,...] [--expect-children /world/final/0=2]
                         [--expect-rows "/states/final/0/q[Scalars:scalars]=21,..."]
                         [--app oclab-pendulum] [--blueprint-only] [--expect-recordings N]

Runs `rerun rrd verify FILE` (the file loads in this rerun version) and `rerun rrd print FILE`,
collects the entity paths of its chunks and the store kinds and application ids of its stores,
and checks that:
  * every --expect path is an entity of the recording;
  * every --expect-children PATH=N has at least N entities directly under PATH;
  * every --expect-rows PATH[COLUMN]=N has exactly N rows in the chunks of PATH that carry
    COLUMN (e.g. a state over the `step` time line: T + 1 rows);
  * there is a recording store (unless --blueprint-only) and a blueprint store, both with the
    application id --app when given;
  * with --expect-recordings N, the file holds exactly N recordings (distinct recording ids:
    e.g. the rounds of a game streamed to one viewer).
Prints one line and exits 0, or prints what is wrong and exits 1. Needs
`pip install rerun-sdk==0.36.3` (run as `python3 -m rerun`).
"""

import argparse
import re
import subprocess
import sys


def fail(path, msg):
    print(f"check_rrd: {path}: {msg}", file=sys.stderr)
    sys.exit(1)


def rerun(*args):
    # The rerun CLI of the rerun-sdk package installed for this python3 (`rerun` on PATH may be
    # another installation, or missing until a pyenv rehash).
    return subprocess.run([sys.executable, "-m", "rerun", *args], capture_output=True, text=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("file")
    ap.add_argument("--expect", default="")
    ap.add_argument("--expect-children", default="")
    ap.add_argument("--expect-rows", default="")
    ap.add_argument("--app", default=None)
    ap.add_argument("--blueprint-only", action="store_true")
    ap.add_argument("--expect-recordings", type=int, default=None)
    args = ap.parse_args()
    path = args.file

    verify = rerun("rrd", "verify", path)
    if verify.returncode != 0:
        fail(path, f"`rerun rrd verify` failed:\n{verify.stdout}{verify.stderr}")
    printed = rerun("rrd", "print", path)
    if printed.returncode != 0:
        fail(path, f"`rerun rrd print` failed:\n{printed.stderr}")
    text = printed.stdout + printed.stderr

    stores = re.findall(r"StoreId\(\s*(Recording|Blueprint),\s*\"([^\"]*)\",\s*\"([^\"]*)\"", text)
    kinds = {k for k, _, _ in stores}
    apps = {a for _, a, _ in stores}
    recordings = {r for k, _, r in stores if k == "Recording"}
    if "Blueprint" not in kinds:
        fail(path, "no blueprint store (the viewer layout is missing)")
    if not args.blueprint_only and "Recording" not in kinds:
        fail(path, "no recording store")
    if args.app and apps != {args.app}:
        fail(path, f"application ids {sorted(apps)}, expected only {args.app}")
    if args.expect_recordings is not None and len(recordings) != args.expect_recordings:
        fail(path, f"{len(recordings)} recordings ({sorted(recordings)}), expected {args.expect_recordings}")

    chunks = re.findall(r"^Chunk\([^)]*\) with (\d+) rows \([^)]*\) - (\S+) - data columns: \[(.*)\]", text, re.M)
    entities = {e for _, e, _ in chunks}
    if not entities:
        fail(path, "no chunk at all")
    for e in filter(None, args.expect.split(",")):
        if e not in entities:
            near = sorted(x for x in entities if x.startswith(e.rsplit("/", 1)[0]))[:10]
            fail(path, f"no entity {e} (entities under its parent: {near})")
    for spec in filter(None, args.expect_children.split(",")):
        parent, n = spec.rsplit("=", 1)
        children = {x for x in entities if x.startswith(parent + "/") and "/" not in x[len(parent) + 1:]}
        if len(children) < int(n):
            fail(path, f"{len(children)} entities directly under {parent} ({sorted(children)}), expected at least {n}")
    for spec in filter(None, args.expect_rows.split(",")):
        m = re.fullmatch(r"(.+)\[(.+)\]=(\d+)", spec)
        if not m:
            fail(path, f"bad --expect-rows entry {spec!r} (PATH[COLUMN]=N)")
        entity, column, n = m.group(1), m.group(2), int(m.group(3))
        rows = sum(int(r) for r, e, cols in chunks if e == entity and column in cols.split(" "))
        if rows != n:
            fail(path, f"{entity} has {rows} rows of {column}, expected {n}")
    print(f"ok: {path}: {len(recordings)} recording(s), {len(entities)} entities, stores {sorted(kinds)}, application {sorted(apps)}")


if __name__ == "__main__":
    main()
