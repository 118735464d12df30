#!/usr/bin/env python3
"""Adds what a fuzzing run found to a target's kept corpus, reduced by a greedy edge cover.

    python3 reduce_corpus.py TARGET [BUDGET_BYTES]     (run in fuzz/, after `cargo afl build`)

Candidates: the corpus's files and the inputs of target/afl/TARGET/default/queue that found new
coverage (`+cov`). Each is run once under afl-showmap; the files are then picked greedily, most
new edges per byte first, until 99 % of the edges the candidates reach are covered or the
budget (default 200 000 bytes) is spent. Seeds stay; picked queue inputs are copied in as
found-NNN. (`cargo afl cmin` reported no edges for three of the four targets here.)
"""
import os
import shutil
import subprocess
import sys
import tempfile

target = sys.argv[1]
budget = int(sys.argv[2]) if len(sys.argv) > 2 else 200_000
corpus = os.path.join("corpus", target)
queue = os.path.join("target", "afl", target, "default", "queue")
seeds = [os.path.join(corpus, n) for n in sorted(os.listdir(corpus))]
found = [os.path.join(queue, n) for n in sorted(os.listdir(queue)) if "+cov" in n]

edges = {}
with tempfile.TemporaryDirectory() as tmp:
    trace = os.path.join(tmp, "trace")
    for f in seeds + found:
        with open(f, "rb") as data:
            subprocess.run(["cargo", "afl", "showmap", "-q", "-t", "3000", "-o", trace, "--",
                            os.path.join("target", "release", target)],
                           stdin=data, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if os.path.exists(trace):
            edges[f] = {line.split(":")[0] for line in open(trace)}
            os.remove(trace)

reached = set().union(*edges.values())
covered = set().union(*(edges.get(f, set()) for f in seeds))
spent, picked = 0, []
while len(covered) < 0.99 * len(reached):
    candidates = [f for f in found if f in edges and f not in picked]
    if not candidates:
        break
    best = max(candidates, key=lambda f: len(edges[f] - covered) / (200 + os.path.getsize(f)))
    if not edges[best] - covered or spent + os.path.getsize(best) > budget:
        break
    covered |= edges[best]
    picked.append(best)
    spent += os.path.getsize(best)

start = sum(n.startswith("found-") for n in os.listdir(corpus))
for i, f in enumerate(picked, start):
    shutil.copy(f, os.path.join(corpus, f"found-{i:03d}"))
print(f"{target}: {len(picked)} inputs added ({spent} bytes); the corpus covers "
      f"{len(covered)} of the {len(reached)} edges its candidates reach")
