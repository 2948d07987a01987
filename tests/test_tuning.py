"""Tuning tool: Pareto front, trade-off rules, space validation, sweeps local and on Dask,
resumption, failed trials, best.toml."""

from __future__ import annotations

import csv
import itertools

import numpy as np
import pytest
from helpers import fast_config, roll_step_profile

from atlas_mpc.config import load_config
from atlas_mpc.errors import ConfigError
from atlas_mpc.profilegen.writer import write_profile_csv
from atlas_mpc.tuning.pareto import choose, pareto_front
from atlas_mpc.tuning.space import SearchSpace

optuna = pytest.importorskip("optuna", reason="optuna not installed (pip install -e '.[tuning]')")

SPACE = {
    "parameters": {
        "mpc.weight_specific_force": {"low": 3.0, "high": 300.0, "scale": "log"},
        "mpc.weight_tilt_rate": {"low": 10.0, "high": 1e4, "scale": "log"},
    }
}


def _brute_front(F):
    """Independent reference: i is on the front iff no j is ≤ everywhere and < somewhere."""
    return np.array(
        [
            not any(all(F[j] <= F[i]) and any(F[j] < F[i]) for j in range(len(F)) if j != i)
            for i in range(len(F))
        ]
    )


def test_pareto_front_matches_brute_force():
    """On random and hand-made sets the front equals a pairwise dominance check."""
    rng = np.random.default_rng(3)
    for F in (rng.random((60, 3)), rng.integers(0, 4, (40, 3)).astype(float)):
        np.testing.assert_array_equal(pareto_front(F), _brute_front(F))
    F = np.array([[1, 1, 1], [2, 2, 2], [0, 3, 1], [1, 1, 1], [3, 0, 0]], float)
    np.testing.assert_array_equal(pareto_front(F), [True, False, True, True, True])


def test_choose_rules():
    """min-E, min-time and knee pick the expected front members; the skid cap is honoured."""
    F = np.array([[1.0, 0.99, 9.0], [2.0, 0.5, 5.0], [4.0, 0.2, 1.0], [5.0, 0.9, 9.5]])
    assert choose(F, "min-E") == 0
    assert choose(F, "min-E", max_skid=0.9) == 1
    assert choose(F, "min-time") == 2
    assert choose(F, "knee") == 1
    assert choose(F, "min-E", max_step_ms=6.0) == 1
    with pytest.raises(ValueError, match="rule"):
        choose(F, "best")


@pytest.mark.parametrize(
    "bad,match",
    [
        ({"parameters": {"mpc.nope": {"low": 1, "high": 2}}}, "no field"),
        ({"parameters": {"mpc.weight_torque": {"low": 0, "high": 2, "scale": "log"}}}, "log"),
        ({"parameters": {"mpc.weight_torque": {"low": 3, "high": 2}}}, "low < high"),
        ({"parameters": {"mpc.weight_torque": {"low": 1, "high": 2, "sclae": "log"}}}, "unknown"),
        ({"parameters": {}}, "no \\[parameters"),
        ({**SPACE, "study": {"sampler": "bayes"}}, "sampler"),
    ],
)
def test_space_is_validated(bad, match):
    """A bad space file is refused with a message naming the key."""
    with pytest.raises(ConfigError, match=match):
        SearchSpace.from_dict(bad, file="space.toml")


def test_grid_of_a_space():
    """Grid values: log-spaced floats, every integer step."""
    space = SearchSpace.from_dict(
        {
            "parameters": {
                "mpc.weight_torque": {"low": 1e-6, "high": 1e-4, "scale": "log"},
                "mpc.horizon_steps": {"low": 20, "high": 40, "step": 10},
            }
        }
    )
    g = space.grid()
    np.testing.assert_allclose(g["mpc.weight_torque"], [1e-6, 1e-5, 1e-4])
    assert g["mpc.horizon_steps"] == [20, 30, 40]


@pytest.fixture(scope="module")
def short_profile(tmp_path_factory):
    prof = roll_step_profile(duration=1.0)
    path = tmp_path_factory.mktemp("prof") / "roll_step.csv"
    write_profile_csv(
        path, prof.t, prof.f_ref, prof.omega_ref, {"source": "synthetic"}, check=False
    )
    return str(path)


def _settings(out, profile, **kw):
    from atlas_mpc.tuning.study import TuneSettings

    base = fast_config(6)
    return TuneSettings(
        space=SearchSpace.from_dict(SPACE),
        profiles=(profile,),
        out_dir=out,
        base=base,
        sampler="random",
        **{"trials": 4, "workers": 2, "seed": 5, **kw},
    )


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _num(x):
    return f"{float(x):.9f}" if x else ""


