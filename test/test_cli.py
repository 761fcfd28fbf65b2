"""The command line as a user calls it: exit codes, JSON, files, one-line errors."""

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import CONFIG_DIR


def cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "sample_consensus.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


def test_design_json_has_every_quantity():
    out = cli("design", "--hmax", 3, "--lambda-min", 0.3, "--lambda-max", 6, "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    for key in ("K", "T", "mu1", "mu2", "a", "b", "c", "d", "k1", "k2", "sigma_max", "certified"):
        assert key in data
    assert [round(k, 4) for k in data["K"]] == [0.0009, 0.1093]
    assert data["certified"] is True and data["sigma_max"] < 1
    assert np.array(data["T"]).shape == (2, 2)


def test_certify_exit_codes(tmp_path):
    region = ["--hmax", 1, "--lambda-min", 5, "--lambda-max", 60]
    plot = tmp_path / "heat.png"
    ok = cli("certify", "--gain", 0.0013, 0.032, *region, "--plot", plot, "--json")
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["certified"] is True
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert cli("certify", "--gain", 0.1, 0.032, *region).returncode == 1
    bad = cli("certify", "--gain", 0.1, "nan", *region)
    assert bad.returncode == 2


def test_a_gain_beyond_float64_is_not_certified_and_still_plotted(tmp_path):
    plot = tmp_path / "heat.png"
    region = ["--hmax", 1, "--lambda-min", 5, "--lambda-max", 60]
    out = cli("certify", "--gain", 1e308, 1e308, *region, "--plot", plot, "--json")
    assert out.returncode == 1, out.stderr
    assert json.loads(out.stdout)["certified"] is False and "Warning" not in out.stderr
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "args, fragment",
    [
        (("design", "--hmax", 0, "--lambda-min", 1, "--lambda-max", 2), "hmax must be > 0"),
        (
            ("design", "--hmax", 1, "--lambda-min", 3, "--lambda-max", 2),
            "lambda_min must be <= lambda_max",
        ),
        (("design", "--hmax", "x", "--lambda-min", 1, "--lambda-max", 2),
         "must be a finite number"),
        (
            (
                "certify",
                "--gain",
                1,
                1,
                "--hmax",
                1,
                "--lambda-min",
                1,
                "--lambda-max",
                2,
                "--transform",
                1,
                1,
                1,
                1,
            ),
            "invertible",
        ),
        (("simulate", "missing.yaml", "--out", "x"), "cannot read"),
        (
            ("simulate", CONFIG_DIR / "example1.yaml", "--agents", 1, "--out", "x"),
            "agents: must be >= 2",
        ),
        (("frobnicate",), "invalid choice"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, fragment):
    out = cli(*args)
    assert out.returncode == 2
    assert fragment in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    assert "Traceback" not in out.stderr


def test_simulate_writes_summary_figure_and_trajectories(tmp_path):
    out = cli("simulate", CONFIG_DIR / "example1.yaml", "--runs", 3, "--steps", 40, "--seed", 5,
              "--out", tmp_path, "--save-trajectories")
    assert out.returncode == 0, out.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["lyapunov_decreased_every_sample"] is True
    assert summary["config"]["seed"] == 5 and summary["runs"] == 3
    assert (tmp_path / "disagreement.png").read_bytes()[:4] == b"\x89PNG"
    data = np.load(tmp_path / "trajectories.npz")
    assert data["h"].shape == (3, 40)
    assert data["position"].shape == data["velocity"].shape == (3, 41, 6, 1)
    assert data["weights"].shape == (3, 4, 6, 6)
    assert data["topology_index"].shape == (3, 40)
    # the weights in force at sample k are weights[r, topology_index[r, k]]: a valid topology
    w = data["weights"][1, data["topology_index"][1, 17]]
    assert np.allclose(w, w.T) and np.all(np.diag(w) == 0)


def test_a_simulation_that_agrees_to_rounding_reports_v_decreased(tmp_path):
    """3000 samples of Example 1: V levels off at rounding, and no judged step has it grow."""
    out = cli("simulate", CONFIG_DIR / "example1.yaml", "--runs", 2, "--steps", 3000,
              "--out", tmp_path)
    assert out.returncode == 0, out.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["lyapunov_decreased_every_sample"] is True
    assert summary["rate_bound_held"] is True
    assert summary["largest_lyapunov_ratio"] < 1
