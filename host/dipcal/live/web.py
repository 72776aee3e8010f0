"""The live view's web server: stdlib http.server, Server-Sent Events, a page of our own.

Bound to 127.0.0.1 unless asked otherwise (``allow_any``): the page shows what the board
sees and has no authentication.  A request whose ``Host`` header is not 127.0.0.1, localhost,
[::1] or the bind address (with any port; bound to every interface, any IP literal) gets
403, so a web page on another name cannot reach it by DNS rebinding.  An IPv6 address
(``::1``) binds an IPv6 socket.

    GET /            the page (page/index.html, live.js, live.css: package data)
    GET /events      text/event-stream: ``event: info`` (the calibration's fitted dip and
                     thresholds, status lines) and one ``data:`` JSON object per update

Example::

    with LiveServer() as srv:          # port 0: any free port
        print(srv.url)
        srv.update({...})
"""

import ipaddress
import json
import os
import queue
import socket
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from dipcal.errors import DipcalError

PAGE_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "page")
_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
          ".css": "text/css; charset=utf-8", ".svg": "image/svg+xml"}
EXIT_USAGE = 2


def is_local(host):
    """True for loopback addresses and 'localhost'."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def host_of(header):
    """The host part of a Host header ("127.0.0.1:8000", "[::1]:8000", "localhost"), lower case."""
    h = (header or "").strip().lower()
    if h.startswith("["):
        return h[1:h.find("]")] if "]" in h else None
    name, sep, port = h.rpartition(":")
    if sep and port.isdigit():
        return name
    return h


class _Handler(BaseHTTPRequestHandler):
    server_version = "dipcal-live"
    timeout = 10  # a page that stops reading cannot hold a thread (or close()) for ever

    def log_message(self, *args):  # no access log on the terminal view
        pass

    def do_GET(self):
        if not self.server.live.host_ok(self.headers.get("Host")):
            self.send_error(403, "unknown Host header (the live view answers 127.0.0.1 and localhost)")
            return
        path = self.path.split("?", 1)[0]
        if path == "/events":
            return self._events()
        name = "index.html" if path in ("/", "/index.html") else path.lstrip("/")
        if "/" in name or name not in os.listdir(PAGE_DIR):
            self.send_error(404, "no such page")
            return
        with open(os.path.join(PAGE_DIR, name), "rb") as fh:
            body = fh.read()
        self.send_response(200)
        self.send_header("Content-Type", _TYPES.get(os.path.splitext(name)[1], "application/octet-stream"))
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def _events(self):
        live = self.server.live
        q = live.subscribe()
        try:
            self.send_response(200)
            self.send_header("Content-Type", "text/event-stream")
            self.send_header("Cache-Control", "no-store")
            self.send_header("Connection", "keep-alive")
            self.end_headers()
            self.wfile.write(live.hello())
            self.wfile.flush()
            while not live.closed:
                try:
                    msg = q.get(timeout=1.0)
                except queue.Empty:
                    msg = b": keep-alive\n\n"
                if msg is None:
                    break
                self.wfile.write(msg)
                self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError, OSError):
            pass
        finally:
            live.unsubscribe(q)


class _Server6(ThreadingHTTPServer):
    address_family = socket.AF_INET6


class LiveServer:
    """Serves the page and fans updates out to every open page."""

    def __init__(self, host="127.0.0.1", port=0, allow_any=False):
        if not is_local(host) and not allow_any:
            raise DipcalError("--bind %s would show the board to the network; the live view binds to "
                              "127.0.0.1 unless you add --bind-any" % host, EXIT_USAGE)
        self.host = host
        self.hosts = {"127.0.0.1", "localhost", "::1", host.lower()}
        self.closed = False
        self._subs = []
        self._lock = threading.Lock()
        self._info = {}
        self._status = ""
        cls = _Server6 if ":" in host else ThreadingHTTPServer
        try:
            self.httpd = cls((host, port), _Handler)
        except (OSError, socket.gaierror) as e:
            raise DipcalError("cannot serve the live view on %s:%s (%s); give another --http-port"
                              % (host, port, e.strerror or e))
        self.httpd.daemon_threads = True
        self.httpd.live = self
        self.port = self.httpd.server_address[1]
        if host in ("localhost", "0.0.0.0"):
            shown = "127.0.0.1"
        elif host == "::":
            shown = "[::1]"
        else:
            shown = "[%s]" % host if ":" in host else host
        self.url = "http://%s:%d/" % (shown, self.port)
        self._thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.2},
                                        daemon=True)

    def start(self):
        self._thread.start()
        return self

    def host_ok(self, header):
        """A Host header this server answers: loopback names, the bind address, and (bound to
        every interface) any IP literal.  A DNS-rebinding page sends its own domain name."""
        h = host_of(header)
        if h in self.hosts:
            return True
        if self.host in ("0.0.0.0", "::") and h:
            try:
                ipaddress.ip_address(h)
                return True
            except ValueError:
                return False
        return False

    def close(self):
        self.closed = True
        self._send(None)  # never blocks: a stalled page's queue drops its oldest update
        self.httpd.shutdown()
        self.httpd.server_close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()
        return False

    # -- fan-out ---------------------------------------------------------------------
    def subscribe(self):
        q = queue.Queue(maxsize=200)
        with self._lock:
            self._subs.append(q)
        return q

    def pages(self):
        """How many pages are subscribed to the updates now."""
        with self._lock:
            return len(self._subs)

    def wait_for_page(self, timeout_s=None):
        """Block until a page listens to the updates (or ``timeout_s`` passed); True if one does."""
        import time
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while self.pages() < 1:
            if deadline is not None and time.monotonic() >= deadline:
                return False
            time.sleep(0.05)
        return True

    def unsubscribe(self, q):
        with self._lock:
            if q in self._subs:
                self._subs.remove(q)

    def _send(self, msg):
        with self._lock:
            subs = list(self._subs)
        for q in subs:
            try:
                q.put_nowait(msg)
            except queue.Full:  # a stalled page: drop its oldest update
                try:
                    q.get_nowait()
                    q.put_nowait(msg)
                except (queue.Empty, queue.Full):
                    pass

    def hello(self):
        return self._event("info", dict(self._info, status=self._status))

    @staticmethod
    def _event(name, obj):
        return ("event: %s\ndata: %s\n\n" % (name, json.dumps(obj))).encode()

    # -- the view interface (as TerminalView) ---------------------------------------------
    def on_info(self, info):
        self._info = dict(info)
        self._send(self.hello())

    def status(self, text):
        self._status = text
        self._send(self.hello())

    def update(self, u):
        self._send(("data: %s\n\n" % json.dumps(u)).encode())

    def message(self, text):
        self.status(text)

    def end(self):
        self.status("stream ended")
