"""Shared helpers for the benchmarks: machine description, timing, scenarios, test states.

Nothing here is timed itself.  The benchmark scripts import this module from ``bench/``
(run as ``python3 bench/run_all.py``), so the project root is put on ``sys.path`` here.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import re
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BENCH = Path(__file__).resolve().parent
# The package and scenarios the benchmark runs: the work tree, or the snapshot of it that
# run_all.py takes at the start (NTRAILER_BENCH_SRC), so edits made while it runs cannot mix
# two versions of the generator into one report.
SRC = Path(os.environ.get("NTRAILER_BENCH_SRC", ROOT))
if str(SRC) not in sys.path:
    sys.path.insert(0, str(SRC))


def snapshot_source(directory: Path) -> Path:
    """Copy ntrailer_sym/ and scenarios/ into ``directory`` and run everything from there."""
    global SRC
    import shutil
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc")
    for name in ("ntrailer_sym", "scenarios"):
        shutil.copytree(ROOT / name, directory / name, ignore=ignore)
    if "ntrailer_sym" in sys.modules:
        raise RuntimeError("snapshot_source must run before ntrailer_sym is imported")
    if str(SRC) in sys.path:
        sys.path.remove(str(SRC))
    SRC = directory
    sys.path.insert(0, str(SRC))
    os.environ["NTRAILER_BENCH_SRC"] = str(SRC)
    return SRC


def scenario_file(name: str) -> Path:
    return SRC / "scenarios" / name

import numpy as np  # noqa: E402

RTOL = 1e-9  # cross-implementation agreement required before anything is timed
# Kernels the benchmark uses live in a folder of its own (regenerated when the generator
# changes), so a benchmark run never writes into the project's generated/.
KERNEL_DIR = Path(os.environ.get("NTRAILER_BENCH_KERNELS", Path("/tmp") / "ntrailer_bench_kernels"))


def load_kernels(n: int, q: int, m: int, mdt: str = "exact"):  # noqa: ANN201
    from ntrailer_sym import kernels
    return kernels.load(n, q, m, mdt, directory=KERNEL_DIR, quiet=True)


def refresh_kernels(shapes: list[tuple[int, int, int]], mdt: str = "exact") -> None:
    """Regenerate the benchmark's modules from the source in use (rewritten only if the text differs).

    The generated file's hash line alone is not enough: ``generator_hash`` hashes the files on
    disk, so a module generated while the generator was being edited can carry the new hash
    with the old code.
    """
    from ntrailer_sym import codegen
    from ntrailer_sym.variant import Variant
    for n, q, m in shapes:
        codegen.write_module(Variant.single(n, q, m, mdt), KERNEL_DIR)


# ----------------------------------------------------------------------------- environment
def subprocess_env(**extra: str) -> dict[str, str]:
    """Environment for child processes: the project importable, nothing else changed."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(SRC) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["NTRAILER_BENCH_SRC"] = str(SRC)
    env.update(extra)
    return env


def loadavg() -> str:
    try:
        one, five, fifteen = os.getloadavg()
    except OSError:
        return "n/a"
    return f"{one:.2f} / {five:.2f} / {fifteen:.2f}"


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _mem_gib() -> str:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                return f"{int(line.split()[1]) / 2**20:.0f} GiB"
    except OSError:
        pass
    return "?"


def _version(module: str) -> str:
    try:
        mod = __import__(module)
        return getattr(mod, "__version__", "?")
    except Exception:  # noqa: BLE001 - optional packages
        return "not installed"


def git_revision() -> str:
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                             text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return rev + (" + uncommitted changes" if dirty else "") if rev else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def machine_description() -> dict[str, str]:
    return {
        "cpu": _cpu_model(),
        "cores": str(os.cpu_count()),
        "memory": _mem_gib(),
        "os": f"{platform.system()} {platform.release()} ({platform.machine()})",
        "python": platform.python_version(),
        "numpy": _version("numpy"),
        "numba": _version("numba"),
        "sympy": _version("sympy"),
        "jax": _version("jax"),
        "casadi": _version("casadi"),
        "revision": git_revision(),
        "generator hash": _generator_hash(),
    }


def _generator_hash() -> str:
    try:
        from ntrailer_sym import codegen
        return codegen.generator_hash()
    except Exception as err:  # noqa: BLE001
        return f"unknown ({type(err).__name__})"


