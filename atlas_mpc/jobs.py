"""The main jobs as library functions (the CLI only parses arguments and calls these)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from atlas_mpc.config import Config
from atlas_mpc.metrics import RunMetrics, run_metrics
from atlas_mpc.profiles import Frame, Profile, default_profile_path, load_profile
from atlas_mpc.runs import read_run, write_run
from atlas_mpc.simulation import SimulationResult, ideal_run, simulate

CONTROLLERS = ("mpc", "lqr", "washout")


@dataclass(frozen=True)
class CueRun:
    """A finished cueing run."""

    result: SimulationResult
    metrics: RunMetrics
    profile: Profile
    config: Config
    out_dir: Path | None


def make_controller(name: str, config: Config, profile: Profile):
    """Controller ``name`` for a profile on the control grid."""
    if name == "mpc":
        from atlas_mpc.controllers.mpc import MpcController

        return MpcController(config, profile)
    if name == "lqr":
        from atlas_mpc.controllers.lqr import LqrController

        return LqrController(config, profile)
    raise ValueError(f"unknown controller {name!r}; available: {', '.join(CONTROLLERS)}")


def load_reference(
    profile_path: str | Path | None, frame: Frame | str, config: Config
) -> tuple[Profile, Profile]:
    """The profile as read and resampled to the control period (at least one horizon)."""
    path = Path(profile_path) if profile_path is not None else default_profile_path()
    raw = load_profile(path, frame, min_duration=config.mpc.horizon)
    return raw, raw.resample(config.mpc.dt)


def cue(
    profile_path: str | Path | None = None,
    *,
    frame: Frame | str = Frame.FLU,
    config: Config | None = None,
    controller: str = "mpc",
    out_dir: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> CueRun:
    """Run one controller in closed loop on a profile; write the run directory if asked.

    Nothing is written unless the whole run succeeds (the directory appears at once).
    """
    config = config or Config()
    raw, profile = load_reference(profile_path, frame, config)
    if controller == "washout":
        result = washout_run(config, profile)
    else:
        ctrl = make_controller(controller, config, profile)
        result = simulate(config, profile, ctrl, progress=progress)
    metrics = run_metrics(result, config)
    out = None
    if out_dir is not None:
        out = write_run(out_dir, result, config, raw, metrics)
    return CueRun(result=result, metrics=metrics, profile=profile, config=config, out_dir=out)


def washout_run(config: Config, profile: Profile) -> SimulationResult:
    """The ideal platform following the classical washout exactly (inverse dynamics)."""
    from atlas_mpc.controllers.washout import washout_trajectory

    w = washout_trajectory(config, profile)
    return ideal_run(
        config,
        profile,
        w.q,
        w.omega_B,
        w.alpha_B,
        "washout",
        {
            "controller": "washout",
            "washout": config.to_dict()["washout"],
            "translational_channel": "unused (gantry not modelled)",
            "translational_unused_rms": np.sqrt(
                np.mean(w.translational_unused**2, axis=0)
            ).tolist(),
        },
    )


def replay(run_dir: str | Path) -> tuple[SimulationResult, dict]:
    """Replay a run's ``commands.csv`` through the plant configured by its ``run.json``;
    returns the result and the recorded trajectory columns, for comparison."""
    files = read_run(run_dir)
    config = Config.from_dict(files.run["config"])
    t = files.commands[:, 0]
    profile = Profile(
        t=t,
        f_ref=np.column_stack([files.trajectory[f"ref_f{a}"] for a in "xyz"]),
        omega_ref=np.column_stack([files.trajectory[f"ref_w{a}"] for a in "xyz"]),
    )
    dt = float(files.run["dt"])
    cfg = dataclasses.replace(config, mpc=dataclasses.replace(config.mpc, dt=dt))
    return simulate(cfg, profile, None, commands=files.commands[:, 1:4]), files.trajectory


def _compare_one(args: tuple) -> tuple[str, dict]:
    """Worker: every controller on one profile; writes the runs, returns the results."""
    path, frame, config, controllers, out_dir = args
    stem = Path(path).stem
    out = {}
    for c in controllers:
        run = cue(path, frame=frame, config=config, controller=c, out_dir=Path(out_dir) / stem / c)
        out[c] = (run.result, run.metrics)
    return stem, out


def compare(
    profiles: list[str | Path],
    *,
    out_dir: str | Path,
    frame: Frame | str = Frame.FLU,
    config: Config | None = None,
    controllers: tuple[str, ...] = CONTROLLERS,
    workers: int = 2,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Run every controller on every profile (profiles in parallel processes), then write
    ``metrics.json`` and the self-contained ``report.html`` into ``out_dir``."""
    import concurrent.futures as cf
    import json
    import multiprocessing as mp
    import os

    from atlas_mpc.report.html import build_report

    config = config or Config()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for p in profiles:  # validate every input before any work starts
        load_reference(p, frame, config)
    tasks = [(str(p), frame, config, controllers, str(out)) for p in profiles]
    results: dict[str, dict] = {}
    done = 0
    if workers > 1 and len(tasks) > 1:
        with cf.ProcessPoolExecutor(
            max_workers=min(workers, len(tasks)), mp_context=mp.get_context("spawn")
        ) as ex:
            for stem, res in ex.map(_compare_one, tasks):
                results[stem] = res
                done += 1
                if progress:
                    progress(done, len(tasks))
    else:
        for t in tasks:
            stem, res = _compare_one(t)
            results[stem] = res
            done += 1
            if progress:
                progress(done, len(tasks))
    metrics = {stem: {c: m.to_dict() for c, (_, m) in res.items()} for stem, res in results.items()}
    for name, text in (
        ("metrics.json", json.dumps(metrics, indent=2) + "\n"),
        ("report.html", build_report(results, config)),
    ):
        tmp = out / f".{name}.tmp"
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, out / name)
    return out
