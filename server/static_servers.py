"""Static HTTP servers for a ``cli.py build`` bundle: nginx and ``python -m http.server``.

Both run as child processes bound to 127.0.0.1 on a free ephemeral port, with every path they
write (nginx: pid, logs, temp folders, config) in a private folder, and are stopped by
``stop()`` (or the ``with`` block).  A static deployment's servers, as tests/server/test_nginx.py
and ``bench hotreload`` run them; the live server (``cli.py serve``) needs neither.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time

NGINX_CONF = """\
daemon off;
master_process off;
worker_processes 1;
pid {state}/nginx.pid;
error_log {state}/error.log warn;
events {{ worker_connections 1024; }}
http {{
    access_log off;
    client_body_temp_path {state}/client_body;
    proxy_temp_path {state}/proxy;
    fastcgi_temp_path {state}/fastcgi;
    uwsgi_temp_path {state}/uwsgi;
    scgi_temp_path {state}/scgi;
    types {{ application/json json; text/plain glsl; text/html html; }}
    default_type application/octet-stream;
    sendfile on;
    tcp_nopush on;
    keepalive_requests 1000000;
    keepalive_timeout 65;
    server {{
        listen 127.0.0.1:{port};
        root {root};
        location / {{ add_header Cache-Control "no-cache"; }}
        location /blobs/ {{ add_header Cache-Control "public, max-age=31536000, immutable"; }}
        location /origins/ {{ add_header Cache-Control "public, max-age=31536000, immutable"; }}
    }}
}}
"""


class StaticServerUnavailable(RuntimeError):
    """The server program is missing or would not start (the message says why)."""


def nginx_path() -> str | None:
    for candidate in (shutil.which("nginx"), "/usr/sbin/nginx"):
        if candidate and os.access(candidate, os.X_OK):
            return candidate
    return None


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _wait_listening(proc: subprocess.Popen, port: int, timeout: float, log_path: str) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise StaticServerUnavailable(f"exited with {proc.returncode}: {_tail(log_path)}")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.02)
    raise StaticServerUnavailable(f"not listening on 127.0.0.1:{port} after {timeout} s: {_tail(log_path)}")


def _tail(path: str) -> str:
    try:
        with open(path, errors="replace") as fh:
            return fh.read()[-2000:].strip() or "(no output)"
    except OSError:
        return "(no log)"


class _Child:
    name = "server"

    def __init__(self, root: str):
        self.root = os.path.realpath(root)
        self.state = tempfile.mkdtemp(prefix=f"shaderkit-{self.name}-")
        self.proc: subprocess.Popen | None = None
        self.port = 0

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def _spawn(self, port: int) -> tuple[list[str], str]:
        raise NotImplementedError

    def start(self, port: int | None = None, attempts: int = 3) -> "_Child":
        for attempt in range(attempts):
            self.port = port or free_port()
            argv, log_path = self._spawn(self.port)
            with open(log_path, "ab") as log:
                self.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log, stderr=log,
                                             cwd=self.state)
            try:
                _wait_listening(self.proc, self.port, 10.0, log_path)
                return self
            except StaticServerUnavailable:
                self._reap()
                if port is not None or attempt == attempts - 1:   # a taken free port: try another
                    raise
        return self

    def stop(self) -> None:
        self._reap()

    def close(self) -> None:
        self._reap()
        shutil.rmtree(self.state, ignore_errors=True)

    def _reap(self) -> None:
        proc, self.proc = self.proc, None
        if proc is None:
            return
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()


class Nginx(_Child):
    """nginx in the foreground, one process, a generated config (``nginx -p STATE -c ... -e ...``)."""

    name = "nginx"

    def __init__(self, root: str, executable: str | None = None):
        executable = executable or nginx_path()
        if executable is None:
            raise StaticServerUnavailable("nginx is not installed (apt-get install nginx)")
        self.executable = executable
        super().__init__(root)

    def _spawn(self, port: int) -> tuple[list[str], str]:
        conf = os.path.join(self.state, "nginx.conf")
        with open(conf, "w") as fh:
            fh.write(NGINX_CONF.format(state=self.state, port=port, root=self.root))
        log_path = os.path.join(self.state, "error.log")
        return [self.executable, "-p", self.state, "-c", conf, "-e", log_path], log_path


class PythonHttpServer(_Child):
    """``python -m http.server`` as the original suggested (HTTP/1.0: a connection per request)."""

    name = "http.server"

    def _spawn(self, port: int) -> tuple[list[str], str]:
        return ([sys.executable, "-m", "http.server", "--bind", "127.0.0.1", "--directory", self.root,
                 str(port)], os.path.join(self.state, "server.log"))
