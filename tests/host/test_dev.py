"""tools/dev.py, the developer entry point: its apt step, with a stand-in for apt-get."""

import os
import time

import pytest

APT_STUB = """#!/bin/sh
echo "$DEBIAN_FRONTEND $*" >> "%(log)s"
case "$*" in
  *install*slow-pkg*) sleep 30 ;;
esac
exit 100
"""


def test_dev_setup_apt_is_bounded_non_interactive_and_updates_once(tmp_path, monkeypatch, capsys):
    """setup_apt with an `apt-get` stand-in on PATH (the real one would change this shared
    machine's packages): non-interactive, with the timeouts, one prerequisite per install,
    `apt-get update` at most once per stamp period, a hung apt-get stopped, the rest reported."""
    if os.name != "posix" or os.geteuid() != 0:
        pytest.skip("setup_apt installs only as root")
    dev = _dev_tool()
    log = tmp_path / "apt.log"
    (tmp_path / "bin").mkdir()
    stub = tmp_path / "bin" / "apt-get"
    stub.write_text(APT_STUB % {"log": log})
    stub.chmod(0o755)
    monkeypatch.setenv("PATH", "%s:%s" % (tmp_path / "bin", os.environ["PATH"]))
    monkeypatch.setattr(dev, "APT_STAMP", tmp_path / "stamp")
    monkeypatch.setattr(dev, "APT_PREREQS", ((str(tmp_path / "no-a"), "pkg-a", "test a"),
                                             (str(tmp_path / "no-b"), "pkg-b pkg-c", "test b")))
    missing = dev.setup_apt()
    assert len(missing) == 2 and "apt-get install pkg-a" in missing[0] and "pkg-b pkg-c" in missing[1]
    calls = log.read_text().splitlines()
    opts = "-o Acquire::http::Timeout=15 -o Acquire::Retries=0 -o DPkg::Lock::Timeout=120"
    assert all(c.startswith("noninteractive " + opts + " ") for c in calls), calls
    verbs = [c[len("noninteractive " + opts + " "):] for c in calls]
    assert verbs == ["install -y -q --no-install-recommends pkg-a", "update -q",
                     "install -y -q --no-install-recommends pkg-b pkg-c"], verbs
    assert (tmp_path / "stamp").exists()
    # a second run (still offline) does not update again
    log.write_text("")
    dev.setup_apt()
    assert not any(" update " in c + " " for c in log.read_text().splitlines()), log.read_text()
    # a hung apt-get is stopped after its timeout
    monkeypatch.setattr(dev, "APT_TIMEOUT_S", {"update": 2, "install": 2})
    monkeypatch.setattr(dev, "APT_PREREQS", ((str(tmp_path / "no-s"), "slow-pkg", "test s"),))
    t0 = time.monotonic()
    assert len(dev.setup_apt()) == 1
    assert time.monotonic() - t0 < 20
    assert "took over 2 s" in capsys.readouterr().out


def _dev_tool():
    import importlib.util
    from conftest import ROOT
    spec = importlib.util.spec_from_file_location("dipcal_dev_tool", os.path.join(ROOT, "tools", "dev.py"))
    dev = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(dev)
    return dev


def test_dev_test_runs_one_worker_per_core_unless_told(monkeypatch):
    dev = _dev_tool()
    monkeypatch.setattr(dev.os, "cpu_count", lambda: 2)
    assert dev._workers([]) == ["-n", "2"] and dev._workers(["tests/host/test_docs.py", "-q"]) == ["-n", "2"]
    monkeypatch.setattr(dev.os, "cpu_count", lambda: 64)
    assert dev._workers([]) == ["-n", str(dev.TEST_WORKERS)]
    monkeypatch.setattr(dev.os, "cpu_count", lambda: None)
    assert dev._workers([]) == ["-n", "1"]
    for given in (["-n", "0"], ["-n4"], ["--numprocesses=3"], ["-p", "no:xdist"], ["-pno:xdist"]):
        assert dev._workers(given) == [], given
    import xdist  # noqa: F401  (the test extra installs it: `-n` must mean something to pytest)
