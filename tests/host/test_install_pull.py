"""`dipcal install` and `dipcal pull` against a real mpremote session on the unix port."""

import os
import re
import sys

import pytest

from conftest import run_dipcal


def test_install_puts_every_board_file_and_reports_the_driver(board):
    r = run_dipcal("install", "--port", board.port)
    assert r.returncode == 0, r.stderr
    import dipcal_device
    import dipcal_model
    for mod in (dipcal_model, dipcal_device):
        base = os.path.dirname(mod.__file__)
        for name in os.listdir(base):
            if name.endswith(".py"):
                got = os.path.join(board.flash, "lib", mod.__name__, name)
                with open(os.path.join(base, name), "rb") as a, open(got, "rb") as b:
                    assert a.read() == b.read(), name
    assert "imports on the board" in r.stdout
    assert "sensor: dipcal's own LSM9DS1 reader (dipcal_device.lsm9ds1reg), no driver to install" in r.stdout
    assert "driver" not in r.stdout.replace("no driver to install", "")


def test_install_reports_a_driver_already_there(board):
    os.makedirs(os.path.join(board.flash, "lib"))
    with open(os.path.join(board.flash, "lib", "lsm9ds1.py"), "w") as fh:
        fh.write("class LSM9DS1:\n    pass\n")
    r = run_dipcal("install", "--port", board.port)
    assert r.returncode == 0, r.stderr
    assert "driver lsm9ds1 is also present (dipcal record --driver lsm9ds1 uses it instead)" in r.stdout


def test_install_circuitpy_drive(tmp_path):
    drive = tmp_path / "CIRCUITPY"
    (drive / "lib").mkdir(parents=True)
    (drive / "boot_out.txt").write_text("Adafruit CircuitPython 9.2.1\n")
    r = run_dipcal("install", "--circuitpy", drive)
    assert r.returncode == 0, r.stderr
    assert (drive / "lib" / "dipcal_device" / "apply.py").is_file()
    assert (drive / "lib" / "dipcal_model" / "calfile.py").is_file()
    assert (drive / "lib" / "dipcal_device" / "lsm9ds1reg.py").is_file()
    assert "no driver to install" in r.stdout and "adafruit_lsm9ds1" not in r.stdout
    (drive / "lib" / "adafruit_lsm9ds1.mpy").write_bytes(b"C\x06")
    r = run_dipcal("install", "--circuitpy", drive)
    assert "driver adafruit_lsm9ds1 is also present" in r.stdout


def test_install_refuses_a_folder_that_is_not_circuitpy(tmp_path):
    r = run_dipcal("install", "--circuitpy", tmp_path)
    assert r.returncode == 1
    assert "does not look like a CIRCUITPY drive" in r.stderr
    assert not (tmp_path / "lib").exists()


def test_install_without_board_is_one_line(tmp_path):
    r = run_dipcal("install", "--port", tmp_path / "ttyNOPE")
    assert r.returncode == 3
    assert r.stderr.count("\n") == 1 and "no such port" in r.stderr


LOG = ("# dipcal-log 1\n# accel_unit: g\n# mag_unit: gauss\nax,ay,az,mx,my,mz\n"
       "0,0,1,0.2,0,-0.4\n1,0,0,0.1,0.2,-0.4\n0,0,1")


def test_pull_checks_and_never_overwrites(board, tmp_path):
    with open(os.path.join(board.flash, "dipcal_log.csv"), "w") as fh:
        fh.write(LOG)
    out = tmp_path / "got.csv"
    r = run_dipcal("pull", "--port", board.port, "-o", out)
    assert r.returncode == 0, r.stderr
    assert out.read_text() == LOG
    assert "2 samples, accel g, mag gauss" in r.stdout
    assert "dipcal_log.csv:7: expected 6 fields, got 3" in r.stdout
    out.write_text("my own notes\n")
    r = run_dipcal("pull", "--port", board.port, "-o", out)
    assert r.returncode == 1 and "exists" in r.stderr
    assert out.read_text() == "my own notes\n"
    r = run_dipcal("pull", "--port", board.port, "-o", out, "--force")
    assert r.returncode == 0 and out.read_text() == LOG


