"""The control socket: a Unix stream socket (mode 0600) speaking JSON lines.

Request:  {"cmd": "status" | "reset" | "arm" | "disarm" | "move", ...}\\n
          move: {"cmd": "move", "to": [q1, q2], "time": T or null}
Response: {"ok": true, ...} or {"ok": false, "error": "..."}\\n

Each connection is served on its own thread (at most `MAX_CLIENTS` at once; more wait in the
listen backlog). A request line is at most `MAX_REQUEST` bytes, nested at most `MAX_DEPTH`
deep, and must arrive whole within `REQUEST_TIMEOUT_S`; anything else is answered with an
error and the connection closed. The handler (`Daemon.handle`) checks every value before
it reaches the loop; an exception it raises is answered, logged and counted, never fatal.
"""

from __future__ import annotations

import json
import logging
import math
import os
import socket
import stat
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..errors import ConfigError, OutputError

log = logging.getLogger(__name__)

COMMANDS = ("status", "reset", "arm", "disarm", "move")
MAX_REQUEST = 4096  # bytes of one request line (a move is about 60)
MAX_DEPTH = 4  # JSON nesting of one request ({"to": [..]} is 2)
MAX_CLIENTS = 16  # connections served at once
REQUEST_TIMEOUT_S = 5.0  # a whole request line must arrive within this
# sun_path is 108 bytes on Linux, including the terminating NUL
MAX_SOCKET_PATH = 107


class RequestError(ValueError):
    """A request that is not valid JSON lines, too long, too deep or of the wrong shape."""


def default_socket_path() -> str:
    """$RUNTIME_DIRECTORY (systemd), then $XDG_RUNTIME_DIR/smcd, then /tmp/smcd-<uid>."""
    rt = os.environ.get("RUNTIME_DIRECTORY")
    if rt:
        return str(Path(rt.split(":")[0]) / "control.sock")
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    if xdg:
        return str(Path(xdg) / "smcd" / "control.sock")
    return f"/tmp/smcd-{os.getuid()}/control.sock"


def check_socket_path(path: str, key: str = "--socket") -> None:
    """Refuse a path that cannot be bound (too long) before anything is opened."""
    size = len(os.fsencode(path))
    if size > MAX_SOCKET_PATH:
        raise ConfigError(key, f"control socket path is {size} bytes; a Unix socket path "
                          f"has at most {MAX_SOCKET_PATH}")


def prepare_socket_dir(path: str) -> None:
    """Create the socket's directory (0700) or check an existing one, as ssh and tmux do: it
    must be owned by this user (or root) and writable by nobody else, or anyone could put
    their own socket, or a symlink, in its place (`OutputError` otherwise)."""
    d = Path(path).parent
    try:
        d.mkdir(mode=0o700, parents=True, exist_ok=True)
        st = os.stat(d)
    except OSError as err:
        raise OutputError(f"control socket directory {d}: {err.strerror or err}") from err
    uid = os.geteuid()
    sticky_root = st.st_uid == 0 and st.st_mode & stat.S_ISVTX  # /tmp itself
    if st.st_uid not in (uid, 0):
        raise OutputError(f"control socket directory {d} is owned by uid {st.st_uid}, not by "
                        f"this user ({uid}): refusing it")
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH) and not sticky_root:
        raise OutputError(f"control socket directory {d} is writable by others (mode "
                        f"{stat.S_IMODE(st.st_mode):04o}): refusing it")


def check_request(line: bytes) -> dict[str, Any]:
    """One request line -> its dict, or `RequestError` (size, nesting, JSON, command)."""
    if len(line) > MAX_REQUEST:
        raise RequestError(f"request longer than {MAX_REQUEST} bytes")
    try:
        text = line.decode()
    except UnicodeDecodeError as err:
        raise RequestError("request is not UTF-8") from err
    if text.count("[") + text.count("{") > MAX_DEPTH:
        _check_depth(text)
    try:
        req = json.loads(text)
    except (ValueError, RecursionError) as err:
        raise RequestError(f"request is not JSON: {err}") from err
    if not isinstance(req, dict) or req.get("cmd") not in COMMANDS:
        raise RequestError(f"unknown command; one of {', '.join(COMMANDS)}")
    return req


def _check_depth(text: str) -> None:
    depth, in_str, esc = 0, False, False
    for ch in text:
        if in_str:
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
            if depth > MAX_DEPTH:
                raise RequestError(f"request nested deeper than {MAX_DEPTH}")
        elif ch in "]}":
            depth -= 1


