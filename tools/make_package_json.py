"""Write package.json, the mip manifest of the board-side code (shared model + device package).

Usage: python3 tools/make_package_json.py [--check]

``mpremote mip install ./package.json`` (or ``github:OWNER/dipcal``) then copies every
listed file to the board's ``lib``.  ``--check`` exits 1 when package.json is stale
(the test suite runs it).  No driver is a dependency: ``dipcal_device.lsm9ds1reg`` reads
the LSM9DS1 itself (micropython-lib's ``lsm9ds1`` or ``adafruit_lsm9ds1`` can be used
instead, through ``dipcal_device.drivers``, by those who have them).
"""

import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = (("shared_model", "dipcal_model"), ("device", "dipcal_device"))


def board_files(root=ROOT):
    """(target path on the board, path in the repo) for every board-side module."""
    out = []
    for top, pkg in PACKAGES:
        base = os.path.join(root, top, pkg)
        for name in sorted(os.listdir(base)):
            if name.endswith(".py"):
                out.append((pkg + "/" + name, top + "/" + pkg + "/" + name))
    return out


def manifest(root=ROOT):
    sys.path.insert(0, os.path.join(root, "shared_model"))
    from dipcal_model import __version__
    return {"urls": [list(p) for p in board_files(root)], "deps": [], "version": __version__}


def text(root=ROOT):
    return json.dumps(manifest(root), indent=2) + "\n"


def main(argv):
    path = os.path.join(ROOT, "package.json")
    want = text()
    if "--check" in argv:
        try:
            with open(path) as fh:
                have = fh.read()
        except OSError:
            have = ""
        if have != want:
            print("package.json is stale: run python3 tools/make_package_json.py")
            return 1
        print("package.json lists %d files" % len(manifest()["urls"]))
        return 0
    with open(path, "w") as fh:
        fh.write(want)
    print("wrote %s (%d files)" % (path, len(manifest()["urls"])))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
