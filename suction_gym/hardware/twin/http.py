"""HTTP for the twin's devices: a threading server whose handler hands each request to a narrow interface.

A device that serves HTTP (the Net F/T box's ``/netftapi2.xml``, the controller's RWS)
implements :class:`HttpResource`: one :class:`HttpRequest` in, one :class:`HttpResponse`
out. The handler parses and writes HTTP/1.1 with keep-alive and knows nothing else of
the twin; TLS (RobotWare 7) wraps the server's socket.
"""

from __future__ import annotations

import contextlib
import json
import ssl
import subprocess
import sys
import urllib.parse
from collections.abc import Mapping
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any, Protocol


@dataclass(frozen=True)
class HttpRequest:
    """A parsed request: method, path without the query, query and form fields, headers, the raw target."""

    method: str
    path: str
    query: dict[str, str]
    form: dict[str, str]
    headers: Mapping[str, str]
    target: str = ""  # the request line's path with its query, as sent


@dataclass(frozen=True)
class HttpResponse:
    """What to answer."""

    status: int
    body: bytes = b""
    content_type: str = "application/json"
    headers: dict[str, str] = field(default_factory=dict)

    @staticmethod
    def json(status: int, value: Any, content_type: str = "application/json",
             headers: dict[str, str] | None = None) -> HttpResponse:
        """A JSON body (None: empty)."""
        body = json.dumps(value).encode() if value is not None else b""
        return HttpResponse(status, body, content_type, dict(headers or {}))


class HttpResource(Protocol):
    """What a device serving HTTP implements."""

    def answer(self, request: HttpRequest) -> HttpResponse: ...


class _QuietServer(ThreadingHTTPServer):
    """A threading HTTP server that does not print clients going away (timeouts, closed TLS)."""

    daemon_threads = True

    def handle_error(self, request: Any, client_address: Any) -> None:
        if not isinstance(sys.exc_info()[1], (OSError, ssl.SSLError)):
            super().handle_error(request, client_address)


class _Handler(BaseHTTPRequestHandler):
    """HTTP/1.1 keep-alive handler: parse, ask the resource, answer; quiet logs."""

    protocol_version = "HTTP/1.1"
    resource: HttpResource

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002  (the base class's name)
        pass

    def _form(self) -> dict[str, str]:
        length = int(self.headers.get("Content-Length", "0") or 0)
        raw = self.rfile.read(length).decode("utf-8", "replace") if length else ""
        if raw.startswith("{"):
            with contextlib.suppress(ValueError):
                return {k: v if isinstance(v, str) else json.dumps(v) for k, v in json.loads(raw).items()}
        return dict(urllib.parse.parse_qsl(raw))

    def _handle(self) -> None:
        split = urllib.parse.urlsplit(self.path)
        request = HttpRequest(self.command, split.path, dict(urllib.parse.parse_qsl(split.query)),
                              self._form() if self.command == "POST" else {}, self.headers, self.path)
        response = self.resource.answer(request)
        self.send_response(response.status)
        for name, value in response.headers.items():
            self.send_header(name, value)
        self.send_header("Content-Type", response.content_type)
        self.send_header("Content-Length", str(len(response.body)))
        self.end_headers()
        self.wfile.write(response.body)

    do_GET = _handle  # noqa: N815  (http.server's names)
    do_POST = _handle  # noqa: N815


def make_server(host: str, port: int, resource: HttpResource, tls: ssl.SSLContext | None = None,
                ) -> ThreadingHTTPServer:
    """A server on (host, port) (0: a free one) answering every request through ``resource``."""
    handler = type("Handler", (_Handler,), {"resource": resource})
    server = _QuietServer((host, port), handler)
    if tls is not None:
        server.socket = tls.wrap_socket(server.socket, server_side=True)
    return server


def server_tls_context(cert: str, key: str) -> ssl.SSLContext:
    """A TLS server context for a certificate and its key."""
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    context.load_cert_chain(cert, key)
    return context


def self_signed_certificate(folder: Path) -> tuple[str, str]:
    """A self-signed certificate for 127.0.0.1 / localhost, made with the openssl command: (cert, key) paths."""
    cert, key = folder / "twin_cert.pem", folder / "twin_key.pem"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", "/CN=127.0.0.1",
         "-addext", "subjectAltName=IP:127.0.0.1,DNS:localhost", "-keyout", str(key), "-out", str(cert)],
        check=True, capture_output=True, timeout=60)
    return str(cert), str(key)
