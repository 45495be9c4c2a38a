"""The NMEA 0183 output's ports besides serial: UDP, a TCP server, a file.

``[output.nmea0183] url`` selects the port (:func:`parse_url`):

* a serial device or a pyserial URL (``/dev/ttyUSB0``, ``socket://``, ``loop://``): pyserial;
* ``udp://HOST[:PORT]``: :class:`UdpSender`, one datagram per sentence block to a unicast,
  broadcast (``SO_BROADCAST`` for 255.255.255.255, an address ending in .255 or with
  ``broadcast = true``) or multicast address (``IP_MULTICAST_TTL`` = ``multicast_ttl``, loopback
  on); with ``iec61162_450 = true`` each datagram is IEC 61162-450 framed
  (:mod:`gyroservice.wire.iec61162_450`);
* ``tcp://[HOST]:PORT``: :class:`TcpServer`, any number of clients up to ``max_clients``; an
  empty HOST binds 127.0.0.1 only (``tcp://0.0.0.0:10110`` serves every interface);
* ``file:PATH``: :class:`FileSink`, the sentences appended to a file gyroservice owns.

The default port is 10110 (the one chart plotters and OpenCPN listen on). Every port is a
non-blocking socket written from the output's poll (no thread, no event loop): a send never
waits. Each port has pyserial's ``write(bytes) -> int`` and ``close()``, so the one
:class:`~gyroservice.output.publisher.Nmea0183Writer` makes the same sentences at the same
rate whatever the port. An ``OSError`` from a UDP send (ENETUNREACH, no route) reaches the
writer, which counts it, logs the first of a burst and sends again at the next due time; a
TCP client's failure only drops that client.
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, BinaryIO, Literal
from urllib.parse import urlsplit

from pydantic import ValidationInfo

from ..model_base import check_files, refuse_control_chars, resolve_path, resolve_url
from ..safe_io import UnsafeFileError, check_append_target, open_append_owned
from ..wire import iec61162_450

_logger = logging.getLogger(__name__)

DEFAULT_PORT = 10110
TCP_DEFAULT_HOST = "127.0.0.1"
#: bytes a TCP client may have waiting for it (about 10 s of THS+HDT+ROT at 20 Hz); a client
#: whose backlog would pass this is dropped
TCP_CLIENT_BUFFER_BYTES = 32 * 1024
TCP_MAX_CLIENTS = 16
_TCP_BACKLOG = 8
_DROP_SEND_FLAGS = getattr(socket, "MSG_NOSIGNAL", 0)


@dataclass(frozen=True)
class NetUrl:
    """A parsed network or file URL: ``scheme`` udp / tcp / file, ``host`` and ``port``
    (udp, tcp), ``path`` (file)."""

    scheme: Literal["udp", "tcp", "file"]
    host: str = ""
    port: int = DEFAULT_PORT
    path: str = ""

    def __str__(self) -> str:
        if self.scheme == "file":
            return f"file:{self.path}"
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.scheme}://{host}:{self.port}"


#: the pyserial URL handlers (serial.serial_for_url); any other scheme is refused
PYSERIAL_SCHEMES = ("socket", "rfc2217", "loop", "spy", "hwgrep", "alt", "cp2110")


def validate_port_url(v: str, info: ValidationInfo) -> str:
    """The ``url`` of a line output (``[output.nmea0183]``, ``[output.tss1]``) as the config
    holds it: ``file:PATH`` resolved against the config file's folder (and, when the config's
    files are checked, one we may append to), ``udp://`` / ``tcp://`` and pyserial URLs as
    written, a device path resolved. ValueError: a malformed URL, an unknown scheme, a file
    that is not ours to write."""
    net = parse_url(refuse_control_chars(v))  # ValueError: a malformed udp/tcp/file URL
    if net is not None and net.scheme == "file":
        path = resolve_path(net.path, info)
        if check_files(info):
            try:
                check_append_target(path)
            except UnsafeFileError as e:
                raise ValueError(str(e)) from None
        return f"file:{path}"
    if net is not None:
        return v
    if "://" in v and v.split("://", 1)[0].lower() not in PYSERIAL_SCHEMES:
        raise ValueError(
            f"{v!r}: unknown URL scheme; use a serial device, udp://HOST:PORT, tcp://[HOST]:PORT, "
            f"file:PATH or a pyserial URL ({', '.join(s + '://' for s in PYSERIAL_SCHEMES)})"
        )
    out = resolve_url(v, info)
    assert out is not None
    return out


def parse_url(url: str) -> NetUrl | None:
    """The :class:`NetUrl` of a ``udp://``, ``tcp://`` or ``file:`` URL; None for anything
    else (a serial device or a pyserial URL). A malformed one is a ValueError saying why."""
    low = url.lower()
    if low.startswith("file:"):
        path = url[5:]
        if path.startswith("//"):  # file:///abs/path
            path = path[2:]
        if not path:
            raise ValueError("file: needs a path (file:/var/log/heading.nmea)")
        return NetUrl("file", path=path)
    if not (low.startswith("udp://") or low.startswith("tcp://")):
        return None
    parts = urlsplit(url)
    scheme = parts.scheme.lower()
    if parts.path not in ("", "/") or parts.query or parts.fragment or parts.username:
        raise ValueError(f"{scheme}:// takes HOST:PORT only (got {url!r})")
    try:
        port = parts.port
    except ValueError:
        raise ValueError(f"{url!r}: the port must be a number in 0..65535") from None
    host = parts.hostname or ""
    if scheme == "udp":
        if not host:
            raise ValueError(f"{url!r}: udp:// needs a destination host (udp://239.192.0.1:60001)")
        if port == 0:
            raise ValueError(f"{url!r}: a UDP destination needs a port other than 0")
        return NetUrl("udp", host, DEFAULT_PORT if port is None else port)
    return NetUrl("tcp", host or TCP_DEFAULT_HOST, DEFAULT_PORT if port is None else port)


@dataclass(frozen=True)
class NetOptions:
    """How a network port sends: ``iec61162_450`` framing with TAG source ``source`` (an SFI
    such as ``HE0001``) and ``line_count`` (``n:``); ``broadcast`` (SO_BROADCAST);
    ``multicast_ttl``; the TCP server's ``max_clients`` and per-client
    ``client_buffer_bytes``."""

    iec61162_450: bool = False
    source: str = "HE0001"
    line_count: bool = False
    broadcast: bool = False
    multicast_ttl: int = 1
    max_clients: int = TCP_MAX_CLIENTS
    client_buffer_bytes: int = TCP_CLIENT_BUFFER_BYTES


def _resolve(host: str, port: int, kind: int, flags: int = 0) -> tuple[int, Any]:
    """The first address of ``host``: (family, sockaddr); OSError (gaierror) when none."""
    infos = socket.getaddrinfo(host, port, type=kind, flags=flags)
    if not infos:  # pragma: no cover - getaddrinfo raises instead
        raise OSError(f"no address for {host}")
    family, _, _, _, addr = infos[0]
    return family, addr


class UdpSender:
    """Sends each block of sentences as one datagram to ``host:port`` (non-blocking).

    ``wall_clock``: the UNIX time of the TAG block's ``c:``. Counts ``datagrams_sent``,
    ``dropped`` (the socket's send buffer was full: the datagram is lost, nothing waits)."""

    def __init__(
        self,
        host: str,
        port: int = DEFAULT_PORT,
        options: NetOptions | None = None,
        *,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.options = options = options or NetOptions()
        if options.iec61162_450:
            iec61162_450.check_source(options.source)
        self._wall_clock = wall_clock
        self.family, self.address = _resolve(host, port, socket.SOCK_DGRAM)
        self.datagrams_sent = 0
        self.dropped = 0
        self._line_count: int | None = None
        sock = socket.socket(self.family, socket.SOCK_DGRAM)
        try:
            sock.setblocking(False)
            ip = ipaddress.ip_address(self.address[0].split("%")[0])
            if ip.is_multicast:
                if self.family == socket.AF_INET6:
                    sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, options.multicast_ttl)
                    sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_LOOP, 1)
                else:
                    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, options.multicast_ttl)
                    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            elif self.family == socket.AF_INET and (options.broadcast or str(ip).endswith(".255")):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        except BaseException:
            sock.close()
            raise
        self._sock: socket.socket | None = sock

    @property
    def broadcast(self) -> bool:
        """Whether SO_BROADCAST is set."""
        return self._sock is not None and bool(self._sock.getsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST))

    def frame(self, payload: bytes) -> bytes:
        """The datagram for ``payload`` (the sentences, CR LF terminated)."""
        opts = self.options
        if not opts.iec61162_450:
            return payload
        count = None
        if opts.line_count:
            count = self._line_count = iec61162_450.next_line_count(self._line_count)
        return iec61162_450.datagram(payload, opts.source, self._wall_clock(), count)

    def write(self, payload: bytes) -> int:
        """Send ``payload`` as one datagram; its length, 0 when the send buffer was full or
        there is nothing to send (no empty datagram). Other send errors (ENETUNREACH,
        EHOSTUNREACH ...) are raised for the writer to count."""
        if self._sock is None:
            raise OSError("UDP socket closed")
        if not payload:
            return 0
        try:
            self._sock.sendto(self.frame(payload), self.address)
        except BlockingIOError:
            self.dropped += 1
            return 0
        self.datagrams_sent += 1
        return len(payload)

    def close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()


