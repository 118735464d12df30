#!/usr/bin/env python3
"""Check an oclab trajectory log (trajectories.mcap) with the official MCAP Python reader.

Usage: check_mcap.py FILE [--expect-topics /demonstrations,/iterates,/final]
       check_mcap.py FILE --cut-off N

With --cut-off N the file is a log cut off by a killed run (no footer): the reader's stream
mode must read exactly N messages, those of the complete chunks, before the file ends.

Checks that the file has a summary with statistics, that its `oclab` metadata record is there,
that every message is JSON with the keys t, x and u (and, for named rows, one value per state or
control name), and that each expected topic has at least one message. Prints one line
("ok: 3 channels, 52 messages, states [q, dq]") and exits 0, or prints what is wrong and exits 1.
Needs `pip install mcap`.
"""

import argparse
import json
import sys


def fail(path, msg):
    print(f"check_mcap: {path}: {msg}", file=sys.stderr)
    sys.exit(1)


def names(meta, key, path):
    try:
        value = json.loads(meta[key])
    except (KeyError, ValueError) as e:
        fail(path, f"oclab metadata has no valid `{key}` JSON array ({e})")
    if not isinstance(value, list) or not all(isinstance(n, str) for n in value):
        fail(path, f"oclab metadata `{key}` is not a JSON array of strings: {meta[key]!r}")
    return value


def check_rows(rows, expected, field, where, path):
    if not isinstance(rows, list):
        fail(path, f"{where}: `{field}` is not an array")
    for k, row in enumerate(rows):
        # Rows are objects keyed by variable name (see oclab-core's trajlog module).
        if not isinstance(row, dict) or sorted(row) != sorted(expected):
            fail(path, f"{where}: {field}[{k}] is {row!r}, expected an object with keys {expected}")
        for name, v in row.items():
            if v is not None and not isinstance(v, (int, float)):
                fail(path, f"{where}: {field}[{k}].{name} is {v!r}, not a number or null")


def cut_off(path, expected):
    """Reads a footerless log record by record with the official stream reader, counting the
    messages of its complete chunks, until the file ends inside a record."""
    try:
        from mcap.records import Footer, Message
        from mcap.stream_reader import StreamReader
    except ImportError:
        fail(path, "the Python package `mcap` is missing: pip install mcap")
    total = 0
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Footer):
                    fail(path, "the file has a footer: it was not cut off")
                if isinstance(record, Message):
                    total += 1
        except Exception as e:  # the end of the file inside a record
            if total == 0 and expected > 0:
                fail(path, f"no message before the reader stopped: {type(e).__name__}: {e}")
    if total != expected:
        fail(path, f"the official reader read {total} messages of the complete chunks, oclab {expected}")
    print(f"ok: cut off after {total} messages")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file")
    parser.add_argument(
        "--expect-topics",
        default="",
        help="comma-separated topics that must each have at least one message",
    )
    parser.add_argument(
        "--cut-off",
        type=int,
        metavar="N",
        help="the file was cut off by a kill: read its complete chunks, expect N messages",
    )
    args = parser.parse_args()
    path = args.file
    if args.cut_off is not None:
        cut_off(path, args.cut_off)
        return
    expected = [t for t in args.expect_topics.split(",") if t]

    try:
        from mcap.reader import make_reader
    except ImportError:
        fail(path, "the Python package `mcap` is missing: pip install mcap")

    try:
        f = open(path, "rb")
    except OSError as e:
        fail(path, f"cannot open: {e}")
    with f:
        # Tell the common failures apart before the reader gives its own, terser errors.
        magic = b"\x89MCAP0\r\n"
        head = f.read(len(magic))
        if head != magic:
            fail(path, "not an MCAP file (it does not start with the MCAP magic bytes)")
        f.seek(-len(magic), 2)
        if f.read(len(magic)) != magic:
            fail(path, "the file is cut off (no footer: the writer was not finished, e.g. the run was killed)")
        f.seek(0)
        try:
            reader = make_reader(f, validate_crcs=True)
            summary = reader.get_summary()
        except Exception as e:  # the reader raises assorted errors on damaged files
            fail(path, f"not a complete MCAP file: {type(e).__name__}: {e}")
        if summary is None:
            fail(path, "no summary section (was the writer finished?)")
        stats = summary.statistics
        if stats is None:
            fail(path, "the summary has no statistics record")
        if not summary.chunk_indexes:
            fail(path, "the summary has no chunk indexes")

        try:
            metas = [m for m in reader.iter_metadata() if m.name == "oclab"]
        except Exception as e:
            fail(path, f"cannot read the metadata: {type(e).__name__}: {e}")
        if len(metas) != 1:
            fail(path, f"expected one `oclab` metadata record, found {len(metas)}")
        meta = metas[0].metadata
        states = names(meta, "states", path)
        controls = names(meta, "controls", path)

        counts = {}
        total = 0
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                where = f"message {message.sequence} on {channel.topic}"
                if channel.message_encoding != "json":
                    fail(path, f"{where}: message encoding {channel.message_encoding!r}, expected 'json'")
                if schema is None or schema.encoding != "jsonschema":
                    fail(path, f"{where}: the channel has no jsonschema schema")
                try:
                    json.loads(schema.data)
                except ValueError as e:
                    fail(path, f"{where}: the schema {schema.name} is not valid JSON ({e})")
                try:
                    value = json.loads(message.data)
                except ValueError as e:
                    fail(path, f"{where}: not valid JSON ({e})")
                if not isinstance(value, dict):
                    fail(path, f"{where}: not a JSON object")
                missing = [k for k in ("t", "x", "u") if k not in value]
                if missing:
                    fail(path, f"{where}: no key {', '.join(missing)}")
                check_rows(value["x"], states, "x", where, path)
                check_rows(value["u"], controls, "u", where, path)
                if len(value["t"]) != len(value["x"]):
                    fail(path, f"{where}: {len(value['t'])} time stamps for {len(value['x'])} states")
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
                total += 1
        except Exception as e:
            fail(path, f"cannot read the messages: {type(e).__name__}: {e}")

    if total != stats.message_count:
        fail(path, f"read {total} messages but the statistics count {stats.message_count}")
    for topic in expected:
        if counts.get(topic, 0) == 0:
            have = ", ".join(f"{t} ({n})" for t, n in sorted(counts.items())) or "none"
            fail(path, f"no message on {topic}; topics with messages: {have}")

    print(
        f"ok: {len(summary.channels)} channels, {total} messages, "
        f"states [{', '.join(states)}], controls [{', '.join(controls)}]"
    )


if __name__ == "__main__":
    main()
