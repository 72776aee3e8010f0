"""The simulator's parts (host/dipcal/simboard/sensor) against each other and the reader."""

import pytest

import sim_lsm9ds1
from sim_bus import SimBus
from sim_clock import SimClock
from sim_motion import Motion, orientation
from dipcal_device import lsm9ds1reg


def test_chip_registers_agree_with_the_reader():
    """The simulator names the registers independently of lsm9ds1reg (a shared wrong number
    would pass every test); under CPython both names are attributes, so they can meet here."""
    shared = [n for n in dir(sim_lsm9ds1) if n[:1] == "_" and n[1:].isupper() and hasattr(lsm9ds1reg, n)]
    for name in ("_WHO_AM_I", "_CTRL_REG1_G", "_CTRL_REG6_XL", "_CTRL_REG8", "_CTRL_REG9", "_FIFO_CTRL",
                 "_OUT_G", "_OUT_XL", "_CTRL_REG1_M", "_CTRL_REG2_M", "_CTRL_REG3_M", "_OUT_M", "_XG_ID",
                 "_MAG_ID", "_SOFT_RST", "_AUTO_INC"):
        assert name in shared, name
    for name in shared:
        assert getattr(sim_lsm9ds1, name) == getattr(lsm9ds1reg, name), name
    # the reader's one reset write is IF_ADD_INC | SW_RESET
    assert lsm9ds1reg._SW_RESET == sim_lsm9ds1._IF_ADD_INC | sim_lsm9ds1._SW_RESET_BIT

class _Echo:
    """A chip of one register file: the two methods a chip on SimBus needs, nothing else."""

    def __init__(self):
        self.regs = bytearray(16)

    def readfrom_mem_into(self, addr, reg, buf):
        for i in range(len(buf)):
            buf[i] = self.regs[(reg + i) & 15]

    def writeto_mem(self, addr, reg, data):
        for i in range(len(data)):
            self.regs[(reg + i) & 15] = data[i]


def test_a_second_chip_joins_the_bus_by_address():
    clock, chip, bus = sim_lsm9ds1.make_board(Motion(orientation((0, 0, 1))).still(1000))
    echo = _Echo()
    bus.devices[0x10] = echo
    assert bus.scan() == [0x10, 0x1E, 0x6B]
    t0 = clock.t_us
    bus.writeto_mem(0x10, 3, b"\x01\x02")
    assert clock.t_us - t0 == 20 + 23 * 4         # a 400 kHz transfer: 2 address + 2 data bytes
    assert bus.readfrom_mem(0x10, 3, 2) == b"\x01\x02" and bus.writes_to(0x10, 4) == [2]
    assert bus.readfrom_mem(0x6B, 0x0F, 1) == b"\x68"     # the LSM9DS1 still answers
    with pytest.raises(OSError):
        bus.readfrom_mem(0x11, 0, 1)                      # nothing there: a NACK
    # busio.I2C on the same chips
    assert bus.try_lock()
    buf = bytearray(2)
    bus.writeto_then_readfrom(0x10, b"\x03", buf)
    assert buf == b"\x01\x02"
    bus.unlock()


def test_a_bus_of_its_own_clock():
    clock = SimClock()
    bus = SimBus({0x10: _Echo()}, clock)
    bus.readfrom_mem(0x10, 0, 4)
    assert clock.t_us == 20 + 23 * 7 and bus.reads == 1
