"""A tuning script as a user writes one: a few weight settings on two profiles, a table
of E (lower is better) and the peak skid-limit use, with the library's Python API.

    python examples/tune_weights.py [PROFILE ...] [--seconds S]

Profiles are files or bundled names (default: the emergency braking and the double lane
change). ``--seconds`` cuts each profile to its first S seconds, for a quick look.
"""

from __future__ import annotations

import argparse
import dataclasses

import atlas_mpc

#: The settings compared: name → dotted configuration keys and values.
SETTINGS = {
    "default": {},
    "force x2": {"mpc.weight_specific_force": 2 * 55.08},
    "rotation x2": {"mpc.weight_angular_velocity": 2 * 1999.0},
    "hold preview": {"mpc.preview": "hold"},
}


def first_seconds(profile: atlas_mpc.Profile, seconds: float | None) -> atlas_mpc.Profile:
    """The profile's first ``seconds`` (all of it for None)."""
    if seconds is None:
        return profile
    keep = profile.t <= profile.t[0] + seconds
    return dataclasses.replace(
        profile,
        t=profile.t[keep],
        f_ref=profile.f_ref[keep],
        omega_ref=profile.omega_ref[keep],
        extra={k: v[keep] for k, v in profile.extra.items()},
    )


def main(argv: list[str] | None = None) -> dict[str, dict[str, float]]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "profiles", nargs="*", default=["car_braking_emergency", "car_double_lane_change"]
    )
    parser.add_argument("--seconds", type=float, default=None)
    args = parser.parse_args(argv)

    base = atlas_mpc.Config()
    profiles = [
        first_seconds(atlas_mpc.load_profile(atlas_mpc.profiles.resolve_profile(p)), args.seconds)
        for p in args.profiles
    ]
    table: dict[str, dict[str, float]] = {}
    for name, changes in SETTINGS.items():
        config = base.replace(changes)
        for profile in profiles:
            run = atlas_mpc.cue(profile, config=config)  # nothing written without out_dir
            table.setdefault(name, {})[profile.name] = run.metrics.score.E
            table[name][f"{profile.name} skid"] = run.metrics.peak_skid_utilisation
    names = [p.name for p in profiles]
    print(f"| setting | {' | '.join(f'E {n}' for n in names)} | peak skid use |")
    print(f"|---|{'---|' * len(names)}---|")
    for name, row in table.items():
        skid = max(row[f"{n} skid"] for n in names)
        print(f"| {name} | {' | '.join(f'{row[n]:.2f}' for n in names)} | {skid:.2f} |")
    return table


if __name__ == "__main__":
    main()
