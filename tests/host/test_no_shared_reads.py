"""Nothing in the suite but tests/host/test_real_driver.py (the real driver),
tests/host/test_record_moves.py (its polled case: micropython-lib's lsm9ds1 driver, skipped
without it), tests/host/test_broad_dev.py and tools/bench_broad.py (the BROAD development
trials) reads the shared folder beside the
repository (``../shared``, ``/work/shared``, ``thirdparty``).  This file has no skip: it runs
whether or not that folder exists."""

import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ALLOWED = {os.path.join("tests", "host", "test_real_driver.py"),
           os.path.join("tests", "host", "test_broad_dev.py"),
           os.path.join("tests", "host", "test_record_moves.py"),
           os.path.join("tools", "bench_broad.py"),
           os.path.join("tests", "host", "test_no_shared_reads.py")}
_SHARED = re.compile(r"thirdparty|\.\./shared\b|[\"']shared[\"']|/work/shared\b|\\\\shared\b", re.I)


def reads_shared(text):
    return _SHARED.search(text) is not None


def test_the_pattern_catches_each_way_of_naming_the_folder():
    for text in ('open("../shared/notes/x.md")', "os.path.join(ROOT, '..', 'shared')",
                 'os.path.join(ROOT, "..", "shared", "x")', "p = '/work/shared/realdata/sap'",
                 'DIR = "/work/shared"', "sys.path.insert(0, THIRDPARTY)", "from thirdparty import x"):
        assert reads_shared(text), text
    for text in ('import dipcal_model  # shared_model/', 'os.path.join(ROOT, "shared_model")',
                 "a shared bus", "sharedness"):
        assert not reads_shared(text), text


def test_nothing_else_in_the_suite_reads_shared():
    hits = []
    for top in ("tests", "tools", ".ci"):      # the suite and what runs it
        for dirpath, _, names in os.walk(os.path.join(ROOT, top)):
            if "node_modules" in dirpath or "__pycache__" in dirpath:
                continue
            for n in names:
                p = os.path.join(dirpath, n)
                rel = os.path.relpath(p, ROOT)
                if (n.endswith((".py", ".mjs", ".sh", ".toml", ".cfg", ".ini")) or n == "run") \
                        and rel not in ALLOWED:
                    with open(p, encoding="utf-8", errors="replace") as fh:
                        if reads_shared(fh.read()):
                            hits.append(rel)
    assert hits == [], hits
