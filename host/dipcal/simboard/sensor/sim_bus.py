"""The I2C bus of the simulated board (MicroPython and CPython).

``SimBus(devices, clock)`` speaks both machine.I2C (``readfrom_mem_into``, ``readfrom_mem``,
``writeto_mem``, ``scan``) and busio.I2C (``try_lock``, ``unlock``, ``writeto``,
``readfrom_into``, ``writeto_then_readfrom``).  Every transfer costs the clock 20 µs +
23 µs/byte (400 kHz) through ``clock.advance_us``; every register write is recorded in
``bus.writes`` as (address, register, bytes).

A chip joins the bus by its addresses: ``devices`` is a dict {7-bit address: chip}, one chip
object may answer at several (the LSM9DS1's two dies: ``SimLSM9DS1.devices()``), and
``bus.devices[addr] = chip`` adds one later.  A chip needs two methods:

* ``readfrom_mem_into(addr, reg, buf)``: fill the bytearray ``buf`` from register ``reg``
  (as the host sent it, flag bits included) on;
* ``writeto_mem(addr, reg, data)``: store the bytes ``data`` from ``reg`` on;

and may have ``write_increments(addr, reg)`` (does a multi-byte write go on to the next
register? default yes), used by ``writes_to``.  An address with no chip answers OSError(19)
(ENODEV), as machine.I2C does for a NACK.
"""

import struct


class SimBus:
    """machine.I2C + busio.I2C look-alike over the chips in ``devices`` {address: chip}."""

    def __init__(self, devices, clock, us_per_byte=23, us_per_transfer=20):
        self.devices = dict(devices)
        self.clock = clock
        self.us_per_byte = us_per_byte
        self.us_per_transfer = us_per_transfer
        self.writes = []
        self._write_inc = []   # per entry of writes: did it auto-increment (for writes_to)
        self.reads = 0
        self._locked = False
        self._ptr = {}

    def _dev(self, addr):
        chip = self.devices.get(addr)
        if chip is None:
            raise OSError(19)  # ENODEV, as machine.I2C does for a NACK
        return chip

    def _cost(self, n):
        self.clock.advance_us(self.us_per_transfer + self.us_per_byte * n)

    def _write(self, addr, reg, data):
        chip = self._dev(addr)
        inc = chip.write_increments(addr, reg) if hasattr(chip, "write_increments") else True
        self.writes.append((addr, reg, data))
        self._write_inc.append(inc)
        chip.writeto_mem(addr, reg, data)

    def _read(self, addr, reg, n):
        self.reads += 1
        out = bytearray(n)
        self._dev(addr).readfrom_mem_into(addr, reg, out)
        return out

    @staticmethod
    def _fill(buf, data, start=0):
        # byte by byte: buf may be a memoryview of array('h')
        for i in range(len(data)):
            struct.pack_into("B", buf, start + i, data[i])

    # machine.I2C
    def scan(self):
        return sorted(self.devices)

    def writeto_mem(self, addr, reg, buf, addrsize=8):
        self._dev(addr)
        data = bytes(buf)
        self._cost(len(data) + 2)
        self._write(addr, reg, data)

    def readfrom_mem(self, addr, reg, n, addrsize=8):
        self._dev(addr)
        self._cost(n + 3)
        return bytes(self._read(addr, reg, n))

    def readfrom_mem_into(self, addr, reg, buf, addrsize=8):
        self._dev(addr)
        n = len(bytes(buf))  # byte length (buf may be a memoryview of array('h'))
        self._cost(n + 3)
        self._fill(buf, self._read(addr, reg, n))

    # busio.I2C
    def try_lock(self):
        if self._locked:
            return False
        self._locked = True
        return True

    def unlock(self):
        self._locked = False

    def _need_lock(self):
        if not self._locked:
            raise RuntimeError("Function requires lock")

    def writeto(self, addr, buf, start=0, end=None):
        self._need_lock()
        self._dev(addr)
        if end is None:
            end = len(buf)
        data = bytes(buf[start:end])
        self._cost(len(data) + 1)
        if not data:
            return  # probe
        self._ptr[addr] = data[0]
        if len(data) > 1:
            self._write(addr, data[0], data[1:])

    def readfrom_into(self, addr, buf, start=0, end=None):
        self._need_lock()
        self._dev(addr)
        if end is None:
            end = len(buf)
        self._cost(end - start + 1)
        self._fill(buf, self._read(addr, self._ptr.get(addr, 0), end - start), start)

    def writeto_then_readfrom(self, addr, out_buffer, in_buffer, out_start=0, out_end=None,
                              in_start=0, in_end=None):
        self._need_lock()
        self._dev(addr)
        if out_end is None:
            out_end = len(out_buffer)
        if in_end is None:
            in_end = len(in_buffer)
        data = bytes(out_buffer[out_start:out_end])
        if len(data) != 1:
            raise OSError(5)
        self._ptr[addr] = data[0]
        self._cost(in_end - in_start + 3)
        self._fill(in_buffer, self._read(addr, data[0], in_end - in_start), in_start)

    def deinit(self):
        pass

    def writes_to(self, addr, reg):
        """Recorded values landing in register ``reg`` of ``addr``, in order, each write
        taken as incrementing or not as the chip said when it was made."""
        out = []
        for k in range(len(self.writes)):
            a, r, data = self.writes[k]
            if a != addr:
                continue
            r &= 0x7F
            if not self._write_inc[k]:
                if r == reg:
                    out.extend(data)
            elif r <= reg < r + len(data):
                out.append(data[reg - r])
        return out
