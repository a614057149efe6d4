"""The TCP sockets a process (and its children) listens on, from /proc/net/tcp and /proc/net/tcp6 (Linux).

A uniquely named module (not conftest): test folders share one sys.path.
"""

from __future__ import annotations

import ipaddress
import os
from dataclasses import dataclass
from pathlib import Path

LISTEN = "0A"


@dataclass(frozen=True)
class Listener:
    address: str
    port: int
    pid: int

    @property
    def loopback(self) -> bool:
        return ipaddress.ip_address(self.address).is_loopback


def _decode(hex_addr: str) -> tuple[str, int]:
    """``0100007F:2695`` -> ("127.0.0.1", 9877); IPv6 as four little-endian 32-bit words."""
    addr, port = hex_addr.split(":")
    raw = bytes.fromhex(addr)
    data = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
    ip = ipaddress.ip_address(data)
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return str(ip), int(port, 16)


def listening_inodes() -> dict[int, tuple[str, int]]:
    """inode -> (address, port) of every LISTEN socket on the machine."""
    out: dict[int, tuple[str, int]] = {}
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        path = Path(table)
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            fields = line.split()
            if len(fields) > 9 and fields[3] == LISTEN:
                out[int(fields[9])] = _decode(fields[1])
    return out


def process_tree(pid: int) -> list[int]:
    """``pid`` and its descendants (from each process's parent id in /proc/*/stat)."""
    parents: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        parents[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
    tree, frontier = [pid], [pid]
    while frontier:
        frontier = [child for child, parent in parents.items() if parent in frontier]
        tree += frontier
    return tree


def socket_inodes(pid: int) -> set[int]:
    inodes: set[int] = set()
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
    except OSError:
        return inodes
    for fd in fds:
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(int(target[8:-1]))
    return inodes


def listeners(pid: int) -> set[Listener]:
    """Every TCP socket that ``pid`` or one of its descendants listens on."""
    table = listening_inodes()
    found: set[Listener] = set()
    for p in process_tree(pid):
        for inode in socket_inodes(p) & table.keys():
            address, port = table[inode]
            found.add(Listener(address, port, p))
    return found
