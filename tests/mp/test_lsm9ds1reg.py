"""dipcal's own LSM9DS1 reader on the register-level simulator (pytest and MicroPython unix port)."""

from array import array

import _simkit as sim
from dipcal_device import lsm9ds1reg, sensors
from dipcal_device.lsm9ds1reg import LSM9DS1
from _mptest import check, raises


def _board(ms=1000, **kw):
    motion = sim.Motion(sim.orientation((0.3, -0.2, 0.93))).still(ms)
    return sim.make_board(motion, **kw)


def _c16(regs, at):
    v = regs[at] | (regs[at + 1] << 8)
    return v - 65536 if v & 0x8000 else v


class _BusioOnly:
    """The simulated bus seen through busio.I2C's methods only (as on CircuitPython)."""

    def __init__(self, bus):
        self.b = bus

    def try_lock(self):
        return self.b.try_lock()

    def unlock(self):
        self.b.unlock()

    def writeto(self, addr, buf, start=0, end=None):
        self.b.writeto(addr, buf, start, end)

    def writeto_then_readfrom(self, addr, out_buffer, in_buffer, out_start=0, out_end=None,
                              in_start=0, in_end=None):
        self.b.writeto_then_readfrom(addr, out_buffer, in_buffer, out_start, out_end, in_start, in_end)


def test_resets_then_writes_and_reads_back_the_logger_settings():
    clock, chip, bus = _board()
    s = LSM9DS1(bus)
    xg, mag = chip.xg_address, chip.mag_address
    check(bus.writes_to(xg, 0x22)[0] == 0x05, "first write to CTRL_REG8 is not SW_RESET with IF_ADD_INC")
    check(bus.writes_to(mag, 0x21)[0] == 0x04, "first write to CTRL_REG2_M is not SOFT_RST")
    check(chip.m[0x20] == 0x7C and chip.mag_odr() == 80.0,
          "m[0x20] %r, mag_odr %r", chip.m[0x20], chip.mag_odr())       # UHP, 80 Hz
    check(chip.m[0x23] == 0x0C and chip.m[0x22] == 0x00 and chip.m[0x24] == 0x40,
          "m[0x23] %r, m[0x22] %r, m[0x24] %r", chip.m[0x23], chip.m[0x22], chip.m[0x24])
    check(chip.xg[0x10] == 0x40 and chip.xg[0x20] == 0x50 and chip.xg_odr() == 59.5,
          "xg[0x10] %r, xg[0x20] %r, xg_odr %r",  # 59.5 Hz, 245 dps, 4 g
          chip.xg[0x10], chip.xg[0x20], chip.xg_odr())
    check(chip.xg[0x23] & 0x02 == 0 and chip.xg[0x2E] == 0x00,
          "xg[0x23] %r, xg[0x2E] %r", chip.xg[0x23], chip.xg[0x2E])   # FIFO off, bypass
    check(chip.xg[0x22] == 0x44, "xg[0x22] %r", chip.xg[0x22])   # BDU, auto-increment
    m = s.meta
    check(m["driver"] == "dipcal lsm9ds1reg" and m["sensor"] == "LSM9DS1",
          "driver %r, sensor %r", m["driver"], m["sensor"])
    check(m["accel_range_g"] == 4 and m["accel_sensitivity_mg_lsb"] == 0.122,
          "accel_range_g %r, accel_sensitivity_mg_lsb %r", m["accel_range_g"],
          m["accel_sensitivity_mg_lsb"])
    check(m["mag_range_gauss"] == 4 and m["mag_sensitivity_mgauss_lsb"] == 0.14,
          "mag_range_gauss %r, mag_sensitivity_mgauss_lsb %r", m["mag_range_gauss"],
          m["mag_sensitivity_mgauss_lsb"])
    check(m["gyro_range_dps"] == 245 and m["gyro_sensitivity_mdps_lsb"] == 8.75,
          "gyro_range_dps %r, gyro_sensitivity_mdps_lsb %r", m["gyro_range_dps"],
          m["gyro_sensitivity_mdps_lsb"])
    check(m["mag_odr_hz"] == 80.0 and m["accel_odr_hz"] == 59.5,
          "mag_odr_hz %r, accel_odr_hz %r", m["mag_odr_hz"], m["accel_odr_hz"])
    check(m["mag_mode"] == "ultra-high-performance", "mag_mode %r", m["mag_mode"])
    check(s.has_gyro and s.mag_per_gauss == 1.0, "has_gyro %r", s.has_gyro)


