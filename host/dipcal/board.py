"""Talking to a MicroPython board through mpremote's serial transport (the real mpremote).

Every failure becomes a one-line ``DipcalError``; every wait has a timeout (mpremote
itself never times out on some ports).

Example::

    from dipcal.board import Board
    with Board("auto") as b:                 # or "/dev/ttyACM0", "COM5", "/dev/pts/3"
        print(b.eval("1 + 1"))
        data = b.read_file("dipcal_log.csv")
"""

import ast
import os

from dipcal.errors import DipcalError

# Exit codes, as documented in the README.
EXIT_NO_BOARD = 3


def _serial_ports():
    import serial.tools.list_ports
    return sorted(serial.tools.list_ports.comports())


# mpremote's port shortcuts.
_SHORTCUTS = {"a": "/dev/ttyACM%d", "u": "/dev/ttyUSB%d", "c": "COM%d"}


def resolve_port(port):
    """'auto' -> the first USB serial port (as `mpremote connect auto`); mpremote's
    shortcuts a0, u0, c0 -> /dev/ttyACM0, /dev/ttyUSB0, COM0; else as given."""
    if port and len(port) >= 2 and port[0] in _SHORTCUTS and port[1:].isdigit():
        port = _SHORTCUTS[port[0]] % int(port[1:])
    if port and port != "auto":
        if not os.path.exists(port) and not port.upper().startswith("COM"):
            raise DipcalError("no such port %s; list ports with `mpremote connect list`" % port,
                              EXIT_NO_BOARD)
        return port
    for p in _serial_ports():
        if p.vid is not None and p.pid is not None:
            return p.device
    raise DipcalError("no board found on USB; plug it in, or give --port "
                      "(list ports with `mpremote connect list`)", EXIT_NO_BOARD)


# Board-side filesystem errors (mpremote turns them into OSError) -> what to do.
_FS_ERRORS = {
    2: "no such file or folder on the board",
    13: "permission denied on the board",
    21: "that is a folder on the board",
    28: "the board's flash is full; delete old logs (dipcal_log.oldN.csv) and try again",
    30: "the board's filesystem is read-only to the host (CircuitPython: use --circuitpy PATH)",
}


def _last_line(text):
    lines = [ln for ln in text.replace("\r", "").split("\n") if ln.strip()]
    return lines[-1].strip() if lines else text.strip()


class Board:
    """One raw-REPL session with a board; use as a context manager."""

    def __init__(self, port="auto", soft_reset=True, timeout=10.0):
        self.port = resolve_port(port)
        self.timeout = timeout
        self.soft_reset = soft_reset
        self.t = None

    # -- session ---------------------------------------------------------------------
    def open(self):
        from mpremote.transport import TransportError
        from mpremote.transport_serial import SerialTransport
        try:
            # timeout=1: a read never blocks for ever (mpremote's own reads on a silent port would).
            self.t = SerialTransport(self.port, baudrate=115200, timeout=1)
        except (TransportError, OSError) as e:
            raise DipcalError("cannot open %s (%s); is another program (a serial monitor, "
                              "Thonny) using it?" % (self.port, e), EXIT_NO_BOARD)
        try:
            self.t.enter_raw_repl(soft_reset=self.soft_reset, timeout_overall=self.timeout)
        except Exception as e:
            self.close()
            raise DipcalError("%s does not answer as a MicroPython board (%s); is MicroPython "
                              "running on it and nothing else using the port?"
                              % (self.port, _last_line(str(e)) or type(e).__name__), EXIT_NO_BOARD)
        return self

    def reset(self, what="a soft reset"):
        """Soft-reset the board and go on in a fresh raw REPL: what runs next has the whole heap,
        as the board's own program has after a reset (no fragments of file transfers)."""
        if not self.soft_reset:
            return
        try:
            self.t.exit_raw_repl()
            self.t.enter_raw_repl(soft_reset=True, timeout_overall=self.timeout)
        except Exception as e:
            raise self._transport_error(what, e)

    def close(self):
        if self.t is None:
            return
        try:
            if self.t.in_raw_repl:
                self.t.exit_raw_repl()
        except Exception:
            pass
        try:
            self.t.close()
        except Exception:
            pass
        self.t = None

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()
        return False

    # -- running code ------------------------------------------------------------------
    def _lost(self, what, e):
        return DipcalError("lost the board on %s during %s (%s)" % (self.port, what, e or type(e).__name__))

    def _transport_error(self, what, e):
        """A DipcalError for whatever the transport raised; re-raise what is ours to see."""
        if isinstance(e, (KeyboardInterrupt, DipcalError)):
            raise e
        if isinstance(e, OSError) and getattr(e, "errno", None) in _FS_ERRORS:
            return DipcalError("%s: %s" % (what, _FS_ERRORS[e.errno]))
        return self._lost(what, e)

    def exec(self, code, timeout=None, what="a command", on_output=None):
        """Run code on the board; return its output text. A board exception -> DipcalError."""
        try:
            self.t.exec_raw_no_follow(code)
            out, err = self.t.follow(timeout or self.timeout, on_output)
        except Exception as e:  # TransportError, SerialException, OSError, short reads
            raise self._transport_error(what, e)
        if err:
            raise DipcalError("board error during %s: %s" % (what, _last_line(err.decode("utf-8", "replace"))))
        return out.decode("utf-8", "replace")

    def eval(self, expr, what="a query"):
        out = self.exec("print(repr(%s))" % expr, what=what).strip()
        try:
            return ast.literal_eval(out)
        except (ValueError, SyntaxError):
            raise DipcalError("unexpected answer from the board during %s: %r" % (what, out[:200]))

    def interrupt(self):
        """Ctrl-C to the running program (keeps the session)."""
        try:
            self.t.serial.write(b"\x03")
        except Exception:
            pass

    # -- files -------------------------------------------------------------------------
    def exists(self, path):
        code = ("import os\n"
                "try:\n os.stat(%r)\n print(1)\n"
                "except OSError:\n print(0)\n" % path)
        return self.exec(code, what="checking %s" % path).strip() == "1"

    def read_file(self, path, what=None):
        try:
            return bytes(self.t.fs_readfile(path))
        except Exception as e:
            if isinstance(e, OSError) and getattr(e, "errno", None) == 2:
                raise DipcalError("no file %s on the board" % path)
            raise self._transport_error(what or "reading %s" % path, e)

    def write_file(self, path, data, what=None):
        try:
            self.t.fs_writefile(path, data)
        except Exception as e:
            raise self._transport_error(what or "writing %s" % path, e)

    def mkdirs(self, path):
        self.exec("import os\n"
                  "p=''\n"
                  "for part in %r.split('/'):\n"
                  " p = part if not p else p + '/' + part\n"
                  " try:\n  os.mkdir(p)\n except OSError:\n  pass\n" % path, what="making %s" % path)

