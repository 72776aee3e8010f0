"""Still-pose logger: guided 12/24-orientation or free sessions, to flash and/or serial.

Runs unchanged on MicroPython, CircuitPython and CPython.  Example (MicroPython)::

    from machine import I2C, Pin
    from dipcal_device import sensors, logger
    s = sensors.MipLSM9DS1(i2c=I2C(0, scl=Pin(5), sda=Pin(4)))
    logger.Session(s, plan="12", path="dipcal_log.csv").run()

The console line protocol (LOG, PROMPT, POSE ... DONE) is dipcal_model.console; the
other jobs live in their own modules: shims (clock, work timer, LED, console commands),
led (status LED), logfiles (rotation, free space), logio (the LogWriter: the log's files,
stream, byte count and row formats), logopen and logappend (opening and continuing a log,
imported only at the start), poses (pose table, matching, coverage), still (the still
detector), plans.

Console commands (one letter + Enter, when a console is attached): ``r`` take the next
still pose even if it repeats one, ``s`` skip the prompted target, ``q`` stop (everything
taken is kept; Ctrl-C does the same).

The log is ``dipcal-log 1`` (shared_model/dipcal_model/logfile.py): one row per pose with
the window mean, count and sd, raw die axes, units and settings in the header.  Each row
is flushed at once; a power cut loses at most the line being written, which the host
reader skips with a warning (and ``append=True`` closes off before continuing).
"""

try:
    import gc
except ImportError:  # pragma: no cover
    gc = None

from dipcal_model import console
from dipcal_model.linalg3 import unit
from dipcal_device import plans, shims, still
from dipcal_device import logio, poses  # noqa: F401  (the session's writer and pose table: kept for the session)