def test_reset_waits_for_the_self_clearing_bits():
    # each reset bit reads 1 for 3 ms after its write (every bus read costs ~0.1 ms here)
    clock, chip, bus = _board(reset_us=3000)
    n0 = bus.reads
    LSM9DS1(bus)
    check(bus.reads - n0 > 40, bus.reads - n0)       # polled, not a fixed wait
    check(chip.xg[0x22] == 0x44 and chip.m[0x21] == 0x00 and chip.m[0x20] == 0x7C,
          "xg[0x22] %r, m[0x21] %r, m[0x20] %r", chip.xg[0x22], chip.m[0x21], chip.m[0x20])
    # a fixed 2 ms would have read the registers while the dies were still resetting
    clock, chip, bus = _board(reset_us=3000)
    bus.writeto_mem(0x6B, 0x22, bytes([0x05]))
    check(bus.readfrom_mem(0x6B, 0x22, 1)[0] & 0x01, "SW_RESET reads 0 right after the reset write")
    clock.sleep_ms(3)
    check(bus.readfrom_mem(0x6B, 0x22, 1)[0] == 0x04, "CTRL_REG8 is not 0x04 once the reset is over")


def test_a_reset_that_never_ends_names_the_die():
    clock, chip, bus = _board(reset_us=(None, 60))
    e = raises(OSError, LSM9DS1, bus)
    check("accel/gyro at 0x6b did not finish its reset within 50 ms" in str(e), e)
    clock, chip, bus = _board(reset_us=(60, None))
    e = raises(OSError, LSM9DS1, bus)
    check("magnetometer at 0x1e did not finish its reset" in str(e) and "power" in str(e), e)


def test_a_register_that_does_not_read_back_says_what_to_check():
    clock, chip, bus = _board()
    write = chip.writeto_mem

    def stuck(addr, reg, data):       # CTRL_REG1_M keeps what another program wrote
        write(addr, reg, data)
        if addr == 0x1E and reg & 0x7F == 0x20:
            chip.m[0x20] = 0x10
    chip.writeto_mem = stuck
    e = raises(OSError, LSM9DS1, bus)
    check("register 0x20 at 0x1e reads 0x10 after writing 0x7c" in str(e), e)
    check("power and wiring" in str(e) and "no other program uses the bus" in str(e), e)


def test_datasheet_sensitivities_at_every_range():
    for a_g, m_g, g_dps, ka, km, kg in ((2, 4, 245, 0.061, 0.14, 8.75), (4, 8, 500, 0.122, 0.29, 17.5),
                                          (8, 12, 2000, 0.244, 0.43, 70.0), (16, 16, 245, 0.732, 0.58, 8.75)):
        clock, chip, bus = _board()
        s = LSM9DS1(bus, accel_range_g=a_g, mag_range_gauss=m_g, gyro_range_dps=g_dps)
        clock.sleep_ms(100)
        out = [0.0] * 9
        s.read(out)
        for i in range(3):
            check(abs(out[i] - _c16(chip.xg, 0x28 + 2 * i) * ka * 0.001) < 1e-9, (a_g, i))
            check(abs(out[3 + i] - _c16(chip.m, 0x28 + 2 * i) * km * 0.001) < 1e-9, (m_g, i))
            check(abs(out[6 + i] - _c16(chip.xg, 0x18 + 2 * i) * kg * 0.001) < 1e-9, (g_dps, i))
        check(s.meta["accel_range_g"] == a_g and s.meta["mag_range_gauss"] == m_g,
              "accel_range_g %r, a_g %r, mag_range_gauss %r, m_g %r", s.meta["accel_range_g"], a_g,
              s.meta["mag_range_gauss"], m_g)
        check(s.meta["gyro_range_dps"] == g_dps,
              "gyro_range_dps %r, g_dps %r", s.meta["gyro_range_dps"], g_dps)
        # and the values are the simulated truth within noise and quantisation
        acc, mag = chip.model.expected(sim.orientation((0.3, -0.2, 0.93)))
        for i in range(3):
            check(abs(out[i] - acc[i]) < 0.02 and abs(out[3 + i] - mag[i]) < 0.03,
                  "abs(out[i] - acc[i]) %r, abs(out[3 + i] - mag[i]) %r", abs(out[i] - acc[i]),
                  abs(out[3 + i] - mag[i]))


