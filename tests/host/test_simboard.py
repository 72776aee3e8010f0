"""The simulator's parts (host/dipcal/simboard/sensor) against each other and the reader."""

import os
import subprocess

import pytest

import sim_lsm9ds1
from conftest import MPREMOTE, ROOT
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


# ---------------------------------------------------------------- the board's clock
def _flash_with_the_package(flash):
    """The board's lib/ as `dipcal install` leaves it (dipcal_model, dipcal_device), copied."""
    import shutil
    for pkg, src in (("dipcal_model", "shared_model"), ("dipcal_device", "device")):
        shutil.copytree(os.path.join(ROOT, src, pkg), os.path.join(flash, "lib", pkg),
                        ignore=shutil.ignore_patterns("__pycache__"))


CLOCK_CODE = """
import time, machine
bus = machine.I2C(0)
bus.writeto_mem(0x6B, 0x20, b"\\x60")          # CTRL_REG6_XL: 119 Hz
chip = bus._b.devices[0x6B]
bus.readfrom_mem(0x6B, 0x28, 6)
i0 = chip._xg_idx
t0 = time.ticks_ms()
time.sleep_ms(%d)
bus.readfrom_mem(0x6B, 0x28, 6)
print("CLOCK", time.ticks_diff(time.ticks_ms(), t0), chip._xg_idx - i0)
"""


@pytest.mark.parametrize("speed,sleep_ms", [("1", 1500), ("max", 60000)])
def test_the_board_clock_and_the_chip_follow_the_speed(tmp_path, speed, sleep_ms):
    """Real time by default; "max" skips the sleeps, and the chip's samples follow the board's
    clock either way (119 Hz: one new sample per 8.4 ms of board time)."""
    import time
    from dipcal import simulate
    from dipcal.simboard import SimBoard
    board = SimBoard(str(tmp_path), simulate.make_truth(3), speed=speed)
    _flash_with_the_package(board.flash)
    assert os.path.exists(os.path.join(board.firmware, "time.py")) == (speed != "1")
    with board:
        t0 = time.monotonic()
        r = subprocess.run([MPREMOTE, "connect", board.port, "exec", CLOCK_CODE % sleep_ms],
                           capture_output=True, text=True, timeout=120)
        wall_s = time.monotonic() - t0
    assert r.returncode == 0, r.stdout + r.stderr
    board_ms, samples = [int(x) for x in r.stdout.split("CLOCK")[1].split()]
    assert board_ms >= sleep_ms and samples >= int(sleep_ms * 0.119) - 1, r.stdout
    if speed == "1":
        assert wall_s >= sleep_ms / 1000.0            # it really waited
    else:
        assert wall_s < sleep_ms / 2000.0             # a minute of board time in far less


def test_a_bad_speed_is_refused_naming_where_it_came_from(monkeypatch):
    from dipcal.errors import DipcalError
    from dipcal.simboard import SPEED_ENV, board_speed
    assert board_speed("max") == 0.0 and board_speed(4) == 4.0
    monkeypatch.delenv(SPEED_ENV, raising=False)
    assert board_speed() == 1.0
    monkeypatch.setenv(SPEED_ENV, "0.5")
    with pytest.raises(DipcalError) as e:
        board_speed()
    assert "DIPCAL_SIM_SPEED='0.5'" in str(e.value) and ">= 1" in str(e.value) and "max" in str(e.value)
