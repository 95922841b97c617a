"""Test set-up shared by the whole suite.

Every ROS process a test starts keeps its DDS traffic on this host
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) and uses a domain id no other test — of
this run or of another pytest run (or ``hydro faults`` campaign) on the same machine —
uses at the same time: each domain is taken with an exclusive lock on a file in the
temp directory (:func:`hydro_experiments.domains.lease_domain`) and released when the
test ends.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from hydro_experiments.domains import lease_domain

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)

_SESSION_LEASE = lease_domain()  # held for the whole run
os.environ["ROS_DOMAIN_ID"] = str(_SESSION_LEASE.domain)


@pytest.fixture
def ros_domain(monkeypatch: pytest.MonkeyPatch) -> Iterator[int]:
    """A ROS_DOMAIN_ID of this test's own (set in os.environ for child processes)."""
    with lease_domain() as lease:
        monkeypatch.setenv("ROS_DOMAIN_ID", str(lease.domain))
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        yield lease.domain