def test_only_the_logger_interface_ships():
    # trimmed for small boards: no per-call tuple helpers, no register dump in the header
    clock, chip, bus = _board()
    s = LSM9DS1(bus)
    for name in ("accel", "magnet", "gyro", "_vec"):
        check(not hasattr(s, name), name)
    check("regs" not in s.meta and not hasattr(lsm9ds1reg, "MAG_MODES"), "meta %r", s.meta)


def test_counts_mode():
    clock, chip, bus = _board()
    s = LSM9DS1(bus, counts=True)
    out = [0.0] * 9
    s.read(out)
    check(out[3] == _c16(chip.m, 0x28) and out[0] == _c16(chip.xg, 0x28),
          "mag x %r, counts %r; accel x %r, counts %r",
          out[3], _c16(chip.m, 0x28), out[0], _c16(chip.xg, 0x28))
    check(s.meta["mag_unit"] == "counts" and abs(s.mag_per_gauss - 1 / 0.00014) < 1e-6,
          "mag_unit %r, abs(s.mag_per_gauss - 1 / 0.00014) %r", s.meta["mag_unit"],
          abs(s.mag_per_gauss - 1 / 0.00014))
    check(s.noise["mag"] > 20, "mag %r", s.noise["mag"])  # 0.003 gauss in 0.14 mgauss counts


def test_busio_bus_gives_the_same_readings():
    clock, chip, bus = _board()
    s1 = LSM9DS1(bus)
    clock2, chip2, bus2 = _board()
    s2 = LSM9DS1(_BusioOnly(bus2))
    check(type(s2.regs).__name__ == "BusioRegs" and isinstance(s1.regs, lsm9ds1reg.MemRegs),
          "type(s2.regs).__name__ %r, regs %r", type(s2.regs).__name__, s1.regs)
    check(s1.meta == s2.meta, "s1.meta %r, s2.meta %r", s1.meta, s2.meta)
    check(chip2.m[0x20] == 0x7C and chip2.xg[0x2E] == 0,
          "m[0x20] %r, xg[0x2E] %r", chip2.m[0x20], chip2.xg[0x2E])
    clock.sleep_ms(40)
    clock2.sleep_ms(40)
    o1 = [0.0] * 9
    o2 = [0.0] * 9
    s1.read(o1)
    s2.read(o2)
    check(o1 == o2, "o1 %r, o2 %r", o1, o2)


def test_other_addresses():
    motion = sim.Motion(sim.orientation((0, 0, 1))).still(500)
    clock, chip, bus = sim.make_board(motion, xg_address=0x6A, mag_address=0x1C)
    # found by probing both addresses of each die (SDO pins low)
    s = LSM9DS1(bus)
    check(s.meta["i2c_addresses"] == "xg=0x6a mag=0x1c" and chip.m[0x20] == 0x7C,
          "i2c_addresses %r, m[0x20] %r", s.meta["i2c_addresses"], chip.m[0x20])
    s = LSM9DS1(bus, xg_address=0x6A, mag_address=0x1C)
    check(s.meta["i2c_addresses"] == "xg=0x6a mag=0x1c", "i2c_addresses %r", s.meta["i2c_addresses"])
    # mixed pins: accel/gyro high, magnetometer low
    clock, chip, bus = sim.make_board(motion, xg_address=0x6B, mag_address=0x1C)
    check(LSM9DS1(bus).meta["i2c_addresses"] == "xg=0x6b mag=0x1c",
          "mixed SDO pins: not found at xg=0x6b mag=0x1c")
    # an address given is the only one tried
    e = raises(OSError, LSM9DS1, bus, mag_address=0x1E)
    check("no LSM9DS1 magnetometer (WHO_AM_I 0x3d): nothing at 0x1e" in str(e), e)
    check("SDO_M pin selects 0x1e or 0x1c" in str(e), e)