def test_pull_missing_or_broken_log(board, tmp_path):
    r = run_dipcal("pull", "--port", board.port, "-o", tmp_path / "x.csv")
    assert r.returncode == 1 and "no dipcal_log.csv on the board" in r.stderr
    with open(os.path.join(board.flash, "dipcal_log.csv"), "w") as fh:
        fh.write("# dipcal-log 1\nax,ay,az\n")
    r = run_dipcal("pull", "--port", board.port, "-o", tmp_path / "x.csv")
    assert r.returncode == 1 and "lacks column(s) mx,my,mz" in r.stderr
    # Kept as it was on the board, under a side name: the refusal must not lose the user's data,
    # and an unusable log never takes the output's name.
    side = tmp_path / "x.csv.board-unusable"
    assert "saved in %s" % side in r.stderr and side.read_text() == "# dipcal-log 1\nax,ay,az\n"
    assert not (tmp_path / "x.csv").exists()
    assert len(r.stderr.strip().splitlines()) == 1
    r = run_dipcal("pull", "--port", board.port, "-o", tmp_path / "no" / "x.csv")
    assert r.returncode == 1 and "no folder" in r.stderr and "Traceback" not in r.stderr
    r = run_dipcal("pull", "--port", board.port, "-o", tmp_path, "--force")
    assert r.returncode == 1 and "is a folder" in r.stderr


@pytest.mark.parametrize("bad", [b"", b"# dipcal-log 1\n# accel_unit: g\nax,ay,az,mx,my,mz\n", b"\x00" * 4096,
                                 b"\xff" * 4096, "# dipcal-log 1\n# note: caf\u00e9\n".encode("latin-1"),
                                 b"# dipcal-log 2\nax,ay,az,mx,my,mz\n0,0,1,0.2,0,-0.4\n",
                                 bytes(range(256)) * 8])
def test_pull_force_keeps_a_good_local_log(tmp_path, bad):
    """Issue 9 item 2: an unusable board log (empty, header only, NUL/0xFF, non-UTF-8, a newer
    version, binary) never replaces the local log, even with --force; its bytes go to a side file."""
    drive = tmp_path / "CIRCUITPY"
    drive.mkdir()
    (drive / "dipcal_log.csv").write_bytes(bad)
    out = tmp_path / "mine.csv"
    out.write_text(LOG)
    (tmp_path / "mine.csv.board-unusable").write_text("an older side file")
    r = run_dipcal("pull", "--circuitpy", drive, "-o", out, "--force")
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert out.read_text() == LOG
    side = tmp_path / "mine.csv.board-unusable-2"
    assert str(side) in r.stderr and "mine.csv is unchanged" in r.stderr
    assert side.read_bytes() == bad
    assert (tmp_path / "mine.csv.board-unusable").read_text() == "an older side file"


def test_pull_refuses_an_output_that_is_the_source(tmp_path):
    drive = tmp_path / "CIRCUITPY"
    drive.mkdir()
    (drive / "dipcal_log.csv").write_text(LOG)
    r = run_dipcal("pull", "--circuitpy", drive, "-o", drive / "." / "dipcal_log.csv", "--force")
    assert r.returncode == 1 and "is also an input" in r.stderr
    assert (drive / "dipcal_log.csv").read_text() == LOG


def test_pull_from_circuitpy(tmp_path):
    drive = tmp_path / "CIRCUITPY"
    drive.mkdir()
    (drive / "dipcal_log.csv").write_text(LOG)
    r = run_dipcal("pull", "--circuitpy", drive, "-o", tmp_path / "p.csv")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "p.csv").read_text() == LOG


def test_port_shortcuts_as_mpremote():
    from dipcal.board import resolve_port
    from dipcal.errors import DipcalError
    import pytest
    with pytest.raises(DipcalError) as e:
        resolve_port("a7")
    assert "/dev/ttyACM7" in str(e.value)
    with pytest.raises(DipcalError) as e:
        resolve_port("u3")
    assert "/dev/ttyUSB3" in str(e.value)