def _key(rows):
    return [
        (
            r["number"],
            r["status"],
            r["mpc.weight_specific_force"],
            r["mpc.weight_tilt_rate"],
            _num(r["mean_E"]),
            _num(r["peak_skid_utilisation"]),
        )
        for r in rows
    ]


@pytest.mark.slow
def test_local_and_dask_sweeps_agree(tmp_path, short_profile):
    """A 4-trial sweep gives the same trials (parameters, E, skid utilisation) in local
    worker processes and on an in-process Dask LocalCluster, for the same seed."""
    distributed = pytest.importorskip("distributed")
    from atlas_mpc.tuning.study import tune

    local = tune(_settings(tmp_path / "local", short_profile))
    with distributed.LocalCluster(n_workers=2, processes=False, dashboard_address=None) as lc:
        with distributed.Client(lc) as client:
            dask = tune(_settings(tmp_path / "dask", short_profile, scheduler=client))
    assert local.n_ok == dask.n_ok == 4
    assert _key(_rows(local.trials_csv)) == _key(_rows(dask.trials_csv))
    # best.toml is a configuration cue accepts, holding the chosen trial's values
    cfg = load_config(local.best_toml, base=fast_config(6))
    for name, v in local.best["params"].items():
        assert getattr(cfg.mpc, name.split(".")[1]) == pytest.approx(v)
    assert local.pareto_png.stat().st_size > 10_000


@pytest.mark.slow
def test_resume_continues_without_repeating(tmp_path, short_profile):
    """Rerunning continues the study: finished trials are kept as they were, a trial left
    in flight by an interruption is marked failed ('interrupted'), and only the missing
    trials are evaluated."""
    from atlas_mpc.tuning.study import JOURNAL, STUDY_NAME, tune

    out = tmp_path / "study"
    tune(_settings(out, short_profile, trials=2))
    first = _key(_rows(out / "trials.csv"))
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(out / JOURNAL))
    )
    optuna.load_study(study_name=STUDY_NAME, storage=storage).ask()  # in flight, then lost
    res = tune(_settings(out, short_profile, trials=4))
    rows = _rows(out / "trials.csv")
    assert _key(rows)[:2] == first
    assert [r["reason"] for r in rows].count("interrupted") == 1
    assert res.n_ok == 4 and len(rows) == 5
    with pytest.raises(ConfigError, match="another space"):
        tune(_settings(out, short_profile, trials=4, seed=6))


@pytest.mark.slow
def test_failed_trials_are_recorded_not_raised(tmp_path, short_profile):
    """A trial that times out, or whose values are invalid, is recorded with its reason;
    the sweep finishes."""
    from atlas_mpc.tuning.study import tune

    res = tune(_settings(tmp_path / "t", short_profile, timeout_s=0.0, trials=2, workers=1))
    rows = _rows(res.trials_csv)
    assert res.n_ok == 0 and res.n_failed == 2 and res.best_toml is None
    assert all(r["status"] == "failed" and "timeout" in r["reason"] for r in rows)

    bad = SearchSpace.from_dict(
        {"parameters": {"mpc.constraint_margin": {"low": 1.5, "high": 2.0}}}
    )
    from dataclasses import replace

    res = tune(replace(_settings(tmp_path / "bad", short_profile, trials=1, workers=1), space=bad))
    (row,) = _rows(res.trials_csv)
    assert row["status"] == "failed" and "constraint_margin" in row["reason"]


@pytest.mark.slow
def test_grid_sampler_covers_the_grid(tmp_path, short_profile):
    """--sampler grid evaluates every grid point once (and no more)."""
    from dataclasses import replace

    from atlas_mpc.tuning.study import tune

    space = SearchSpace.from_dict(
        {
            "parameters": {"mpc.weight_tilt_rate": {"low": 10.0, "high": 1000.0, "scale": "log"}},
            "study": {"grid_points": 3},
        }
    )
    s = replace(_settings(tmp_path / "g", short_profile, trials=10, workers=1), space=space)
    res = tune(replace(s, sampler="grid"))
    vals = sorted(float(r["mpc.weight_tilt_rate"]) for r in _rows(res.trials_csv))
    np.testing.assert_allclose(vals, [10.0, 100.0, 1000.0])
    assert list(itertools.chain(vals)) == vals


def test_evaluate_command(short_profile, tmp_path, capsys):
    """``atlas-mpc evaluate`` prints the per-profile and mean E of a configuration."""
    from atlas_mpc.cli import main

    cfg = tmp_path / "c.toml"
    cfg.write_text("[mpc]\nhorizon_steps = 6\n")
    assert main(["evaluate", short_profile, "--config", str(cfg)]) == 0
    out = capsys.readouterr().out
    assert "mean E" in out and "roll_step.csv" in out
