"""``common.memory``: freed heap pages go back to the system only when asked (glibc), and
the peak resident size can be reset and read; the memory still available (kernel,
control group) is read for the memory guard."""

import numpy as np
import pytest

from common.memory import peak_resident_mb, reset_peak_resident, resident_mb, return_freed_memory


def test_freed_heap_pages_are_kept_until_returned():
    # 96 kB arrays: below glibc's mmap threshold, so they live on the heap; the last one
    # is kept, so the heap cannot simply shrink from its top.  From a trimmed heap: free
    # pages already resident (other tests in this process) would take the arrays.
    return_freed_memory()
    before = resident_mb()
    chunks = [np.ones(12_000) for _ in range(3000)]  # 275 MB
    kept = chunks[-1]
    held = resident_mb()
    assert held - before > 250
    del chunks
    assert resident_mb() - before > 250  # freed, but the allocator keeps the pages
    assert return_freed_memory()
    assert resident_mb() - before < 25
    assert kept.sum() == 12_000


def test_the_peak_is_reset_to_the_current_size():
    # An anonymous mapping, not malloc: once PETSc is loaded, even a 305 MB array freed
    # stays resident (the worker that ran other tests first showed it), so only an unmap
    # makes the peak stand above the current size.
    import mmap

    assert reset_peak_resident()
    size = 305 * 2**20
    region = mmap.mmap(-1, size)
    page = b"\x01" * 2**20
    for _ in range(size // len(page)):
        region.write(page)  # touched: resident
    region.close()
    assert peak_resident_mb() - resident_mb() > 250
    assert reset_peak_resident()
    assert peak_resident_mb() - resident_mb() < 10


def _cgroup_tree(tmp_path, version, limit, usage, inactive):
    """A fake control-group mount and membership file, as the kernel lays them out."""
    if version == 2:
        membership = "0::/job_7/step_0\n"
        group = tmp_path / "job_7" / "step_0"
        files = {"memory.max": limit, "memory.current": usage,
                 "memory.stat": f"anon 5\ninactive_file {inactive}\nactive_file 9\n"}
    else:
        membership = "5:cpuset:/\n4:memory:/slurm/job_7\n0::/\n"
        group = tmp_path / "memory" / "slurm" / "job_7"
        files = {"memory.limit_in_bytes": limit, "memory.usage_in_bytes": usage,
                 "memory.stat": f"cache 3\ntotal_inactive_file {inactive}\n"}
    group.mkdir(parents=True)
    for name, text in files.items():
        (group / name).write_text(f"{text}\n")
    (tmp_path / "cgroup").write_text(membership)
    return str(tmp_path / "cgroup"), str(tmp_path)


@pytest.mark.parametrize("version", [1, 2])
def test_a_control_group_limit_leaves_its_limit_less_what_is_used(tmp_path, version):
    from common.memory import cgroup_room_bytes

    gib = 2**30
    membership, root = _cgroup_tree(tmp_path, version, 8 * gib, 5 * gib, 1 * gib)
    assert cgroup_room_bytes(membership, root) == 4 * gib  # the file cache is reclaimable


@pytest.mark.parametrize("version", [1, 2])
def test_no_control_group_limit_means_no_room_figure(tmp_path, version):
    from common.memory import cgroup_room_bytes

    unlimited = "max" if version == 2 else str(2**63 - 4096)
    membership, root = _cgroup_tree(tmp_path, version, unlimited, 5, 1)
    assert cgroup_room_bytes(membership, root) is None


def test_available_memory_is_the_kernels_figure_here():
    from mpi4py import MPI

    from common.memory import available_mb, cgroup_room_bytes, node_share_mb

    with open("/proc/meminfo") as fh:
        info = {line.split(":")[0]: int(line.split()[1]) / 1024 for line in fh}
    available = available_mb()
    assert 0 < available <= info["MemTotal"]
    if cgroup_room_bytes() is None:
        assert abs(available - info["MemAvailable"]) < 0.02 * info["MemTotal"]
    share, ranks = node_share_mb(MPI.COMM_SELF)
    assert ranks == 1 and abs(share - available) < 0.02 * info["MemTotal"]
