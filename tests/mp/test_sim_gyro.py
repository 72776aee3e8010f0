"""The simulated chips' gyro errors at register level: y_g = T_g w + h_g, the datasheet noise,
seeded (pytest and MicroPython unix port)."""

import math

import _simkit as sim
import sim_bmi270
import sim_errors
from _mptest import check
from dipcal_device.lsm9ds1reg import LSM9DS1


def _turning(ms=3000):
    # a steady turn about a tilted axis, long enough to sample its constant rate
    R0 = sim.orientation((0, 0, 1))
    axis = (0.48, -0.6, 0.64)
    n = math.sqrt(sum(a * a for a in axis))
    axis = tuple(a / n for a in axis)
    R1 = [[sum(R0[i][k] * sim.rot_axis(axis, math.radians(150))[k][j] for k in range(3))
           for j in range(3)] for i in range(3)]
    return sim.Motion(R0).still(300).rotate_to(R1, ms).still(1000)


def _c16(regs, at):
    v = regs[at] | (regs[at + 1] << 8)
    return v - 65536 if v & 0x8000 else v


def _tw_h(T, w, h):
    return [T[i][0] * w[0] + T[i][1] * w[1] + T[i][2] * w[2] + h[i] for i in range(3)]


def test_lsm9ds1_gyro_registers_hold_T_w_plus_h():
    motion = _turning()
    clock, chip, bus = sim.make_board(motion, params={"noise": {"accel": 0.002, "mag": 0.0025, "gyro": 0.0}})
    s = LSM9DS1(bus)
    T = sim.EXAMPLE["gyro"]["T"]
    h = sim.EXAMPLE["gyro"]["h"]
    out = [0.0] * 9
    seen = 0
    for t in (600, 1200, 1800, 2500):
        clock.sleep_ms(t - clock.ticks_ms())
        s.read(out)
        w = motion.state(chip._xg_idx * 1000.0 / chip.xg_odr())[1]
        check(math.sqrt(sum(x * x for x in w)) > 20.0, "not turning at %d ms: %r", t, w)
        want = _tw_h(T, w, h)
        for i in range(3):
            check(abs(out[6 + i] - want[i]) <= 0.5 * 0.00875 + 1e-6, "t %d axis %d: %r vs %r",
                  t, i, out[6 + i], want[i])
        seen += 1
        # the scale and cross-axis terms matter: T = I would be off by more than 10 LSB
        plain = [w[i] + h[i] for i in range(3)]
        check(max(abs(out[6 + i] - plain[i]) for i in range(3)) > 10 * 0.00875, "T_g not applied")
    check(seen == 4, "seen %r", seen)


def test_bmi270_gyro_registers_hold_T_w_plus_h():
    motion = _turning()
    clock, chips, bus = sim_bmi270.make_board(motion, params={"noise": {"accel": 0.001, "mag": 0.006,
                                                                        "gyro": 0.0}})
    bus.writeto_mem(0x68, 0x7D, bytes([0x06]))      # PWR_CTRL: accel and gyro on
    bus.writeto_mem(0x68, 0x43, bytes([0x02]))      # GYR_RANGE +-500 dps
    T = sim.EXAMPLE["gyro"]["T"]
    h = sim.EXAMPLE["gyro"]["h"]
    lsb = 500.0 / 32768.0
    for t in (700, 1500, 2400):
        clock.sleep_ms(t - clock.ticks_ms())
        raw = bus.readfrom_mem(0x68, 0x12, 6)
        chip = chips.imu
        w = motion.state(chip._idx * 1000.0 / sim_bmi270.odr_hz(chip.r[0x40] & 0x0F))[1]
        want = _tw_h(T, w, h)
        for i in range(3):
            check(abs(_c16(raw, 2 * i) * lsb - want[i]) <= 0.5 * lsb + 1e-6, "t %d axis %d", t, i)


