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

Objects built from the stubs (``StubObject``, ``StubModule``): exactly the stub's members
with the stub's signatures (positional count, keyword names), AttributeError for anything
else.  ``board`` (the Nano 33 BLE definition), ``busio`` and ``digitalio`` made of them, over
the simulated LSM9DS1, run ``cpbus.circuitpython_i2c``, dipcal's own reader, a short logger
Session, ``drivers.AdafruitLSM9DS1`` with the real Adafruit library, and the CircuitPython
branch of ``sensors.make_sensor`` (through its ``_circuitpython()`` switch): every call made
on those objects, by whatever code, is checked.

Imports inside CircuitPython code (``== "circuitpython"`` branches, ``try:`` blocks importing
a stub module, cpbus.py, drivers.AdafruitLSM9DS1) may name only stub modules, dipcal's own,
``adafruit_lsm9ds1`` and ``CP_STANDARD`` (time, sys, os, gc, select, json, math, struct,
array, errno: CircuitPython has them; circuitpython-stubs does not describe them, so their
attributes are not checked here).

Each check is shown to fail on a planted mistake (``test_a_call_circuitpython_lacks_*``,
``test_an_import_circuitpython_lacks_is_caught``).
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


# ---------------------------------------------------------------------------------------------
# Running the CircuitPython path on objects built from the stubs.  The scan above sees only
# the calls it can attribute to a CircuitPython class; these fakes have exactly the members
# the stubs give (with the stubs' signatures: positional count, keyword names) and raise
# AttributeError for anything else, so any call the code makes on them is checked, wherever
# the object travels (cpbus, lsm9ds1reg, drivers, the logger).

import inspect  # noqa: E402
import types  # noqa: E402

SIM_DIR = os.path.join(ROOT, "host", "dipcal", "simboard", "sensor")


def _signature(fn):
    """inspect.Signature of a stub function (``self`` dropped)."""
    a = fn.args
    P = inspect.Parameter
    pos = a.posonlyargs + a.args
    first_default = len(pos) - len(a.defaults)
    params = []
    for i, arg in enumerate(pos):
        kind = P.POSITIONAL_ONLY if arg in a.posonlyargs else P.POSITIONAL_OR_KEYWORD
        params.append(P(arg.arg, kind, default=P.empty if i < first_default else None))
    if a.vararg:
        params.append(P(a.vararg.arg, P.VAR_POSITIONAL))
    for arg, d in zip(a.kwonlyargs, a.kw_defaults):
        params.append(P(arg.arg, P.KEYWORD_ONLY, default=P.empty if d is None else None))
    if a.kwarg:
        params.append(P(a.kwarg.arg, P.VAR_KEYWORD))
    if params and params[0].name == "self":
        params = params[1:]
    return inspect.Signature(params)


def _checked(where, fn_node, impl):
    sig = _signature(fn_node)

    def call(*args, **kw):
        try:
            sig.bind(*args, **kw)
        except TypeError as e:
            raise TypeError("%s%s called as in no CircuitPython: %s" % (where, sig, e)) from None
        return impl(*args, **kw)
    return call


USED = set()   # (module.Class, member) the runs below touched, for the coverage assertion


class StubObject:
    """An instance of stub class ``module.cls``: its members come from ``impl`` (the simulated
    part), anything the stub class lacks is an AttributeError."""

    def __init__(self, module, cls, impl):
        node = stub(module).resolve((cls,))[0]
        assert isinstance(node, ast.ClassDef), (module, cls)
        self.__dict__.update(_members=Stub._members(node.body), _impl=impl, _where="%s.%s" % (module, cls))

    def __getattr__(self, name):
        m = self._members.get(name)
        if m is None or name.startswith("__"):
            raise AttributeError("%s has no %r in circuitpython-stubs" % (self._where, name))
        USED.add((self._where, name))
        value = getattr(self._impl, name)
        if isinstance(m, ast.FunctionDef):
            return _checked("%s.%s" % (self._where, name), m, value)
        return value

    def __setattr__(self, name, value):
        if name not in self._members:
            raise AttributeError("%s has no %r in circuitpython-stubs" % (self._where, name))
        USED.add((self._where, name))
        setattr(self._impl, name, value)


