"""Hostile input: every file and command line of the corpus is refused with one line, exit 2,
within a second, and nothing is written (issue 8, section 3).

The corpus is written at test time by ``tests/hostile/make_corpus.py`` (more than 500 scenario
files covering every schema field, plus hostile command lines). Each case runs through the real
entry point ``cli.main`` in-process; a few also run as a separate process to prove that no
traceback, warning or second line reaches stderr and that memory stays bounded.
"""

from __future__ import annotations

import importlib.util
import os
import resource
import shutil
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest

from ntrailer_sym import cli, runner, scenario  # noqa: F401 - imported before timing
from ntrailer_sym.kernels import PROJECT_ROOT

_spec = importlib.util.spec_from_file_location("make_corpus", Path(__file__).parent / "hostile" / "make_corpus.py")
corpus = importlib.util.module_from_spec(_spec)
sys.modules["make_corpus"] = corpus
_spec.loader.exec_module(corpus)

FILE_CASES = corpus.file_cases()
COMMAND_CASES = corpus.command_cases()
SCENARIO1 = PROJECT_ROOT / "scenarios" / "scenario1.toml"


@pytest.fixture()
def generated_dir(tmp_path, monkeypatch):
    """Kernels go to an empty folder: a refused command must leave it empty."""
    folder = tmp_path / "generated"
    folder.mkdir()
    monkeypatch.setenv("NTRAILER_GENERATED_DIR", str(folder))
    return folder


def run_main(argv: list[str], capsys) -> tuple[int, list[str], float]:
    """cli.main in-process, with every warning an error; returns (code, stderr lines, seconds).

    Seconds of this process's CPU time, so that other jobs on a shared machine do not count."""
    capsys.readouterr()
    start = time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an overflow warning before the error line is a failure
        try:
            code = cli.main(argv)
        except SystemExit as exc:  # argparse
            code = exc.code
    seconds = time.process_time() - start
    err = capsys.readouterr().err
    return code, err.splitlines(), seconds


def test_the_corpus_covers_every_field_and_class():
    assert len(FILE_CASES) >= 100 and len(COMMAND_CASES) >= 20
    expects = " ".join(expect for _, _, expect in FILE_CASES)
    for table, (required, optional) in scenario.TABLES.items():
        for key in required | optional:
            where = f"{table}[0].{key}" if table in ("ellipses", "lines") else f"{table}.{key}"
            assert where in expects, f"no hostile case for {where}"
    for key in scenario.TOP:
        assert key in expects, f"no hostile case for {key}"
    for kind in ("not UTF-8", "nested too deeply", "too large", "not valid TOML", "outside the workspace"):
        assert kind in expects, kind
    names = {name for name, _, _ in FILE_CASES}
    assert len(names) == len(FILE_CASES)


@pytest.mark.parametrize("name, raw, expect", FILE_CASES, ids=[c[0] for c in FILE_CASES])
def test_hostile_file_is_one_line_exit_2_nothing_written(name, raw, expect, tmp_path, capsys, generated_dir):
    path = tmp_path / name
    path.write_bytes(raw)
    out = tmp_path / "out"
    code, lines, seconds = run_main(["run", str(path), "--out", str(out)], capsys)
    assert code == 2, lines
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"ntrailer: error: {path}: "), lines[0]
    assert expect in lines[0], lines[0]
    assert "Traceback" not in lines[0]
    assert not out.exists()
    assert not any(generated_dir.iterdir())
    assert seconds < 1.0, f"{name}: {seconds:.2f} s"


def _fill(argv: tuple[str, ...], tmp_path: Path) -> tuple[list[str], dict[str, Path]]:
    places = {"scenario": tmp_path / "scenario1.toml", "out": tmp_path / "out", "file": tmp_path / "a_file",
              "folder": tmp_path / "a_folder"}
    shutil.copy(SCENARIO1, places["scenario"])
    places["file"].write_text("keep me\n")
    places["folder"].mkdir()
    return [arg.format(**{k: str(v) for k, v in places.items()}) for arg in argv], places


