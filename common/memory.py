"""This process's memory: its resident size, and giving freed heap pages back to the system.

glibc's allocator keeps freed chunks for reuse instead of returning them; once
petsc4py.PETSc is imported that holds even for large blocks (a 305 MB array freed stays
resident, where without PETSc it is unmapped at once: measured 2026-12-17).  A sparse
factorization freed and the next one allocated need not fit each other's holes: the
4.5e5-DOF quench (2 ranks, block low-rank factors) went from 11.9 to 16.3 GB in use at
its first refactorization, and with exact factors that step was killed by the OOM killer.
``malloc_trim`` after the old factorization is destroyed hands the pages back, so the new
one starts from what the first one started from (``tests/test_fullmodel_step_solvers.py``).

:func:`available_mb` and :func:`node_share_mb` say how much memory a new allocation can
still have: what the kernel calls available, or less where the job's control group is
limited (a batch system's ``--mem``).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

_MB = 2.0**20


def _libc():
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
    except OSError:
        return None
    return libc if libc is not None and hasattr(libc, "malloc_trim") else None


_LIBC = _libc()


def resident_mb() -> float:
    """This process's resident memory now, in MB (Linux ``/proc/self/statm``)."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / _MB


def return_freed_memory() -> bool:
    """Give the allocator's free heap pages back to the system (glibc ``malloc_trim(0)``).
    Returns False where the C library has no such call (then nothing is done)."""
    if _LIBC is None:
        return False
    _LIBC.malloc_trim(ctypes.c_size_t(0))
    return True


def release_memory() -> None:
    """Collect Python's garbage, then give the allocator's free pages back."""
    import gc

    gc.collect()
    return_freed_memory()


def peak_resident_mb() -> float:
    """This process's peak resident memory in MB since the last :func:`reset_peak_resident`
    (``VmHWM``; ``getrusage``'s maximum is not reset with it in every process)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def reset_peak_resident() -> bool:
    """Collect garbage, give freed pages back, then reset the peak to the current size
    (Linux ``/proc/self/clear_refs``); False if the peak could not be reset."""
    release_memory()
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


_UNLIMITED = 2**60  # control groups write "max" (v2) or about 2^63 (v1) for no limit


def _read_number(path) -> int | None:
    try:
        with open(path) as fh:
            text = fh.read().strip()
    except OSError:
        return None
    if text == "max":
        return None
    try:
        value = int(text)
    except ValueError:
        return None
    return None if value >= _UNLIMITED else value


def _stat_value(path, key: str) -> int:
    try:
        with open(path) as fh:
            for line in fh:
                name, _, value = line.partition(" ")
                if name == key:
                    return int(value)
    except (OSError, ValueError):
        pass
    return 0


def cgroup_room_bytes(membership: str = "/proc/self/cgroup",
                      root: str = "/sys/fs/cgroup") -> int | None:
    """What this process's memory control group (v1 or v2) still allows: its limit less
    what it uses, reclaimable file cache not counted; None without a limit."""
    try:
        with open(membership) as fh:
            lines = fh.read().splitlines()
    except OSError:
        return None
    rooms = []
    for line in lines:
        _, controllers, path = line.split(":", 2)
        if controllers == "":  # v2: one unified hierarchy
            candidates = [f"{root}{path}", root]
            files = ("memory.max", "memory.current", "memory.stat", "inactive_file")
        elif "memory" in controllers.split(","):
            candidates = [f"{root}/memory{path}", f"{root}/memory"]
            files = ("memory.limit_in_bytes", "memory.usage_in_bytes", "memory.stat",
                     "total_inactive_file")
        else:
            continue
        for base in candidates:  # the path as the host names it may not be mounted
            if not os.path.exists(f"{base}/{files[0]}"):
                continue
            limit = _read_number(f"{base}/{files[0]}")
            if limit is not None:
                used = (_read_number(f"{base}/{files[1]}") or 0) - _stat_value(
                    f"{base}/{files[2]}", files[3])
                rooms.append(limit - max(used, 0))
            break
    return min(rooms) if rooms else None


def available_mb() -> float:
    """The memory a new allocation of this process can have, in MB: the kernel's
    ``MemAvailable``, or the room left in a memory-limited control group if smaller."""
    available = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    available = int(line.split()[1]) * 1024
                    break
    except OSError:
        pass
    room = cgroup_room_bytes()
    candidates = [v for v in (available, room) if v is not None]
    if not candidates:
        raise OSError("neither /proc/meminfo nor a control group says what memory is free")
    return max(min(candidates), 0) / _MB


def node_share_mb(comm) -> tuple[float, int]:
    """(each rank's even share of the memory available on its node, in MB; the number of
    ranks on the most crowded node), the same on every rank of ``comm`` (collective)."""
    from mpi4py import MPI

    node = comm.Split_type(MPI.COMM_TYPE_SHARED)
    try:
        share = node.allreduce(available_mb(), op=MPI.MIN) / node.size
        crowd = node.size
    finally:
        node.Free()
    return comm.allreduce(share, op=MPI.MIN), comm.allreduce(crowd, op=MPI.MAX)
