"""Live mode under injected faults (issue 21): a car lane change streamed at 50 Hz over
UDP through a fault proxy into `atlas-mpc live` at 100 Hz with the virtual platform, one
fault at a time.

    python benchmarks/live_faults.py

Prints, per fault: plant violations, the drops by cause, watchdog events, the time to
neutral after an outage, and missed periods.
"""

from __future__ import annotations

from atlas_mpc.process import realtime_process_settings

realtime_process_settings()

import threading

from atlas_mpc.config import Config
from atlas_mpc.live.faults import FaultProxy, Faults, stream_profile
from atlas_mpc.live.run import run_live
from atlas_mpc.profiles import load_profile, resolve_profile

CASES = {
    "none": (Faults(), None, 8.0),
    "10 % loss": (Faults(loss=0.1, seed=1), None, 8.0),
    "±20 ms jitter (reorders)": (Faults(delay=0.02, jitter=0.02, seed=2), None, 8.0),
    "garbage 10 %, duplicates 10 %": (Faults(garbage=0.1, duplicate=0.1, seed=3), None, 8.0),
    "1 s outage at 3 s": (Faults(outages=((3.0, 1.0),)), None, 8.0),
    "simulator restart at 4 s": (Faults(), 4.0, 8.0),
    "stream ends at 2.5 s (outage for good)": (Faults(outages=((2.5, 100.0),)), None, 14.0),
}


def one(name, faults, restart_at, seconds, cfg, prof):
    box = {}

    def start(addr):
        box["proxy"] = FaultProxy(("127.0.0.1", 0), addr, faults).__enter__()
        box["sender"] = threading.Thread(
            target=stream_profile, args=(prof, box["proxy"].address, 50.0),
            kwargs={"restart_at": restart_at},
        )  # fmt: skip
        box["sender"].start()

    try:
        run = run_live(cfg, "atlas:127.0.0.1:0", "virtual", duration=seconds, on_listen=start)
    finally:
        box["sender"].join(60)
        box["proxy"].__exit__(None, None, None)
    proxy = box["proxy"].counts
    drops = {k: v for k, v in run.dropped.items() if v}
    events = "; ".join(f"{t:.2f} s {w}" for t, w in run.log.events)
    neutral = ", ".join(f"{d:.2f} s" for _, d in run.log.neutral_times) or "-"
    print(f"| {name} | {run.metrics.violations} | {proxy['lost']} lost, {proxy['outage']} in "
          f"outage | {drops or '-'} | {neutral} | {run.log.missed_periods} | {events} |",
          flush=True)  # fmt: skip


def main() -> int:
    cfg = Config().replace("mpc.preview", "hold")
    prof = load_profile(resolve_profile("car_double_lane_change"))
    print(
        "| fault | violations | proxy | dropped by the controller | time to neutral "
        "| missed periods | events |\n|---|---|---|---|---|---|---|"
    )
    for name, (faults, restart_at, seconds) in CASES.items():
        one(name, faults, restart_at, seconds, cfg, prof)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