class StubModule(types.ModuleType):
    """Module ``name`` with the stub's names only; ``impls`` gives the test's implementation of
    each name used (a class's constructor is checked against the stub's ``__init__``)."""

    def __init__(self, name, impls, board=None):
        super().__init__(name)
        self.__dict__["_stub"] = stub(name, board)
        self.__dict__["_impls"] = impls

    def __getattr__(self, attr):
        node, missing = self._stub.resolve((attr,))
        if node is None:
            raise AttributeError("module %r has no %r in circuitpython-stubs" % (self.__name__, attr))
        USED.add((self.__name__, attr))
        if attr not in self._impls:
            raise AttributeError("%s.%s exists in CircuitPython but this test has no stand-in "
                                 "for it: add one" % (self.__name__, attr))
        impl = self._impls[attr]
        if isinstance(node, ast.ClassDef):
            init = [n for n in node.body if isinstance(n, ast.FunctionDef) and n.name == "__init__"]
            return _checked("%s.%s" % (self.__name__, attr), init[0], impl) if init else impl
        if isinstance(node, ast.FunctionDef):
            return _checked("%s.%s" % (self.__name__, attr), node, impl)
        return impl


class _Pin:
    def __init__(self, name):
        self.name = name


class _EmptyBus:
    """What board.I2C() gives on a Nano 33 BLE with nothing on the header pins."""

    def try_lock(self):
        return True

    def unlock(self):
        pass

    def scan(self):
        return []

    def deinit(self):
        pass


class _PinState:
    def __init__(self, pin, powered):
        self.pin = pin
        self.powered = powered
        self.value = False

    def switch_to_output(self, value=False, drive_mode=None):
        self.value = value
        if value:
            self.powered.add(self.pin.name)

    def deinit(self):
        pass


def circuitpython_nano(chip_bus):
    """(board, busio, digitalio) of an Arduino Nano 33 BLE Sense from the stubs, the LSM9DS1
    (``chip_bus``, a sim_bus.SimBus) on SCL1/SDA1, answering once VDD_ENV is high."""
    pins = {n: _Pin(n) for n in ("SCL", "SDA", "SCL1", "SDA1", "VDD_ENV", "R_PULLUP")}
    powered = set()
    opened = []

    def board_i2c():
        return StubObject("busio", "I2C", _EmptyBus())

    def busio_i2c(scl, sda, frequency=100000, timeout=255):
        assert (scl.name, sda.name) == ("SCL1", "SDA1"), (scl.name, sda.name)
        assert "VDD_ENV" in powered, "the internal bus was opened before its sensor supply"
        opened.append(frequency)
        return StubObject("busio", "I2C", chip_bus)

    board = StubModule("board", dict(pins, I2C=board_i2c), board=LSM9DS1_BOARD)
    busio = StubModule("busio", {"I2C": busio_i2c})
    digitalio = StubModule("digitalio", {"DigitalInOut": lambda pin: StubObject(
        "digitalio", "DigitalInOut", _PinState(pin, powered))})
    board.__dict__["_powered"] = powered
    board.__dict__["_opened"] = opened
    return board, busio, digitalio


@pytest.fixture
def cp_device(monkeypatch):
    """dipcal_device and the simulator importable; cpbus's per-boot cache emptied."""
    for p in (os.path.join(ROOT, "device"), os.path.join(ROOT, "shared_model"), SIM_DIR):
        monkeypatch.syspath_prepend(p)
    from dipcal_device import cpbus
    monkeypatch.setattr(cpbus, "_cp", {})
    import _simkit
    return _simkit


def _nano(sim, ms=4000, motion=None):
    motion = motion or sim.Motion(sim.orientation((0.3, -0.2, 0.93))).still(ms)
    clock, chip, bus = sim.make_board(motion)
    return (clock, chip, bus) + circuitpython_nano(bus)


