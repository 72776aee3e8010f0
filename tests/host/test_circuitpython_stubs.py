"""The CircuitPython code path against ``circuitpython-stubs`` (CircuitPython's own PEP 561 stubs).

Every module that ships to the board (device/dipcal_device, shared_model/dipcal_model) is
read with ``ast``.  Whatever it asks of a CircuitPython module that the stubs describe
(board, busio, digitalio, supervisor, microcontroller, storage, usb_cdc, micropython, ...)
must exist there:

* ``import X`` / ``from X import name``;
* attribute chains on the module, also through an alias (``self._sup = supervisor`` then
  ``self._sup.runtime.serial_bytes_available``), followed into the stubs' classes and the
  types of their annotated attributes;
* names asked for by feature detection (``hasattr(X, "n")``, ``getattr(X, "n", d)``);
* keyword arguments of calls into those modules (``busio.I2C(.., frequency=..)``);
* methods and keywords called on objects of known CircuitPython classes (``BUS_OBJECTS``:
  the busio.I2C in ``cpbus.BusioRegs`` and ``cpbus._answers``, the digitalio.DigitalInOut in
  ``cpbus``);
* the ``board`` pins the code looks for exist on the Arduino Nano 33 BLE (the LSM9DS1
  board; ``board_definitions/arduino_nano_33_ble`` in the stubs).

``time``, ``sys``, ``os``, ``gc``, ``select``, ``json``, ``math``, ``struct``, ``array`` are
CPython standard-library names, which circuitpython-stubs does not describe: not checked here.
"""

import ast
import os
import re
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BOARD_SOURCES = [os.path.join(ROOT, top, pkg) for top, pkg in
                 (("device", "dipcal_device"), ("shared_model", "dipcal_model"))]
LSM9DS1_BOARD = "arduino_nano_33_ble"

# Functions that take a module as a parameter of the same name (the caller imports it)
MODULE_PARAMS = {"cpbus.py": ("board", "busio", "digitalio")}
# (module file, class or function, receiver expression) -> the CircuitPython class it is
BUS_OBJECTS = {
    ("cpbus.py", "BusioRegs", "self.i2c"): ("busio", "I2C"),
    ("cpbus.py", "_answers", "i2c"): ("busio", "I2C"),
    ("cpbus.py", "circuitpython_i2c", "p"): ("digitalio", "DigitalInOut"),
}


def _stub_root():
    for p in sys.path:
        if os.path.isfile(os.path.join(p, "board-stubs", "__init__.pyi")):
            return p
    pytest.fail("circuitpython-stubs is not installed (pip install -e .[test])")


STUBS = _stub_root()
STUB_MODULES = sorted(n[:-6] for n in os.listdir(STUBS)
                      if n.endswith("-stubs") and os.path.isfile(os.path.join(STUBS, n, "__init__.pyi")))


class Stub:
    """Names of one stub module: functions, classes (with members) and annotated variables."""

    def __init__(self, path):
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
        try:
            self.tree = ast.parse(text)
        except SyntaxError:
            # PEP 695 generics (``def const[T](expr: T)``) need Python 3.12: drop the [T]
            self.tree = ast.parse(re.sub(r"^(\s*(?:def|class) \w+)\[[^\]]*\]", r"\1", text, flags=re.M))
        self.names = self._members(self.tree.body)
        folder = os.path.dirname(path)
        for sub in os.listdir(folder):   # subpackages (ulab.numpy)
            if os.path.isfile(os.path.join(folder, sub, "__init__.pyi")):
                self.names.setdefault(sub, ast.Module(body=[], type_ignores=[]))

    @staticmethod
    def _members(body):
        out = {}
        for node in body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                out[node.name] = node
            elif isinstance(node, ast.ClassDef):
                out[node.name] = node
            elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                out[node.target.id] = node
            elif isinstance(node, ast.Assign):
                for t in node.targets:
                    if isinstance(t, ast.Name):
                        out[t.id] = node
            elif isinstance(node, (ast.Import, ast.ImportFrom)):
                for a in node.names:
                    out.setdefault((a.asname or a.name).split(".")[0], node)
        return out

    def resolve(self, chain):
        """The node for chain ("runtime", "serial_bytes_available"), or the first missing name."""
        scope = self.names
        node = None
        for i, name in enumerate(chain):
            if scope is None or name not in scope:
                return None, ".".join(chain[:i + 1])
            node = scope[name]
            if isinstance(node, ast.ClassDef):
                scope = self._members(node.body)
            elif isinstance(node, ast.AnnAssign) and isinstance(node.annotation, ast.Name) \
                    and isinstance(self.names.get(node.annotation.id), ast.ClassDef):
                scope = self._members(self.names[node.annotation.id].body)
            else:
                scope = None   # a function, a plain value: no attributes known beyond it
        return node, None