def test_nothing_at_either_address_says_what_was_tried():
    clock, chip, bus = _board(xg_address=0x55)
    e = raises(OSError, LSM9DS1, bus)
    check("no LSM9DS1 accel/gyro (WHO_AM_I 0x68): nothing at 0x6b, nothing at 0x6a" in str(e), e)
    check("check power and wiring" in str(e) and bus.writes == [],
          "str(e) %r, writes %r", str(e), bus.writes)


def test_who_am_i_mismatch_is_refused_before_any_write():
    clock, chip, bus = _board()
    chip.m[0x0F] = 0x3C   # another chip
    e = raises(OSError, LSM9DS1, bus)
    check("no LSM9DS1 magnetometer (WHO_AM_I 0x3d): WHO_AM_I 0x3c at 0x1e, nothing at 0x1c" in str(e),
          e)
    check(bus.writes == [], "writes %r", bus.writes)


def test_bad_settings_name_the_choices():
    clock, chip, bus = _board()
    e = raises(ValueError, LSM9DS1, bus, accel_range_g=3)
    check("accel range (g) 3 is not one of 2, 4, 8, 16" in str(e), e)
    e = raises(ValueError, LSM9DS1, bus, mag_odr_hz=100)
    check("0.625" in str(e) and "80" in str(e), e)
    e = raises(ValueError, LSM9DS1, bus, gyro_range_dps=1000)
    check("245, 500, 2000" in str(e), e)
    e = raises(TypeError, LSM9DS1, object())
    check("not an I2C bus" in str(e), "str(e) %r", str(e))


def test_make_sensor_defaults_to_the_own_reader():
    clock, chip, bus = _board()
    s = sensors.make_sensor(i2c=bus, accel_range_g=8)
    check(isinstance(s, LSM9DS1) and type(s) is LSM9DS1 and s.meta["accel_range_g"] == 8, "s %r", s)
    e = raises(ValueError, sensors.make_sensor, i2c=bus, driver="lsm9ds2")
    check("dipcal, lsm9ds1, adafruit_lsm9ds1" in str(e), "str(e) %r", str(e))


def test_the_adapter_names_of_sensors_still_reach_the_drivers():
    from dipcal_device import drivers
    check(sensors.MipLSM9DS1 is drivers.MipLSM9DS1, "sensors.MipLSM9DS1 is %r", sensors.MipLSM9DS1)
    check(sensors.AdafruitLSM9DS1 is drivers.AdafruitLSM9DS1,
          "sensors.AdafruitLSM9DS1 is %r", sensors.AdafruitLSM9DS1)
    raises(AttributeError, getattr, sensors, "NoSuchSensor")


def test_make_sensor_takes_the_micropython_lib_names_too():
    # dipcal_board.json files and calls written for the driver adapter keep working
    clock, chip, bus = _board()
    s = sensors.make_sensor(i2c=bus, accel_scale=2, magnet_scale=8, gyro_scale=500)
    check(s.meta["accel_range_g"] == 2 and s.meta["mag_range_gauss"] == 8,
          "accel_range_g %r, mag_range_gauss %r", s.meta["accel_range_g"], s.meta["mag_range_gauss"])
    check(s.meta["gyro_range_dps"] == 500, "gyro_range_dps %r", s.meta["gyro_range_dps"])
    e = raises(ValueError, sensors.make_sensor, i2c=bus, accel_g=2)
    check("sensor keyword 'accel_g' unknown; use one of accel_range_g, accel_scale," in str(e), e)
    check(" imu" not in str(e) and " lsm" not in str(e), e)   # the other adapters' own keywords
    raises(ValueError, sensors.make_sensor, i2c=bus, imu=None)


