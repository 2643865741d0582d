"""A plain TCP forwarder on 127.0.0.1 (the link that LinkCutter cuts by stopping it).

    python -m tests.reliability.proxy LISTEN_PORT UPSTREAM_PORT
"""

from __future__ import annotations

import contextlib
import socket
import sys
import threading


def _pump(src: socket.socket, dst: socket.socket) -> None:
    try:
        while data := src.recv(65536):
            dst.sendall(data)
    except OSError:
        pass
    finally:
        for s in (src, dst):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)


def main(listen_port: int, upstream_port: int) -> None:
    server = socket.create_server(("127.0.0.1", listen_port))
    while True:
        client, _ = server.accept()
        try:
            up = socket.create_connection(("127.0.0.1", upstream_port), timeout=2.0)
        except OSError:
            client.close()
            continue
        up.settimeout(None)
        for a, b in ((client, up), (up, client)):
            a.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            threading.Thread(target=_pump, args=(a, b), daemon=True).start()


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]))