class Session:
    """One logging session: ``Session(sensor, plan, out, path, **options)``, every option a
    keyword with its default in logsetup.OPTIONS (an unknown one is refused).  The main ones:

    sensor       an adapter from dipcal_device.sensors (read(out), has_gyro, meta, noise)
    plan         '12', '24' or 'free'
    out          'file' (flash), 'serial' (stream LOG lines), 'both', or 'auto' (file, falling
                 back to serial when the filesystem is read-only, e.g. CIRCUITPY)
    path         log file; an existing one is renamed to NAME.old.csv unless append=True
    still_ms     how long the board must be still for a pose (window), default 1000
    sample_ms    sampling period, default 20 (50 Hz; the LSM9DS1 runs at 59.5 / 80 Hz)
    min_angle_deg  a new pose's gravity must differ this much from every pose (default 20)
    min_heading_deg  (24 plan) or its heading by this much (default 45; estimated from the
                 magnetometer with field_h_gauss, the local horizontal field, default 0.2)
    match_deg    a guided pose counts for a target within this angle (default 30)
    tolerance    multiplies the stillness thresholds (default 1; 3 in free, hand-held, mode)
    raw          also log every sample of each pose window (to NAME_raw.csv / RAW lines)
    moves        log the raw gyro samples between poses (to NAME_moves.csv / MOVE lines;
                 default True when the sensor has a gyro): every sample of the chip's FIFO
                 when the sensor has one (gyro_n), else one per step
    moves_max_bytes  the moves file's byte budget on flash (default 32768)
    max_poses, max_bytes, reserve_bytes   bounds; start is refused if flash lacks the room
    led          status LED (Pin, DigitalInOut or pin number); console: StdinCommands()
    clock, printer, statvfs   injectable for tests (fake time, captured output, fake flash)
    """

    def __init__(self, sensor, plan="12", out="file", path="dipcal_log.csv", **options):
        import dipcal_device
        had = dipcal_device.loaded(("dipcal_device.logsetup",))
        from dipcal_device import logsetup  # run once: its code leaves no heap behind
        try:
            logsetup.setup(self, sensor, plan, out, path, options)
        finally:
            dipcal_device.unload(("dipcal_device.logsetup",), had)

    @property
    def n_poses(self):
        """Poses in this log (appended ones included)."""
        return self.poses.n

    @property
    def _done(self):
        return self.poses.done

    # ------------------------------------------------------------------ output
    def say(self, tag, text):
        self.printer(tag + " " + text)

    def _remaining(self):
        return [t.index for t in self.plan.targets if not self._done[t.index - 1]]

    def _next_target(self):
        n = len(self.plan.targets)
        for step in range(1, n + 1):
            i = (self.current + step) % n
            if not self._done[i]:
                self.current = i
                return True
        return False

    def _prompt(self):
        if self.guided:
            t = self.plan.targets[self.current]
            self.say("PROMPT", t.prompt(t.index, len(self.plan.targets)))
        else:
            self.say("PROMPT", "pose %d: hold the board still in a new orientation (%d taken)"
                      % (self.n_poses + 1, self.n_poses))

    def _progress(self):
        if self.guided:
            taken = [str(t.index) for t in self.plan.targets if self._done[t.index - 1]]
            rem = [str(i) for i in self._remaining()]
            self.say("PROGRESS", console.PROGRESS % (len(taken), len(self.plan.targets), ",".join(taken) or "-", ",".join(rem) or "-"))
        else:
            self.say("PROGRESS", console.PROGRESS_FREE % (self.n_poses, self.min_poses))

    def coverage(self):
        return self.poses.coverage()

    def _coverage_line(self):
        cov, tot, gap, missing = self.coverage()
        extra = ""
        if self.guided:
            # What the plan itself reaches when every target is taken (the 24 plan's six
            # faces leave the 8 corners 54.7 deg away): judge a guided session by that.
            if self._plan_cover is None:
                ups = [t.up for t in self.plan.targets]
                self._plan_cover = plans.coverage(ups)[0]
            extra = " plan_max=%d" % self._plan_cover
        self.say("COVERAGE", console.COVERAGE % (cov, tot, extra, gap, ",".join(missing) or "-"))
        return cov == tot

    def _accept(self, now):
        """A still window while armed: the pose it makes, (target index or -1, n, accel
        mean, mag mean, up, repeat), or None when it repeats a pose, matches no remaining
        target, or the session holds max_poses (each said on the console)."""
        n = self.det.stats(self._mean, self._sd)
        mean = self._mean
        if self.has_gyro:
            self.det.set_bias(mean[6], mean[7], mean[8])
        a = (mean[0], mean[1], mean[2])
        m = (mean[3], mean[4], mean[5])
        u = unit(a)
        repeat = self._repeat
        self._repeat = False
        self._armed = False
        self._last_event = now
        if not repeat:
            close = self.poses.closest(u, self.poses.horizontal(u, m), self.min_angle_deg)
            if close is not None:
                self.say("INFO", "still, but within %.1f deg of pose %d: move to a new orientation "
                          "(or send r to repeat it)" % (close[1], close[0] + 1))
                return None
        target = -1
        if self.guided:
            i = self.poses.match(u, self.current, self.match_deg, repeat)[0]
            if i is not None:
                target = i
            elif not (self.extras or repeat):
                nearest = self.poses.match(u, self.current, self.match_deg, True)
                if nearest[0] is not None:
                    hint = "target %d is %.0f deg away" % (nearest[0] + 1, nearest[1])
                else:
                    hint = "no target within %.0f deg" % self.match_deg
                self.say("INFO", "still, but not a planned orientation (%s); adjust the board" % hint)
                return None
        if self.n_poses >= self.max_poses:
            self._finish("max_poses")
            return None
        return target, n, a, m, u, repeat

    def _record(self, now, pose):
        """Log an accepted pose (the row, raw samples), say so, and move the plan on."""
        target, n, a, m, u, repeat = pose
        t_ms = self.clock.ticks_diff(now, self._t0)
        tag = str(target + 1) if target >= 0 else "-"
        w = self.writer
        pid = w.write_pose(t_ms, tag, n, self._mean, self._sd)
        if not pid:
            self.say("WARN", "log reached max_bytes=%d; stopping (poses so far are saved)" % w.max_bytes)
            self._finish("log_full")
            return
        w.write_raw(pid, t_ms, n, self.det, self.sample_ms)
        self.n_new += 1
        self.poses.remember(a, m)
        self._blink_until = self.clock.ticks_add(now, 600)
        self.say("POSE", console.POSE % (pid, tag, n, t_ms, u[0], u[1], u[2], " repeat=1" if repeat else ""))
        if target >= 0:
            self._done[target] = 1
        self._progress()
        complete = self._coverage_line()
        if self.guided:
            if not self._remaining():
                self._finish("complete")
                return
            if self._done[self.current]:  # the prompted target was taken
                self._next_target()
        elif complete and self.n_poses >= self.min_poses and self.until_complete:
            self.say("INFO", "gravity sphere covered with %d poses" % self.n_poses)
            self._finish("complete")
            return
        if self.n_poses >= self.max_poses:
            self._finish("max_poses")
            return
        self._prompt()

    # ------------------------------------------------------------------ control
    def request_repeat(self):
        """Take the next still window as a pose even if it repeats an orientation."""
        self._repeat = True
        self._armed = True
        self.det.reset()
        self.say("INFO", "repeat: hold still to take this orientation again")

    def skip(self):
        if self.guided:
            skipped = self.current + 1
            if self._next_target():
                self.say("INFO", "skipped target %d (still remaining)" % skipped)
                self._prompt()

    def stop(self):
        self._stop = True

    def _finish(self, reason):
        if self.reason is None:
            self.reason = reason

    def _command(self, c):
        c = c.lower()
        if c == "r":
            self.request_repeat()
        elif c == "s":
            self.skip()
        elif c == "q":
            self.say("INFO", "stop requested")
            self.stop()

    def _led(self, now, code):
        if self.led is None:
            return
        if self.reason is not None:
            self.led.set(False)
        elif self._blink_until is not None and self.clock.ticks_diff(self._blink_until, now) > 0:
            self.led.set((now // 100) % 2 == 0)
        elif code == 0 or (code == still.FILLING and self.det.count > 0):
            self.led.set(True)
        else:
            self.led.set((now // 500) % 2 == 0)

    def _feedback(self, now, code):
        det = self.det
        if not (code & still.FILLING):
            # a full window that is not still: the board moved (or the field changed)
            self._armed = True
            if code == still.MAG:
                if not self._mag_warned:
                    self._mag_warned = True
                    self.say("WARN", "magnetic field changing while the board is still: keep magnets, "
                                      "tools, phones and cables away")
            else:
                self._mag_warned = False
        if self.clock.ticks_diff(now, self._last_event) > self.remind_ms:
            self._last_event = now
            sd = det.worst_sd()
            msg = "waiting: %s; window sd accel %.4g (limit %.4g) mag %.4g (limit %.4g)" % (
                still.reason_text(code), sd[0], det.sd_max[0], sd[1], det.sd_max[1])
            if self.has_gyro:
                msg += " gyro %.4g (limit %.4g)" % (sd[2], det.sd_max[2])
            if code & (still.GYRO_RATE | still.DRIFT):
                hint = "; turn it no further and let it rest"
            else:
                hint = "; if the board is resting, raise tolerance or noise"
            self.say("INFO", msg + hint)
            self._prompt()

    def _heap(self):
        if gc is not None and hasattr(gc, "mem_free"):
            if self.heap_probe:
                gc.collect()
            f = gc.mem_free()
            if self.heap_free_min is None or f < self.heap_free_min:
                self.heap_free_min = f

    def summary(self):
        cov, tot, gap, missing = self.coverage()
        return {
            "reason": self.reason, "poses": self.n_poses, "new_poses": self.n_new,
            "remaining": self._remaining() if self.guided else [],
            "coverage": (cov, tot), "gap_deg": gap, "missing": missing,
            "path": None if self.writer.out == "serial" else self.path,
            "loops": self.loops, "late": self.late,
            "loop_us_mean": (self.work_us_sum // self.loops) if self.loops else 0,
            "loop_us_max": self.work_us_max, "heap_free_min": self.heap_free_min,
        }

    # ------------------------------------------------------------------ main loop
    def start(self):
        """Check the flash, open the log, write the header, print the first prompt."""
        self.writer.open(self)
        self._t0 = self.clock.ticks_ms()
        self._last_event = self._t0
        self.say("INFO", "dipcal logger: plan %s, %s, still %d ms at %d ms/sample, log to %s" % (
            self.plan.name, self.sensor.meta.get("driver", "?"), self.still_ms, self.sample_ms,
            "serial console" if self.writer.out == "serial" else self.path))
        if self.guided:
            if not self._remaining():
                self._finish("complete")
                return
            if self._done[self.current]:
                self._next_target()
        self._prompt()

    def step(self, now):
        """Take one sample and act on it (the body of run(); tests may drive it directly)."""
        t0 = shims.perf_us()
        self.sensor.read(self._sample)
        w = self.writer
        if w.move:   # the move since the last pose, up to and including the next pose's step
            t_ms = self.clock.ticks_diff(now, self._t0)
            if self.gyro_fifo:
                w.write_moves(t_ms, self.sensor.gyro_buf, 0, self.sensor.gyro_n)
            else:
                w.write_moves(t_ms, self._sample, 6, 1)
        code = self.det.push(self._sample)
        if self.det.bias_relearned != self._bias_relearned:
            self._bias_relearned = self.det.bias_relearned
            self.say("INFO", "gyro zero-rate level moved (warm-up?): re-learned from a still window")
        if code == 0:
            if self._armed:
                pose = self._accept(now)
                if pose is not None:
                    self._record(now, pose)
        else:
            self._feedback(now, code)
        self._led(now, code)
        if self.console is not None and self.loops % 5 == 0:
            c = self.console.read_char()
            if c is not None:
                self._command(c)
        w = shims.perf_diff(shims.perf_us(), t0)
        self.loops += 1
        self.work_us_sum += w
        if w > self.work_us_max:
            self.work_us_max = w
        if self.loops % 50 == 0:
            self._heap()

    def _loop(self, max_ms):
        clock = self.clock
        nxt = clock.ticks_ms()
        while self.reason is None:
            if self._stop:
                self._finish("stopped")
                break
            now = clock.ticks_ms()
            wait = clock.ticks_diff(nxt, now)
            if wait > 0:
                clock.sleep_ms(wait)
                now = clock.ticks_ms()
            elif wait < -self.sample_ms:
                self.late += 1
                nxt = now
            nxt = clock.ticks_add(nxt, self.sample_ms)
            if max_ms is not None and clock.ticks_diff(now, self._t0) >= max_ms:
                self._finish("timeout")
                break
            self.step(now)

    def run(self, max_ms=None):
        """Log until complete, stopped (q, Ctrl-C, stop()), full, or ``max_ms`` elapsed.
        Returns summary(); the log keeps everything taken."""
        try:
            try:
                self.start()
            except OSError:
                # Flash full or not writable with out='file' (the ERROR line is printed):
                # nothing was taken; DONE still ends the session for a host waiting for it.
                self._finish("error")
                self.writer.close()
                self.say("DONE", console.DONE % (self.reason, self.n_poses, 0, "-"))
                raise
            try:
                self._loop(max_ms)
            except OSError as e:
                # A loose I2C wire (EIO, ENODEV) or a flash that fails mid-session: say so and
                # end with DONE like every session, so a host waiting for it is not left hanging.
                self.say("ERROR", "sensor or flash error during the session: %s; the poses "
                                   "taken are kept" % (e,))
                self._finish("error")
        except KeyboardInterrupt:
            self._finish("stopped")
        finally:
            self.writer.close()
        if self.led is not None:
            self.led.set(False)
        s = self.summary()
        if self.guided and s["remaining"]:
            self.say("INFO", "targets not taken: %s" % ",".join([str(i) for i in s["remaining"]]))
        self.say("STATS", console.STATS % (
            s["loops"], s["loop_us_mean"], s["loop_us_max"], s["late"], s["heap_free_min"]))
        self.say("DONE", console.DONE % (
            self.reason, self.n_poses, self.n_new, s["path"] or "-"))
        return s
