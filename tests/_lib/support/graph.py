"""Starting and stopping node processes in tests; DDS traffic capture."""

from __future__ import annotations

import os
import socket
import struct
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from hydro_experiments.launch import stop_processes

ROOT = Path(__file__).resolve().parents[3]


def node_command(module: str, *ros_args: str) -> list[str]:
    """``python -m <module> --ros-args ...`` (the node's entry point)."""
    return [sys.executable, "-m", module, "--ros-args", *ros_args]


@contextmanager
def processes(*commands: list[str], env: dict[str, str] | None = None
              ) -> Iterator[list[subprocess.Popen]]:
    """Start processes; on exit SIGINT, then SIGKILL whatever is left (always)."""
    procs: list[subprocess.Popen] = []
    try:
        for cmd in commands:
            procs.append(subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                          env={**os.environ, **(env or {})},
                                          start_new_session=True))
        yield procs
    finally:
        stop_processes(procs, timeout=10.0)


def run_node_expecting_exit(module: str, *ros_args: str, timeout: float = 60.0
                            ) -> subprocess.CompletedProcess:
    """Run a node that must exit by itself (e.g. on a bad parameter)."""
    return subprocess.run(node_command(module, *ros_args), capture_output=True, text=True,
                          timeout=timeout)


class RtpsCapture:
    """Counts RTPS (DDS) packets on the non-loopback interfaces while it runs.

    An AF_PACKET socket (root) sees every frame of the interface; an RTPS message over
    UDP starts with the magic ``RTPS``.
    """

    def __init__(self) -> None:
        self.count = 0
        self.frames = 0
        self._stop = threading.Event()
        self._sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.ntohs(0x0003))
        self._sock.settimeout(0.2)
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                frame, addr = self._sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            if addr[0] == "lo":
                continue
            self.frames += 1
            if len(frame) < 14 + 20 + 8 + 4 or struct.unpack("!H", frame[12:14])[0] != 0x0800:
                continue
            ihl = (frame[14] & 0x0F) * 4
            if frame[14 + 9] != 17:  # UDP
                continue
            payload = frame[14 + ihl + 8:]
            if payload[:4] == b"RTPS":
                self.count += 1

    def __enter__(self) -> RtpsCapture:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self._sock.close()