def now_utc() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")


# ----------------------------------------------------------------------------- timing
def median(values: list[float]) -> float:
    return float(statistics.median(values)) if values else float("nan")


def time_call(fn, repeats: int, *, warmup: int = 1) -> list[float]:  # noqa: ANN001
    """Wall times (s) of ``repeats`` calls of ``fn()`` after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def _last_json(stdout: str) -> dict:
    lines = [line for line in stdout.splitlines() if line.strip()]
    if lines and lines[-1].lstrip().startswith("{"):
        return json.loads(lines[-1])
    return {"stdout": stdout[-2000:]}


def run_python(code: str, *, timeout: float, args: list[str] | None = None, cwd: Path | None = None,
               env: dict | None = None) -> dict:
    """Run ``code`` in a fresh interpreter; it must print one JSON object on its last stdout line.

    Returns that object plus ``wall`` (s, the whole child process including interpreter start
    and imports) or ``{"timeout": True, "wall": timeout}``.
    """
    t0 = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, "-c", code, *(args or [])], cwd=cwd or SRC, env=env or subprocess_env(),
                              capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"timeout": True, "wall": timeout}
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"child failed (rc {proc.returncode}):\n{proc.stderr[-4000:]}")
    result = _last_json(proc.stdout)
    result["wall"] = wall
    return result


def run_script(args: list[str], *, timeout: float, env: dict | None = None) -> dict:
    """Like ``run_python`` for a script file with arguments."""
    t0 = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, *args], cwd=SRC, env=env or subprocess_env(),
                              capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"timeout": True, "wall": timeout}
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{args[0]} failed (rc {proc.returncode}):\n{proc.stderr[-4000:]}")
    result = _last_json(proc.stdout)
    result["wall"] = wall
    return result


# ----------------------------------------------------------------------------- comparisons
def rel_error(a, b) -> float:  # noqa: ANN001
    """Norm-wise relative difference max|a-b| / max|b| (per vector), the largest over rows."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    b = np.atleast_2d(np.asarray(b, dtype=float))
    if a.shape != b.shape:
        raise ValueError(f"shape mismatch {a.shape} vs {b.shape}")
    err = 0.0
    for ra, rb in zip(a, b):
        if not (np.all(np.isfinite(ra)) and np.all(np.isfinite(rb))):
            return float("inf")
        scale = max(float(np.max(np.abs(rb))), 1e-300)
        err = max(err, float(np.max(np.abs(ra - rb))) / scale)
    return err


# ----------------------------------------------------------------------------- scenarios
@dataclass(frozen=True)
class Case:
    """A benchmark shape: where its parameters come from, the vector itself and test states."""

    label: str
    n: int
    q: int
    m: int
    origin: str  # the scenario file, or a note that it is synthetic
    params: np.ndarray
    x0: np.ndarray
    target: tuple[float, float]
    target_radius: float
    states: np.ndarray  # admissible states (rows) along a guarded trajectory, v and omega nonzero
    start: np.ndarray  # start state of the fixed-step timing runs (one of ``states``)

    @property
    def shape(self) -> tuple[int, int, int]:
        return (self.n, self.q, self.m)


def scenario1():
    from ntrailer_sym import scenario
    return scenario.load(scenario_file("scenario1.toml"))


