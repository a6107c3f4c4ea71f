"""Outcome log of the robustness tests (issue 7), read by tools/robustness_report.py.

When the environment variable DEC_ROBUSTNESS_LOG names a file, every :func:`record` call appends
one JSON line ``{"section": ..., ...}`` to it; otherwise recording does nothing, so the tests run
the same with or without the report.
"""
import json
import os

ENV = "DEC_ROBUSTNESS_LOG"


def record(section, **row):
    path = os.environ.get(ENV)
    if not path:
        return
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(json.dumps({"section": section, **row}, ensure_ascii=False, default=str) + "\n")
