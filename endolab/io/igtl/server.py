"""An OpenIGTLink server that publishes what endolab computes (transforms, images) to Slicer or any client.

``IgtlServer(port).send_transform("T_tracker_cam", T)`` sends a ``TRANSFORM`` named ``T_tracker_cam`` to
every connected client; in 3D Slicer (OpenIGTLinkIF, a client connector to this port) it becomes a linear
transform node of that name whose matrix maps ``cam`` coordinates to ``tracker`` coordinates (Slicer's
"to parent" transform is endolab's ``T_parent_child``), in mm. ``send_image`` sends an ``IMAGE`` (8-bit
grey, or a BGR image sent as RGB).

It listens on 127.0.0.1 unless given another host. Like PlusServer it answers each client in the highest
header version the client has sent (v1 until then; ``header_version=2`` forces v2), replies to
``GET_STATUS`` with ``STATUS`` OK, and in v2 adds PlusServer's ``TransformStatus``/``TransformValid``
metadata to transforms. A client that does not take a message within ``send_timeout_s`` is disconnected
(an event) rather than allowed to stall the caller.
"""

from __future__ import annotations

import socket
import threading
import time

from ...errors import DeviceError, InputError
from .publish import Publisher
from .wire import (
    DEFAULT_PORT,
    HEADER_SIZE,
    STATUS_OK,
    StatusMessage,
    check_device_name,
    close_socket,
    pack,
    parse_header,
)

__all__ = ["IgtlServer"]


class _Client:
    def __init__(self, sock: socket.socket, address):
        self.sock, self.address = sock, f"{address[0]}:{address[1]}"
        self.version = 1  # the highest header version this client has sent
        self.spoke = threading.Event()  # it has sent a message
        self.lock = threading.Lock()
        self.alive = True
        self.thread: threading.Thread | None = None


def _recv_exact(sock: socket.socket, n: int, stop: threading.Event) -> bytes | None:
    out = bytearray()
    while len(out) < n:
        try:
            chunk = sock.recv(n - len(out))
        except socket.timeout:
            if stop.is_set():
                return None
            continue
        except OSError:
            return None
        if not chunk:
            return None
        out += chunk
    return bytes(out)


