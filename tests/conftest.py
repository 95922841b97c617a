"""Test set-up shared by the whole suite.

Every ROS process a test starts keeps its DDS traffic on this host
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) and uses a domain id no other test — of
this run or of another pytest run on the same machine — uses at the same time: each
domain is taken with an exclusive lock on a file in the temp directory and released
when the test ends.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)
DOMAINS = range(140, 233)  # valid ROS 2 domain ids, above those people use by hand
LOCK_DIR = Path(tempfile.gettempdir()) / "hydro-servo-domains"


def _take_domain() -> tuple[int, int]:
    """Lock a free domain id: (domain, fd of its lock file)."""
    LOCK_DIR.mkdir(exist_ok=True)
    start = os.getpid() % len(DOMAINS)
    for i in range(len(DOMAINS)):
        domain = DOMAINS[(start + i) % len(DOMAINS)]
        fd = os.open(LOCK_DIR / f"{domain}.lock", os.O_CREAT | os.O_RDWR, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return domain, fd
        except BlockingIOError:
            os.close(fd)
    raise RuntimeError("no free ROS domain id for the tests")


_SESSION_DOMAIN, _SESSION_FD = _take_domain()  # held for the whole run
os.environ["ROS_DOMAIN_ID"] = str(_SESSION_DOMAIN)


@pytest.fixture
def ros_domain(monkeypatch: pytest.MonkeyPatch) -> Iterator[int]:
    """A ROS_DOMAIN_ID of this test's own (set in os.environ for child processes)."""
    domain, fd = _take_domain()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    try:
        yield domain
    finally:
        os.close(fd)  # releases the lock
