"""CircuitPython: the busio.I2C bus the LSM9DS1 is on (used by ``sensors.make_sensor``), and
register access through busio.I2C (``BusioRegs``, used by ``lsm9ds1reg`` for such a bus).

Example::

    import board, busio, digitalio
    from dipcal_device.cpbus import circuitpython_i2c
    i2c = circuitpython_i2c(board, busio, digitalio)        # or scl="SCL1", sda="SDA1"
"""

class BusioRegs:
    """Register access through a busio.I2C-style bus (try_lock / writeto / writeto_then_readfrom)."""

    def __init__(self, i2c):
        self.i2c = i2c
        self._out = bytearray(2)
        self._b1 = bytearray(1)

    def _lock(self):
        while not self.i2c.try_lock():
            pass

    def write(self, addr, reg, val):
        self._out[0] = reg
        self._out[1] = val & 0xFF
        self._lock()
        try:
            self.i2c.writeto(addr, self._out)
        finally:
            self.i2c.unlock()

    def read(self, addr, reg):
        self.read_into(addr, reg, self._b1)
        return self._b1[0]

    def read_into(self, addr, reg, buf):
        self._out[0] = reg
        self._lock()
        try:
            self.i2c.writeto_then_readfrom(addr, self._out, buf, out_end=1)
        finally:
            self.i2c.unlock()


_XG_ADDRESSES = (0x6B, 0x6A)
POWER_PINS = ("VDD_ENV", "R_PULLUP")  # Arduino Nano 33 BLE (Sense): sensor supply, I2C pull-ups
_cp = {}  # CircuitPython: the bus and the power pins opened here, kept for a second make_sensor


def _pin(board, name):
    if isinstance(name, int):
        raise ValueError("on CircuitPython give pin names, e.g. scl=\"SCL1\", sda=\"SDA1\" (not %d)" % name)
    if not isinstance(name, str):
        return name
    p = getattr(board, name, None)
    if p is None:
        raise ValueError("board.%s does not exist on this board; give pin names from dir(board), "
                         "e.g. scl=\"SCL\", sda=\"SDA\"" % name)
    return p


def _answers(i2c, addresses):
    while not i2c.try_lock():
        pass
    try:
        found = i2c.scan()
    finally:
        i2c.unlock()
    for a in addresses:
        if a in found:
            return True
    return False


def circuitpython_i2c(board, busio, digitalio, scl=None, sda=None, freq=400000):
    """busio.I2C for the LSM9DS1 on CircuitPython: ``scl``/``sda`` pins (names such as "SCL1",
    or Pins) when given; else board.I2C() when an LSM9DS1 answers there; else the board's
    second bus SCL1/SDA1 (the Arduino Nano 33 BLE and BLE Sense have the IMU on that internal
    bus, powered through VDD_ENV with pull-ups on R_PULLUP, switched on first as Arduino's
    own core does)."""
    if "i2c" in _cp:
        return _cp["i2c"]
    if scl is not None or sda is not None:
        if scl is None or sda is None:
            raise ValueError("give both scl and sda pin names, or neither")
        i2c = busio.I2C(_pin(board, scl), _pin(board, sda), frequency=freq)
    else:
        i2c = None
        why = None
        try:
            i2c = board.I2C()
        except (RuntimeError, ValueError, AttributeError) as e:
            why = e  # e.g. "No pull up found on SDA or SCL": nothing on the header pins
        if (i2c is None or not _answers(i2c, _XG_ADDRESSES)) and hasattr(board, "SCL1") and hasattr(board, "SDA1"):
            pins = []
            for name in POWER_PINS:
                if hasattr(board, name):
                    p = digitalio.DigitalInOut(getattr(board, name))
                    p.switch_to_output(value=True)
                    pins.append(p)
            if pins:
                import time
                time.sleep(0.05)  # LSM9DS1 boot after power-up
                _cp["power"] = pins
            i2c = busio.I2C(board.SCL1, board.SDA1, frequency=freq)
        elif i2c is None:
            raise OSError("no I2C bus: board.I2C() failed (%s); wire the LSM9DS1 to SCL/SDA with "
                          "pull-ups, or give scl= and sda= pin names" % why)
    _cp["i2c"] = i2c
    return i2c
