"""Private ROS 2 domain ids for processes that must not hear each other.

A graph started by a test or by ``hydro faults`` must not receive the DDS traffic of any
other graph on the machine (another test, another pytest run, a user's ``hydro launch``).
Each caller takes a domain id with :func:`lease_domain`: an exclusive, non-blocking
``flock`` on ``<tmp>/hydro-servo-domains/<id>.lock``, held until the lease is released
(or the process dies: the kernel drops the lock); an id that a running process still has
as its ``ROS_DOMAIN_ID`` (a released lease's leftover nodes) is not handed out either.
Every process started for the lease
gets :meth:`DomainLease.env`: that ``ROS_DOMAIN_ID``, ``ROS_AUTOMATIC_DISCOVERY_RANGE=
LOCALHOST`` (DDS stays on this host) and no ``ROS_STATIC_PEERS``.

The ids come from :data:`DOMAINS` (140-232, valid ROS 2 ids above those people pick by
hand); ``tests/conftest.py`` takes its ids here too, so tests and campaigns running at
the same time never share one.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType

from hydro_msgs_py.errors import HydroError

__all__ = ["DOMAINS", "LOCK_DIR", "DomainLease", "DomainError", "domains_of_running_processes",
           "lease_domain", "local_env"]

DOMAINS = range(140, 233)
"""Domain ids handed out (valid ROS 2 ids, above the ones people use by hand)."""
LOCK_DIR = Path(tempfile.gettempdir()) / "hydro-servo-domains"
"""Where the lock files are (shared by every user of this module on the machine)."""


class DomainError(HydroError):
    """No domain id is free."""


def local_env(domain: int, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """An environment for ROS processes on ``domain`` that keep their DDS traffic local.

    Parameters
    ----------
    domain
        The ``ROS_DOMAIN_ID``.
    base
        The environment to start from (default: ``os.environ``).
    """
    env = dict(os.environ if base is None else base)
    env["ROS_DOMAIN_ID"] = str(int(domain))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    return env


class DomainLease:
    """One locked domain id (a context manager; :meth:`release` frees it).

    Attributes
    ----------
    domain : int
        The ``ROS_DOMAIN_ID``.
    """

    def __init__(self, domain: int, fd: int | None) -> None:
        self.domain = domain
        self._fd = fd

    @classmethod
    def borrowed(cls, domain: int) -> DomainLease:
        """A domain the caller already holds (e.g. a test fixture's): :meth:`release`
        does nothing."""
        return cls(domain, None)

    def env(self, base: Mapping[str, str] | None = None) -> dict[str, str]:
        """:func:`local_env` of this domain."""
        return local_env(self.domain, base)

    def release(self) -> None:
        """Free the id (idempotent)."""
        if self._fd is not None:
            os.close(self._fd)  # closing the file releases the flock
            self._fd = None

    def __enter__(self) -> DomainLease:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.release()

    def __repr__(self) -> str:
        return f"DomainLease(domain={self.domain}, held={self._fd is not None})"


def domains_of_running_processes(proc: Path = Path("/proc")) -> set[int]:
    """The ``ROS_DOMAIN_ID`` of every running process whose environment this user can
    read (``/proc/<pid>/environ``; empty where there is no ``/proc``).

    A lease is released when its holder is done, not when the processes started for it
    have ended: the nodes of a graph run in sessions of their own, and a launcher killed
    after a timeout leaves them running. Such a domain stays taken while they run, so the
    next lease never puts a new graph beside them.
    """
    used: set[int] = set()
    try:
        entries = [e.name for e in os.scandir(proc) if e.name.isdigit()]
    except OSError:
        return used
    for pid in entries:
        try:
            environ = (proc / pid / "environ").read_bytes()
        except OSError:  # gone, or another user's
            continue
        for var in environ.split(b"\0"):
            if var.startswith(b"ROS_DOMAIN_ID="):
                with contextlib.suppress(ValueError):
                    used.add(int(var[len(b"ROS_DOMAIN_ID="):]))
                break
    return used


def lease_domain(*, lock_dir: Path | None = None, domains: range = DOMAINS) -> DomainLease:
    """Lock a domain id no other user of this module holds.

    The search starts at an id derived from the process id, so concurrent processes
    rarely try the same ids first. ``domains``: the ids to choose from (default
    :data:`DOMAINS`).

    Raises
    ------
    DomainError
        When every id of :data:`DOMAINS` is taken.
    """
    directory = LOCK_DIR if lock_dir is None else Path(lock_dir)
    directory.mkdir(exist_ok=True)
    start = os.getpid() % len(domains)
    for i in range(len(domains)):
        domain = domains[(start + i) % len(domains)]
        fd = os.open(directory / f"{domain}.lock", os.O_CREAT | os.O_RDWR, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        if domain in domains_of_running_processes():  # a released lease's leftovers
            os.close(fd)
            continue
        return DomainLease(domain, fd)
    raise DomainError(f"no free ROS domain id (allowed: {domains.start}-{domains.stop - 1}, "
                      f"all locked in {str(directory)!r})")