def _synthetic_scenario3_data() -> dict:
    """A plausible n=12, q=6, m=5 problem (used when scenarios/scenario3.toml does not exist).

    Table 1 geometry and weights, 12 trailers of length 4, a larger workspace so the
    straight 60 m train fits, six ellipses and five segments away from the start.
    """
    n = 12
    ellipses = [((0.0, 20.0), (3.0, 2.0)), ((30.0, 0.0), (3.0, 2.0)), ((-30.0, 10.0), (3.0, 2.0)),
                ((20.0, -30.0), (3.0, 2.0)), ((-20.0, -35.0), (3.0, 2.0)), ((45.0, 30.0), (3.0, 2.0))]
    lines = [((-50.0, -5.0), (-35.0, -5.0)), ((35.0, -45.0), (35.0, -30.0)), ((-5.0, 35.0), (15.0, 35.0)),
             ((-70.0, 30.0), (-55.0, 40.0)), ((55.0, -10.0), (65.0, 5.0))]
    return {
        "name": "scenario3-shape (synthetic)",
        "mdt": "exact",
        "robot": {"trailers": n, "tractor_length": 5.0, "trailer_lengths": 4.0, "width": 3.0,
                  "clearance_length": 0.3, "clearance_width": 0.2},
        "start": {"position": [10.0, 55.0], "angles_deg": [0.0] * (n + 1), "v": 0.0, "omega": 0.0},
        "target": {"position": [-40.0, -50.0], "radius": 1.0},
        "limits": {"v_max": 5.0, "phi_max_deg": 70.0, "theta_max_deg": 80.0},
        "workspace": {"eta1": 80.0, "eta2": 80.0},
        "ellipses": [{"centre": list(c), "semi_axes": list(a)} for c, a in ellipses],
        "lines": [{"from": list(a), "to": list(b)} for a, b in lines],
        "control": {"alpha": 0.01, "xi": 0.01, "xi_star": 0.01, "varsigma": 0.01, "varsigma_star": 0.01,
                    "chi": 0.1, "chi_star": 0.1},
        "convergence": {"delta1": 10.0, "delta2": 10.0},
        "integration": {"dt": 0.01, "t_final": 400.0, "record_every": 10, "dt_min": 1e-7},
    }


def scenario3():
    """(Scenario, origin note) for the Scenario 3 shape n=12, q=6, m=5."""
    from ntrailer_sym import scenario
    path = scenario_file("scenario3.toml")
    if path.exists():
        sc = scenario.load(path)
        if (sc.shape.n, sc.shape.q, sc.shape.m) == (12, 6, 5):
            return sc, "scenarios/scenario3.toml"
        note = (f"scenarios/scenario3.toml has shape n={sc.shape.n}, q={sc.shape.q}, m={sc.shape.m}, "
                "not 12/6/5, so a synthetic n=12, q=6, m=5 problem (bench/common.py) is used")
    else:
        note = "synthetic n=12, q=6, m=5 problem in bench/common.py (scenarios/scenario3.toml does not exist yet)"
    return scenario.parse(_synthetic_scenario3_data(), "bench/common.py:scenario3-shape"), note