class IgtlServer(Publisher):
    """An OpenIGTLink server; a :class:`~endolab.io.igtl.publish.Publisher` (``send_transform``,
    ``send_image``, ``send_transforms``) to every connected client.

    Parameters
    ----------
    port : int
        TCP port (0: any free port; :attr:`port` is the one bound).
    host : str
        Interface to listen on; 127.0.0.1 (this computer only) by default.
    header_version : {"client", 1, 2}
        ``"client"``: PlusServer's rule (v1 until the client has sent v2); 1 or 2: always that version.
    send_timeout_s : float
        A client that blocks a send for longer is disconnected.
    """

    def __init__(
        self,
        port: int = DEFAULT_PORT,
        *,
        host: str = "127.0.0.1",
        header_version="client",
        send_timeout_s: float = 1.0,
    ):
        if header_version not in ("client", 1, 2):
            raise InputError(f"header_version must be 'client', 1 or 2; got {header_version!r}")
        if not isinstance(port, int) or not 0 <= port < 65536:
            raise InputError(f"port must be an integer 0-65535 (0: any free port); got {port!r}")
        self.host, self.header_version, self.send_timeout_s = host, header_version, float(send_timeout_s)
        self._requested_port = port
        self._listener: socket.socket | None = None
        self._clients: list[_Client] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._accept_thread: threading.Thread | None = None
        self._joined = threading.Condition(self._lock)
        self._events: list[dict] = []

    # ---- life cycle ---------------------------------------------------------------------------------

    def start(self) -> IgtlServer:
        """Bind and listen (idempotent).

        Raises
        ------
        DeviceError
            The port is taken or the host is not an interface of this computer.
        """
        if self._listener is not None:
            return self
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.host, self._requested_port))
        except OSError as exc:
            sock.close()
            raise DeviceError(
                f"cannot listen on {self.host}:{self._requested_port} ({exc}): choose a free port "
                "(another OpenIGTLink server, e.g. PlusServer, may hold it)"
            ) from exc
        sock.listen(8)
        sock.settimeout(0.2)
        self._listener = sock
        self._accept_thread = threading.Thread(target=self._accept_loop, name="igtl-server", daemon=True)
        self._accept_thread.start()
        return self

    @property
    def port(self) -> int:
        """The port listened on (the one bound when constructed with port 0)."""
        if self._listener is None:
            raise InputError("the server is not started; call start() first")
        return self._listener.getsockname()[1]

    def stop(self) -> None:
        """Disconnect every client and stop listening (idempotent)."""
        self._stop.set()
        if self._accept_thread is not None:
            self._accept_thread.join(5.0)
            self._accept_thread = None
        if self._listener is not None:
            self._listener.close()
            self._listener = None
        with self._lock:
            clients, self._clients = self._clients, []
        for c in clients:
            self._close_client(c)
            if c.thread is not None:
                c.thread.join(5.0)

    def __enter__(self) -> IgtlServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def n_clients(self) -> int:
        with self._lock:
            return len(self._clients)

    def wait_for_client(self, timeout_s: float = 10.0) -> bool:
        """Block until a client is connected (True) or ``timeout_s`` passes (False)."""
        with self._joined:
            return self._joined.wait_for(
                lambda: bool(self._clients) or self._stop.is_set(), timeout_s
            ) and bool(self._clients)

    def wait_for_message(self, timeout_s: float = 10.0) -> bool:
        """Block until a connected client has sent a message, e.g. its first query (True), or
        ``timeout_s`` passes (False)."""
        t_end = time.monotonic() + timeout_s
        while not self._stop.is_set():
            with self._lock:
                if any(c.spoke.is_set() for c in self._clients):
                    return True
            if time.monotonic() >= t_end:
                return False
            time.sleep(0.002)
        return False

    def drain_events(self) -> list[dict]:
        """Client connections and disconnections since the last call (``{"t_ns", "type", "detail"}``)."""
        with self._lock:
            out, self._events = self._events, []
        return out

    # ---- sending ------------------------------------------------------------------------------------

    def send_message(
        self, msg, *, metadata: dict | None = None, message_id: int = 0, timestamp_s: float | None = None
    ) -> int | None:
        """Send a pyigtl message to every client, in each client's header version.

        Returns
        -------
        int or None
            Host ``time.monotonic_ns()`` just before the first ``sendall``; None without a client.
        """
        check_device_name(msg.device_name)  # even without a client, so a bad name shows at once
        with self._lock:
            clients = list(self._clients)
        packed: dict[int, bytes] = {}
        t_send = None
        for c in clients:
            v = c.version if self.header_version == "client" else self.header_version
            if v not in packed:
                packed[v] = pack(
                    msg, header_version=v, message_id=message_id, metadata=metadata, timestamp_s=timestamp_s
                )
            t_send = t_send or time.monotonic_ns()
            self._send_to(c, packed[v])
        return t_send

    def send_status(self, code: int = STATUS_OK, *, name: str = "", text: str = "", device: str = "") -> None:
        """Send a STATUS message (code 1: OK; 19: exiting)."""
        self.send_message(StatusMessage(code, 0, name, text, timestamp=time.time(), device_name=device))

    def _send_to(self, c: _Client, data: bytes) -> None:
        try:
            with c.lock:
                c.sock.sendall(data)
        except OSError as exc:  # a timeout included: the stream is cut mid-message, so the client goes
            self._drop(c, f"send failed: {exc}")

    # ---- connections --------------------------------------------------------------------------------

    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                sock, address = self._listener.accept()
            except socket.timeout:
                continue
            except OSError:
                return
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.settimeout(self.send_timeout_s)
            c = _Client(sock, address)
            c.thread = threading.Thread(target=self._client_loop, args=(c,), name="igtl-client", daemon=True)
            with self._joined:
                self._clients.append(c)
                self._events.append(
                    {"t_ns": time.monotonic_ns(), "type": "client", "detail": {"from": c.address}}
                )
                self._joined.notify_all()
            c.thread.start()

    def _client_loop(self, c: _Client) -> None:
        """Read what the client sends: learn its header version, answer GET_STATUS, skip the rest."""
        while c.alive and not self._stop.is_set():
            raw = _recv_exact(c.sock, HEADER_SIZE, self._stop)
            if raw is None:
                break
            try:
                h = parse_header(raw)
            except InputError:
                break
            if h.body_size and _recv_exact(c.sock, h.body_size, self._stop) is None:
                break
            c.version = max(c.version, h.version)
            c.spoke.set()
            if h.type == "GET_STATUS":
                v = c.version if self.header_version == "client" else self.header_version
                reply = StatusMessage(STATUS_OK, 0, "OK", "", timestamp=time.time(), device_name=h.device)
                self._send_to(c, pack(reply, header_version=v))
        self._drop(c, "the client closed the connection")

    def _drop(self, c: _Client, why: str) -> None:
        with self._lock:
            if c in self._clients:
                self._clients.remove(c)
                self._events.append(
                    {
                        "t_ns": time.monotonic_ns(),
                        "type": "client_gone",
                        "detail": {"from": c.address, "why": why},
                    }
                )
        self._close_client(c)

    @staticmethod
    def _close_client(c: _Client) -> None:
        c.alive = False
        close_socket(c.sock)
