#!/usr/bin/env python3
"""Decodes an MCAP written by vinept with the mcap-ros2-support decoder (which parses vinept's
ros2msg schema text) and compares every message with tests/fixtures/expected.json.

    VINEPT_KEEP_REWRITTEN=/tmp/rewritten.mcap cargo test --test library campaign_writer
    /tmp/fx/bin/python scripts/check_written_mcap.py /tmp/rewritten.mcap
"""
import json
import sys
from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def plain(value):
    if hasattr(value, "__slots__"):
        return {k: plain(getattr(value, k)) for k in value.__slots__}
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return value


def same(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return a == b


expected = json.loads((Path(__file__).resolve().parent.parent / "tests/fixtures/expected.json").read_text())
expected = [e for e in expected if e["topic"] != "/pose"]
with open(sys.argv[1], "rb") as f:
    got = [(c.topic, m.log_time, plain(d)) for _, c, m, d in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
assert len(got) == len(expected), (len(got), len(expected))
bad = [(t, e["topic"]) for (t, lt, d), e in zip(got, expected) if t != e["topic"] or lt != e["log_time"] or not same(d, e["message"])]
print(f"{len(got)} messages decoded by mcap-ros2-support; {len(bad)} differ from expected.json")
sys.exit(1 if bad else 0)
