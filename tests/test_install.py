"""Installed like a library: what a wheel holds, where kernels are looked up, a read-only install.

The wheel test builds a wheel from a copy of the project's files, installs it into a temporary
virtual environment (its dependencies come from this interpreter's site-packages through a .pth
file, so nothing is downloaded), makes the environment read-only and runs a bundled scenario from
another folder.  CI runs as root, for whom chmod does not stop writes, so "nothing was written into
the install" is checked by comparing a listing of every file (size, mtime) before and after.
"""

from __future__ import annotations

import ast
import importlib.metadata
import json
import os
import re
import shutil
import stat
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import pytest

from ntrailer_sym import kernels, regenerate, resources
from ntrailer_sym.variant import Variant

ROOT = Path(__file__).resolve().parent.parent
COMMITTED = sorted((ROOT / "generated").glob("lbcs_*.py"))


# ----------------------------------------------------------------------------- declared dependencies
def _dist_name(requirement: str) -> tuple[str, list[str]]:
    match = re.match(r"\s*([A-Za-z0-9_.-]+)\s*(?:\[([^\]]*)\])?", requirement)
    assert match, requirement
    extras = [e.strip() for e in (match.group(2) or "").split(",") if e.strip()]
    return re.sub(r"[-_.]+", "-", match.group(1)).lower(), extras


