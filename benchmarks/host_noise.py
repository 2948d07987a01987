"""The machine's own timing noise: one fixed piece of work, timed back to back.

    python benchmarks/host_noise.py [--seconds 60] [--every MS [--spin]]

The work is of the real-time step's kind and size (three Cholesky factorisations of a
96×96 matrix with their solves and a 400×96 Gram product, about 0.33 ms on the 2-core
development VM) and never changes, so every difference in its time is the machine's.
It prints the median, p99 and max of its times [ms], and the median of each of
``--seconds`` equal slices of the run (about one second each), which shows the slow
phases: on the development VM, idle, in two 60 s runs the p99 was 2.1 and 2.3 times
the median, the one-second medians reached 1.8 and 2.3 times the others, and one run of
the work took 189 ms.

With ``--every MS`` the work runs once every MS milliseconds, as a control loop runs its
step, waiting in between by sleeping (or, with ``--spin``, by spinning). On the
development VM, idle, it then took 2.1–2.8 times its back-to-back time: 20 s runs of
each, every 7 ms, p50 0.99 ms sleeping and 1.00 ms spinning, against 0.35 and 0.47 ms
back to back before and after them.

Pin it as the benchmarks are pinned (``taskset -c 1``) to compare with them.
"""

from __future__ import annotations

from atlas_mpc.process import realtime_process_settings

realtime_process_settings()  # one BLAS thread, before NumPy is imported

import argparse
import sys
import time


def fixed_work(H, A, b) -> None:
    """The work timed: three Cholesky factors of ``H`` with a solve each, and ``AᵀA``."""
    from scipy.linalg import cho_factor, cho_solve

    for _ in range(3):
        cho_solve(cho_factor(H), b)
    A.T @ A


def main(argv: list[str] | None = None) -> int:
    import numpy as np

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="how long to run [s]")
    ap.add_argument("--every", type=float, metavar="MS", help="run the work once every MS ms")
    ap.add_argument("--spin", action="store_true", help="with --every: spin, not sleep")
    a = ap.parse_args(argv)
    if not 1.0 <= a.seconds <= 3600.0:
        ap.error(f"--seconds must be between 1 and 3600, not {a.seconds:g}")
    if a.every is not None and not 0.1 <= a.every <= 1000.0:
        ap.error(f"--every must be between 0.1 and 1000 ms, not {a.every:g}")
    rng = np.random.default_rng(0)
    A = rng.standard_normal((400, 96))
    H, b = A.T @ A + np.eye(96), rng.standard_normal(96)
    times = []
    end = time.perf_counter() + a.seconds
    tick = time.perf_counter()
    while time.perf_counter() < end:
        if a.every is not None:  # the next tick, as a control loop waits for it
            tick += a.every / 1e3
            while (left := tick - time.perf_counter()) > 0:
                if not a.spin:
                    time.sleep(left)
        t0 = time.perf_counter()
        fixed_work(H, A, b)
        times.append(time.perf_counter() - t0)
    t = 1e3 * np.asarray(times)
    slices = [np.median(s) for s in np.array_split(t, max(1, round(a.seconds)))]
    med = float(np.median(t))
    print(f"{t.size} runs: median {med:.3f} ms, p99 {np.percentile(t, 99):.3f} ms "
          f"({np.percentile(t, 99) / med:.2f}× the median), max {t.max():.3f} ms")  # fmt: skip
    print(
        f"slice medians: {min(slices):.3f}–{max(slices):.3f} ms; "
        f"{sum(s > 1.3 * med for s in slices)} of {len(slices)} above 1.3× the median"
    )
    print(" ".join(f"{s:.3f}" for s in slices))
    return 0


if __name__ == "__main__":
    sys.exit(main())
