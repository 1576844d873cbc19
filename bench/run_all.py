"""``make bench``: every benchmark of the project, written to BENCHMARKS.md.

Only the preamble and the sections this script writes (``GENERATED``) are replaced: the other
sections of BENCHMARKS.md are written by the other scripts ``make bench`` runs (sweeps, tune,
maps, compile levers, batches, escape) and are kept in place.

    python3 bench/run_all.py            # full run (about 15-20 min on 2 cores) -> BENCHMARKS.md
    python3 bench/run_all.py --quick    # reduced sizes and repeats (< ~2 min) -> bench/BENCHMARKS.quick.md

Sections (each can be chosen with --only):
  gen     generation time vs n (q=6, m=5), op counts, module size; the naive route for comparison
  numba   cold compile and cached load of the kernels, in fresh processes
  step    time per RK4 step: generated (guarded and plain) vs SymPy lambdify, JAX and CasADi
  sweep   sweep throughput on 1 and 2 cores

JAX and CasADi come from the optional ``bench`` extra (pip install -e '.[bench]'); when
one is missing its rows say so and the rest still runs.  Raw results go to
bench/last_run.json (or the --json path).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402
import numpy as np  # noqa: E402

SECTIONS = ("gen", "numba", "step", "sweep")
GEN_SIZES = (1, 2, 4, 8, 12, 24, 50)
GEN_Q, GEN_M = 6, 5
NAIVE_SIZES = ((0, 1, 1), (1, 1, 1), (2, 1, 1), (4, 8, 4))
NAIVE_LIMIT, NAIVE_BUDGET = 180.0, 330.0  # per shape, and for the whole naive section (s)
GUARDED_T = 120.0  # simulated seconds of the timed guarded runs (12000 steps at dt = 0.01)
DT = 0.001  # fixed-step timing runs: small enough that plain RK4 stays inside the domain


def log(msg: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# ============================================================================ 1. generation
_GEN_CHILD = r"""
import json, re, sys, time
from pathlib import Path
t_start = time.perf_counter()
import sympy as sp
from sympy.printing.codeprinter import CodePrinter
from ntrailer_sym import codegen
from ntrailer_sym.variant import Variant
t_import = time.perf_counter() - t_start
acc = {}
stack = []
def timed(key, fn):
    def wrapper(*a, **k):
        nested = key in stack
        stack.append(key)
        t0 = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            dt = time.perf_counter() - t0
            stack.pop()
            if not nested:
                acc[key] = acc.get(key, 0.0) + dt
                if key == "print":
                    for outer in set(stack):
                        acc["print@" + outer] = acc.get("print@" + outer, 0.0) + dt
    return wrapper
CodePrinter.doprint = timed("print", CodePrinter.doprint)
hooked = [name for name in ("term_kernels", "_state_code") if hasattr(codegen, name)]
for name in hooked:
    setattr(codegen, name, timed(name, getattr(codegen, name)))
n, q, m, out = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), Path(sys.argv[4])
t0 = time.perf_counter()
gm = codegen.generate(Variant.single(n, q, m))
t1 = time.perf_counter()
out.mkdir(parents=True, exist_ok=True)
(out / (gm.name + ".py")).write_text(gm.source)
t2 = time.perf_counter()
def part(name):
    if name not in hooked:
        return None
    return acc.get(name, 0.0) - acc.get("print@" + name, 0.0)
m_eval = re.search(r"one evaluation[^:\n]*: (\d+)", gm.source)
m_step = re.search(r"one RK4 step[^:\n]*: (\d+)", gm.source)
print(json.dumps({"import_s": t_import, "generate_s": t1 - t0, "write_s": t2 - t1,
                  "print_s": acc.get("print", 0.0), "term_kernels_s": part("term_kernels"),
                  "state_code_s": part("_state_code"),
                  "ops": {k: int(v) for k, v in gm.op_counts.items()},
                  "ops_eval": int(m_eval.group(1)) if m_eval else None,
                  "ops_step": int(m_step.group(1)) if m_step else None,
                  "bytes": len(gm.source.encode()), "lines": gm.source.count("\n")}))
"""


def bench_gen(quick: bool) -> dict:
    sizes = (1, 4, 12) if quick else GEN_SIZES
    repeats = 1 if quick else 3
    rows = []
    for n in sizes:
        walls, details = [], []
        for _ in range(repeats):
            with tempfile.TemporaryDirectory(prefix="ntrailer_bench_gen_") as tmp:
                # `make gen N=n` is `ntrailer gen --n n --q 6 --m 5`: the same entry point, timed whole
                r = common.run_script(["-m", "ntrailer_sym.cli", "gen", "--n", str(n), "--q", str(GEN_Q),
                                       "--m", str(GEN_M), "--out", tmp], timeout=900)
                walls.append(r["wall"])
            with tempfile.TemporaryDirectory(prefix="ntrailer_bench_gen_") as tmp:
                details.append(common.run_python(_GEN_CHILD, args=[str(n), str(GEN_Q), str(GEN_M), tmp],
                                                 timeout=900))
        med = {k: common.median([d[k] for d in details]) for k in
               ("import_s", "generate_s", "write_s", "print_s")}
        for k in ("term_kernels_s", "state_code_s"):
            vals = [d[k] for d in details if d.get(k) is not None]
            med[k] = common.median(vals) if vals else None
        d0 = details[0]
        rows.append({"n": n, "wall": common.median(walls), "walls": walls, **med, "ops": d0["ops"],
                     "ops_eval": d0["ops_eval"], "ops_step": d0["ops_step"], "bytes": d0["bytes"],
                     "lines": d0["lines"]})
        log(f"gen n={n}: make-gen wall {common.median(walls):.2f} s, generate {med['generate_s']:.2f} s")
    prof = common.run_python(_PROFILE_CHILD, args=[str(sizes[-1]), str(GEN_Q), str(GEN_M)], timeout=900)
    return {"rows": rows, "repeats": repeats, "load": common.loadavg(), "profile": prof}


_PROFILE_CHILD = r"""
import cProfile, json, linecache, pstats, sys
from ntrailer_sym import codegen
from ntrailer_sym.variant import Variant
n, q, m = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
pr = cProfile.Profile()
pr.enable()
codegen.generate(Variant.single(n, q, m))
pr.disable()
st = pstats.Stats(pr)
total = max(ct for (_, _, name), (_, _, _, ct, _) in st.stats.items() if name == "generate")
rows = []
for (fn, line, name), (cc, nc, tt, ct, callers) in st.stats.items():
    if ("ntrailer_sym/codegen/" in fn or "ntrailer_sym/symbolic/" in fn) and name != "generate":
        rows.append({"file": fn.rsplit("/", 1)[-1], "line": line, "function": name, "cumtime": ct,
                     "share": ct / total, "calls": nc, "source": linecache.getline(fn, line).strip()[:140]})