@pytest.mark.parametrize("case", COMMAND_CASES, ids=[c.name for c in COMMAND_CASES])
def test_hostile_command_line_is_one_line_exit_2_nothing_written(case, tmp_path, capsys, generated_dir):
    argv, places = _fill(case.argv, tmp_path)
    code, lines, seconds = run_main(argv, capsys)
    assert code == 2, lines
    assert len(lines) == 1, lines
    assert lines[0].startswith("ntrailer: error: "), lines[0]
    assert case.expect in lines[0], lines[0]
    assert not places["out"].exists()
    assert places["file"].read_text() == "keep me\n"
    assert not any(places["folder"].iterdir())
    assert not any(generated_dir.iterdir())
    assert seconds < 1.0, f"{case.name}: {seconds:.2f} s"


SUBPROCESS_FILES = ["utf16.toml", "nested-arrays.toml", "int-5000-digits.toml", "binary-junk.toml"]
SUBPROCESS_MUTATIONS = ["trailers-1e9", "trailers-1000-consistent", "t-final-1e9", "everything-1e308",
                        "max-steps-1e30", "dt-5e-324"]


def _limit_memory() -> None:  # the child may not use more than 2 GiB of address space
    resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))


def test_in_a_separate_process_there_is_no_traceback_and_memory_is_bounded(tmp_path, generated_dir):
    by_name = {name: (raw, expect) for name, raw, expect in FILE_CASES}
    picked = [name for name in by_name if name in SUBPROCESS_FILES
              or any(name.endswith(f"-{m}.toml") for m in SUBPROCESS_MUTATIONS)]
    assert len(picked) == len(SUBPROCESS_FILES) + len(SUBPROCESS_MUTATIONS)
    runs = [(["run", str(tmp_path / name), "--out", str(tmp_path / "out")], by_name[name][1]) for name in picked]
    for name in picked:
        (tmp_path / name).write_bytes(by_name[name][0])
    runs += [(["gen", "--n", "1000000"], "--n"), (["check", "--n", "2", "--states", "-5"], "--states"),
             (["run", str(SCENARIO1), "--out", str(tmp_path / "out"), "--dt", "inf"], "--dt")]
    env = dict(os.environ, PYTHONWARNINGS="error")
    for argv, expect in runs:
        proc = subprocess.run([sys.executable, "-m", "ntrailer_sym.cli", *argv], capture_output=True, text=True,
                              env=env, cwd=tmp_path, timeout=120, preexec_fn=_limit_memory)
        lines = proc.stderr.splitlines()
        assert proc.returncode == 2, (argv, proc.stderr[-2000:])
        assert len(lines) == 1 and lines[0].startswith("ntrailer: error: ") and expect in lines[0], proc.stderr
        assert proc.stdout == ""
    assert not (tmp_path / "out").exists()
    assert not any(generated_dir.iterdir())


def test_a_check_of_no_states_cannot_pass():
    from ntrailer_sym import check
    from ntrailer_sym.variant import Variant

    for states in (0, -5, True, 2.5):
        with pytest.raises(ValueError, match="states must be an integer >= 1"):
            check.run_check(1, 1, 1, states=states)
    rows = (check.CheckRow("L", 0.0, 1e-9),)
    assert not check.CheckReport(Variant.single(1, 1, 1), 0, rows, 0.0).passed()
    assert check.CheckReport(Variant.single(1, 1, 1), 1, rows, 0.0).passed()
    assert not check.CheckReport(Variant.single(1, 1, 1), 1, (check.CheckRow("L", float("nan"), 1e-9),),
                                 0.0).passed()


def test_refusing_a_file_imports_neither_sympy_nor_numba(tmp_path):
    """The loader's own copy of the ellipse modes matches the model's, and refusing bad input in
    a fresh process never waits for SymPy or numba to import."""
    from ntrailer_sym import symbolic

    assert scenario.MDT_MODES == symbolic.MDT_MODES
    bad = tmp_path / "bad.toml"
    bad.write_bytes(SCENARIO1.read_bytes().replace(b"width = 3.0", b"width = true"))
    code = ("import sys\nfrom ntrailer_sym import cli\ncode = cli.main(['run', sys.argv[1], '--out', sys.argv[2]])\n"
            "print(code, 'sympy' in sys.modules, 'numba' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code, str(bad), str(tmp_path / "out")], capture_output=True,
                          text=True, timeout=120)
    assert proc.stdout.split() == ["2", "False", "False"], proc.stdout + proc.stderr
