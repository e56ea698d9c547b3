"""Which TCP ports a process tree listens on, polled while it runs (the Ray sweeps must stay on loopback)."""
import ipaddress
import threading

import psutil


def is_loopback(ip: str) -> bool:
    address = ipaddress.ip_address(ip.split("%")[0])
    if isinstance(address, ipaddress.IPv6Address) and address.ipv4_mapped is not None:
        address = address.ipv4_mapped
    return address.is_loopback


def tree(pids) -> set[int]:
    """The processes ``pids`` and all their descendants that are alive now."""
    found = set()
    for pid in pids:
        try:
            process = psutil.Process(pid)
            found.add(pid)
            found.update(child.pid for child in process.children(recursive=True))
        except psutil.NoSuchProcess:
            pass
    return found


class ListenerPoll:
    """Every ``interval`` seconds, the listening sockets of the process trees of ``roots()``: ``seen`` holds
    (ip, port, process name) of each, ``outside`` those not on a loopback address."""

    def __init__(self, roots, interval: float = 0.25):
        self.roots, self.interval = roots, interval
        self.seen: set[tuple] = set()
        self.outside: set[tuple] = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            pids = tree(self.roots())
            for conn in psutil.net_connections(kind="inet"):
                if conn.status != psutil.CONN_LISTEN or conn.pid not in pids:
                    continue
                try:
                    name = psutil.Process(conn.pid).name()
                except psutil.NoSuchProcess:
                    name = "?"
                entry = (conn.laddr.ip, conn.laddr.port, name)
                self.seen.add(entry)
                if not is_loopback(conn.laddr.ip):
                    self.outside.add(entry)
            self._stop.wait(self.interval)

    def __enter__(self) -> "ListenerPoll":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