rows.sort(key=lambda r: -r["cumtime"])
print(json.dumps({"n": n, "total": total, "rows": rows[:8]}))
"""


def _run_naive(n: int, q: int, m: int, timeout: float) -> dict:
    """The naive route in a child process; on timeout, report the last phase it finished."""
    cmd = [sys.executable, str(common.BENCH / "naive.py"), "--n", str(n), "--q", str(q), "--m", str(m)]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=common.SRC, env=common.subprocess_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=timeout)
        timed_out = False
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        timed_out = True
    wall = time.perf_counter() - t0
    phases = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    if not timed_out and proc.returncode != 0:
        raise RuntimeError(f"naive n={n} q={q} m={m} failed:\n{err[-3000:]}")
    last = phases[-1] if phases else {}
    return {"n": n, "q": q, "m": m, "timeout": timed_out, "limit": timeout, "wall": wall, **last}


_GEN_SMALL_CHILD = r"""
import json, sys, time
from ntrailer_sym import codegen
from ntrailer_sym.variant import Variant
t0 = time.perf_counter()
gm = codegen.generate(Variant.single(N, Q, M))
import re
m_eval = re.search(r"one evaluation[^:\n]*: (\d+)", gm.source)
print(json.dumps({"generate_s": time.perf_counter() - t0, "ops_eval": int(m_eval.group(1)) if m_eval else None}))
"""


def bench_naive(quick: bool) -> dict:
    timeout = 15.0 if quick else NAIVE_LIMIT
    budget = 15.0 if quick else NAIVE_BUDGET
    sizes = NAIVE_SIZES[:1] if quick else NAIVE_SIZES
    rows = []
    failed_at = None
    t_start = time.perf_counter()
    for n, q, m in sizes:
        if failed_at is not None and n >= failed_at[0] and q >= failed_at[1] and m >= failed_at[2]:
            rows.append({"n": n, "q": q, "m": m, "skipped": True, "limit": timeout})
            continue
        # the last shapes get what is left of the section's budget (at least a minute)
        limit = min(timeout, max(60.0 if not quick else timeout, budget - (time.perf_counter() - t_start)))
        r = _run_naive(n, q, m, limit)
        code = _GEN_SMALL_CHILD.replace("N, Q, M", f"{n}, {q}, {m}")
        r["structured"] = common.run_python(code, timeout=600)
        rows.append(r)
        log(f"naive n={n} q={q} m={m}: " + (f"did not finish in {limit:.0f} s" if r["timeout"]
                                              else f"{r['total_s']:.1f} s"))
        if r["timeout"]:
            failed_at = (n, q, m)
    return {"rows": rows, "timeout": timeout, "budget": budget, "load": common.loadavg()}


# ============================================================================ 2. numba
_COMPILE_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import numpy as np
from pathlib import Path
from ntrailer_sym import kernels, integrate
t_import_pkg = time.perf_counter() - t0
d = np.load(DATA)
t1 = time.perf_counter()
mod = kernels.load(N, Q, M, "exact", directory=Path(DIR), generate_missing=False, quiet=True)
t_import_mod = time.perf_counter() - t1
x, p = d["x"], d["p"]
t2 = time.perf_counter()
mod.evaluate(x, p)
t_eval = time.perf_counter() - t2
opts = integrate.IntegrationOptions(dt=0.01, t_final=0.05, record_every=1)
t3 = time.perf_counter()
integrate.integrate(mod, x, p, target=(float(d["target"][0]), float(d["target"][1])), target_radius=1.0, options=opts)
t_int = time.perf_counter() - t3
print(json.dumps({"import_pkg_s": t_import_pkg, "import_module_s": t_import_mod, "evaluate_s": t_eval,
                  "integrate_s": t_int, "first_calls_s": t_eval + t_int, "inside_s": time.perf_counter() - t0}))
"""


def bench_numba(cases: list[common.Case], quick: bool) -> dict:
    from ntrailer_sym import codegen
    from ntrailer_sym.variant import Variant
    cold_repeats, warm_repeats = (1, 1) if quick else (3, 5)
    rows = []
    for case in (cases[:1] if quick else cases):
        cold, warm = [], []
        with tempfile.TemporaryDirectory(prefix="ntrailer_bench_numba_") as tmp:
            data = Path(tmp) / "data.npz"
            np.savez(data, x=case.x0, p=case.params, target=np.array(case.target))
            for rep in range(cold_repeats):
                d = Path(tmp) / f"cold{rep}"
                codegen.write_module(Variant.single(case.n, case.q, case.m, "exact"), d)
                code = (_COMPILE_CHILD.replace("DATA", repr(str(data))).replace("DIR", repr(str(d)))
                        .replace("N, Q, M", f"{case.n}, {case.q}, {case.m}"))
                cold.append(common.run_python(code, timeout=900))
                log(f"numba {case.label}: cold {cold[-1]['wall']:.1f} s")
                if rep == 0:
                    for _ in range(warm_repeats):
                        warm.append(common.run_python(code, timeout=900))
                    log(f"numba {case.label}: cached {common.median([w['wall'] for w in warm]):.2f} s")
                    # what a bare interpreter costs here, to separate it from loading
                    base = common.run_python("import json, numpy, numba; print(json.dumps({}))", timeout=120)
        rows.append({"label": case.label, "shape": case.shape, "cold": cold, "warm": warm,
                     "python_numba_s": base["wall"]})
    return {"rows": rows, "load": common.loadavg()}


# ============================================================================ 3. per step
def _guarded_runner(mod, case: common.Case, t_final: float):  # noqa: ANN001, ANN202
    from ntrailer_sym import integrate
    opts = integrate.IntegrationOptions(dt=0.01, t_final=t_final, record_every=10**6)

    def run():  # noqa: ANN202
        return integrate.integrate(mod, case.x0, case.params, target=case.target,
                                   target_radius=case.target_radius, options=opts)
    return run


def bench_step(cases: list[common.Case], quick: bool) -> dict:
    import impl_casadi
    import impl_jax
    repeats = 3 if quick else 15
    # the Scenario 1 shape needs ~4 min of SymPy on this machine; the n=12 shape far more
    lam_timeout = {4: 480.0, 12: 150.0}
    out = {"cases": [], "repeats": repeats, "dt": DT}
    jax_ok, jax_note = impl_jax.available()
    ca_ok, ca_note = impl_casadi.available()
    out["jax_note"], out["casadi_note"] = jax_note, ca_note
    for case in (cases[:1] if quick else cases):
        out["cases"].append(_step_case(case, quick, repeats, lam_timeout, (jax_ok, jax_note), (ca_ok, ca_note)))
    out["load"] = common.loadavg()
    return out


