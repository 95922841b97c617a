"""A stand-in controller process: answers every rod-position sample with a zero command.

``python tests/support/responder.py --mode pump --clock realtime`` — the library's
:mod:`hydro_experiments.standin` (``--law zero``, its default), kept here for the tests
that start it by path: small and fast (one subscription, EventsExecutor), so that a
realtime DAQ bridge test does not depend on the estimator and controller keeping up
with 1 kHz on a busy machine, and so that a test can SIGKILL "the controller".
"""

from __future__ import annotations

import sys

from hydro_experiments.standin import main

if __name__ == "__main__":
    sys.exit(main())
