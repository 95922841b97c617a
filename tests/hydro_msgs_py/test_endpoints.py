"""Readers of processes that are gone: the GUID rule and the process table (no rclpy)."""

from __future__ import annotations

import os
import subprocess
import sys

from hydro_msgs_py.endpoints import FASTDDS_VENDOR, gone_local_processes, live_process_ids

HOST = b"\x78\xfd"


def _gid(pid: int, host: bytes = HOST, vendor: bytes = FASTDDS_VENDOR) -> bytes:
    """A Fast DDS endpoint GUID: vendor, host id, the pid's low 16 bits, the rest."""
    return vendor + host + (pid & 0xFFFF).to_bytes(2, "little") + b"\xe4\x64" + bytes(8)


OWN = _gid(1000)


def test_a_reader_whose_process_is_not_running_is_gone() -> None:
    assert gone_local_processes([_gid(2000), _gid(3000)], OWN, {1000, 3000}) == [2000]


def test_only_the_low_16_bits_of_the_pid_are_compared() -> None:
    # the GUID holds 16 bits: a running pid with the same low bits keeps the reader alive
    assert gone_local_processes([_gid(70000)], OWN, {1000, 70000 - 65536}) == []
    assert gone_local_processes([_gid(70000)], OWN, {1000}) == [70000 - 65536]


def test_readers_of_other_hosts_or_vendors_or_without_a_process_table_are_alive() -> None:
    assert gone_local_processes([_gid(2000, host=b"\x00\x01")], OWN, {1000}) == []
    assert gone_local_processes([_gid(2000, vendor=b"\x01\x10")], OWN, {1000}) == []
    assert gone_local_processes([_gid(2000)], _gid(1000, vendor=b"\x01\x10"), {1000}) == []
    assert gone_local_processes([_gid(2000)], OWN, None) == []


def test_the_process_table_holds_this_process_and_not_a_killed_unreaped_child() -> None:
    # the child blocks reading its stdin until killed: alive for as long as the test needs
    child = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"],
                             stdin=subprocess.PIPE)
    try:
        assert {os.getpid(), child.pid} <= live_process_ids()
        child.kill()
        os.waitid(os.P_PID, child.pid, os.WEXITED | os.WNOWAIT)  # dead, still a zombie
        assert os.path.exists(f"/proc/{child.pid}")
        assert child.pid not in live_process_ids()
    finally:
        child.kill()
        child.wait(timeout=10)
        child.stdin.close()