def test_install_mpy_replaces_the_sources_and_back(board):
    r = run_dipcal("install", "--port", board.port)
    assert r.returncode == 0, r.stderr
    r = run_dipcal("install", "--port", board.port, "--mpy")
    assert r.returncode == 0, r.stderr
    assert "installed" in r.stdout and ".mpy files" in r.stdout and "imports on the board" in r.stdout
    pkg = os.path.join(board.flash, "lib", "dipcal_device")
    names = os.listdir(pkg)
    assert "apply.mpy" in names and "apply.py" not in names, names
    with open(os.path.join(pkg, "apply.mpy"), "rb") as fh:
        assert fh.read(1) == b"M"        # mpy header
    r = run_dipcal("install", "--port", board.port)
    assert r.returncode == 0, r.stderr
    names = os.listdir(pkg)
    assert "apply.py" in names and "apply.mpy" not in names, names


def _circuitpy(tmp_path, version="9.2.1"):
    drive = tmp_path / "CIRCUITPY"
    (drive / "lib").mkdir(parents=True)
    if version:
        (drive / "boot_out.txt").write_text("Adafruit CircuitPython %s on 2024-11-20; Arduino Nano 33 BLE "
                                            "with nRF52840\nBoard ID:arduino_nano_33_ble\n" % version)
    return drive


def test_install_mpy_for_circuitpy_refuses_micropythons_compiler(tmp_path):
    """PyPI's mpy-cross writes MicroPython's 'M' format; CircuitPython 9 reads only 'C' v6."""
    drive = _circuitpy(tmp_path)
    r = run_dipcal("install", "--circuitpy", drive, "--mpy")
    assert r.returncode == 1
    err = r.stderr.strip()
    assert err.count("\n") == 0, err
    assert "CircuitPython 9.2.1 reads CircuitPython .mpy v6 files" in err, err
    assert "writes MicroPython .mpy v6" in err and "incompatible .mpy file" in err, err
    assert "mpy-cross and mpy-cross-multi both compile for MicroPython only" in err, err
    assert "--mpy-cross EXE" in err and not re.search(r"\d+\.\d+\.\d+\.post|multi \d", err), err
    assert not (drive / "lib" / "dipcal_device").exists()   # nothing half-installed


def test_install_mpy_for_circuitpy_needs_its_version(tmp_path):
    drive = _circuitpy(tmp_path, version=None)
    r = run_dipcal("install", "--circuitpy", drive, "--mpy")
    assert r.returncode == 1 and "has no boot_out.txt" in r.stderr
    drive = _circuitpy(tmp_path / "b", version="11.0.0")
    r = run_dipcal("install", "--circuitpy", drive, "--mpy")
    assert r.returncode == 1 and "which .mpy format CircuitPython 11.0.0 reads" in r.stderr