def test_circuitpython_i2c_own_reader_and_a_session_on_stub_objects(cp_device, tmp_path):
    sim = cp_device
    from dipcal_device import cpbus, logger, plans
    from dipcal_device.lsm9ds1reg import LSM9DS1
    targets = plans.get("12").targets[:3]
    motion = sim.guided_motion(targets, hold_ms=2500, move_ms=800)
    clock, chip, bus, board, busio, digitalio = _nano(sim, motion=motion)
    i2c = cpbus.circuitpython_i2c(board, busio, digitalio)
    assert isinstance(i2c, StubObject) and board._opened == [400000]
    assert board._powered == {"VDD_ENV", "R_PULLUP"}
    s = LSM9DS1(i2c)
    assert type(s.regs).__name__ == "BusioRegs" and s.meta["mag_odr_hz"] == 80.0
    out = [0.0] * 9
    s.read(out)
    sess = logger.Session(s, plan="12", path=str(tmp_path / "log.csv"), clock=clock,
                          printer=sim.Capture(), max_poses=3)
    res = sess.run(max_ms=motion.duration_ms + 2000)
    assert res["poses"] == 3, res
    for need in (("busio.I2C", "writeto_then_readfrom"), ("busio.I2C", "writeto"),
                 ("busio.I2C", "try_lock"), ("busio.I2C", "unlock"), ("busio.I2C", "scan"),
                 ("digitalio.DigitalInOut", "switch_to_output"), ("board", "SCL1"), ("board", "I2C")):
        assert need in USED, (need, sorted(USED))


def test_adafruit_adapter_on_stub_objects(cp_device):
    pytest.importorskip("adafruit_lsm9ds1", reason="pip install -e .[test]")
    sim = cp_device
    from dipcal_device import cpbus, drivers
    clock, chip, bus, board, busio, digitalio = _nano(sim)
    i2c = cpbus.circuitpython_i2c(board, busio, digitalio)
    s = drivers.AdafruitLSM9DS1(i2c)
    clock.sleep_ms(50)
    out = [0.0] * 9
    s.read(out)
    assert s.meta["driver"] == "adafruit_lsm9ds1" and chip.m[0x20] == 0x7C
    assert ("busio.I2C", "readfrom_into") in USED or ("busio.I2C", "writeto_then_readfrom") in USED


def test_make_sensor_circuitpython_branch_on_stub_modules(cp_device, monkeypatch):
    sim = cp_device
    from dipcal_device import sensors
    clock, chip, bus, board, busio, digitalio = _nano(sim)
    for name, mod in (("board", board), ("busio", busio), ("digitalio", digitalio)):
        monkeypatch.setitem(sys.modules, name, mod)
    monkeypatch.setattr(sensors, "_circuitpython", lambda: True)
    s = sensors.make_sensor(accel_range_g=8)
    assert s.meta["accel_range_g"] == 8 and board._opened == [400000]


def test_a_call_circuitpython_lacks_fails_on_the_stub_objects(cp_device):
    """The fakes themselves: machine.I2C's method, a positional start=, a wrong keyword."""
    sim = cp_device
    clock, chip, bus, board, busio, digitalio = _nano(sim)
    i2c = StubObject("busio", "I2C", bus)
    with pytest.raises(AttributeError, match="busio.I2C has no 'readfrom_mem_into'"):
        i2c.readfrom_mem_into(0x6B, 0x0F, bytearray(1))
    assert not hasattr(i2c, "readfrom_mem")          # feature detection sees it absent
    assert i2c.try_lock()
    with pytest.raises(TypeError, match="called as in no CircuitPython"):
        i2c.writeto(0x6B, b"\x0f", 0, 1)              # start/end are keyword-only
    with pytest.raises(TypeError, match="called as in no CircuitPython"):
        busio.I2C(board.SCL1, board.SDA1, freq=400000)
    with pytest.raises(AttributeError, match="module 'board' has no 'D13'"):
        board.D13
    with pytest.raises(AttributeError, match="no stand-in"):
        StubModule("busio", {}).SPI


# ---------------------------------------------------------------------------------------------
# Imports inside CircuitPython code: only modules the stubs describe, dipcal's own, the
# Adafruit driver, and a short list of standard modules CircuitPython has.  CircuitPython
# code is: the ``if sys.implementation.name == "circuitpython":`` branches (and
# ``_circuitpython()``), ``try:`` blocks that import a stub module (feature detection), the
# CircuitPython-only module cpbus.py and class drivers.AdafruitLSM9DS1.

