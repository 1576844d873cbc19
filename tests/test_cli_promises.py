"""What the README promises about `ntrailer run` / `ntrailer check` and the kernel loader.

Every `ntrailer` call here is a separate process (`python -m ntrailer_sym.cli`), as a user runs
it; the first run goes into an empty kernel folder (generation on demand), the others share
the session's kernel folder (conftest ``cli_kernel_dir``), where the tiny shape is compiled once.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from ntrailer_sym import cli, codegen, kernels, scenario
from ntrailer_sym.integrate import Trajectory
from ntrailer_sym.kernels import PROJECT_ROOT, KernelError
from ntrailer_sym.variant import Variant

DATA = Path(__file__).parent / "data"
TINY = DATA / "sweep_tiny.toml"  # n = 1, q = 1, m = 1; converges at t ~ 22 s
FIRST_RUN_SCENE = DATA / "first_run_tiny.toml"  # what the first run into an empty folder runs (conftest)


def ntrailer(*args: str, gen_dir: Path, cwd: Path = PROJECT_ROOT) -> subprocess.CompletedProcess:
    env = dict(os.environ, NTRAILER_GENERATED_DIR=str(gen_dir),
               PYTHONPATH=os.pathsep.join([str(PROJECT_ROOT), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-m", "ntrailer_sym.cli", *args], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=900)


@pytest.fixture(scope="module")
def gen_dir(cli_kernel_dir) -> Path:
    return cli_kernel_dir


# the tests of the first run share one worker (pytest-xdist --dist loadgroup): one run into an empty folder
FIRST_RUN = pytest.mark.xdist_group("cli-first-run")


@pytest.fixture(scope="module")
def first_run(cli_first_run):
    """The first `ntrailer run` into an empty kernel folder (conftest): kernels generated on demand."""
    return cli_first_run[:2]


# ----------------------------------------------------------------------------- ntrailer run
@FIRST_RUN
def test_on_demand_generation_note_goes_to_stderr_and_line_starts_with_name(cli_first_run):
    proc, out, empty_dir = cli_first_run
    assert proc.returncode == 0, proc.stderr
    assert (empty_dir / f"{codegen.module_name(Variant.single(0, 0, 0))}.py").exists()
    assert re.search(r"^ntrailer: generating kernels for n=0, q=0, m=0, mdt=exact "
                     r"\(first use of this shape on this machine\) -> ", proc.stderr, re.M)
    assert "generating" not in proc.stdout
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1, proc.stdout  # one line, and it starts with the scenario name and the outcome
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "converged"
    assert lines[0].startswith("first_run_tiny: converged at t=")
    assert float(re.search(r"at t=(\S+) s", lines[0]).group(1)) == pytest.approx(summary["time"], abs=0.005)


def test_run_options_strict_verbose_t_final_dt_plot_format_animate(gen_dir, tmp_path):
    out = tmp_path / "out"
    proc = ntrailer("run", str(TINY), "--out", str(out), "--t-final", "0.3", "--dt", "0.01", "--strict", "-v",
                    "--plot", "--format", "svg", "--animate", gen_dir=gen_dir)
    # --strict: a run that has not converged (0.3 s) exits 1, and says why on the line
    assert proc.returncode == 1, proc.stderr
    assert "generating" not in proc.stderr  # the module from the first run is reused
    stdout = proc.stdout.splitlines()
    assert stdout[0].startswith("sweep_tiny: timeout at t=0.30 s")
    # -v: the summary as JSON, then every file written
    summary = json.loads((out / "summary.json").read_text())
    start = stdout.index("{")
    end = start + next(k for k, line in enumerate(stdout[start:]) if line == "}")
    assert json.loads("\n".join(stdout[start: end + 1])) == summary
    written = [Path(line.removeprefix("wrote ")) for line in stdout[end + 1:]]
    assert all(line.startswith("wrote ") for line in stdout[end + 1:])
    names = {p.name for p in written}
    assert {"trajectory.npz", "summary.json", "trajectory.svg", "velocities.svg", "controllers.svg",
            "lyapunov.svg"} <= names
    anim = [p for p in written if p.stem == "animation"]
    assert len(anim) == 1 and anim[0].suffix in (".gif", ".mp4") and anim[0].stat().st_size > 0
    for p in written:
        assert p.exists() and p.parent == out
        if p.suffix == ".svg":
            assert b"<svg" in p.read_bytes()[:400]
    assert not list(out.glob("*.png"))  # --format svg, not the default png
    # --t-final and --dt: the run stopped at 0.3 s with nominal steps of 0.01 s
    assert summary["time"] == pytest.approx(0.3) and summary["outcome"] == "timeout"
    traj = Trajectory.load(out / "trajectory.npz")
    assert np.allclose(traj.step, 0.01) and summary["steps_accepted"] == 30 and summary["steps_rejected"] == 0
    rec = tomllib.loads(TINY.read_text())["integration"].get("record_every", 10)
    assert np.allclose(np.diff(traj.t), 0.01 * rec)


def test_strict_exits_0_when_converged(gen_dir, tmp_path):
    proc = ntrailer("run", str(TINY), "--out", str(tmp_path / "o"), "--strict", gen_dir=gen_dir)
    assert proc.returncode == 0 and proc.stdout.startswith("sweep_tiny: converged"), (proc.stdout, proc.stderr)


@pytest.mark.parametrize("flag, value, field", [("--dt", "-0.01", "integration.dt"),
                                                ("--t-final", "0", "integration.t_final")])
def test_bad_option_values_are_one_line_errors(gen_dir, tmp_path, capsys, flag, value, field):
    """An option is held to the file field's rule and named as both: '--dt (integration.dt)'."""
    out = tmp_path / "o"
    assert cli.main(["run", str(TINY), "--out", str(out), flag, value]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("ntrailer: error: "), err
    assert TINY.name in err and f"{flag} ({field}): must be positive" in err, err
    assert not out.exists()


# ----------------------------------------------------------------------------- ntrailer check
def corrupt_kinematics(source: str) -> str:
    """Scale the tractor's turn rate theta0' = omega in the closed loop by 1 + 1e-6 (body, not header)."""
    head, sep, body = source.partition("def _rhs(")
    assert sep, "generated module has no _rhs"
    new_body, count = re.subn(r"^(\s+dx\[2\] = )(.+)$", r"\g<1>1.000001*(\g<2>)", body, count=1, flags=re.M)
    assert count == 1, "generated _rhs has no dx[2] line: update corrupt_kinematics"
    return head + sep + new_body


def test_check_fails_on_a_corrupted_module(tmp_path):
    """`ntrailer check` finds a wrong coefficient in generated code: exit 1 and FAIL."""
    gen = tmp_path / "generated"
    path = codegen.write_module(Variant.single(0, 0, 0), gen)  # the smallest shape: the quickest compile
    good = path.read_text()
    bad = corrupt_kinematics(good)
    assert bad != good and bad.splitlines()[:20] == good.splitlines()[:20]  # header (and its hash) intact
    path.write_text(bad)
    proc = ntrailer("check", "--n", "0", "--q", "0", "--m", "0", "--states", "2", gen_dir=gen)
    assert proc.returncode == 1, (proc.stdout, proc.stderr)
    lines = proc.stdout.strip().splitlines()
    assert lines[-1] == "FAIL"
    assert "generating" not in proc.stderr and path.read_text() == bad  # it used the corrupted module
    errors = {line.split()[0] + " " + line.split()[1]: float(re.search(r"max rel error (\S+)", line).group(1))
              for line in lines if "max rel error" in line}
    assert errors["closed loop"] > 1e-9  # the rhs differs from SymPy's
    assert errors["L generated"] <= 1e-9  # L itself was not touched


# ----------------------------------------------------------------------------- the kernel loader
def test_stale_module_is_regenerated_and_generate_missing_false_refuses(tmp_path, capsys):
    directory = tmp_path / "gen"
    with pytest.raises(KernelError, match=r"no kernels for n=1, q=0, m=1.*ntrailer gen --n 1 --q 0 --m 1"):
        kernels.load(1, 0, 1, directory=directory, generate_missing=False)
    path = codegen.write_module(Variant.single(1, 0, 1), directory)
    fresh = path.read_text()
    current = codegen.generator_hash()
    stale = fresh.replace(current, "0" * len(current))
    assert stale != fresh
    path.write_text(stale)
    with pytest.raises(KernelError, match="no current kernels"):
        kernels.load(1, 0, 1, directory=directory, generate_missing=False)
    assert path.read_text() == stale  # refused, and left alone
    module = kernels.load(1, 0, 1, directory=directory)
    assert "ntrailer: generating kernels for n=1, q=0, m=1" in capsys.readouterr().err
    assert path.read_text() == fresh and module.GENERATOR_HASH == current


# ----------------------------------------------------------------------------- the start
def test_start_omega_at_or_beyond_omega_max_is_refused(tmp_path, capsys):
    doc = tomllib.loads(TINY.read_text())
    lim, l0 = doc["limits"], doc["robot"]["tractor_length"]
    omega_max = lim["v_max"] * math.tan(math.radians(lim["phi_max_deg"])) / l0
    for omega, refused in ((0.999 * omega_max, False), (omega_max, True), (-omega_max, True),
                           (1.5 * omega_max, True)):
        doc["start"]["omega"] = omega
        if not refused:
            assert scenario.parse(doc, "tiny.toml").start_omega == omega
            continue
        with pytest.raises(scenario.ScenarioError, match=r"^tiny\.toml: start\.omega: "):
            scenario.parse(doc, "tiny.toml")
    # through the command line: one line, exit 2, nothing written
    text = TINY.read_text().replace("[start]\n", f"[start]\nomega = {-omega_max!r}\n")
    bad = tmp_path / "spin.toml"
    bad.write_text(text)
    assert cli.main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith(f"ntrailer: error: {bad}: start.omega: ")
    assert not (tmp_path / "o").exists()


# ----------------------------------------------------------------------------- the L-dot tolerance
@FIRST_RUN
def test_ldot_tolerance_is_the_documented_one(first_run):
    """README: L-dot must match -delta1 v^2 - delta2 omega^2 to within 1e-9 max(1, |target|), in
    `ntrailer check` and in run summaries alike (relative for |target| >= 1, absolute below)."""
    from dataclasses import replace

    from ntrailer_sym import check, runner

    def report(ldot_error: float) -> check.CheckReport:
        row = check.CheckRow("L-dot", ldot_error, check.LDOT_TOL)
        return check.CheckReport(Variant.single(0, 1, 1), 1, (row,), 0.0)

    assert check.LDOT_TOL == 1e-9
    assert report(0.0).passed() and not report(2e-9).passed() and report(0.9e-9).passed()
    _, out = first_run
    sc = scenario.load(FIRST_RUN_SCENE)
    traj = Trajectory.load(out / "trajectory.npz")
    target = -sc.control.delta1 * traj.x[:, -2] ** 2 - sc.control.delta2 * traj.x[:, -1] ** 2
    assert target[0] == 0.0 and abs(target).max() > 10.0  # starts at rest, then drives
    k = int(np.argmax(abs(target)))
    for index, error, expected in ((0, 5e-10, 5e-10), (k, 5e-10 * abs(target[k]), 5e-10)):
        ldot = target.copy()
        ldot[index] += error
        summary = runner.summarize(sc, replace(traj, lyapunov_dot=ldot))
        assert summary["Ldot_max_rel_deviation"] == pytest.approx(expected, rel=1e-6)
        assert float(np.max(check.ldot_deviation(ldot, target))) == pytest.approx(expected, rel=1e-6)
