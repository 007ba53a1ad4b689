"""What a SUMO env may leave behind in this test process: ``sumo`` children and open files."""

from __future__ import annotations

import os


def sumo_children() -> set[int]:
    """Process ids of ``sumo`` processes whose parent is this process."""
    out = set()
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            with open(f"/proc/{pid}/comm") as f:
                comm = f.read().strip()
        except OSError:
            continue
        if int(fields[1]) == os.getpid() and comm.startswith("sumo"):
            out.add(int(pid))
    return out


def open_fds() -> int:
    """The number of file descriptors this process holds open."""
    return len(os.listdir("/proc/self/fd"))