def test_main_log_reports_a_sensor_it_cannot_open_and_returns():
    from dipcal_device import main_log
    clock, chip, bus = _board()
    chip.xg[0x0F] = 0x00   # not an LSM9DS1 (WHO_AM_I)
    check(main_log.run(plan="12", i2c=bus, clock=clock, console=False, max_ms=100) is None,
          "main_log.run without an LSM9DS1 is not None")
    clock, chip, bus = _board()
    check(main_log.run(plan="12", i2c=bus, sensor_kw={"accel_g": 2}, clock=clock, console=False,
                       max_ms=100) is None, "main_log.run with an unknown sensor keyword is not None")


def test_a_driver_asked_for_but_absent_says_how_to_get_it():
    clock, chip, bus = _board()
    e = raises(ImportError, sensors.make_sensor, i2c=bus, driver="lsm9ds1")
    check("mpremote mip install lsm9ds1" in str(e) and "leave out --driver" in str(e), e)
    check(bus.writes == [], "writes %r", bus.writes)


def test_the_fits_axis_map_agrees_with_the_simulators_figure_1_geometry():
    from dipcal_model.axes import axis_map
    P = sim.die_map()
    check([list(r) for r in P] == [list(r) for r in axis_map("LSM9DS1")],
          "simulator map %r, fit map %r", P, axis_map("LSM9DS1"))
    check(sim.ErrorModel().P == P, "ErrorModel().P %r", sim.ErrorModel().P)
    # the geometry is not a trivial identity: mag X opposite accel X, a reflection
    check(P[0][0] == -1 and P[1][1] == 1 and P[2][2] == 1,
          "P[0][0] %r, P[1][1] %r, P[2][2] %r", P[0][0], P[1][1], P[2][2])
    # a swapped figure would give a different map
    other = {"accel_gyro": sim.FIGURE1_AXES["accel_gyro"], "mag": ((0, 1, 0), (1, 0, 0), (0, 0, 1))}
    check([list(r) for r in sim.die_map(other)] != [list(r) for r in axis_map("LSM9DS1")],
          "a swapped figure gives the same map %r", sim.die_map(other))


# ------------------------------------------------------------------ the FIFO (fifo=True)
def _fifo_board(noise_gyro=0.0):
    """Still, a turn about a tilted axis, still: the rate steps make the sample order visible."""
    R0 = sim.orientation((0, 0, 1))
    R1 = sim.orientation((1, 0, 0), "Y", 1)
    motion = sim.Motion(R0).still(700).rotate_to(R1, 900).still(700).rotate_to(R0, 600).still(2000)
    params = {"noise": {"accel": 0.002, "mag": 0.0025, "gyro": noise_gyro}}
    return sim.make_board(motion, params=params)


class _Samples:
    """The drained gyro samples, oldest first, in one preallocated array (small heaps)."""

    def __init__(self, n_max):
        self.a = array("f", bytes(12 * n_max))
        self.n = 0

    def __len__(self):
        return self.n

    def __getitem__(self, k):
        return (self.a[3 * k], self.a[3 * k + 1], self.a[3 * k + 2])


def _drain_for(clock, s, ms, step_ms, keep=True):
    """Read every step_ms for ms (simulated); the drained gyro samples (or only their count)."""
    got = _Samples(int(ms * 0.119) + 40 if keep else 0)
    out = [0.0] * 9
    t_end = clock.ticks_ms() + ms
    while clock.ticks_ms() < t_end:
        clock.sleep_ms(step_ms)
        s.read(out)
        n = s.gyro_n
        check(0 <= n <= 32, "gyro_n %r", n)
        if keep:
            for i in range(3 * n):
                got.a[3 * got.n + i] = s.gyro_buf[i]
        got.n += n
        if n:   # out holds the newest drained sample's gyro
            for i in range(3):
                check(out[6 + i] == s.gyro_buf[3 * n - 3 + i], "out %r", out[6:9])
    return got


