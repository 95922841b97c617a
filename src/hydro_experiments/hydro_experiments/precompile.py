"""Compile the numba kernels into numba's cache: ``python -m hydro_experiments.precompile``.

``scripts/bootstrap`` runs it once per set-up, as an installer compiles extensions: the
first run of a fresh checkout (``make demo``, the first test of each worker) then loads
the kernels instead of spending about 20 s compiling them. Every kernel is compiled by
running what uses it on a short signal: the offline loop of both drives (the plant's
step, the sensors' reading, the compiled KF and UKF, the compiled loop), a step of each
filter with the ``filterpy`` backend (its compiled hooks) and of the identifier, and the
pump drive's energy of that run (the model's leakage flows over arrays).
"""

from __future__ import annotations

import sys
import time

import numpy as np

__all__ = ["main"]


def main() -> int:
    start = time.perf_counter()
    from hydro_analysis.energy import pump_energy
    from hydro_analysis.runconfig import run_config
    from hydro_estimator import EstimatorConfig, make_estimator
    from hydro_estimator.identify import IdentifierConfig, ParameterIdentifier
    from hydro_experiments.simulate import simulate

    for mode in ("pump", "valve"):
        config = run_config(mode=mode, reference="chirp", duration=0.2)
        records = simulate(config, progress=False)
        if mode == "pump":
            pump_energy(records["p_a"], records["p_b"], records["n1"], records["n2"],
                        records["v"], params=config.params)
        z = np.array([50.0, 4.1, 7.9])
        command = np.array([10.0, 12.0]) if mode == "pump" else 0.1
        for steps in (make_estimator(config.params, mode,
                                     EstimatorConfig(filter_backend="filterpy")),
                      ParameterIdentifier(config.params, mode, IdentifierConfig())):
            for _ in range(3):
                steps.step(z, command)
    print(f"precompile: numba kernels compiled or cached in {time.perf_counter() - start:.1f} s",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