def _still_sd(odr_code, n=1500, seed=3):
    motion = sim.Motion(sim.orientation((0, 0, 1))).still(60000)
    clock, chip, bus = sim.make_board(motion, seed=seed)
    bus.writeto_mem(0x6B, 0x10, bytes([odr_code << 5]))   # gyro ODR, 245 dps
    odr = chip.xg_odr()
    # running sums about the first sample (no lists of samples: small heaps)
    ref = None
    s1 = [0.0, 0.0, 0.0]
    s2 = [0.0, 0.0, 0.0]
    for _ in range(n):
        clock.advance_us(int(1e6 / odr) + 1)
        raw = bus.readfrom_mem(0x6B, 0x18, 6)
        x = [_c16(raw, 2 * i) * 0.00875 for i in range(3)]
        if ref is None:
            ref = x
        for i in range(3):
            d = x[i] - ref[i]
            s1[i] += d
            s2[i] += d * d
    return odr, [math.sqrt((s2[i] - s1[i] * s1[i] / n) / (n - 1)) for i in range(3)]


def test_gyro_noise_is_the_rate_noise_density_over_the_nyquist_band():
    for code in (2, 3, 4):                        # 59.5, 119, 238 Hz
        odr, sds = _still_sd(code)
        want = math.sqrt((sim_errors.GYRO_NOISE_DENSITY * math.sqrt(odr / 2.0)) ** 2 + 0.00875 ** 2 / 12)
        for i in range(3):
            # 1500 samples: the sd scatters by ~2 %
            check(abs(sds[i] / want - 1.0) < 0.08, "odr %r axis %d: sd %.4f, want %.4f", odr, i, sds[i], want)


def test_gyro_truth_is_seeded_and_of_the_datasheet_size():
    a = sim_errors.gyro_truth(7)
    check(a == sim_errors.gyro_truth(7), "same seed, different gyro")
    check(a != sim_errors.gyro_truth(8), "different seeds, same gyro")
    big_off = 0.0
    for seed in range(1, 30):
        g = sim_errors.gyro_truth(seed)
        for i in range(3):
            check(abs(g["T"][i][i] - 1.0) < 0.1, "scale %r", g["T"][i][i])
            check(abs(g["h"][i]) <= 2.5, "bias %r", g["h"][i])
            for j in range(3):
                if i != j:
                    check(abs(g["T"][i][j]) < math.radians(4.0), "cross-axis %r", g["T"][i][j])
                    big_off = max(big_off, abs(g["T"][i][j]))
    check(big_off > math.radians(0.5), "no cross-axis term above 0.5 deg in 29 seeds")
    # the same seed gives the same samples; another seed other noise
    def samples(seed):
        clock, chip, bus = sim.make_board(_turning(), seed=seed)
        bus.writeto_mem(0x6B, 0x10, bytes([0x60]))     # 119 Hz
        out = []
        for _ in range(20):
            clock.sleep_ms(30)
            out.append(bytes(bus.readfrom_mem(0x6B, 0x18, 6)))
        return out
    check(samples(5) == samples(5), "not reproducible")
    check(samples(5) != samples(6), "seed ignored")


def test_from_calibration_takes_the_gyro_entry():
    cal = {"accel": sim.EXAMPLE["accel"], "mag": sim.EXAMPLE["mag"],
           "gyro": {"T": [[1.01, 0.0, 0.0], [0.0, 0.99, 0.02], [0.0, 0.0, 1.0]], "h": [0.5, 0.0, -0.5]},
           "units": {"gyro": "dps"}}
    m = sim.ErrorModel.from_calibration(cal)
    y = m.gyro_expected((10.0, 0.0, 100.0))
    check(max(abs(y[i] - (10.6, 2.0, 99.5)[i]) for i in range(3)) < 1e-9, "gyro %r", y)
    cal["units"]["gyro"] = "rad/s"
    cal["gyro"]["h"] = [0.01, 0.0, 0.0]
    m = sim.ErrorModel.from_calibration(cal, gyro_bias=None)
    check(abs(m.hg[0] - math.degrees(0.01)) < 1e-9, "rad/s bias %r", m.hg)
    m = sim.ErrorModel.from_calibration(cal, gyro_bias=[1.0, 2.0, 3.0])
    check(m.hg == [1.0, 2.0, 3.0] and m.Tg[1][2] == 0.02, "gyro_bias %r %r", m.hg, m.Tg)
    # without a gyro entry: the example's
    m = sim.ErrorModel.from_calibration({"accel": sim.EXAMPLE["accel"], "mag": sim.EXAMPLE["mag"]})
    check(m.Tg == sim.EXAMPLE["gyro"]["T"], "default T %r", m.Tg)
