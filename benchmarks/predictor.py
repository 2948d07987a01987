"""The ``predict`` preview against ``hold``, ``decay`` and the oracle, in closed loop
(issue 22): the fitted linear predictor (atlas_mpc.predictor) of each profile fitted
without that profile's class (ridge chosen by cross-validation within the other
classes), beside the damped trend (``predict`` without a predictor file).

    python benchmarks/predictor.py [PROFILE ...] [--json FILE]

Prints a markdown table per profile: E for oracle, linear, trend, hold and decay, and
the share of the hold → oracle gap each causal preview recovers.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import warnings
from pathlib import Path

from atlas_mpc import predictor as P
from atlas_mpc.config import Config
from atlas_mpc.jobs import closed_loop, load_reference
from atlas_mpc.metrics import run_metrics
from atlas_mpc.profiles import bundled_profiles


def held_out_models(config: Config, named, tmp: Path) -> dict[str, Path]:
    """Per class: the predictor fitted on the other classes, saved under ``tmp``."""
    classes = P.profile_classes(named)
    dt = config.mpc.control_period
    out = {}
    for held in classes:
        train = {c: ps for c, ps in classes.items() if c != held}
        ridge = P.best_ridge(P.cross_validate(train, dt)) if len(train) >= 2 else 10.0
        model = P.fit([p for ps in train.values() for p in ps], dt, ridge)
        out[held] = model.save(tmp / f"without_{held}.npz")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("profiles", nargs="*", help="bundled names (default: all)")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    config = Config()
    every = [b.name for b in bundled_profiles()]
    named = [(n, load_reference(n, None, config, sanity=False)[1]) for n in every]
    tmp = Path(tempfile.mkdtemp())
    models = held_out_models(config, named, tmp)
    rows = {}
    print("| profile | oracle | linear | trend | hold | decay | gap recovered: linear | trend |")
    print("|---|---|---|---|---|---|---|---|")
    for name in args.profiles or every:
        prof = dict(named)[name]
        runs = {"oracle": ("oracle", ""), "linear": ("predict", str(models[name.split("_")[0]])),
                "trend": ("predict", ""), "hold": ("hold", ""), "decay": ("decay", "")}  # fmt: skip
        E = {}
        for key, (preview, file) in runs.items():
            cfg = config.replace("mpc.preview", preview, "mpc.predictor", file)
            E[key] = float(run_metrics(closed_loop(cfg, prof, "mpc"), cfg).score.E)
        gap = E["hold"] - E["oracle"]
        rec = {k: (E["hold"] - E[k]) / gap if abs(gap) > 1e-9 else float("nan")
               for k in ("linear", "trend")}  # fmt: skip
        rows[name] = {**E, "recovered": rec}
        cells = " | ".join(f"{E[k]:.3f}" for k in runs)
        share = f"{100 * rec['linear']:+.0f} % | {100 * rec['trend']:+.0f} %"
        print(f"| {name} | {cells} | {share} |", flush=True)
        if args.json:
            args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
