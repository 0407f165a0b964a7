"""This machine's memory [bytes], and the cap on a process's address space that makes running
out of it an allocation failure the solver reports (undecided) rather than the kernel's kill."""
from __future__ import annotations

import math

MEMORY_FRACTION = 0.85     # address-space cap, as a fraction of physical memory


def limit_memory(fraction: float = MEMORY_FRACTION) -> None:
    """Cap this process's address space at ``fraction`` of physical memory (never raising an
    existing lower cap), so that running out of memory is an allocation failure the solver
    reports rather than the kernel's out-of-memory kill."""
    import resource
    phys = machine_memory_bytes()
    if not math.isfinite(phys):
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = int(fraction * phys)
    if soft == resource.RLIM_INFINITY or soft > cap:
        if hard != resource.RLIM_INFINITY:
            cap = min(cap, hard)
        resource.setrlimit(resource.RLIMIT_AS, (cap, hard))


def machine_memory_bytes() -> float:
    """Physical memory of this machine [bytes] (inf where the OS does not say)."""
    import os
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return math.inf
