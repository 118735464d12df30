#!/usr/bin/env python3
"""Fails when a build that CI (or a user) runs after the README's test command would compile a
shared dependency again with other features, i.e. rebuild nalgebra, rapier and every oclab crate.

Each selection below is compared with the test command's: every (package, features) unit of the
test command that the selection also uses must be the same unit. The fix is to add the missing
features to platform/workspace-hack/Cargo.toml, which the message names.
"""
import subprocess
import sys

# (what it is, cargo arguments, packages whose features are meant to differ)
SELECTIONS = [
    ("the README's first command", ["-p", "oclab", "-e", "normal,build"], set()),
    ("the rerun recordings' tests", ["-p", "oclab", "-p", "oclab-viz", "--features", "oclab/rerun"], {"oclab"}),
    ("the rerun binary", ["-p", "oclab", "--features", "rerun", "-e", "normal,build"], {"oclab"}),
    ("the MVE cross-check", ["-p", "oclab-methods", "-p", "oclab-tests", "--features", "oclab-methods/sdp"],
     {"oclab-methods", "clarabel", "oclab", "oclab-tests"}),
    ("the benchmarks", ["-p", "oclab-benches"], {"oclab-benches", "clap", "clap_builder"}),
    ("the crash harness's second run", ["-p", "oclab-tests"], set()),
]


def units(args):
    """package name and version → the feature sets it is built with (host and target)."""
    edges = [] if "-e" in args else ["-e", "normal,build,dev"]
    out = subprocess.run(["cargo", "tree", "--prefix", "none", "-f", "{p} [{f}]", *edges, *args],
                         check=True, capture_output=True, text=True).stdout
    found = {}
    for line in out.splitlines():
        if " [" not in line:
            continue
        package = " ".join(line.split(" ")[:2])
        features = line[line.index(" [") + 2:line.rindex("]")]
        found.setdefault(package, set()).add(features)
    return found


def main():
    test = units([])
    failed = False
    for what, args, meant in SELECTIONS:
        other = units(args)
        # Each unit of the test command must be among the selection's (which may add units of its
        # own, e.g. a build script's copy): otherwise everything above that package is rebuilt.
        for package, features in sorted(test.items()):
            if package.split(" ")[0] in meant or package not in other or features <= other[package]:
                continue
            failed = True
            print(f"check_shared_features: {what} builds {package} with features "
                  f"{sorted(other[package])}, the test command with {sorted(features)}: "
                  "the same features in platform/workspace-hack/Cargo.toml let it reuse the "
                  "test command's build", file=sys.stderr)
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