class _Client:
    __slots__ = ("peer", "pending", "sock")

    def __init__(self, sock: socket.socket, peer: str) -> None:
        self.sock = sock
        self.peer = peer
        self.pending = bytearray()


class TcpServer:
    """A TCP server on ``host:port`` (port 0: any free port, see :attr:`address`) writing
    every block of sentences to each connected client, without ever waiting for one.

    What a client has not taken yet waits in its own buffer of at most
    ``options.client_buffer_bytes``; a client whose buffer would overflow (it stopped
    reading) is dropped, counted in ``clients_dropped`` and logged once, and the others are
    not affected. Connections beyond ``options.max_clients`` are closed at once
    (``clients_refused``). What clients send is never read (the kernel's receive buffer
    bounds it)."""

    def __init__(
        self, host: str = TCP_DEFAULT_HOST, port: int = DEFAULT_PORT, options: NetOptions | None = None
    ) -> None:
        self.options = options or NetOptions()
        family, addr = _resolve(host, port, socket.SOCK_STREAM, socket.AI_PASSIVE)
        sock = socket.socket(family, socket.SOCK_STREAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind(addr)
            sock.listen(_TCP_BACKLOG)
            sock.setblocking(False)
        except BaseException:
            sock.close()
            raise
        self._listener: socket.socket | None = sock
        self.address: tuple[str, int] = sock.getsockname()[:2]
        self._clients: list[_Client] = []
        self.clients_accepted = 0
        self.clients_dropped = 0
        self.clients_refused = 0

    @property
    def clients(self) -> int:
        """Clients connected now."""
        return len(self._clients)

    def pending_bytes(self) -> int:
        """Bytes waiting in the clients' buffers (at most max_clients x client_buffer_bytes)."""
        return sum(len(c.pending) for c in self._clients)

    def accept(self) -> None:
        """Take the connections waiting (called by :meth:`write`; tests call it too)."""
        listener = self._listener
        while listener is not None:
            try:
                sock, peer = listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # ECONNABORTED, EMFILE: this connection only
                _logger.warning("NMEA 0183 TCP accept on %s:%d: %s", *self.address, exc)
                return
            name = f"{peer[0]}:{peer[1]}"
            if len(self._clients) >= self.options.max_clients:
                self.clients_refused += 1
                _logger.warning(
                    "NMEA 0183 TCP %s:%d: refusing %s (max_clients = %d)",
                    *self.address,
                    name,
                    self.options.max_clients,
                )
                sock.close()
                continue
            sock.setblocking(False)
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                # the kernel's share of a stalled client's backlog bounded like ours
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.options.client_buffer_bytes)
            self._clients.append(_Client(sock, name))
            self.clients_accepted += 1
            _logger.info("NMEA 0183 TCP %s:%d: client %s connected", *self.address, name)

    def write(self, payload: bytes) -> int:
        """Queue ``payload`` for every client and send what each takes now; returns
        ``len(payload)`` (the bytes of the stream, whoever got them)."""
        if self._listener is None:
            raise OSError("TCP server closed")
        self.accept()
        if not payload:  # nothing to queue: no send per client
            return 0
        cap = self.options.client_buffer_bytes
        keep: list[_Client] = []
        for client in self._clients:
            if len(client.pending) + len(payload) > cap:
                self._drop(client, f"stopped reading ({len(client.pending)} bytes waiting)", counted=True)
                continue
            client.pending += payload
            if self._flush(client):
                keep.append(client)
        self._clients = keep
        return len(payload)

    def _flush(self, client: _Client) -> bool:
        """Send what ``client`` takes; False when it went away (it is closed here: a client
        that closed its end is seen by the send after the one its RST answers)."""
        try:
            sent = client.sock.send(client.pending, _DROP_SEND_FLAGS)
        except (BlockingIOError, InterruptedError):
            return True
        except OSError as exc:  # EPIPE, ECONNRESET
            self._drop(client, str(exc))
            return False
        del client.pending[:sent]
        return True

    def _drop(self, client: _Client, why: str, *, counted: bool = False) -> None:
        if counted:
            self.clients_dropped += 1
            _logger.warning("NMEA 0183 TCP %s:%d: dropping client %s: %s", *self.address, client.peer, why)
        else:
            _logger.info("NMEA 0183 TCP %s:%d: client %s left: %s", *self.address, client.peer, why)
        client.sock.close()

    def close(self) -> None:
        for client in self._clients:
            client.sock.close()
        self._clients = []
        listener, self._listener = self._listener, None
        if listener is not None:
            listener.close()