def test_fifo_reader_sets_continuous_mode_at_119_hz():
    clock, chip, bus = _fifo_board()
    s = LSM9DS1(bus, fifo=True)
    check(chip.xg[0x2E] == 0xC0 and chip.xg[0x23] & 0x02, "FIFO_CTRL %r, CTRL_REG9 %r",
          chip.xg[0x2E], chip.xg[0x23])
    check(chip.xg_odr() == 119.0 and s.gyro_fifo_hz == 119.0, "odr %r", chip.xg_odr())
    m = s.meta
    check(m["gyro_source"] == "fifo" and m["gyro_fifo_hz"] == 119.0 and m["gyro_odr_hz"] == 119.0,
          "meta %r", m)
    check(len(s.gyro_buf) == 96 and s.gyro_n == 0 and s.gyro_overruns == 0, "buf %r", len(s.gyro_buf))
    # an ODR given is kept; the bypass reader has no FIFO attributes (the logger polls it)
    clock, chip, bus = _fifo_board()
    check(LSM9DS1(bus, fifo=True, xg_odr_hz=238).gyro_fifo_hz == 238.0, "238 Hz not kept")
    clock, chip, bus = _fifo_board()
    s = LSM9DS1(bus)
    check(not hasattr(s, "gyro_n") and "gyro_source" not in s.meta and chip.xg[0x2E] == 0,
          "bypass reader has FIFO attributes")


def test_fifo_delivers_every_sample_at_the_odr():
    clock, chip, bus = _fifo_board()
    s = LSM9DS1(bus, fifo=True)
    t0_us = clock.t_us
    got = _drain_for(clock, s, 4500, 40, keep=False)
    t1_us = clock.t_us
    # every sample the chip put in the FIFO was drained, none twice, none lost
    check(s.gyro_overruns == 0 and chip.fifo_overwritten == 0, "overruns %r", s.gyro_overruns)
    check(len(got) + chip.fifo_level == chip.fifo_stored, "drained %d + left %d != stored %d",
          len(got), chip.fifo_level, chip.fifo_stored)
    # and their count is the ODR times the simulated time
    want = (t1_us - t0_us) * 1e-6 * 119.0
    check(abs(len(got) + chip.fifo_level - want) <= 2.0, "%d samples in %.3f s at 119 Hz (want %.1f)",
          len(got), (t1_us - t0_us) * 1e-6, want)


def test_fifo_samples_are_the_motion_s_rates_through_the_error_model():
    clock, chip, bus = _fifo_board()
    s = LSM9DS1(bus, fifo=True)
    got = _drain_for(clock, s, 4000, 55)
    check(len(got) > 400, "only %d samples", len(got))
    lsb = 0.00875
    # the samples are consecutive ODR ticks: one offset aligns all of them with the motion
    best = None
    for j0 in range(0, 200):
        err = 0.0
        for k in range(len(got)):
            want = chip.model.gyro_expected(chip.motion.state((j0 + k) * 1000.0 / 119.0)[1])
            e = max(abs(got[k][i] - want[i]) for i in range(3))
            if e > err:
                err = e
            if err > 10 * lsb:
                break
        if best is None or err < best[1]:
            best = (j0, err)
    check(best[1] <= 0.5 * lsb + 1e-4, "no alignment of the %d samples within half an LSB: best %r",
          len(got), best)
    turning = [g for g in got if abs(g[0]) + abs(g[1]) + abs(g[2]) > 50.0]
    check(len(turning) > 100, "the turns are not in the samples (%d turning)", len(turning))


def test_fifo_overrun_is_counted_when_not_drained():
    clock, chip, bus = _fifo_board(noise_gyro=0.08)
    s = LSM9DS1(bus, fifo=True)
    out = [0.0] * 9
    clock.sleep_ms(100)
    s.read(out)
    check(s.gyro_overruns == 0 and 10 <= s.gyro_n <= 13, "gyro_n %r", s.gyro_n)
    clock.sleep_ms(600)                       # 71 samples into 32 levels
    s.read(out)
    check(s.gyro_n == 32 and s.gyro_overruns == 1, "gyro_n %r, overruns %r", s.gyro_n, s.gyro_overruns)
    check(chip.fifo_overwritten >= 35, "overwritten %r", chip.fifo_overwritten)
    clock.sleep_ms(100)
    s.read(out)                               # drained in time again: no new overrun
    check(s.gyro_overruns == 1 and 10 <= s.gyro_n <= 15, "gyro_n %r, overruns %r", s.gyro_n,
          s.gyro_overruns)