def _declared_distributions() -> set[str]:
    """Distributions that `pip install -e '.[dev,dask,parquet]'` (make setup) asks for, with the
    distributions an extra like dask[distributed] pulls in; and the `servers` extra that
    `make test-servers` installs (the server tests skip, saying why, without it)."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    requirements = list(project["dependencies"])
    for extra in ("dev", "dask", "parquet", "servers"):
        requirements += project["optional-dependencies"][extra]
    declared = set()
    for requirement in requirements:
        name, extras = _dist_name(requirement)
        declared.add(name)
        try:  # the servers extra is not installed by make setup: its own requirements are unknown then
            pulled = (importlib.metadata.requires(name) or []) if extras else []
        except importlib.metadata.PackageNotFoundError:
            pulled = []
        for line in pulled:
            if any(re.search(rf"extra\s*==\s*['\"]{e}['\"]", line) for e in extras):
                declared.add(_dist_name(line)[0])
    return declared


def _imported_top_level_modules(folder: Path) -> set[str]:
    names = set()
    for path in folder.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names


def test_every_third_party_import_of_the_package_and_tests_is_declared():
    """A fresh venv gets only what pyproject declares (tests/test_integrator.py once imported scipy
    without declaring it). Scans the package, the committed modules and the tests; bench/ has its
    own extra.
    """
    local = {"ntrailer_sym", *(p.stem for p in (ROOT / "tests").glob("*.py"))}
    imported = set()
    for folder in ("ntrailer_sym", "tests", "generated"):
        imported |= _imported_top_level_modules(ROOT / folder)
    third_party = sorted(imported - set(sys.stdlib_module_names) - local)
    assert {"numpy", "sympy", "numba", "scipy"} <= set(third_party)
    providers = importlib.metadata.packages_distributions()
    declared = _declared_distributions()
    missing = {}
    for module in third_party:
        # not installed (the servers extra outside make test-servers): a distribution of the module's name
        dists = {_dist_name(d)[0] for d in providers.get(module, [])} or {_dist_name(module)[0]}
        if not dists & declared:
            missing[module] = sorted(dists) or "not installed"
    assert not missing, f"imported but not declared in pyproject.toml: {missing}"


# ----------------------------------------------------------------------------- loader order
@pytest.fixture()
def clean_env(monkeypatch, tmp_path):
    monkeypatch.delenv(resources.GENERATED_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg-cache"))
    return tmp_path


def test_search_order_in_a_source_checkout(clean_env, monkeypatch):
    cache = clean_env / "xdg-cache" / "ntrailer_sym" / "generated"
    assert resources.user_cache_dir() == cache
    assert kernels.search_path() == [ROOT / "generated", cache]
    assert kernels.default_gen_dir() == ROOT / "generated"  # ntrailer gen keeps the project's layout
    override = clean_env / "mine"
    monkeypatch.setenv(resources.GENERATED_ENV, str(override))
    assert kernels.search_path() == [override, ROOT / "generated"]
    assert kernels.on_demand_dir() == override and kernels.default_gen_dir() == override


def test_installed_package_modules_are_copied_to_the_cache_and_never_written(clean_env, monkeypatch):
    """Outside a checkout a shipped module is imported from a copy in the cache (numba writes
    __pycache__ beside the imported file); the installed copy is not touched."""
    packaged = clean_env / "site" / "ntrailer_sym" / "generated"
    packaged.mkdir(parents=True)
    for source in COMMITTED:
        shutil.copy(source, packaged / source.name)
    before = sorted(p.name for p in packaged.iterdir())
    monkeypatch.setattr(resources, "source_root", lambda: None)
    monkeypatch.setattr(resources, "shipped_generated_dir", lambda: packaged)
    assert kernels.default_gen_dir() == resources.user_cache_dir()
    for variant in regenerate.bundled_variants():  # every kind: one train, moving obstacles, several trains
        path = kernels.resolve(variant, generate_missing=False, quiet=True)
        source = ROOT / "generated" / path.name
        assert path == resources.user_cache_dir() / source.name
        assert path.read_bytes() == source.read_bytes()
    assert sorted(p.name for p in packaged.iterdir()) == before


def test_stale_and_missing_modules_are_not_used(clean_env, monkeypatch):
    override = clean_env / "mine"
    override.mkdir()
    monkeypatch.setenv(resources.GENERATED_ENV, str(override))
    for variant in regenerate.bundled_variants():
        source = kernels.resolve(variant, generate_missing=False)
        assert source == ROOT / "generated" / source.name
        current = re.search(r"generator source hash (\w+)", source.read_text()).group(1)
        (override / source.name).write_text(source.read_text().replace(current, "0" * len(current), 1))
        # a stale module in the first folder is skipped for the current one shipped with the project
        assert kernels.resolve(variant, generate_missing=False) == source
        with pytest.raises(kernels.KernelError, match="no current kernels"):
            kernels.resolve(variant, override, generate_missing=False)
    with pytest.raises(kernels.KernelError, match=r"no kernels for n=0, q=0, m=0.*ntrailer gen --n 0"):
        kernels.resolve(Variant.single(0, 0, 0), generate_missing=False)
    with pytest.raises(kernels.KernelError, match=r"no kernels for trains n=0,1, q=0, m=0.*moving.*"
                                                   r"ntrailer gen --trains 0,1 --q 0 --m 0 --mdt exact --moving"):
        kernels.resolve(Variant((0, 1), 0, 0, timed=True), generate_missing=False)


def test_unwritable_cache_is_a_one_line_kernel_error(clean_env, monkeypatch):
    blocker = clean_env / "a-file"
    blocker.write_text("")
    monkeypatch.setenv(resources.GENERATED_ENV, str(blocker / "sub"))
    with pytest.raises(kernels.KernelError, match=f"cannot write kernels into .*{resources.GENERATED_ENV}"):
        kernels.resolve(Variant.single(0, 0, 0), quiet=True)


def test_modules_are_written_through_temporary_files_unique_to_each_writer(tmp_path, monkeypatch):
    """Two writers of the same module never share a temporary file (a fixed ``X.py.tmp`` name made
    two processes generating the same shape clash): each writes its own, renamed into place whole."""
    import threading

    target = tmp_path / "lbcs_n0_q0_m0_exact.py"
    fixed = tmp_path / "lbcs_n0_q0_m0_exact.py.tmp"
    fixed.write_text("another writer's half-written file")
    seen: list[str] = []
    real_replace = os.replace

    def spy(src, dst):  # noqa: ANN001
        seen.append(str(src))
        real_replace(src, dst)

    payloads = [f"# writer {k}\n".encode() * 2000 for k in range(8)]
    monkeypatch.setattr(os, "replace", spy)
    threads = [threading.Thread(target=resources.write_atomic, args=(target, data)) for data in payloads]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    monkeypatch.undo()
    assert len(set(seen)) == len(payloads) and str(fixed) not in seen
    assert target.read_bytes() in payloads  # one whole module, never a mix
    assert fixed.read_text() == "another writer's half-written file"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([target.name, fixed.name])


def test_scenarios_command_lists_and_copies_without_overwriting(tmp_path, capsys):
    from ntrailer_sym import cli

    assert cli.main(["scenarios"]) == 0
    listing = capsys.readouterr().out.splitlines()
    assert Path(listing[0]) == resources.scenarios_dir() == ROOT / "scenarios"
    bundled = sorted(p.relative_to(ROOT / "scenarios").as_posix() for p in (ROOT / "scenarios").rglob("*")
                     if p.suffix in cli.BUNDLED_SUFFIXES)
    assert sorted(line.strip() for line in listing[1:]) == bundled
    dest = tmp_path / "copies"
    assert cli.main(["scenarios", "--copy", str(dest)]) == 0
    for rel in bundled:
        assert (dest / rel).read_bytes() == (ROOT / "scenarios" / rel).read_bytes()
    (dest / bundled[0]).write_text("mine")
    capsys.readouterr()
    assert cli.main(["scenarios", "--copy", str(dest)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exists; nothing copied" in err
    assert (dest / bundled[0]).read_text() == "mine"


# ----------------------------------------------------------------------------- the wheel
@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """A wheel built (offline, with this interpreter's setuptools) from a copy of the project files."""
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc", "*.tmp")
    for name in ("ntrailer_sym", "generated", "scenarios"):
        shutil.copytree(ROOT / name, src / name, ignore=ignore)
    dist = tmp_path_factory.mktemp("dist")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
                           "-q", "-w", str(dist), str(src)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (path,) = dist.glob("ntrailer_sym-*.whl")
    return path


def test_wheel_ships_modules_and_scenarios_inside_the_package(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {name.split("/")[0] for name in names}
    assert tops == {"ntrailer_sym", next(t for t in tops if t.endswith(".dist-info"))}, tops
    assert not any(name.startswith("generated/") for name in names)
    for module in COMMITTED:
        assert f"ntrailer_sym/generated/{module.name}" in names
    for scenario in sorted(p for p in (ROOT / "scenarios").rglob("*") if p.suffix in (".toml", ".svg", ".map",
                                                                                      ".geojson")):
        assert f"ntrailer_sym/scenarios/{scenario.relative_to(ROOT / 'scenarios').as_posix()}" in names
    for source in sorted((ROOT / "ntrailer_sym").rglob("*.py")):  # every subpackage (e.g. scenario/) is listed
        assert f"ntrailer_sym/{source.relative_to(ROOT / 'ntrailer_sym').as_posix()}" in names, source


def _snapshot(root: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(root)): (p.lstat().st_size, p.lstat().st_mtime_ns) for p in root.rglob("*")}


def _chmod_tree(root: Path, writable: bool) -> None:
    for path in [root, *root.rglob("*")]:
        if path.is_symlink():
            continue
        mode = path.stat().st_mode
        write = stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH
        path.chmod(mode | stat.S_IWUSR if writable else mode & ~write)


def test_read_only_wheel_install_runs_a_bundled_scenario_from_another_folder(wheel, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    python = venv / "bin" / "python"
    # without PYTHONPATH: a checkout on it (with its .egg-info) would make pip think the wheel installed
    clean = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index",
                           "-q", str(wheel)], capture_output=True, text=True, timeout=300, env=clean)
    assert proc.returncode == 0, proc.stderr[-3000:]
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    assert not (site / "generated").exists()
    # dependencies (numba, sympy, ...) from this interpreter; .pth lines are not processed as site
    # folders, so an editable ntrailer_sym of this interpreter is not picked up
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    # and the folders they come from when this interpreter's own environment shares them (a .pth)
    deps |= {p for p in sys.path if p.endswith("site-packages") and Path(p, "numpy").is_dir()}
    (site / "_test_deps.pth").write_text("\n".join(sorted(deps)) + "\n")

    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", resources.GENERATED_ENV)}
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")
    before = _snapshot(venv)
    _chmod_tree(venv, writable=False)
    try:
        where = subprocess.run([str(python), "-c", "import ntrailer_sym; print(ntrailer_sym.__file__)"],
                               capture_output=True, text=True, env=env, cwd=work, timeout=60)
        assert Path(where.stdout.strip()).is_relative_to(site), where
        ntrailer = str(venv / "bin" / "ntrailer")
        listed = subprocess.run([ntrailer, "scenarios", "--copy", "scenarios"], capture_output=True, text=True,
                                env=env, cwd=work, timeout=60)
        assert listed.returncode == 0, listed.stderr
        run = subprocess.run([ntrailer, "run", "scenarios/scenario1.toml", "--out", "out", "--t-final", "1.0"],
                             capture_output=True, text=True, env=env, cwd=work, timeout=600)
        # every shipped module (one train, moving obstacles, several trains) is found, none generated
        found = subprocess.run([str(python), "-c", _FIND_SHIPPED], capture_output=True, text=True, env=env, cwd=work,
                               timeout=300)
    finally:
        _chmod_tree(venv, writable=True)
    assert run.returncode == 0, run.stderr[-3000:]
    line = run.stdout.strip().splitlines()[-1]
    assert line.startswith("scenario1: timeout at t=1.00 s"), line
    summary = json.loads((work / "out" / "summary.json").read_text())
    assert summary["outcome"] == "timeout" and summary["time"] == pytest.approx(1.0)
    assert _snapshot(venv) == before, "the run wrote into the installation"
    cached = tmp_path / "cache" / "ntrailer_sym" / "generated"
    module = "lbcs_n4_q8_m4_exact.py"  # Scenario 1's shape
    assert (cached / module).read_bytes() == (ROOT / "generated" / module).read_bytes()
    assert list((cached / "__pycache__").glob("*.nbi")), "numba's cache is not beside the module"
    assert found.returncode == 0 and not found.stderr, found.stderr[-3000:]
    names = found.stdout.split()
    assert sorted(names) == sorted(p.name for p in COMMITTED)
    assert any(name.endswith("_moving.py") for name in names) and any("_trains_" in name for name in names)
    for name in names:
        assert (cached / name).read_bytes() == (ROOT / "generated" / name).read_bytes()


_FIND_SHIPPED = """
from ntrailer_sym import kernels, regenerate
for variant in regenerate.bundled_variants():
    print(kernels.resolve(variant, generate_missing=False).name)
"""
