"""The ntrailer command: gen, run, check, errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from ntrailer_sym import cli, codegen
from ntrailer_sym.kernels import PROJECT_ROOT
from ntrailer_sym.variant import Variant

TINY = """
name = "tiny"
[robot]
trailers = 1
tractor_length = 2.0
trailer_lengths = 2.0
width = 1.0
clearance_length = 0.1
clearance_width = 0.1
[start]
position = [-10.0, 8.0]
angles_deg = [0.0, 0.0]
[target]
position = [5.0, -5.0]
radius = 0.5
[limits]
v_max = 3.0
phi_max_deg = 60.0
theta_max_deg = 80.0
[workspace]
eta1 = 20.0
eta2 = 20.0
[[ellipses]]
centre = [0.0, 10.0]
semi_axes = [1.5, 1.0]
[[lines]]
from = [0.0, -15.0]
to = [0.0, -10.0]
[control]
alpha = 0.01
xi = 0.01
xi_star = 0.01
varsigma = 0.01
varsigma_star = 0.01
chi = 0.1
chi_star = 0.1
[convergence]
delta1 = 2.0
delta2 = 2.0
[integration]
dt = 0.01
t_final = 3.0
record_every = 5
"""


@pytest.fixture(scope="module")
def env(cli_kernel_dir):
    # the session's CLI kernel folder (conftest): TINY has the tiny shape compiled there
    os.environ["NTRAILER_GENERATED_DIR"] = str(cli_kernel_dir)
    yield cli_kernel_dir
    os.environ.pop("NTRAILER_GENERATED_DIR", None)


@pytest.fixture()
def tiny(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


def ntrailer(*args: str, env_dir=None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    if env_dir is not None:
        env["NTRAILER_GENERATED_DIR"] = str(env_dir)
    return subprocess.run([sys.executable, "-m", "ntrailer_sym.cli", *args], capture_output=True, text=True,
                          env=env, cwd=PROJECT_ROOT, timeout=600)


def test_help_for_every_command():
    for sub in ("gen", "run", "check", "sweep"):
        with pytest.raises(SystemExit) as info:
            cli.main([sub, "--help"])
        assert info.value.code == 0


def test_scenarios_help_names_every_bundled_folder():
    from ntrailer_sym import resources

    parser = cli.build_parser()
    text = " ".join(parser._subparsers._group_actions[0].choices["scenarios"].description.split())
    folders = sorted(p.name for p in resources.scenarios_dir().iterdir() if p.is_dir() and p.name != "__pycache__")
    assert folders and all(f"{name}/" in text for name in folders), (folders, text)


def test_gen_writes_the_generators_module_byte_for_byte(tmp_path, capsys):
    """`ntrailer gen` writes exactly codegen's text under the variant's name (that the text is the
    same in a fresh interpreter with another hash seed: tests/test_codegen.py)."""
    assert cli.main(["gen", "--n", "2", "--q", "1", "--m", "1", "--out", str(tmp_path / "a")]) == 0
    assert "wrote" in capsys.readouterr().out
    variant = Variant.single(2, 1, 1)
    written = (tmp_path / "a" / f"{codegen.module_name(variant)}.py").read_bytes()
    assert written == codegen.generate(variant).source.encode()


def test_gen_rejects_negative_n(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["gen", "--n", "-3"])
    assert info.value.code == 2


def test_run_writes_npz_and_summary_and_prints_outcome(env, tiny, tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["run", str(tiny), "--out", str(out)]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    summary = json.loads((out / "summary.json").read_text())
    # 3 s is too short to reach the target, and the run stays admissible: a timeout at t_final
    assert summary["outcome"] == "timeout" and summary["time"] == pytest.approx(3.0), summary
    assert line.startswith("tiny: timeout at t=3.00 s")
    for key in ("outcome", "time", "final_distance", "min_barrier", "L_start", "L_end", "steps_accepted",
                "steps_rejected"):
        assert key in summary
    with np.load(out / "trajectory.npz", allow_pickle=False) as z:
        assert z["x"].shape[1] == len(z["state_names"]) == 6 and len(z["t"]) == summary["records"]  # n = 1
        assert z["lyapunov"][-1] < z["lyapunov"][0]


def test_run_bad_scenario_is_one_line_exit_2(env, tiny, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(TINY.replace("width = 1.0", "width = -1.0"))
    proc = ntrailer("run", str(bad), "--out", str(tmp_path / "o"), env_dir=env)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0
    assert "bad.toml: robot.width: must be positive" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "o").exists()  # no partial output
    assert proc.stdout == ""  # and no result line


def test_run_missing_file_exit_2(tmp_path):
    proc = ntrailer("run", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "nope.toml: cannot read" in proc.stderr and "Traceback" not in proc.stderr


def test_check_passes_and_prints_errors(env, capsys):
    # the command's path on the smallest shape (the derivation itself: test_derivation, test_coordinates)
    assert cli.main(["check", "--n", "0", "--q", "0", "--m", "0", "--states", "3"]) == 0
    out = capsys.readouterr().out
    assert "PASS" in out and "max rel error" in out