def test_no_registry_compiler_writes_circuitpythons_format(tmp_path):
    """Every target of mpy-cross-multi (the registry's multi-version compiler) writes 'M'."""
    import shutil
    import subprocess
    import pytest
    exe = shutil.which("mpy-cross-multi", path=os.path.dirname(sys.executable))
    if exe is None:
        pytest.fail("mpy-cross-multi missing: pip install -e .[test]")
    src = tmp_path / "x.py"
    src.write_text("x = 1\n")
    for mp in ("1.12", "1.19", "1.20", "1.22", "1.23"):
        out = tmp_path / ("x%s.mpy" % mp)
        r = subprocess.run([exe, "--micropython", mp, "-o", str(out), str(src)], capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        assert out.read_bytes()[:1] == b"M", mp


def _cp_compiler(tmp_path):
    """A stand-in for CircuitPython's mpy-cross (in no registry): writes a 'C' v6 header."""
    fake = tmp_path / "cp-mpy-cross"
    fake.write_text("#!%s\nimport sys\nargs = sys.argv[1:]\nout = args[args.index('-o') + 1]\n"
                    "open(out, 'wb').write(b'C\\x06\\x00\\x1f' + open(args[-1], 'rb').read())\n"
                    % sys.executable)
    fake.chmod(0o755)
    return fake


class _CircuitPythonBoard:
    """A board on --port that answers as CircuitPython 9.2.1 does (no CircuitPython interpreter
    runs here); files written are kept in ``files``."""

    port = "fake-cp"

    def __init__(self):
        self.files = {}
        self.execs = []

    def eval(self, expr, what=""):
        if expr == "__import__('sys').path":
            return ["", "/", ".frozen", "/lib"]
        if "implementation.name" in expr:
            return "circuitpython"
        if "implementation.version" in expr:
            return (9, 2, 1)
        if "__version__" in expr:
            return "test"
        raise AssertionError("unexpected eval %r" % expr)

    def exec(self, code, what=""):
        self.execs.append(code)
        return "0\n" if "print(1)" in code else ""

    def mkdirs(self, folder):
        pass

    def write_file(self, path, data, what=""):
        self.files[path] = data


def test_install_port_mpy_on_a_circuitpython_board(tmp_path):
    from dipcal.commands import install
    from dipcal.errors import DipcalError
    import pytest
    b = _CircuitPythonBoard()
    said = []
    install.install_board(b, say=said.append, mpy=True, mpy_cross=str(_cp_compiler(tmp_path)))
    assert b.files and all(p.startswith("/lib/") and p.endswith(".mpy") for p in b.files), sorted(b.files)
    assert b.files["/lib/dipcal_device/apply.mpy"][:2] == b"C\x06"
    assert any("/lib/dipcal_device/apply.py" in c for c in b.execs)   # the stale .py removed
    assert any(".mpy files into /lib" in line for line in said), said
    # MicroPython's mpy-cross (PyPI's, in this venv) is refused for it, before anything is written
    b = _CircuitPythonBoard()
    with pytest.raises(DipcalError) as e:
        install.install_board(b, say=said.append, mpy=True)
    assert "CircuitPython 9.2.1 reads CircuitPython .mpy v6 files" in str(e.value), e.value
    assert "writes MicroPython .mpy" in str(e.value) and b.files == {}


def test_install_mpy_on_micropython_refuses_circuitpythons_compiler(board, tmp_path):
    r = run_dipcal("install", "--port", board.port, "--mpy", "--mpy-cross", _cp_compiler(tmp_path))
    assert r.returncode == 1, r.stdout + r.stderr
    err = r.stderr.strip()
    assert err.count("\n") == 0, err
    assert "writes CircuitPython .mpy v6 files, not MicroPython's" in err, err
    assert "give MicroPython's mpy-cross, or leave out --mpy" in err, err
    assert not os.path.exists(os.path.join(board.flash, "lib", "dipcal_device"))


def test_install_mpy_for_circuitpy_with_a_compiler_that_writes_its_format(tmp_path):
    """CircuitPython's own mpy-cross is not in any registry, so this stand-in (a script that
    writes a 'C' v6 header) shows the install path once the probe accepts a compiler."""
    drive = _circuitpy(tmp_path)
    (drive / "lib" / "dipcal_device").mkdir()
    (drive / "lib" / "dipcal_device" / "apply.py").write_text("# an older install\n")
    fake = _cp_compiler(tmp_path)
    r = run_dipcal("install", "--circuitpy", drive, "--mpy", "--mpy-cross", fake)
    assert r.returncode == 0, r.stderr
    assert ".mpy files into" in r.stdout
    pkg = drive / "lib" / "dipcal_device"
    names = sorted(os.listdir(pkg))
    assert "apply.mpy" in names and "apply.py" not in names, names
    assert (pkg / "apply.mpy").read_bytes()[:2] == b"C\x06"
    assert not [n for n in names if n.endswith(".tmp")]


def test_install_mpy_cross_needs_mpy(tmp_path):
    drive = _circuitpy(tmp_path)
    r = run_dipcal("install", "--circuitpy", drive, "--mpy-cross", "/bin/true")
    assert r.returncode == 1 and "--mpy-cross is used with --mpy" in r.stderr
