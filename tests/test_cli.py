"""The atlas-mpc command line: inspect."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from atlas_mpc.cli import main


def test_inspect_json(capsys):
    """`inspect --json` prints one JSON object with the documented keys and values."""
    assert main(["inspect", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    for key in (
        "platform",
        "jacobian_superposition",
        "jacobian_exact",
        "wheel_speed_map",
        "drive_axes",
        "static_normal_forces",
        "static_skid_torque_limit",
    ):
        assert key in data
    J, K = np.array(data["jacobian_exact"]), np.array(data["wheel_speed_map"])
    np.testing.assert_allclose(J @ K, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(data["static_skid_torque_limit"], 192.0, atol=0.1)
    assert data["platform"]["alpha"] == np.deg2rad(40.0)
    np.testing.assert_allclose(np.linalg.norm(data["drive_axes"], axis=1), 1.0)


def test_inspect_text_and_bad_config(tmp_path):
    """Text output is readable; a bad configuration exits non-zero with a message on stderr."""
    ok = subprocess.run(
        [sys.executable, "-m", "atlas_mpc.cli", "inspect"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert ok.returncode == 0 and "skid limit" in ok.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text("[platform]\nmass = -1\n")
    r = subprocess.run(
        [sys.executable, "-m", "atlas_mpc.cli", "inspect", "--config", str(bad)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode != 0
    assert "platform.mass" in r.stderr and str(bad) in r.stderr and r.stdout == ""
