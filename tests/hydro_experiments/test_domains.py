"""Domain leases: a locked id is never handed out twice, nor one a running process
still has in its environment (a released lease's leftover nodes)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from hydro_experiments.domains import (
    DOMAINS,
    DomainError,
    domains_of_running_processes,
    lease_domain,
)
from hydro_experiments.faults.harness import poll_until

pytestmark = pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads /proc")


def _sleeper(domain: int) -> subprocess.Popen[bytes]:
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain)}
    # runs until the test closes its stdin (or kills it)
    return subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"], env=env,
                            stdin=subprocess.PIPE)


# ids of this module's own, beyond ROS's: no other test's processes have them
IDS = range(DOMAINS.stop + 100, DOMAINS.stop + 104)


def test_a_running_process_s_domain_is_seen_until_it_ends() -> None:
    proc = _sleeper(IDS[0])
    try:
        assert poll_until(lambda: IDS[0] in domains_of_running_processes(), 10)
    finally:
        proc.kill()
        proc.wait()
    assert IDS[0] not in domains_of_running_processes()


def test_a_lease_skips_locked_ids_and_ids_of_running_processes(tmp_path) -> None:
    held = [lease_domain(lock_dir=tmp_path, domains=IDS) for _ in range(len(IDS) - 2)]
    free = sorted(set(IDS) - {lease.domain for lease in held})
    try:
        proc = _sleeper(free[0])
        try:
            assert poll_until(lambda: free[0] in domains_of_running_processes(), 10)
            with lease_domain(lock_dir=tmp_path, domains=IDS) as lease:
                assert lease.domain == free[1]
            with lease_domain(lock_dir=tmp_path, domains=IDS) as lease, pytest.raises(DomainError):
                lease_domain(lock_dir=tmp_path, domains=IDS)  # free[0] is the process's
        finally:
            proc.kill()
            proc.wait()
        first, second = (lease_domain(lock_dir=tmp_path, domains=IDS) for _ in range(2))
        assert {first.domain, second.domain} == set(free)  # free again once it ended
        first.release()
        second.release()
    finally:
        for lease in held:
            lease.release()