CP_STANDARD = ("array", "errno", "gc", "json", "math", "os", "select", "struct", "sys", "time")
CP_OTHER = ("adafruit_lsm9ds1",)   # circup install, Adafruit's CircuitPython library
CP_ONLY = {"cpbus.py": None, "drivers.py": ("AdafruitLSM9DS1",)}


def _is_cp_test(node):
    """``sys.implementation.name == "circuitpython"`` or ``_circuitpython()``."""
    if isinstance(node, ast.Call) and _dotted(node.func) in ("_circuitpython",):
        return "body"
    if isinstance(node, ast.Compare) and len(node.ops) == 1 and \
            any(isinstance(x, ast.Constant) and x.value == "circuitpython"
                for x in [node.left] + node.comparators):
        return "body" if isinstance(node.ops[0], ast.Eq) else "orelse"
    return None


def circuitpython_regions(tree, name):
    """AST nodes whose bodies run only on CircuitPython."""
    out = []
    if name in CP_ONLY:
        if CP_ONLY[name] is None:
            return [tree]
        out += [n for n in ast.walk(tree) if isinstance(n, ast.ClassDef) and n.name in CP_ONLY[name]]
    for node in ast.walk(tree):
        if isinstance(node, ast.If):
            side = _is_cp_test(node.test)
            if side:
                out.append(ast.Module(body=getattr(node, side), type_ignores=[]))
        elif isinstance(node, ast.Try):
            for sub in node.body:
                if isinstance(sub, ast.Import) and any(a.name in STUB_MODULES for a in sub.names):
                    out.append(ast.Module(body=node.body, type_ignores=[]))
                    break
    return out


def circuitpython_imports(sources=None):
    """(file:line, module) for each import inside CircuitPython code."""
    found = []
    for base in sources or BOARD_SOURCES:
        for name in sorted(os.listdir(base)):
            if not name.endswith(".py"):
                continue
            path = os.path.join(base, name)
            with open(path, encoding="utf-8") as fh:
                tree = ast.parse(fh.read(), path)
            for region in circuitpython_regions(tree, name):
                for node in ast.walk(region):
                    where = "%s:%d" % (os.path.relpath(path, ROOT), getattr(node, "lineno", 0))
                    if isinstance(node, ast.Import):
                        found += [(where, a.name) for a in node.names]
                    elif isinstance(node, ast.ImportFrom):
                        found.append((where, node.module))
    return sorted(set(found))


def _allowed(module):
    top = module.split(".")[0]
    return top in STUB_MODULES or top in CP_STANDARD or top in CP_OTHER or \
        top in ("dipcal_device", "dipcal_model")


def test_circuitpython_code_imports_only_what_circuitpython_has():
    found = circuitpython_imports()
    modules = {m for _, m in found}
    # the scan sees the CircuitPython imports we know are there
    for need in ("board", "busio", "digitalio", "supervisor", "adafruit_lsm9ds1", "dipcal_device.cpbus"):
        assert need in modules, (need, found)
    bad = ["%s: import %s" % (w, m) for w, m in found if not _allowed(m)]
    assert bad == [], "not in CircuitPython (circuitpython-stubs) nor in %s: %s" % (
        ", ".join(CP_STANDARD), "; ".join(bad))


def test_an_import_circuitpython_lacks_is_caught(tmp_path):
    (tmp_path / "x.py").write_text(
        "import sys\n"
        "def f():\n"
        "    if sys.implementation.name == 'circuitpython':\n"
        "        import machine\n"
        "        import board\n"
        "    else:\n"
        "        import machine as m2\n"
        "def g():\n"
        "    if sys.implementation.name != 'circuitpython':\n"
        "        import machine as m3\n"
        "    else:\n"
        "        import ulab.numpy\n"
        "        import framebuf\n"
        "try:\n"
        "    import supervisor\n"
        "    import pyb\n"
        "except ImportError:\n"
        "    pass\n")
    found = circuitpython_imports([str(tmp_path)])
    assert sorted(m for _, m in found if not _allowed(m)) == ["framebuf", "machine", "pyb"], found
