"""The real-time preset under a hard 10 ms budget on every bundled profile, one at a time
(sequential: the step times are those of one controller owning one core).

    python benchmarks/realtime.py [--budget-ms 10] [--preview oracle] [--json FILE] [PROFILE ...]

For each profile it runs the default controller (rti, 100 Hz, commands checked by the
safety layer) with ``solver.time_budget_ms`` set, and prints a Markdown table: steps,
step time p50 / p99 / max after the start-up step [ms], steps over the budget after
start-up (their solve is not used: the last plan is followed), fallbacks, violations
and E. Default profiles: every CSV in ``cueing_profiles/``.
"""

from __future__ import annotations

from atlas_mpc.process import realtime_process_settings

realtime_process_settings()  # before NumPy is imported

import argparse
import dataclasses
import json
import sys
from pathlib import Path


def run(path: Path, budget_ms: float, preview: str) -> dict:
    import numpy as np

    from atlas_mpc.config import Config
    from atlas_mpc.jobs import load_reference
    from atlas_mpc.metrics import run_metrics

    base = Config()
    cfg = dataclasses.replace(
        base,
        mpc=dataclasses.replace(base.mpc, preview=preview),
        solver=dataclasses.replace(base.solver, time_budget_ms=budget_ms),
    )
    from atlas_mpc.controllers.mpc import MpcController
    from atlas_mpc.simulation import simulate

    _, grid = load_reference(path, "flu", cfg)
    # the start-up solve before the loop, as live mode does it: every step counts
    result = simulate(cfg, grid, MpcController(cfg), warm_up=True)
    m = run_metrics(result, cfg)
    st = result.step_time_ms
    return {
        "profile": path.stem,
        "steps": int(result.t.size),
        "p50_ms": float(np.percentile(st, 50)),
        "p99_ms": float(np.percentile(st, 99)),
        "max_ms": float(np.max(st)),
        "over_budget": int(np.count_nonzero(result.over_budget)),
        "fallbacks": int(m.fallbacks),
        "violations": int(m.violations),
        "E": float(m.score.E),
    }


def main(argv: list[str] | None = None) -> int:
    import atlas_mpc  # noqa: F401  (single-threaded BLAS before NumPy loads)
    from atlas_mpc.profiles import PROFILE_DIR

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("profiles", nargs="*")
    ap.add_argument("--budget-ms", type=float, default=10.0)
    ap.add_argument("--preview", default="oracle", choices=["oracle", "hold", "decay"])
    ap.add_argument("--json", help="also write the rows to this file")
    a = ap.parse_args(argv)
    paths = [Path(p) for p in a.profiles] or sorted(PROFILE_DIR.glob("*.csv"))
    rows = []
    print(
        f"budget {a.budget_ms:g} ms, preview {a.preview}\n\n"
        "| profile | steps | p50 [ms] | p99 [ms] | max [ms] | over budget | fallbacks "
        "| violations | E |\n|---|---|---|---|---|---|---|---|---|"
    )
    for p in paths:
        r = run(p, a.budget_ms, a.preview)
        rows.append(r)
        print(
            f"| {r['profile']} | {r['steps']} | {r['p50_ms']:.2f} | {r['p99_ms']:.2f} "
            f"| {r['max_ms']:.2f} | {r['over_budget']} | {r['fallbacks']} "
            f"| {r['violations']} | {r['E']:.2f} |",
            flush=True,
        )
    st = [r["max_ms"] for r in rows]
    print(
        f"\nall: worst step {max(st):.2f} ms, {sum(r['over_budget'] for r in rows)} over "
        f"budget, {sum(r['violations'] for r in rows)} violations"
    )
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