_stub_cache = {}


def stub(module, board=None):
    key = (module, board)
    if key not in _stub_cache:
        if board:
            path = os.path.join(STUBS, "board_definitions", board, "__init__.pyi")
        else:
            path = os.path.join(STUBS, module + "-stubs", "__init__.pyi")
        _stub_cache[key] = Stub(path)
    return _stub_cache[key]


def _keywords(fn):
    """Parameter names a stub function (or class __init__) takes; None if it takes **kw."""
    if isinstance(fn, ast.ClassDef):
        init = [n for n in fn.body if isinstance(n, ast.FunctionDef) and n.name == "__init__"]
        if not init:
            return set()
        fn = init[0]
    if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
        return None
    if fn.args.kwarg is not None:
        return None
    return {a.arg for a in fn.args.args + fn.args.kwonlyargs + fn.args.posonlyargs}


def _dotted(node):
    """'self.i2c.writeto' for an Attribute/Name chain, else None."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name):
        parts.append(node.id)
        return ".".join(reversed(parts))
    return None


def _scopes(tree):
    """(enclosing class-or-function name, node) for every node, outermost definition wins."""
    out = []

    def walk(node, owner):
        for child in ast.iter_child_nodes(node):
            o = owner
            if owner is None and isinstance(child, (ast.ClassDef, ast.FunctionDef)):
                o = child.name
            out.append((o, child))
            walk(child, o)
    walk(tree, None)
    return out


def _mark_parents(tree):
    for node in ast.walk(tree):
        for child in ast.iter_child_nodes(node):
            child._parent = node


def uses():
    """Every use of a stub-described module: (file:line, module, chain, keywords or None)."""
    found = []
    for base in BOARD_SOURCES:
        for name in sorted(os.listdir(base)):
            if not name.endswith(".py"):
                continue
            path = os.path.join(base, name)
            with open(path, encoding="utf-8") as fh:
                tree = ast.parse(fh.read(), path)
            _mark_parents(tree)
            where = os.path.relpath(path, ROOT)
            nodes = _scopes(tree)
            alias = {}   # local name or self.attr -> stub module
            for owner, node in nodes:
                if isinstance(node, ast.FunctionDef):
                    # a parameter named after the module is that module (cpbus takes board,
                    # busio and digitalio from its caller)
                    for arg in node.args.args:
                        if arg.arg in MODULE_PARAMS.get(name, ()):
                            alias[arg.arg] = arg.arg
                if isinstance(node, ast.Import):
                    for a in node.names:
                        if a.name in STUB_MODULES:
                            alias[a.asname or a.name] = a.name
                            found.append(("%s:%d" % (where, node.lineno), a.name, (), None))
                elif isinstance(node, ast.ImportFrom) and node.module in STUB_MODULES:
                    for a in node.names:
                        found.append(("%s:%d" % (where, node.lineno), node.module, (a.name,), None))
            for owner, node in nodes:
                if isinstance(node, ast.Assign) and isinstance(node.value, ast.Name) \
                        and node.value.id in alias:
                    for t in node.targets:
                        d = _dotted(t)
                        if d:
                            alias[d] = alias[node.value.id]
            for owner, node in nodes:
                at = "%s:%d" % (where, getattr(node, "lineno", 0))
                if isinstance(node, ast.Attribute) and not isinstance(getattr(node, "_parent", None), ast.Attribute):
                    d = _dotted(node)
                    if d:
                        for a in sorted(alias, key=len, reverse=True):
                            if d.startswith(a + "."):
                                found.append((at, alias[a], tuple(d[len(a) + 1:].split(".")), None))
                                break
                if isinstance(node, ast.Call):
                    f = _dotted(node.func)
                    kws = tuple(k.arg for k in node.keywords if k.arg)
                    if f in ("hasattr", "getattr") and len(node.args) >= 2 \
                            and isinstance(node.args[1], ast.Constant) and _dotted(node.args[0]) in alias:
                        found.append((at, alias[_dotted(node.args[0])], (node.args[1].value,), None))
                    if f and kws:
                        for a in sorted(alias, key=len, reverse=True):
                            if f.startswith(a + "."):
                                found.append((at, alias[a], tuple(f[len(a) + 1:].split(".")), kws))
                                break
                    if f and "." in f:
                        recv, _, meth = f.rpartition(".")
                        cls = BUS_OBJECTS.get((name, owner, recv))
                        if cls:
                            found.append((at, cls[0], (cls[1], meth), kws))
    return found


USES = uses()


def test_the_stubs_are_circuitpythons_own():
    from importlib import metadata
    dist = metadata.distribution("circuitpython-stubs")
    assert dist.metadata["Name"] == "circuitpython-stubs"
    assert int(dist.version.split(".")[0]) >= 10
    for m in ("board", "busio", "digitalio", "supervisor", "microcontroller", "micropython"):
        assert m in STUB_MODULES, m


def test_the_scan_finds_what_the_circuitpython_path_uses():
    """A blind scan passes trivially: it must see the uses we know are there."""
    seen = {(m, c) for _, m, c, _ in USES}
    for need in (("board", ("I2C",)), ("busio", ("I2C",)), ("digitalio", ("DigitalInOut",)),
                 ("busio", ("I2C", "writeto_then_readfrom")), ("busio", ("I2C", "try_lock")),
                 ("busio", ("I2C", "scan")), ("digitalio", ("DigitalInOut", "switch_to_output")),
                 ("micropython", ("const",))):
        assert need in seen, (need, sorted(seen))


@pytest.mark.parametrize("use", USES, ids=["%s %s.%s" % (u[0], u[1], ".".join(u[2])) for u in USES])
def test_each_use_exists_in_the_stubs(use):
    at, module, chain, kws = use
    if not chain:
        assert os.path.isfile(os.path.join(STUBS, module + "-stubs", "__init__.pyi"))
        return
    s = stub(module)
    node, missing = s.resolve(chain)
    if node is None and module == "board":
        # board pins are board-specific: the LSM9DS1 board's definition must have them
        node, missing = stub("board", LSM9DS1_BOARD).resolve(chain)
        assert node is not None, "%s: board.%s is not a pin of %s in circuitpython-stubs" % (
            at, missing, LSM9DS1_BOARD)
    assert node is not None, "%s: %s.%s does not exist in circuitpython-stubs" % (at, module, missing)
    if kws:
        allowed = _keywords(node)
        if allowed is not None:
            bad = [k for k in kws if k not in allowed]
            assert not bad, "%s: %s.%s takes no keyword %s (it takes %s)" % (
                at, module, ".".join(chain), ", ".join(bad), ", ".join(sorted(allowed - {"self"})))


def test_the_power_pins_exist_on_the_lsm9ds1_board():
    sys.path.insert(0, os.path.join(ROOT, "device"))
    try:
        from dipcal_device import cpbus
    finally:
        sys.path.pop(0)
    nano = stub("board", LSM9DS1_BOARD)
    for pin in cpbus.POWER_PINS + ("SCL1", "SDA1", "I2C"):
        assert nano.resolve((pin,))[0] is not None, pin


def test_a_call_circuitpython_lacks_fails_the_check():
    """The check itself: names CircuitPython does not have are caught."""
    assert stub("supervisor").resolve(("ticks_us",))[0] is None
    assert stub("busio").resolve(("I2C", "readfrom_mem_into"))[0] is None     # machine.I2C only
    assert stub("supervisor").resolve(("runtime", "serial_bytes_available"))[0] is not None
    init = stub("busio").resolve(("I2C",))[0]
    assert "freq" not in _keywords(init) and "frequency" in _keywords(init)