def finite(value: Any, what: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    """A JSON number as a finite float within [lo, hi], else `RequestError` (a bool, a string
    or an integer too large for a float is refused too)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise RequestError(f"{what} must be a number, got {type(value).__name__}")
    try:
        x = float(value)
    except OverflowError as err:
        raise RequestError(f"{what} is out of range") from err
    if not (math.isfinite(x) and lo <= x <= hi):
        raise RequestError(f"{what} must be finite and within [{lo:g}, {hi:g}], got {x:g}")
    return x


class ControlServer:
    """Accepts connections on a thread and serves each on its own (bounded);
    `handler(request) -> response` does the work."""

    def __init__(self, path: str, handler: Callable[[dict[str, Any]], dict[str, Any]], *,
                 max_clients: int = MAX_CLIENTS,
                 request_timeout_s: float = REQUEST_TIMEOUT_S) -> None:
        self.path = path
        self.handler = handler
        self.requests = 0  # requests answered
        self.rejected = 0  # malformed or oversized requests, timed-out connections
        self.errors = 0  # requests whose handler raised (logged with traceback)
        self.request_timeout_s = request_timeout_s
        self._stop = threading.Event()
        self._slots = threading.BoundedSemaphore(max_clients)
        self._lock = threading.Lock()
        self._clients: dict[threading.Thread, socket.socket] = {}
        check_socket_path(path)
        prepare_socket_dir(path)
        p = Path(path)
        if p.exists() or p.is_symlink():
            probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                probe.connect(path)
            except OSError:
                p.unlink()  # stale socket of a dead daemon
            else:
                raise OutputError(f"control socket {path} is in use by another daemon")
            finally:
                probe.close()
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
        old = os.umask(0o177)  # the socket is created 0600: no window with wider access
        try:
            self._sock.bind(path)
        except OSError as err:
            self._sock.close()
            raise OutputError(f"cannot bind control socket {path}: {err.strerror or err}"
                            ) from err
        finally:
            os.umask(old)
        os.chmod(path, 0o600)
        self._sock.listen(socket.SOMAXCONN)
        self._sock.settimeout(0.1)
        self._thread = threading.Thread(target=self._serve, name="smcd-control", daemon=True)

    def start(self) -> ControlServer:
        self._thread.start()
        return self

    @property
    def clients(self) -> int:
        """Connections being served now."""
        return len(self._clients)

    def _serve(self) -> None:
        while not self._stop.is_set():
            if not self._slots.acquire(timeout=0.1):
                continue  # all slots busy: new connections wait in the backlog
            try:
                conn, _ = self._sock.accept()
            except TimeoutError:
                self._slots.release()
                continue
            except OSError:
                self._slots.release()
                if not self._stop.is_set():
                    self.errors += 1
                    log.exception("control socket accept failed; no more connections")
                return
            t = threading.Thread(target=self._client, args=(conn,), name="smcd-control-client",
                                 daemon=True)
            with self._lock:
                self._clients[t] = conn
            t.start()

    def _client(self, conn: socket.socket) -> None:
        try:
            with conn:
                self._connection(conn)
        except OSError as err:
            log.info("control connection ended: %s", err)
        except Exception:  # never lose the server to one connection; counted
            self.errors += 1
            log.exception("control connection failed")
        finally:
            with self._lock:
                self._clients.pop(threading.current_thread(), None)
            self._slots.release()

    def _connection(self, conn: socket.socket) -> None:
        buf = bytearray()
        while not self._stop.is_set():
            deadline = time.monotonic() + self.request_timeout_s
            try:
                line = self._read_line(conn, buf, deadline)
            except RequestError as err:  # too long or too slow: no way to resync
                self.rejected += 1
                log.warning("control request refused: %s", err)
                self._answer(conn, {"ok": False, "error": str(err)})
                return
            if line is None:
                return
            self._answer(conn, self._respond(line))

    def _read_line(self, conn: socket.socket, buf: bytearray, deadline: float) -> bytes | None:
        """The next line (without its newline), None at EOF or stop; `RequestError` if it is
        longer than MAX_REQUEST or does not arrive whole by `deadline`."""
        while True:
            i = buf.find(b"\n")
            if i >= 0:
                line = bytes(buf[:i])
                del buf[:i + 1]
                return line
            if len(buf) > MAX_REQUEST:
                raise RequestError(f"request longer than {MAX_REQUEST} bytes")
            rem = deadline - time.monotonic()
            if rem <= 0:
                raise RequestError(f"no complete request within {self.request_timeout_s:g} s")
            conn.settimeout(min(rem, 0.2))
            try:
                chunk = conn.recv(MAX_REQUEST + 1)
            except TimeoutError:
                if self._stop.is_set():
                    return None
                continue
            if not chunk:
                return None
            buf += chunk

    def _respond(self, line: bytes) -> dict[str, Any]:
        try:
            req = check_request(line)
            resp = self.handler(req)
        except (ValueError, TypeError) as err:  # a request the handler refused
            self.rejected += 1
            return {"ok": False, "error": str(err)}
        except Exception as err:
            self.errors += 1
            log.exception("control request %.80r failed", line)
            return {"ok": False, "error": f"internal error: {err!r}"}
        self.requests += 1
        return resp

    def _answer(self, conn: socket.socket, resp: dict[str, Any]) -> None:
        try:
            data = json.dumps(resp, allow_nan=False, default=str).encode()
        except ValueError as err:  # a non-finite number in the answer
            self.errors += 1
            log.exception("control answer not JSON")
            data = json.dumps({"ok": False, "error": f"internal error: {err}"}).encode()
        conn.settimeout(self.request_timeout_s)
        conn.sendall(data + b"\n")

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._sock.close()
        with self._lock:
            clients = list(self._clients.items())
        for t, conn in clients:
            try:
                conn.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            t.join(timeout=2.0)
        try:
            os.unlink(self.path)
        except FileNotFoundError:
            pass


def request(path: str, req: dict[str, Any], timeout: float = 5.0) -> dict[str, Any]:
    """One request/response over the control socket (the client side of `smcd ctl`)."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.settimeout(timeout)
        s.connect(path)
        s.sendall(json.dumps(req).encode() + b"\n")
        f = s.makefile("rb")
        line = f.readline()
    if not line:
        raise ConnectionError(f"{path}: the daemon closed the connection")
    return json.loads(line)
