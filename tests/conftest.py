"""Test set-up shared by the whole suite.

Every ROS process a test starts keeps its DDS traffic on this host
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) and uses a test-private domain id, so
tests never see each other's graphs nor anything on the network.
"""

from __future__ import annotations

import itertools
import os

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)
# Domain ids 0..101 are safe with the default port mapping; start from one derived
# from this process so that two suites running at once do not share a domain.
_DOMAIN_BASE = 10 + (os.getpid() % 40)
os.environ["ROS_DOMAIN_ID"] = str(_DOMAIN_BASE)
_domains = itertools.count(_DOMAIN_BASE + 40)


@pytest.fixture
def ros_domain(monkeypatch: pytest.MonkeyPatch) -> int:
    """A fresh ROS_DOMAIN_ID for this test (set in os.environ for child processes)."""
    domain = 10 + (next(_domains) - 10) % 90
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return domain