def _step_case(case: common.Case, quick: bool, repeats: int, lam_timeout: float, jax_av: tuple,
               ca_av: tuple) -> dict:
    import impl_casadi
    import impl_jax
    (jax_ok, jax_note), (ca_ok, ca_note) = jax_av, ca_av
    log(f"step: {case.label}")
    mod = common.load_kernels(case.n, case.q, case.m)
    gen_fixed = common.fixed_rk4(mod)
    # each timed run lasts ~0.1-0.2 s, so a scheduler tick on this shared machine is a small part of it
    steps = {"gen": 16000, "jax": 1000, "casadi": 300, "lambdify": 5}
    if case.n >= 12:
        steps = {"gen": 8000, "jax": 500, "casadi": 150, "lambdify": 3}
    if quick:
        steps = {k: max(1, v // 8) for k, v in steps.items()}
    res = {"label": case.label, "shape": case.shape, "origin": case.origin, "steps": steps,
           "ops": dict(mod.OP_COUNTS), "impls": {}}
    # reference values at the test states
    ref = {"L": np.array([mod.lyapunov(x, case.params) for x in case.states]),
           "grad": np.array([mod.gradient(x, case.params) for x in case.states]),
           "rhs": np.array([mod.rhs(x, case.params) for x in case.states])}
    gen_fixed(case.start, case.params, DT, 2)
    ref_final = {k: gen_fixed(case.start, case.params, DT, v) for k, v in steps.items()}

    # generated, guarded: the project's integrator from the scenario start
    t_final = GUARDED_T if not quick else 10.0
    guarded = _guarded_runner(mod, case, t_final)
    traj = guarded()
    res["guarded_steps"] = (traj.steps_accepted, traj.steps_rejected)
    res["guarded_outcome"] = traj.outcome
    res["guarded_t"] = t_final
    nsteps_guarded = traj.steps_accepted + traj.steps_rejected

    n_acc = traj.steps_accepted
    timers = {"gen_guarded": (lambda: guarded(), nsteps_guarded),
              # the same path without the guards: plain RK4 from the scenario start at the guarded run's dt
              "gen_fixed_path": (lambda: gen_fixed(case.x0, case.params, 0.01, n_acc), n_acc),
              "gen_fixed": (lambda: gen_fixed(case.start, case.params, DT, steps["gen"]), steps["gen"])}
    checks = {}
    setup = {}
    if jax_ok:
        t0 = time.perf_counter()
        J = impl_jax.build(case.n, case.q, case.m)
        jx = {"L": np.array([float(J["lyapunov"](x, case.params)) for x in case.states]),
              "grad": np.array([np.asarray(J["gradient"](x, case.params)) for x in case.states]),
              "rhs": np.array([np.asarray(J["rhs"](x, case.params)) for x in case.states])}
        xj = np.asarray(J["rk4"](case.start, case.params, DT, steps["jax"]))
        setup["jax"] = time.perf_counter() - t0
        checks["jax"] = {k: common.rel_error(jx[k], ref[k]) for k in ref}
        checks["jax"]["final"] = common.rel_error(xj, ref_final["jax"])
        rk4 = J["rk4"]
        timers["jax"] = (lambda: rk4(case.start, case.params, DT, steps["jax"]).block_until_ready(),
                         steps["jax"])
    if ca_ok:
        t0 = time.perf_counter()
        C = impl_casadi.build(case.n, case.q, case.m)
        cx = {"L": np.array([float(C["lyapunov"](x, case.params)) for x in case.states]),
              "grad": np.array([np.asarray(C["gradient"](x, case.params)).ravel() for x in case.states]),
              "rhs": np.array([np.asarray(C["rhs"](x, case.params)).ravel() for x in case.states])}
        fC = C["rk4"](steps["casadi"])
        xc = np.asarray(fC(case.start, case.params, DT))[:, -1]
        setup["casadi"] = time.perf_counter() - t0
        res["casadi_instructions"] = {"rhs": C["rhs_ops"], "rk4_step": C["step_ops"]}
        checks["casadi"] = {k: common.rel_error(cx[k], ref[k]) for k in ref}
        checks["casadi"]["final"] = common.rel_error(xc, ref_final["casadi"])
        timers["casadi"] = (lambda: fC(case.start, case.params, DT), steps["casadi"])
    for name, chk in checks.items():
        if max(chk.values()) > common.RTOL:
            log(f"  {name} does NOT agree with the generated kernels: {chk}; not timed")
            timers.pop(name, None)
    # interleaved repeats: every implementation sees the same load drift
    times: dict[str, list[float]] = {k: [] for k in timers}
    for fn, _ in timers.values():
        fn()
    load0 = common.loadavg()
    cpu: dict[str, list[float]] = {k: [] for k in timers}
    for _ in range(repeats):
        for name, (fn, nsteps) in timers.items():
            c0 = time.process_time()
            t0 = time.perf_counter()
            fn()
            times[name].append((time.perf_counter() - t0) / nsteps)
            cpu[name].append((time.process_time() - c0) / nsteps)
    res["load"] = [load0, common.loadavg()]
    for name in timers:
        res["impls"][name] = {"per_step": common.median(times[name]), "samples": times[name],
                              "cpu_per_step": common.median(cpu[name]), "cpu_samples": cpu[name],
                              "steps": timers[name][1], "setup_s": setup.get(name)}
    res["checks"] = checks
    for name, note in (("jax", jax_note), ("casadi", ca_note)):
        if note:
            res["impls"][name] = {"skipped": note}
        elif name not in res["impls"]:
            res["impls"][name] = {"skipped": f"results differ from the generated kernels: {checks.get(name)}"}
    # (a) SymPy lambdify: its own process, under a timeout
    if jax_ok:
        res["impls"]["jax_1core"] = _bench_jax_one_core(case, steps, repeats, ref_final["jax"])
    if quick:
        res["impls"]["lambdify"] = {"skipped": "not run with --quick"}
    else:
        res["impls"]["lambdify"] = _bench_lambdify(case, steps, lam_timeout.get(case.n, 150.0), repeats=3,
                                                    ref=ref, ref_final=ref_final["lambdify"])
    for name, r in res["impls"].items():
        if "per_step" in r:
            log(f"  {name}: {common.fmt_us(r['per_step'])} per step")
        else:
            log(f"  {name}: {r.get('skipped')}")
    return res


def _bench_jax_one_core(case: common.Case, steps: dict, repeats: int, ref_final: np.ndarray) -> dict:
    """JAX in a child process confined to one core from its start (so XLA sizes its threads for one core),
    timed interleaved with the generated plain RK4 in that same process."""
    with tempfile.TemporaryDirectory(prefix="ntrailer_bench_jax1_") as tmp:
        data = Path(tmp) / "data.npz"
        np.savez(data, params=case.params, start=case.start, dt=DT, gen_steps=steps["gen"], jax_steps=steps["jax"])
        try:
            r = common.run_script([str(common.BENCH / "impl_jax.py"), "--n", str(case.n), "--q", str(case.q),
                                   "--m", str(case.m), "--data", str(data), "--repeats", str(repeats)],
                                  timeout=600)
        except RuntimeError as err:
            return {"skipped": f"child failed: {str(err)[-300:]}"}
    if r.get("timeout"):
        return {"skipped": "did not finish in 600 s"}
    err = common.rel_error(np.array(r["x_final"]), ref_final)
    out = {"checks_final": err, "steps": steps["jax"], "cpu_set": r["cpu_set"], "load": r["load"]}
    if err > common.RTOL:
        out["skipped"] = f"final state differs from the generated kernels by {err:.1e}"
        return out
    out.update(per_step=common.median(r["per_step"]), samples=r["per_step"],
               cpu_per_step=common.median(r["cpu_per_step"]),
               gen_per_step_same_process=common.median(r["gen_per_step"]))
    return out


def _bench_lambdify(case: common.Case, steps: dict, timeout: float, repeats: int, ref: dict,
                    ref_final: np.ndarray) -> dict:
    with tempfile.TemporaryDirectory(prefix="ntrailer_bench_lam_") as tmp:
        data = Path(tmp) / "data.npz"
        np.savez(data, params=case.params, states=case.states, start=case.start, dt=DT, gen_steps=steps["gen"])
        r = common.run_script([str(common.BENCH / "impl_lambdify.py"), "--n", str(case.n), "--q", str(case.q),
                               "--m", str(case.m), "--data", str(data), "--steps", str(steps["lambdify"]),
                               "--repeats", str(repeats)], timeout=timeout)
    if r.get("timeout"):
        return {"skipped": f"setup (build L, sympy.diff, lambdify) did not finish in {timeout:.0f} s", "timeout": True,
                "limit": timeout}
    chk = {k: common.rel_error(np.array(r[k]), ref[k]) for k in ("L", "grad", "rhs")}
    chk["final"] = common.rel_error(np.array(r["x_final"]), ref_final)
    out = {"setup_s": r["setup_s"], "build_s": r["build_s"], "diff_s": r["diff_s"], "lambdify_s": r["lambdify_s"],
           "checks": chk, "steps": r["steps"], "load": r["load"]}
    if max(chk.values()) > common.RTOL:
        out["skipped"] = f"results differ from the generated kernels: {chk}"
        return out
    out.update(per_step=common.median(r["per_step"]), samples=r["per_step"],
               gen_per_step_same_process=common.median(r["gen_per_step"]))
    return out


# ============================================================================ 4. sweep
def bench_sweep(quick: bool) -> dict:
    runs, t_final, repeats = (4, 10.0, 1) if quick else (16, 60.0, 5)
    r = common.run_script([str(common.BENCH / "throughput.py"), "--runs", str(runs), "--t-final", str(t_final),
                           "--repeats", str(repeats), "--workers", "1", "2"], timeout=1800)
    return r


# ============================================================================ extra: what costs speed
def _kernel_census(path: Path) -> list[dict]:
    """Divisions, clamps, guarded divisions and statements in each body-obstacle kernel's code."""
    src = path.read_text()
    rows = []
    for name in re.findall(r"^#   (_\w+): (\d+)$", src, flags=re.M):
        match = re.search(r"^def " + re.escape(name[0]) + r"\(.*?\n(.*?)\n    return ", src, flags=re.M | re.S)
        if not match:
            continue
        body = re.sub(r'""".*?"""', "", match.group(1), flags=re.S)
        code = [line for line in body.splitlines() if line.strip() and not line.strip().startswith("#")]
        rows.append({"kernel": name[0], "ops": int(name[1]), "statements": len(code),
                     "divisions": sum(line.count("/") for line in code),
                     "clamps": sum(line.count("_clamp(") for line in code),
                     "guarded_divisions": sum(line.count("_gdiv(") for line in code)})
    return rows


def bench_analysis(cases: list[common.Case], quick: bool) -> dict:
    """Evidence for where the generated code spends time (op counts; component timings)."""
    out: dict = {}
    out["census"] = {case.label: _kernel_census(Path(common.load_kernels(case.n, case.q, case.m).__file__))
                     for case in cases[:1]}
    # component timings: L+grad only (_evaluate) vs the full rhs, per call, in an njit loop
    out["components"] = [_component_timing(case, quick) for case in (cases[:1] if quick else cases)]
    import variants
    with tempfile.TemporaryDirectory(prefix="ntrailer_bench_variants_") as tmp:
        out["variants"] = [variants.compare(case, ("frozen", "fastmath", "inline"),
                                            repeats=3 if quick else 15, steps=500 if quick else 2000,
                                            directory=Path(tmp) / f"n{case.n}")
                           for case in (cases[:1] if quick else cases)]
    return out


def _component_timing(case: common.Case, quick: bool) -> dict:
    from numba import njit
    mod = common.load_kernels(case.n, case.q, case.m)
    ev, rh = mod._evaluate, mod._rhs
    ws = mod.WORK_SIZE

    @njit(cache=False)
    def loop_eval(x, p, reps):  # noqa: ANN001, ANN202
        g = np.empty(x.shape[0])
        w = np.empty(ws)
        acc = 0.0
        nob = np.empty(0)
        for _ in range(reps):
            acc += ev(x, p, g, w, nob)[0]
        return acc

    @njit(cache=False)
    def loop_rhs(x, p, reps):  # noqa: ANN001, ANN202
        g = np.empty(x.shape[0])
        w = np.empty(ws)
        dx = np.empty(x.shape[0])
        acc = 0.0
        nob = np.empty(0)
        for _ in range(reps):
            acc += rh(x, p, g, w, dx, nob)[0]
        return acc

    reps = 2000 if not quick else 200
    loop_eval(case.start, case.params, 1)
    loop_rhs(case.start, case.params, 1)
    te, tr = [], []
    for _ in range(7 if not quick else 2):
        t0 = time.perf_counter()
        loop_eval(case.start, case.params, reps)
        te.append((time.perf_counter() - t0) / reps)
        t0 = time.perf_counter()
        loop_rhs(case.start, case.params, reps)
        tr.append((time.perf_counter() - t0) / reps)
    nb = case.n + 1
    pairs = nb * (case.q + case.m)
    return {"label": case.label, "evaluate": common.median(te), "rhs": common.median(tr),
            "barriers": 2 + case.n + nb * (4 * case.q + 4 * case.m + 8), "body_obstacle_pairs": pairs}


# ============================================================================ report
def _ratio(a: float | None, b: float | None) -> str:
    if a is None or b is None or not b or (isinstance(a, float) and math.isnan(a)):
        return "n/a"
    r = a / b
    return f"{r:,.0f}x" if r >= 100 else f"{r:.1f}x"


def _caption(meta: dict, load: object = None) -> str:
    load_txt = ""
    if load:
        load_txt = f"; load average (1/5/15 min) {load if isinstance(load, str) else ' -> '.join(load)}"
    return (f"*Machine: {meta['machine_short']}. Command: `{meta['command']}`. Date: {meta['date']}{load_txt}.*")


def write_report(results: dict, path: Path) -> None:
    meta = results["meta"]
    mach = meta["machine"]
    L: list[str] = []
    L += ["# Benchmarks", "",
          f"Written by `{meta['command']}` (`make bench`) on {meta['date']}, in {meta['elapsed_s'] / 60:.1f} min"
          + (" (**--quick**: reduced sizes and repeats, not the full benchmark)" if meta["quick"] else "") + ".",
          "Do not edit by hand: rerun `make bench`. The run works on a copy of `ntrailer_sym/` and `scenarios/` "
          "taken when it starts (generator hash below), so edits made meanwhile do not mix into it.", "",
          "| machine | |", "| --- | --- |"]
    for k in ("cpu", "cores", "memory", "os", "python", "numpy", "numba", "sympy", "jax", "casadi", "revision",
              "generator hash"):
        L.append(f"| {k} | {mach[k]} |")
    L += ["", f"Load average (1/5/15 min) at start: {meta['load_start']}, at end: {meta['load_end']}. "
          "This machine has 2 cores, which other jobs may share (see the load averages, also given under each table), "
          "so absolute timings are noisy; "
          "every timing is the median of several runs, and every comparison is a ratio of medians taken in "
          "the same run (the per-step implementations are timed interleaved, round by round).", ""]

    targets: list[tuple[str, str, str]] = []

    # ---------------------------------------------------------------- 1. generation
    gen = results.get("gen")
    if gen:
        rows = gen["rows"]
        L += ["## 1. Generation time vs n (q = 6, m = 5)", "",
              f"`make gen N=n` is `ntrailer gen --n n --q 6 --m 5`; the first column is that command's wall time "
              f"in a fresh process (interpreter start and imports included), median of {gen['repeats']}. "
              "The breakdown comes from a separate process that times `codegen.generate` in-process: "
              "*SymPy* is model building, differentiation, CSE and op counting "
              "(of which *term kernels* are the n-independent body-obstacle kernels and *state code* the "
              "unrolled O(n) parts); *code writing* is SymPy's printing to Python text, "
              "assembling the module and writing the file.", "",
              "| n | `make gen` wall | generate | SymPy | term kernels | state code | code writing | "
              "ops / evaluation | ops / RK4 step | size |",
              "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for r in rows:
            sympy_s = r["generate_s"] - r["print_s"]
            writing = r["print_s"] + r["write_s"]
            L.append(f"| {r['n']} | {common.fmt_s(r['wall'])} | {common.fmt_s(r['generate_s'])} | "
                     f"{common.fmt_s(sympy_s)} | {common.fmt_s(r['term_kernels_s'])} | "
                     f"{common.fmt_s(r['state_code_s'])} | {common.fmt_s(writing)} | "
                     f"{r['ops_eval']:,} | {r['ops_step']:,} | {r['bytes'] / 1024:.1f} KiB, {r['lines']:,} lines |")
        L += ["", _caption(meta, gen["load"]), ""]
        kernel_ops = {k: v for k, v in rows[0]["ops"].items() if not k.startswith("state:")}
        L += ["Op counts (SymPy `count_ops` after CSE) of the n-independent kernels: "
              + ", ".join(f"`{k}` {v}" for k, v in kernel_ops.items()) + ". The per-evaluation count is the "
              "generator's own estimate (kernels times obstacle pairs plus the O(n) state code).", ""]
        by_n = {r["n"]: r for r in rows}
        if 12 in by_n:
            w12 = by_n[12]["wall"]
            targets.append(("`make gen N=12` <= 30 s", common.fmt_s(w12), "met" if w12 <= 30 else "**missed**"))
        if 50 in by_n:
            w50 = by_n[50]["wall"]
            targets.append(("`make gen N=50` <= 3 min", common.fmt_s(w50), "met" if w50 <= 180 else "**missed**"))
        if len(rows) >= 3:
            (n1, r1), (n2, r2) = (rows[-2]["n"], rows[-2]), (rows[-1]["n"], rows[-1])
            e_total = math.log(r2["generate_s"] / r1["generate_s"]) / math.log(n2 / n1)
            e_wall = math.log(r2["wall"] / r1["wall"]) / math.log(n2 / n1)
            msg = (f"Growth between n = {n1} and n = {n2}: `make gen` wall {common.fmt_s(r1['wall'])} -> "
                   f"{common.fmt_s(r2['wall'])} (as n^{e_wall:.2f}), `generate` as n^{e_total:.2f}")
            if r1.get("state_code_s") and r2.get("state_code_s"):
                e_state = math.log(r2["state_code_s"] / r1["state_code_s"]) / math.log(n2 / n1)
                msg += (f"; the n-independent term kernels take a constant {common.fmt_s(r2['term_kernels_s'])}, "
                        f"and the n-dependent state code grows as n^{e_state:.2f} "
                        f"({common.fmt_s(r1['state_code_s'])} -> {common.fmt_s(r2['state_code_s'])}).")
                near_state, near_wall = e_state < 1.3, e_wall < 1.3
                verdict = ("met" if near_state else
                           f"whole command: {'met' if near_wall else '**missed**'}; n-dependent part: **missed** "
                           f"(n^{e_state:.2f})")
                targets.append(("generation time grows close to linearly in n",
                                f"whole `make gen` as n^{e_wall:.2f} between n = {n1} and {n2} "
                                f"({common.fmt_s(r2['wall'])} at n = {n2}); its n-dependent part as n^{e_state:.2f}",
                                verdict))
            else:  # no state-code time in the breakdown: the whole command's growth only
                targets.append(("generation time grows close to linearly in n",
                                f"whole `make gen` as n^{e_wall:.2f} between n = {n1} and {n2} "
                                f"({common.fmt_s(r2['wall'])} at n = {n2}); its n-dependent part not timed apart",
                                f"whole command: {'met' if e_wall < 1.3 else '**missed**'}; n-dependent part: "
                                "not measured"))
            L += [msg, ""]
        prof = gen.get("profile") or {}
        if prof.get("rows"):
            L += [f"Where `codegen.generate` spends its time at n = {prof['n']} (cProfile, cumulative time, share of "
                  f"the profiled {common.fmt_s(prof['total'])}; profiling slows SymPy down, so only the shares "
                  "matter):", "",
                  "| share | calls | where | source line |", "| ---: | ---: | --- | --- |"]
            for r in prof["rows"]:
                src = r["source"].replace("|", "\\|")
                L.append(f"| {r['share'] * 100:.0f}% | {r['calls']} | `{r['file']}:{r['line']}` {r['function']} | "
                         f"`{src}` |")
            L += [""]
    naive = results.get("naive")
    if naive:
        L += ["### The naive route", "",
              "One SymPy expression for the whole L with `Min`/`Max` clamps (and a `Piecewise` for the guarded "
              "division), `sympy.diff` of it in every state variable, then CSE of [L, grad L] "
              f"(`bench/naive.py`), in a child process with a {naive['timeout']:.0f} s limit per shape "
              f"(and {naive.get('budget', 0):.0f} s for the whole table, so the last shape may get less). "
              "Compared with `codegen.generate` for the same shape (which also emits the controllers, the "
              "integrator and the barrier list).", "",
              "| n | q | m | build L (Min/Max) | diff | CSE | naive total | ops after CSE | generator | "
              "generator ops / evaluation |",
              "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for r in naive["rows"]:
            if r.get("skipped"):
                L.append(f"| {r['n']} | {r['q']} | {r['m']} | not run: a smaller shape already exceeded "
                         f"{r['limit']:.0f} s | | | | | | |")
                continue
            st = r.get("structured", {})
            if r["timeout"]:
                done = r.get("phase")
                got = {"build": "build finished, then", "diff": "build and diff finished, then"}.get(done, "")
                L.append(f"| {r['n']} | {r['q']} | {r['m']} | {common.fmt_s(r.get('build_s'))} | "
                         f"{common.fmt_s(r.get('diff_s'))} | | **did not finish in {r['limit']:.0f} s** "
                         f"{('(' + got + ' the limit)') if got else ''} | | {common.fmt_s(st.get('generate_s'))} | "
                         f"{st.get('ops_eval') or 0:,} |")
            else:
                L.append(f"| {r['n']} | {r['q']} | {r['m']} | {common.fmt_s(r['build_s'])} | "
                         f"{common.fmt_s(r['diff_s'])} | {common.fmt_s(r['cse_s'])} | "
                         f"{common.fmt_s(r['total_s'])} | {r['ops']:,} | {common.fmt_s(st.get('generate_s'))} | "
                         f"{st.get('ops_eval') or 0:,} |")
        L += ["", _caption(meta, naive["load"]), ""]
        lam_rows = [(c["label"], c["impls"]["lambdify"]) for c in results.get("step", {}).get("cases", [])]
        lam_txt = []
        for label, r in lam_rows:
            if r.get("timeout"):
                lam_txt.append(f"{label}: did not finish in {r['limit']:.0f} s")
            elif "setup_s" in r:
                lam_txt.append(f"{label}: {common.fmt_s(r['setup_s'])} (build {common.fmt_s(r['build_s'])}, "
                               f"sympy.diff {common.fmt_s(r['diff_s'])}, lambdify with CSE "
                               f"{common.fmt_s(r['lambdify_s'])})")
        if lam_txt:
            L += ["The full differentiation is also what the lambdify baseline of section 3 needs, with the "
                  "model's own clamp functions instead of Min/Max: " + "; ".join(lam_txt) + ".", ""]
        L += ["Why the design is as it is: differentiating one monolithic L costs time that grows with the "
              "whole expression for every state variable, and `Min`/`Max` make SymPy compare and "
              "rewrite arguments while it builds the expression; the generator differentiates each barrier "
              "type once, in a single body's pose, and leaves the sums over bodies and obstacles to runtime "
              "loops.", ""]

    # ---------------------------------------------------------------- 2. numba
    nb = results.get("numba")
    if nb:
        L += ["## 2. numba: cold compile and cached load", "",
              "Each figure is a fresh Python process on a module generated into a fresh folder (cold: no numba "
              "cache; cached: a second process on the same folder, loading numba's cache). *first calls* is the "
              "first `evaluate` plus the first `integrate.integrate` (a 5-step run), i.e. what compiles or "
              "loads; *process* is the whole child process (interpreter, numpy, numba and package imports "
              "included). Medians; the bare `python -c 'import numpy, numba'` is shown for reference.", "",
              "| shape | cold: first calls | cold: process | cached: first calls | cached: process | "
              "bare python+numba |",
              "| --- | ---: | ---: | ---: | ---: | ---: |"]
        for r in nb["rows"]:
            cf = common.median([c["first_calls_s"] for c in r["cold"]])
            cw = common.median([c["wall"] for c in r["cold"]])
            wf = common.median([c["first_calls_s"] for c in r["warm"]])
            ww = common.median([c["wall"] for c in r["warm"]])
            L.append(f"| {r['label']} | {common.fmt_s(cf)} (evaluate "
                     f"{common.fmt_s(common.median([c['evaluate_s'] for c in r['cold']]))}, integrate "
                     f"{common.fmt_s(common.median([c['integrate_s'] for c in r['cold']]))}) | {common.fmt_s(cw)} | "
                     f"{common.fmt_s(wf)} | {common.fmt_s(ww)} | {common.fmt_s(r['python_numba_s'])} |")
            if r["shape"][0] == 12:
                targets.append(("first numba compile of the N=12 kernels <= 60 s", f"{common.fmt_s(cw)} "
                                f"(process; first calls {common.fmt_s(cf)})", "met" if cw <= 60 else "**missed**"))
                targets.append(("second process loads the N=12 kernels from numba's cache in <= 2 s",
                                f"{common.fmt_s(ww)} (process; first calls {common.fmt_s(wf)})",
                                "met" if ww <= 2 else "**missed**"))
        L += ["", f"Cold repeats: {len(nb['rows'][0]['cold'])}, cached repeats: {len(nb['rows'][0]['warm'])}.",
              _caption(meta, nb["load"]), ""]

    # ---------------------------------------------------------------- 3. per step
    step = results.get("step")
    if step:
        L += ["## 3. Time per RK4 step", "",
              "All implementations compute the same closed loop (L of eq 15 with the errata's corrections, "
              "exact-mode ellipse minimiser, nested-clamp segment distance, gradient, controllers of eq 18). "
              "Before timing, each is checked against the generated kernels at 8 admissible states along a "
              "guarded Scenario trajectory (L, grad L and x' must agree to 1e-9 relative, norm-wise per state) and "
              "on the final state of its timed run; an implementation that disagrees is not timed.", "",
              "* **generated, guarded**: the project's `integrate.integrate` (guarded RK4, dt = 0.01, from the "
              f"scenario start, {GUARDED_T:g} s of simulated time); time / (accepted + rejected steps).",
              f"* **generated, plain**: a fixed-step RK4 (dt = {DT}, from a state in mid-manoeuvre) in an `@njit` "
              "loop over the generated `_rhs` (`bench/common.py`), the like-for-like comparison with the others, "
              "which run the same steps from the same state. The *guarded run's path* row is the same loop from the "
              "scenario start at dt = 0.01, i.e. the guarded run's steps without the guards.",
              "* **JAX**: `bench/impl_jax.py`, vectorised over bodies x sides x obstacles, float64, `jax.grad`, "
              "RK4 in `lax.scan`, `jax.jit` (CPU).",
              "* **CasADi**: `bench/impl_casadi.py`, SX graph, `casadi.gradient`, one RK4 step as an SX Function, "
              "`mapaccum` over the steps, evaluated by CasADi's SX virtual machine.",
              "* **SymPy lambdify**: `symbolic.build_system` (whole L), `sympy.diff`, `lambdify(cse=True)` to NumPy, "
              "RK4 in Python (`bench/impl_lambdify.py`, own process under a time limit; its ratio uses the "
              "generated plain RK4 timed in that same process).", ""]
        for c in step["cases"]:
            im = c["impls"]
            base_f = im.get("gen_fixed", {}).get("per_step")
            base_g = im.get("gen_guarded", {}).get("per_step")
            acc, rej = c["guarded_steps"]
            L += [f"### {c['label']}", "", f"Parameters: {c['origin']}. Guarded run: {acc} accepted + {rej} "
                  f"rejected steps, outcome {c['guarded_outcome']} at {c.get('guarded_t', GUARDED_T):g} s.", "",
                  "| implementation | per step (median) | fastest run | CPU time per step (median) | "
                  "steps per timed run | vs generated plain | vs generated guarded | vs guarded, CPU time | setup | "
                  "agreement (max rel. error L / grad / x' / final) |",
                  "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
            names = {"gen_guarded": "generated, guarded (`integrate.integrate`)",
                     "gen_fixed_path": "generated, plain RK4 on the guarded run's path (dt = 0.01 from the start)",
                     "gen_fixed": "generated, plain fixed-step RK4", "jax": "JAX (jit, grad, lax.scan)",
                     "jax_1core": "JAX, process confined to one core (own process)",
                     "casadi": "CasADi SX (VM, mapaccum)", "lambdify": "SymPy lambdify (NumPy)"}
            base_gc = im.get("gen_guarded", {}).get("cpu_per_step")
            for key in ("gen_guarded", "gen_fixed_path", "gen_fixed", "jax", "jax_1core", "casadi", "lambdify"):
                r = im.get(key, {})
                chk = c["checks"].get(key) or r.get("checks")
                if key == "jax_1core" and "checks_final" in r:
                    chk = {**c["checks"].get("jax", {}), "final": r["checks_final"]}
                chk_txt = (" / ".join(f"{chk[k]:.1e}" for k in ("L", "grad", "rhs", "final")) if chk else
                           ("reference" if key.startswith("gen") else ""))
                if "per_step" not in r:
                    L.append(f"| {names[key]} | not timed: {r.get('skipped', 'n/a')} | | | | | | | "
                             f"{common.fmt_s(r.get('setup_s'))} | {chk_txt} |")
                    continue
                vs_f = _ratio(r["per_step"], base_f)
                vs_g = _ratio(r["per_step"], base_g)
                vs_gc = _ratio(r.get("cpu_per_step"), base_gc)
                if key in ("lambdify", "jax_1core"):
                    vs_f = _ratio(r["per_step"], r["gen_per_step_same_process"]) + " (same process)"
                setup = common.fmt_s(r.get("setup_s")) if r.get("setup_s") is not None else ""
                cpu_txt = common.fmt_us(r["cpu_per_step"]) if r.get("cpu_per_step") is not None else ""
                L.append(f"| {names[key]} | {common.fmt_us(r['per_step'])} | {common.fmt_us(min(r['samples']))} | "
                         f"{cpu_txt} | {r['steps']:,} | {vs_f} | {vs_g} | {vs_gc} | {setup} | {chk_txt} |")
            loads = c.get("load")
            L += ["", f"{step['repeats']} interleaved rounds (lambdify: 3, in its own process). *per step* is the "
                  "median over rounds of wall time / steps; *fastest run* the best round; *CPU time* the process "
                  "CPU time (`time.process_time`, all threads) / steps, which other jobs on the machine inflate "
                  "much less than wall time. *setup*: JAX tracing and XLA compilation; CasADi graph building, "
                  "gradient and Function creation; lambdify building L, differentiating and lambdifying.",
                  _caption(meta, loads), ""]
            jx, ca = im.get("jax", {}), im.get("casadi", {})
            j1 = im.get("jax_1core", {})
            if jx.get("cpu_per_step") and jx["cpu_per_step"] > 1.2 * jx["per_step"]:
                txt = (f"JAX's CPU time is {jx['cpu_per_step'] / jx['per_step']:.1f}x its wall time: its runtime "
                       "keeps a second thread busy, so its CPU-time ratio overstates what it would cost on a busy "
                       "machine.")
                if "per_step" in j1:
                    txt += (f" Confined to one core from its start (`os.sched_setaffinity` before importing JAX, "
                            f"so XLA sizes its thread pools for one core) it takes {common.fmt_us(j1['per_step'])} "
                            f"per step, {j1['per_step'] / j1['gen_per_step_same_process']:.1f}x the generated plain "
                            "step timed in that same process: the per-core comparison.")
                L += [txt, ""]
            if c["shape"] == (4, 8, 4):
                g, gc = base_g, base_gc
                for r, need, label in ((jx, 25.0, "Scenario 1 shape: guarded step >= 25x faster than JAX"),
                                       (ca, 1.0, "Scenario 1 shape: guarded step faster than CasADi")):
                    if "per_step" in r and g:
                        ratio, ratio_cpu = r["per_step"] / g, r["cpu_per_step"] / gc
                        met = ratio >= need if need > 1 else ratio > 1
                        met_cpu = ratio_cpu >= need if need > 1 else ratio_cpu > 1
                        verdict = "met" if met else "**missed**"
                        if met != met_cpu:
                            verdict += f" (by CPU time: {'met' if met_cpu else 'missed'})"
                        if r is jx and "per_step" in j1:
                            one = j1["per_step"] / j1["gen_per_step_same_process"]
                            verdict = "met" if met else "**missed**"
                            if (one >= need) != met:
                                verdict += f" (JAX on one core: {'met' if one >= need else 'missed'})"
                            ratio_txt = (f"{ratio:.1f}x by median wall time; {one:.1f}x against JAX confined to one "
                                         "core (vs the plain generated step in that process)")
                        else:
                            ratio_txt = f"{ratio:.1f}x by median wall time, {ratio_cpu:.1f}x by CPU time"
                        targets.append((label, f"{ratio_txt} (plain step: {r['per_step'] / base_f:.1f}x)", verdict))
                    else:
                        targets.append((label, f"not measured ({r.get('skipped', '')})", "not measured"))
                if g:
                    verdict = "met" if g <= 20e-6 else "**missed**"
                    if (g <= 20e-6) != (gc <= 20e-6):
                        verdict += f" (by CPU time: {'met' if gc <= 20e-6 else 'missed'})"
                    targets.append(("Scenario 1 shape: one guarded RK4 step <= 20 us median",
                                    f"{common.fmt_us(g)} median wall time (CPU time {common.fmt_us(gc)}, fastest "
                                    f"round {common.fmt_us(min(im['gen_guarded']['samples']))})", verdict))
            if c.get("casadi_instructions"):
                L += [f"Size of the computation: CasADi's SX graph has {c['casadi_instructions']['rhs']:,} "
                      f"instructions per closed-loop evaluation ({c['casadi_instructions']['rk4_step']:,} per RK4 "
                      "step).", ""]

    # ---------------------------------------------------------------- 4. sweep
    sw = results.get("sweep")
    if sw:
        L += ["## 4. Sweep throughput on 1 and 2 cores", ""]
        if sw["method"] == "sweep":
            L += [f"`ntrailer_sym.sweep.run_sweep` (process executor) over Scenario 1 with a {sw['runs']}-run "
                  f"delta1 (25..40) x delta2 (5..20) grid, `integration.t_final` = {sw['t_final']:g} s, into a "
                  "fresh folder per repeat; wall time of the whole call (pool start, kernel loading in the "
                  "workers, parsing and checking each run's scenario, the clearance post-check and the CSV). "
                  f"Median of {sw['repeats']}, 1 and 2 workers interleaved.", ""]
        else:
            L += [f"**ntrailer_sym.sweep was not used** ({sw.get('note') or 'not present'}): this is the "
                  f"throughput of {sw['runs']} independent guarded integrations of Scenario 1 (t_final = "
                  f"{sw['t_final']:g} s, a different delta1 in 25..40 / delta2 in 5..20 each) on a "
                  "`multiprocessing` pool of 1 and 2 workers, workers started and kernels loaded before timing. "
                  f"Median of {sw['repeats']}.", ""]
        L += ["| workers | wall | runs / s | RK4 steps / s | time inside the integrator | speed-up | "
              "worker CPU time | CPU / (wall x workers) | outcomes |",
              "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
        base = None
        for w, reps in sw["results"].items():
            wall = common.median([r["wall"] for r in reps])
            steps = common.median([r["steps"] for r in reps])
            integ = common.median([r["integrate_time"] for r in reps])
            base = base or wall
            oc = ", ".join(f"{k} {v}" for k, v in reps[0].get("outcomes", {}).items())
            cpu = common.median([r.get("worker_cpu", float("nan")) for r in reps])
            L.append(f"| {w} | {common.fmt_s(wall)} | {sw['runs'] / wall:.2f} | {steps / wall:,.0f} | "
                     f"{integ / wall / int(w) * 100:.0f}% of worker time | {base / wall:.2f}x | "
                     f"{common.fmt_s(cpu)} | {cpu / wall / int(w) * 100:.0f}% | {oc} |")
        L += ["", "*worker CPU time*: user + system CPU time of the worker processes (pool start and kernel "
              "loading included, `getrusage(RUSAGE_CHILDREN)`); with a free core per worker, CPU / (wall x "
              "workers) is near 100%, so a low figure means the workers waited for a core (other jobs) or for "
              "the parent.", _caption(meta, sw.get("load")), ""]

    # ---------------------------------------------------------------- what costs speed
    an = results.get("analysis")
    if an:
        L += ["## Where the generated code spends its time", ""]
        comp = an.get("components", [])
        if comp:
            L += ["Per call, in an `@njit` loop at one state (median of 7):", "",
                  "| shape | barriers | L + grad L (`_evaluate`) | closed loop (`_rhs`) | per barrier |",
                  "| --- | ---: | ---: | ---: | ---: |"]
            for r in comp:
                L.append(f"| {r['label']} | {r['barriers']} | {common.fmt_us(r['evaluate'])} | "
                         f"{common.fmt_us(r['rhs'])} | {r['rhs'] / r['barriers'] * 1e9:.1f} ns |")
            L += [""]
        for label, census in an.get("census", {}).items():
            L += [f"What one call of each body-obstacle kernel computes ({label}; counted in the generated "
                  "source): every call recomputes its obstacle-only and body-only subexpressions (e.g. the "
                  "ellipse's 1/a^2, 1/b^2), and each barrier then costs one more division, 1/value, in the "
                  "accumulation.", "",
                  "| kernel | barriers per call | SymPy ops | statements | divisions | clamps | guarded divisions |",
                  "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
            per_call = {"_ellipse": 4, "_line": 4, "_walls": 8}
            for r in census:
                L.append(f"| `{r['kernel']}` | {per_call.get(r['kernel'], '')} | {r['ops']} | {r['statements']} | "
                         f"{r['divisions']} | {r['clamps']} | {r['guarded_divisions']} |")
            L += [""]
        for v in an.get("variants", []):
            info = v["variants"]
            base = info["generated"].get("per_step")
            L += [f"Variants of the generated module, {v['label']}: plain fixed-step RK4, {v['steps']} steps, "
                  f"{v['repeats']} interleaved rounds (`bench/variants.py`; each is the generator's output with "
                  "one change). *frozen*: every clamp differentiated as a constant, exact here by the envelope "
                  "theorem; *fastmath*: numba `fastmath={'contract', 'arcp', 'reassoc', 'nsz', 'afn'}` (no "
                  "`nnan`/`ninf`, so the NaN guards stay); *inline*: `inline='always'` on the body-obstacle "
                  "kernels.", "",
                  "| variant | ops / evaluation | per step (median) | fastest round | CPU per step | vs generated | "
                  "max rel. diff of x' |", "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
            for k, r in info.items():
                if "per_step" not in r:
                    err = f"{r['rel_error']:.1e}" if "rel_error" in r else ""
                    L.append(f"| {k} | {r.get('ops_eval') or ''} | not timed: {r.get('skipped')} | | | | {err} |")
                    continue
                L.append(f"| {k} | {r.get('ops_eval') or 0:,} | {common.fmt_us(r['per_step'])} | "
                         f"{common.fmt_us(r['min'])} | {common.fmt_us(r['cpu'])} | "
                         + ("1.0x" if k == "generated" else f"{_ratio(base, r['per_step'])} faster") + " | "
                         + (f"{r['rel_error']:.1e}" if "rel_error" in r else "reference") + " |")
            L += ["", _caption(meta, v.get("load")), ""]
        if an.get("notes"):
            L += an["notes"] + [""]

    # ---------------------------------------------------------------- targets
    L += ["## Targets", "", "| target | measured | |", "| --- | --- | --- |"]
    for t, m_, ok in targets:
        L.append(f"| {t} | {m_} | {ok} |")
    missed = [t for t in targets if "missed" in t[2]]
    L += ["", ("Missed: " + "; ".join(f"{t} (measured {m_})" for t, m_, _ in missed) + ".") if missed
          else "All measured targets are met.", "", _caption(meta), ""]
    if results.get("errors"):
        L += ["## Errors during the run", ""] + [f"* {e}" for e in results["errors"]] + [""]
    text = "\n".join(L)
    stray = [h for h, _ in common.split_sections(text)[1] if not _generated(h)]
    if stray:  # a heading renamed here must be renamed in GENERATED too, or the old section would stay
        raise ValueError(f"headings missing from GENERATED: {stray}")
    old = path.read_text() if path.exists() else ""
    path.write_text(common.merge_sections(old, text, owned_by_run(text, partial=meta.get("partial", False)),
                                          own_preamble=not meta.get("partial", False)))


def owned_by_run(text: str, *, partial: bool):  # noqa: ANN201
    """Which of the file's sections this run's text replaces. A full run owns every GENERATED
    heading (one it no longer writes is dropped); a partial run (``--only``) replaces just the
    result sections it wrote, and keeps the preamble, the targets and every section it did not run."""
    if not partial:
        return _generated
    written = {h for h, _ in common.split_sections(text)[1]}
    return lambda h: _generated(h) and h in written and not h.startswith(("## Targets", "## Errors during the run"))


# The sections write_report writes (heading prefixes): a rerun replaces these and the preamble;
# every other section of the file (written by the other bench scripts make bench runs) stays as it
# is, where it is.
GENERATED = ("## 1. ", "## 2. ", "## 3. ", "## 4. ", "## Where the generated code spends its time", "## Targets",
             "## Errors during the run")


def _generated(heading: str) -> bool:
    return heading.startswith(GENERATED)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="reduced sizes and repeats (< ~2 min)")
    ap.add_argument("--only", nargs="+", choices=(*SECTIONS, "naive", "analysis"), help="run only these sections")
    ap.add_argument("--output", type=Path, help="markdown file (default BENCHMARKS.md, or bench/BENCHMARKS.quick.md"
                    " with --quick)")
    ap.add_argument("--json", type=Path, help="raw results (default bench/last_run.json or bench/last_quick.json)")
    args = ap.parse_args()
    output = args.output or (common.BENCH / "BENCHMARKS.quick.md" if args.quick else common.ROOT / "BENCHMARKS.md")
    # a partial run (--only) keeps the full run's raw results
    raw = args.json or (common.BENCH / ("last_quick.json" if args.quick else
                                        "last_partial.json" if args.only else "last_run.json"))
    only = set(args.only or (*SECTIONS, "naive", "analysis"))
    command = "python3 bench/run_all.py" + (" --quick" if args.quick else "") + (
        f" --only {' '.join(args.only)}" if args.only else "")
    snapshot = None
    if "NTRAILER_BENCH_SRC" not in os.environ:
        snapshot = Path(tempfile.mkdtemp(prefix="ntrailer_bench_src_"))
        common.snapshot_source(snapshot)
    try:
        return _run(args, only, command, output, raw)
    finally:
        if snapshot is not None:
            shutil.rmtree(snapshot, ignore_errors=True)


def _run(args: argparse.Namespace, only: set, command: str, output: Path, raw: Path) -> int:
    common.refresh_kernels([(4, 8, 4)] if args.quick else [(4, 8, 4), (12, 6, 5)])
    mach = common.machine_description()
    meta = {"command": command, "date": common.now_utc(), "quick": args.quick, "machine": mach,
            "machine_short": f"{mach['cpu']}, {mach['cores']} cores, {mach['memory']}, Python {mach['python']}, "
                             f"numba {mach['numba']}",
            "load_start": common.loadavg(), "partial": bool(args.only)}
    results: dict = {"meta": meta, "errors": []}
    t0 = time.perf_counter()
    log(f"{command}: load {meta['load_start']}")

    def section(name: str, fn, *a):  # noqa: ANN001, ANN202
        if name not in only:
            return
        log(f"section {name}")
        try:
            results[name] = fn(*a)
        except Exception as err:  # noqa: BLE001 - report it, keep the other sections
            traceback.print_exc()
            results["errors"].append(f"section {name}: {type(err).__name__}: {str(err)[:800]}")

    cases = common.cases(first_only=args.quick) if only & {"numba", "step", "analysis"} else []
    section("gen", bench_gen, args.quick)
    section("naive", bench_naive, args.quick)
    section("numba", bench_numba, cases, args.quick)
    section("sweep", bench_sweep, args.quick)
    section("step", bench_step, cases, args.quick)
    section("analysis", bench_analysis, cases, args.quick)
    meta["elapsed_s"] = time.perf_counter() - t0
    meta["load_end"] = common.loadavg()
    raw.write_text(json.dumps(results, indent=1, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))
    write_report(results, output)
    log(f"wrote {output} and {raw} in {meta['elapsed_s'] / 60:.1f} min")
    return 1 if results["errors"] else 0


if __name__ == "__main__":
    sys.exit(main())