class FileSink:
    """Appends the sentences to ``path``, a regular file gyroservice created (an existing
    file it did not create is refused: :class:`~gyroservice.safe_io.UnsafeFileError`);
    flushed after every write for whoever tails it. ``truncate``: start it empty, and flush
    only when the buffer fills and at :meth:`close` (``gyroservice replay``)."""

    def __init__(self, path: str | os.PathLike[str], *, truncate: bool = False) -> None:
        self.path = os.fspath(path)
        self._flush_each = not truncate
        directory = os.path.dirname(os.path.abspath(self.path))
        os.makedirs(directory, exist_ok=True)
        self._fh: BinaryIO | None = open_append_owned(self.path, "NMEA 0183 output")
        if truncate:
            os.ftruncate(self._fh.fileno(), 0)

    def write(self, payload: bytes) -> int:
        if self._fh is None:
            raise OSError(f"{self.path} closed")
        self._fh.write(payload)
        if self._flush_each:
            self._fh.flush()
        return len(payload)

    def flush(self) -> None:
        if self._fh is not None:
            self._fh.flush()

    def close(self) -> None:
        fh, self._fh = self._fh, None
        if fh is not None:
            fh.close()


Port = UdpSender | TcpServer | FileSink


def open_port(url: NetUrl, options: NetOptions | None = None, *, truncate_file: bool = False) -> Port:
    """The port ``url`` names (OSError when it cannot be opened: no address, port in use)."""
    if url.scheme == "udp":
        return UdpSender(url.host, url.port, options)
    if url.scheme == "tcp":
        return TcpServer(url.host, url.port, options)
    return FileSink(url.path, truncate=truncate_file)


def port_factory(options: NetOptions | None = None, *, truncate_file: bool = False) -> Callable[..., Any]:
    """A ``serial_factory`` for :class:`~gyroservice.output.publisher.Nmea0183Writer`: the
    network or file port of a ``udp://`` / ``tcp://`` / ``file:`` URL (pyserial's keyword
    arguments are ignored), ValueError for any other URL."""

    def factory(url: str, **_serial_kwargs: Any) -> Port:
        net = parse_url(url)
        if net is None:
            raise ValueError(f"{url!r} is not a udp://, tcp:// or file: URL")
        return open_port(net, options, truncate_file=truncate_file)

    return factory


__all__ = [
    "DEFAULT_PORT",
    "TCP_CLIENT_BUFFER_BYTES",
    "TCP_DEFAULT_HOST",
    "TCP_MAX_CLIENTS",
    "FileSink",
    "NetOptions",
    "NetUrl",
    "Port",
    "TcpServer",
    "UdpSender",
    "open_port",
    "parse_url",
    "port_factory",
]