def test_fifo_counts_mode_and_reads_between_samples():
    clock, chip, bus = _fifo_board()
    s = LSM9DS1(bus, fifo=True, counts=True)
    out = [0.0] * 9
    clock.sleep_ms(30)
    s.read(out)
    n = s.gyro_n
    check(n >= 2 and s.meta["gyro_unit"] == "counts", "gyro_n %r", n)
    for i in range(3 * n):
        check(s.gyro_buf[i] == int(s.gyro_buf[i]), "count %r", s.gyro_buf[i])
    keep = out[:]
    s.read(out)                               # no new sample since: nothing drained, out kept
    check(s.gyro_n == 0 and out[0:3] == keep[0:3] and out[6:9] == keep[6:9], "out %r", out)


def test_fifo_setting_is_checked_and_only_for_the_own_reader():
    clock, chip, bus = _fifo_board()
    e = raises(ValueError, LSM9DS1, bus, fifo="yes")
    check("fifo 'yes': give True" in str(e), e)
    e = raises(ValueError, sensors.make_sensor, i2c=bus, driver="lsm9ds1", fifo=True)
    check("sensor keyword 'fifo' needs dipcal's own LSM9DS1 reader" in str(e), e)
    s = sensors.make_sensor(i2c=bus, fifo=True)
    check(s.meta["gyro_source"] == "fifo", "meta %r", s.meta)


def test_fifo_of_the_simulated_chip_at_register_level():
    # the registers as another driver sees them: FSS counts, OVRN, FTH, FIFO mode stops when full
    clock, chip, bus = _fifo_board()
    bus.writeto_mem(0x6B, 0x10, bytes([0x60]))     # 119 Hz gyro
    bus.writeto_mem(0x6B, 0x23, bytes([0x02]))     # FIFO_EN
    bus.writeto_mem(0x6B, 0x2E, bytes([0xC0 | 10]))  # continuous, FTH 10
    clock.sleep_ms(50)                              # ~6 samples
    src = bus.readfrom_mem(0x6B, 0x2F, 1)[0]
    check(5 <= src & 0x3F <= 7 and not src & 0xC0, "FIFO_SRC %r", src)
    clock.sleep_ms(50)
    src = bus.readfrom_mem(0x6B, 0x2F, 1)[0]
    check(src & 0x80 and not src & 0x40, "FTH not set at %r", src)
    # (a sample arriving between the reads adds one: counted by the chip's fifo_stored)
    n, k = src & 0x3F, chip.fifo_stored
    bus.readfrom_mem(0x6B, 0x18, 6)                 # a gyro read takes nothing
    check(bus.readfrom_mem(0x6B, 0x2F, 1)[0] & 0x3F == n + chip.fifo_stored - k, "gyro read took a level")
    n, k = bus.readfrom_mem(0x6B, 0x2F, 1)[0] & 0x3F, chip.fifo_stored
    bus.readfrom_mem(0x6B, 0x28, 6)                 # the accel read does
    check(bus.readfrom_mem(0x6B, 0x2F, 1)[0] & 0x3F == n - 1 + chip.fifo_stored - k,
          "accel read took no level")
    clock.sleep_ms(400)
    src = bus.readfrom_mem(0x6B, 0x2F, 1)[0]
    check(src & 0x3F == 32 and src & 0x40, "full continuous FIFO %r", src)
    bus.writeto_mem(0x6B, 0x2E, bytes([0x00]))     # bypass empties it
    check(bus.readfrom_mem(0x6B, 0x2F, 1)[0] == 0, "bypass kept the FIFO")
    bus.writeto_mem(0x6B, 0x2E, bytes([0x20]))     # FIFO mode: stops when full, no overrun
    clock.sleep_ms(500)
    src = bus.readfrom_mem(0x6B, 0x2F, 1)[0]
    check(src & 0x3F == 32 and not src & 0x40, "FIFO mode %r", src)
