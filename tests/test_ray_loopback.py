"""The sweep's local Ray instance listens on loopback only (issue: a Ray instance that stays on loopback).

The test starts the instance the sweep starts (:class:`rmdsl.sweep.ray_backend.RayPool`
without an address: ``_node_ip_address="127.0.0.1"``, no dashboard), finds the
listening TCP sockets of its processes (this process's descendants, through
``/proc``: their socket inodes against ``/proc/net/tcp`` and ``tcp6``), and
checks each is bound to a loopback address. It shuts the instance down
through its own handle (``ray.shutdown()``).

Ray 2.61's core gRPC servers (GCS, raylet, core workers, object manager)
still bind the wildcard address whatever the node IP (ray-project/ray#65867
describes it; #59852 began binding the node IP), and Ray offers no setting
for it: the test is an expected failure, strict, so that it fails the day a
Ray release fixes it and the marker can go.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

pytest.importorskip("ray")

#: /proc/net/tcp{,6} spell addresses in host byte order hex.
LOOPBACK = {"0100007F", "00000000000000000000000001000000"}
LISTEN = "0A"


def _children() -> dict[int, list[int]]:
    kids: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        ppid = int(text.rsplit(")", 1)[1].split()[1])
        kids.setdefault(ppid, []).append(int(stat.parent.name))
    return kids


def _descendants(pid: int) -> set[int]:
    kids, out, todo = _children(), set(), [pid]
    while todo:
        for child in kids.get(todo.pop(), []):
            if child not in out:
                out.add(child)
                todo.append(child)
    return out


def _socket_inodes(pids: set[int]) -> set[str]:
    inodes = set()
    for pid in pids:
        try:
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                target = os.readlink(fd)
                if target.startswith("socket:["):
                    inodes.add(target[8:-1])
        except OSError:  # the process ended, or is not ours to read
            continue
    return inodes


def _listening(inodes: set[str]) -> list[tuple[str, int]]:
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            rows = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            cols = row.split()
            address, port = cols[1].split(":")
            if cols[3] == LISTEN and cols[9] in inodes:
                found.append((address, int(port, 16)))
    return found


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux's /proc")
@pytest.mark.xfail(strict=True, reason="Ray 2.61 binds its core gRPC servers to the wildcard address; no Ray setting changes it")
def test_the_local_ray_instance_listens_on_loopback_only():
    import ray

    from rmdsl.sweep.ray_backend import RayPool

    if ray.is_initialized():
        pytest.skip("a Ray instance of another test is running")
    pool = RayPool(None, 1, None, 0)
    try:
        sockets = _listening(_socket_inodes(_descendants(os.getpid()) | {os.getpid()}))
    finally:
        pool.close()
        ray.shutdown()
    assert sockets, "found no listening socket of the Ray instance"
    exposed = [(a, p) for a, p in sockets if a not in LOOPBACK]
    assert not exposed, f"listening beyond loopback: {exposed}"
