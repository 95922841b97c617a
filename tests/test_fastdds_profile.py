"""The project's Fast DDS profile is what the processes run with (for months the
variable named only Fast DDS 3's ``FASTDDS_DEFAULT_PROFILES_FILE``, which Jazzy's Fast
DDS 2.14 ignores: 512 KiB segments and 3 s heartbeats, multi-second recorder stalls)."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

from support.graph import node_command

from hydro_msgs_py.node_support import FASTDDS_PROFILE, FASTDDS_PROFILE_VARIABLES

SHM = Path("/dev/shm")
PROFILE_SEGMENT_BYTES = 16 * 1024 * 1024  # <segment_size> of config/fastdds_profile.xml


def _segments() -> dict[str, int]:
    return {p.name: p.stat().st_size for p in SHM.glob("fastrtps_*") if p.is_file()}


def test_every_profile_variable_names_the_profile() -> None:
    assert "<segment_size>16777216</segment_size>" in FASTDDS_PROFILE.read_text()
    for variable in FASTDDS_PROFILE_VARIABLES:  # set by conftest, inherited by children
        assert os.environ[variable] == str(FASTDDS_PROFILE), variable


def test_a_node_runs_with_the_profiles_shared_memory_segment(ros_domain) -> None:
    before = _segments()
    proc = subprocess.Popen(node_command("hydro_controller.reference_node"),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 30
        new: dict[str, int] = {}
        while not new and time.monotonic() < deadline:
            time.sleep(0.2)
            new = {n: s for n, s in _segments().items() if n not in before}
        assert new, "the node made no shared-memory segment"
        assert max(new.values()) >= PROFILE_SEGMENT_BYTES, new  # Fast DDS' default: 512 KiB
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out
    assert "XMLPARSER" not in out and "Error" not in out, out  # the profile parses