def make_case(label: str, sc, origin: str, *, states: int = 8, t_probe: float = 20.0) -> Case:  # noqa: ANN001
    """Parameters, start and ``states`` test states from a short guarded run of the generated kernels."""
    from ntrailer_sym import integrate
    shape = sc.shape
    mod = load_kernels(shape.n, shape.q, shape.m, sc.mdt)
    opts = replace(sc.integration, t_final=t_probe, record_every=5)
    traj = integrate.integrate(mod, sc.initial_state(), sc.params(), target=sc.target,
                               target_radius=sc.target_radius, options=opts)
    xs = traj.x[1:]
    moving = xs[(np.abs(xs[:, -2]) > 1e-3) & (np.abs(xs[:, -1]) > 1e-4)]
    if len(moving) < states:
        raise RuntimeError(f"{label}: only {len(moving)} moving states in the first {t_probe} s")
    pick = moving[np.linspace(0, len(moving) - 1, states).round().astype(int)]
    return Case(label, shape.n, shape.q, shape.m, origin, sc.params(), sc.initial_state(),
                tuple(sc.target), sc.target_radius, pick, pick[len(pick) // 2].copy())


def cases(first_only: bool = False) -> list[Case]:
    """The Scenario 1 shape and (unless ``first_only``) the Scenario 3 shape."""
    out = [make_case("Scenario 1 shape (n=4, q=8, m=4)", scenario1(), "scenarios/scenario1.toml")]
    if not first_only:
        s3, note3 = scenario3()
        out.append(make_case("Scenario 3 shape (n=12, q=6, m=5)", s3, note3))
    return out


# ----------------------------------------------------------------------------- generated kernels
_FIXED_RK4 = {}


def fixed_rk4(mod):  # noqa: ANN001, ANN201
    """Plain fixed-step RK4 over the generated ``_rhs`` (no guards): comparable to JAX/CasADi loops.

    Compiled once per module; returns run(x0, p, dt, nsteps) -> final state.
    """
    key = id(mod)
    if key in _FIXED_RK4:
        return _FIXED_RK4[key]
    from numba import njit
    rhs = mod._rhs
    work_size = mod.WORK_SIZE

    @njit(cache=False, nogil=True, error_model="numpy")
    def run(x0, p, dt, nsteps):
        nx = x0.shape[0]
        x = x0.copy()
        xs = np.empty(nx)
        k1 = np.empty(nx)
        k2 = np.empty(nx)
        k3 = np.empty(nx)
        k4 = np.empty(nx)
        grad = np.empty(nx)
        work = np.empty(work_size)
        nobar = np.empty(0)
        for _ in range(nsteps):
            rhs(x, p, grad, work, k1, nobar)
            for i in range(nx):
                xs[i] = x[i] + 0.5 * dt * k1[i]
            rhs(xs, p, grad, work, k2, nobar)
            for i in range(nx):
                xs[i] = x[i] + 0.5 * dt * k2[i]
            rhs(xs, p, grad, work, k3, nobar)
            for i in range(nx):
                xs[i] = x[i] + dt * k3[i]
            rhs(xs, p, grad, work, k4, nobar)
            for i in range(nx):
                x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        return x

    _FIXED_RK4[key] = run
    return run


def numpy_rk4(rhs, x0: np.ndarray, dt: float, nsteps: int) -> np.ndarray:  # noqa: ANN001
    """Fixed-step RK4 in Python over a NumPy rhs (for lambdify)."""
    x = np.array(x0, dtype=float)
    for _ in range(nsteps):
        k1 = rhs(x)
        k2 = rhs(x + 0.5 * dt * k1)
        k3 = rhs(x + 0.5 * dt * k2)
        k4 = rhs(x + dt * k3)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def fmt_s(seconds: float) -> str:
    if seconds is None or (isinstance(seconds, float) and math.isnan(seconds)):
        return "n/a"
    if seconds >= 100:
        return f"{seconds:.0f} s"
    if seconds >= 1:
        return f"{seconds:.2f} s"
    if seconds >= 1e-3:
        return f"{seconds * 1e3:.1f} ms"
    return f"{seconds * 1e6:.1f} us"


def fmt_us(seconds: float) -> str:
    us = seconds * 1e6
    if us >= 1e5:
        return f"{us / 1e3:,.0f} ms"
    if us >= 100:
        return f"{us:,.0f} us"
    return f"{us:.2f} us"


def layout_offset(shape, name: str) -> int:  # noqa: ANN001
    from ntrailer_sym import layout
    return layout.field(shape, name).offset



# ----------------------------------------------------------------------------- BENCHMARKS.md
def split_sections(text: str) -> tuple[str, list[tuple[str, str]]]:
    """Markdown -> (preamble before the first ``## `` heading, [(heading line, section text)])."""
    parts = re.split(r"(?m)^(?=## )", text)
    preamble, sections = parts[0], []
    for part in parts[1:]:
        sections.append((part.split("\n", 1)[0].rstrip(), part))
    return preamble, sections


def merge_sections(old: str, new: str, owned: Callable[[str], bool], *, own_preamble: bool) -> str:
    """``old`` with the sections of ``new`` written in: a section whose heading ``owned`` claims
    is dropped from old unless new has it (then it is replaced in place); a section old lacks goes
    right after the section before it in new (at the end if that one is not in the file); every
    other section of old (hand-kept, or written by another script) stays as it is, where it is.
    The preamble is new's if ``own_preamble``, else old's."""
    old_pre, old_sections = split_sections(old)
    new_pre, new_sections = split_sections(new)
    fresh = dict(new_sections)
    out: list[tuple[str, str]] = []
    for heading, body in old_sections:
        if not owned(heading):
            out.append((heading, body))
        elif heading in fresh and all(heading != h for h, _ in out):
            out.append((heading, fresh[heading]))
    previous = None
    for heading, body in new_sections:
        placed = [h for h, _ in out]
        if heading not in placed:
            at = placed.index(previous) + 1 if previous in placed else len(out)
            out.insert(at, (heading, body))
        previous = heading
    pieces = [new_pre if own_preamble else old_pre, *(body for _, body in out)]
    return "\n\n".join(p.rstrip("\n") for p in pieces if p.strip()) + "\n"
