"""Stream calibrated readings on the console, 10-20 times a second (for ``dipcal live``).

Same line protocol as the logger (first word the tag)::

    INFO live hz=15 avg=4 inclination_deg=54.600 accel_norm=0.03 mag_norm=0.05 dip_deg=3.0 units=g,gauss
         [gyro_raw_unit=dps] [gyro_unit=dps]
    LIVE t_ms=1234 heading_deg=123.45 pitch_deg=1.23 roll_deg=-0.45 dip_deg=54.61 fn=1.0002 bn=0.9987
         flags=0 f=0.0215,-0.0079,0.9998 b=... ya=<raw accel> ym=<raw mag>
         [yg=<raw gyro>] [w=<calibrated rate>]                                    (one line)
    ERROR <text>
    DONE reason=seconds|stopped|interrupted|error n=150

``heading_deg=-`` when the heading is undefined (+x vertical).  ``flags`` are
``dipcal_device.disturb``'s (1 motion, 2 magnetic).  ``yg`` (and ``gyro_raw_unit``)
when the sensor has a gyro; ``w``, the calibrated angular rate in accel axes (and
``gyro_unit``, the calibration's ``units.gyro``) when the calibration has a gyro entry.
Each update is the mean of ``avg`` raw samples spread over the period.  ``q`` + Enter on the console, or Ctrl-C, stops it.

Example::

    from dipcal_device import live
    live.run()                       # the sensor the logger used, calibration.json
    live.run(hz=10, seconds=30)
"""

from dipcal_device import store
from dipcal_model import liveline as _line  # the LIVE line's one writer (dipcal live reads it)


def run(hz=15, seconds=None, avg=4, cal_path=store.DEFAULT_PATH, sensor=None, console=True,
        axis=(1.0, 0.0, 0.0), declination_deg=0.0):
    """Print LIVE lines until ``seconds`` pass, ``q`` or Ctrl-C; returns the number printed."""
    if hz < 1 or hz > 50:
        raise ValueError("hz must be 1..50, got %r" % (hz,))
    n = 0
    reason = "error"
    try:
        from dipcal_device.apply import Calibrator
        try:
            cal = Calibrator.load(cal_path, axis, declination_deg)
        except (OSError, ValueError) as e:
            print("ERROR no usable calibration %s (%s): run `dipcal push CALIB.json` first" % (cal_path, e))
            return 0
        if sensor is None:
            try:
                from dipcal_device import config
                sensor = config.open_sensor()
            except (OSError, ValueError, ImportError, TypeError) as e:
                print("ERROR cannot open the sensor (%s)" % e)
                return 0
        ds = cal.disturbance()
        lim = ds.limits
        u = cal.cal["units"]
        has_g = getattr(sensor, "has_gyro", True)
        cal_g = cal.has_gyro() and has_g
        extra = ""
        if has_g:
            meta = getattr(sensor, "meta", None) or {}
            extra += " gyro_raw_unit=%s" % meta.get("gyro_unit", "dps")
        if cal_g:
            extra += " gyro_unit=%s" % cal.gyro_unit
        print("INFO live hz=%d avg=%d inclination_deg=%.3f accel_norm=%s mag_norm=%s dip_deg=%s units=%s,%s%s"
              % (hz, avg, cal.inclination_deg, lim[0], lim[1], lim[2], u["accel"], u["mag"], extra))
        con = None
        if console:
            from dipcal_device.shims import StdinCommands  # the logger's non-blocking console
            con = StdinCommands()
        period = 1000 // hz
        step = period // avg if avg > 1 else period
        buf = [0.0] * 9
        ya = [0.0, 0.0, 0.0]
        ym = [0.0, 0.0, 0.0]
        yg = [0.0, 0.0, 0.0]
        from dipcal_device.shims import Clock  # the logger's clock (MicroPython, CircuitPython, CPython)
        clock = Clock()
        ticks = clock.ticks_ms
        diff = clock.ticks_diff
        sleep_ms = clock.sleep_ms
        t0 = ticks()
        next_t = 0
        reason = "seconds"
        while True:
            for i in range(3):
                ya[i] = 0.0
                ym[i] = 0.0
                yg[i] = 0.0
            t_mid = diff(ticks(), t0) + (avg - 1) * step // 2
            for k in range(avg):
                sensor.read(buf)
                for i in range(3):
                    ya[i] += buf[i]
                    ym[i] += buf[3 + i]
                    yg[i] += buf[6 + i]
                if k < avg - 1:
                    sleep_ms(step)
            for i in range(3):
                ya[i] /= avg
                ym[i] /= avg
                yg[i] /= avg
            f, b = cal.apply(ya, ym)
            try:
                h = cal.heading_deg()
            except ValueError:
                h = None  # printed "-"
            p, r = cal.pitch_roll_deg()
            ds.check(f, b)
            print(_line.live_line(t_mid, h, p, r, cal.dip_deg(), ds.accel_err + 1.0, ds.mag_err + 1.0, ds.flags,
                                  f, b, ya, ym, yg if has_g else None, cal.rate(yg) if cal_g else None))
            n += 1
            if con is not None and con.read_char() in ("q", "Q"):
                reason = "stopped"
                break
            now = diff(ticks(), t0)
            if seconds is not None and now >= seconds * 1000:
                break
            next_t += period
            if next_t > now:
                sleep_ms(next_t - now)
            else:
                next_t = now  # late (slow bus or console): no burst to catch up
    except KeyboardInterrupt:
        reason = "interrupted"
    except OSError as e:
        print("ERROR sensor read failed (%s)" % e)
        reason = "error"
    print("DONE reason=%s n=%d" % (reason, n))
    return n
