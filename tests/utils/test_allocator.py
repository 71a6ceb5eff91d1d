"""glibc kept from handing freed blocks back: fewer page faults for the same allocations, and a way out."""

import os
import subprocess
import sys

import pytest

CHURN = """
import resource, sys, torch
from semmap.utils.allocator import keep_freed_memory
print(keep_freed_memory())
torch.set_num_threads(1)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):  # what a loop's steps do: blocks of 0.5-2 MiB, 50 MiB in all, made, filled and freed
    blocks = [torch.ones(128 * 1024 * (1 + i % 4)) for i in range(40)]
    del blocks
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def churn(**env) -> tuple[str, int]:
    """(what keep_freed_memory returned, page faults of the churn) in a fresh process."""
    clean = {k: v for k, v in os.environ.items() if not k.startswith(("MALLOC_", "GLIBC_TUNABLES", "SEMMAP_SYSTEM"))}
    result = subprocess.run([sys.executable, "-c", CHURN], capture_output=True, text=True, env={**clean, **env},
                            check=True)
    set_, faults = result.stdout.split()
    return set_, int(faults)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="mallopt is glibc's")
def test_kept_memory_halves_the_page_faults_and_can_be_turned_off():
    tuned, tuned_faults = churn()
    untuned, faults = churn(SEMMAP_SYSTEM_MALLOC="1")
    assert (tuned, untuned) == ("True", "False")
    assert tuned_faults < 0.7 * faults, (tuned_faults, faults)  # here 13.7 k against 26.0 k
    assert churn(MALLOC_TRIM_THRESHOLD_="0")[0] == "False"  # the user's own glibc settings win
