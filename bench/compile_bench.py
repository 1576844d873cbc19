"""Where a shape's cold compile goes, and what each lever saves: ``python bench/compile_bench.py``.

Each lever is a fresh process with an empty numba cache (``NUMBA_CACHE_DIR`` and
``XDG_CACHE_HOME`` pointed at fresh temporary folders) on a copy of the committed module,
changed only as the lever says.  The process times the run path (the first
``integrate.integrate``, the one entry point a run compiles), then the guarded RK4 step of the
compiled code on the Scenario 1 start (so the step-time ratio of every lever is measured on
the code that lever compiled).  CPU time (``time.process_time``) is the figure to compare on a
loaded machine; wall time is shown beside it.  numba's own compiler passes are read from each
compiled function's ``metadata['pipeline_times']``; the LLVM share is the ``numba:llvm_lock``
event (the optimiser and the machine-code emitter run under that lock).

    python bench/compile_bench.py                   # Scenario 1 shape, every lever
    python bench/compile_bench.py --shape 12,6,5    # another committed shape
    python bench/compile_bench.py --only before,current  # a subset of levers
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402

SHAPES = {(4, 8, 4): "scenario1.toml", (12, 6, 5): "scenario3.toml"}
TARGETS = {(4, 8, 4): 5.0, (12, 6, 5): 8.0}  # issue 21: cold compile of the run path, seconds
BIG_KERNELS = ("_ellipse", "_line", "_walls")


def _no_ir_inlining(text: str) -> str:
    """The big barrier kernels compiled as functions of their own (LLVM may still inline them)."""
    for name in BIG_KERNELS:
        text = re.sub(rf"(@njit\([^\n]*), inline='always'\)\n(def {name}\()", r"\1)\n\2", text)
    return text


def _with_numba_pipeline(text: str) -> str:
    """The module's njit without its PIPELINE: numba's default pipeline."""
    fixed = text.replace("return numba_njit(pipeline_class=PIPELINE, **options)", "return numba_njit(**options)")
    assert fixed != text, "the module's njit wrapper changed: update this lever"
    return fixed


# the commit this work started from: its modules' compile is the "before" row, measured in the same run
BASELINE_REV = "74ce7ab"

# this bench's child compiles without ntrailer_sym.typecache / at numba's own LLVM level (-O3)
OFF = {"NTRAILER_BENCH_TYPECACHE": "0", "NTRAILER_BENCH_LLVMOPT": "0"}

LEVERS = {
    # name: (what it changes, which module text, transform, environment)
    "before": (f"the module as generated at {BASELINE_REV} (before the compile levers), numba's typing as it is",
               "before", lambda t: t, OFF),
    "notypecache": ("the committed module: barrier kernels written in place of their calls (codegen.inline), one "
                    "overload per callee (no integer-literal arguments), no slice assignments in the loop, the "
                    "obstacle loops split into a branch-free (vectorised) pass and an ordered one, _evaluate's body "
                    "written into _rhs, numba's pipeline with only the passes the code needs (the module's PIPELINE); "
                    "numba's typing and LLVM level as they are", "current", lambda t: t, OFF),
    "pipeline": ("current, with numba's own nopython pipeline (SSA reconstruction, every rewrite and untyped pass)",
                 "current", _with_numba_pipeline, {}),
    "current": ("notypecache, compiled as a run compiles it: built-in operator signatures memoised while it "
                "compiles (ntrailer_sym.typecache), LLVM at -O2 (ntrailer_sym.llvmopt)", "current", lambda t: t, {}),
    "o3": ("current, at numba's own LLVM level -O3 (a run compiles at -O2: ntrailer_sym.llvmopt)", "current",
           lambda t: t, {"NTRAILER_BENCH_LLVMOPT": "0"}),
    "opt0": ("current, LLVM -O0 (NUMBA_OPT=0)", "current", lambda t: t, {"NUMBA_OPT": "0"}),
    "noinline": ("before, with _ellipse/_line/_walls called, not inlined at numba-IR level (LLVM still may)",
                 "before", _no_ir_inlining, OFF),
}


_CHILD = r"""
import contextlib, json, os, sys, time
from pathlib import Path
import numpy as np
import numba
from numba.core import event
from ntrailer_sym import integrate, kernels, llvmopt, scenario, typecache
if os.environ.get("NTRAILER_BENCH_TYPECACHE") == "0":
    typecache.memoised = contextlib.nullcontext
if os.environ.get("NTRAILER_BENCH_LLVMOPT") == "0":
    llvmopt.level = lambda opt: contextlib.nullcontext()
sc = scenario.load(Path(SCENARIO))
mod = kernels.import_module_file(Path(MODULE))
x0, p = sc.initial_state(), sc.params()
llvm = [0.0]
opts = integrate.IntegrationOptions(dt=0.01, t_final=0.01, record_every=10**6)
with event.install_timer("numba:llvm_lock", lambda d: llvm.__setitem__(0, llvm[0] + d)):
    c0, w0 = time.process_time(), time.perf_counter()
    integrate.integrate(mod, x0, p, target=sc.target, target_radius=sc.target_radius, options=opts)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
passes, overloads = {}, {}
for name in dir(mod):
    f = getattr(mod, name)
    if isinstance(f, numba.core.registry.CPUDispatcher) and f.overloads:
        overloads[name] = len(f.overloads)
        for cres in f.overloads.values():
            for pipe in cres.metadata.get("pipeline_times", {}).values():
                for key, t in pipe.items():
                    pname = key.split("_", 1)[1]
                    passes.setdefault(pname, {})[name] = passes.get(pname, {}).get(name, 0.0) + t.run
# guarded steps of the compiled code: 6,000 steps from the scenario start, CPU time per step
opts = integrate.IntegrationOptions(dt=0.01, t_final=60.0, record_every=10**6)
per = []
for _ in range(ROUNDS):
    c0 = time.process_time()
    tr = integrate.integrate(mod, x0, p, target=sc.target, target_radius=sc.target_radius, options=opts)
    per.append((time.process_time() - c0) / (tr.steps_accepted + tr.steps_rejected))
print(json.dumps({"compile_cpu_s": cpu, "compile_wall_s": wall, "llvm_lock_wall_s": llvm[0],
                  "passes": passes, "overloads": overloads, "step_cpu_s": sorted(per)[len(per) // 2],
                  "steps": tr.steps_accepted + tr.steps_rejected, "outcome": tr.outcome,
                  "t_end": tr.t_end, "x_end": [float(v) for v in tr.x[-1]]}))
"""


def measure(shape: tuple[int, int, int], levers: list[str], rounds: int = 5) -> dict:
    """One fresh-cache child per lever, in the order given; the raw results and the ratios to ``before``."""
    from ntrailer_sym import codegen
    from ntrailer_sym.variant import Variant
    variant = Variant.single(*shape, "exact")
    name_py = f"{codegen.module_name(variant)}.py"
    sources = {"current": (common.SRC / "generated" / name_py).read_text(),
               "before": subprocess.run(["git", "show", f"{BASELINE_REV}:generated/{name_py}"], cwd=common.SRC,
                                        capture_output=True, text=True, check=True).stdout}
    rows = {}
    with tempfile.TemporaryDirectory(prefix="ntrailer_compile_") as tmp:
        for name in levers:
            what, kind, transform, env = LEVERS[name]
            folder = Path(tmp) / name  # fresh: numba's cache goes to folder/__pycache__, empty until this child
            folder.mkdir()
            module = folder / f"{codegen.module_name(variant)}_{name}.py"
            module.write_text(transform(sources[kind]))
            code = (_CHILD.replace("SCENARIO", repr(str(common.scenario_file(SHAPES[shape]))))
                    .replace("MODULE", repr(str(module))).replace("ROUNDS", str(rounds)))
            child_env = common.subprocess_env(XDG_CACHE_HOME=str(folder / "xdg"), **env)
            child_env.pop("NUMBA_CACHE_DIR", None)
            before = common.loadavg()
            res = common.run_python(code, timeout=1200, env=child_env)
            rows[name] = {"what": what, "load": f"{before} -> {common.loadavg()}", "module": str(module), **res}
            print(f"[compile {time.strftime('%H:%M:%S')}] {name}: cpu {res['compile_cpu_s']:.2f} s, "
                  f"wall {res['compile_wall_s']:.2f} s, step {res['step_cpu_s'] * 1e6:.2f} us",
                  file=sys.stderr, flush=True)
        # same numba settings: step times side by side (the typing memo does not change the machine code)
        side = [n for n in levers if not any(k.startswith("NUMBA_") for k in LEVERS[n][3])]
        if len(side) > 1:
            code = (_SIDE_BY_SIDE.replace("SCENARIO", repr(str(common.scenario_file(SHAPES[shape]))))
                    .replace("MODULES", repr({n: rows[n]["module"] for n in side})).replace("ROUNDS", str(3 * rounds)))
            child_env = common.subprocess_env()
            child_env.pop("NUMBA_CACHE_DIR", None)
            res = common.run_python(code, timeout=1200, env=child_env)
            for n in side:
                rows[n]["step_side_by_side_s"] = res[n]
    return {"shape": list(shape), "rows": rows, "machine": common.machine_description(), "date": common.now_utc()}


_SIDE_BY_SIDE = r"""
import json, time
from pathlib import Path
from ntrailer_sym import integrate, kernels, scenario
sc = scenario.load(Path(SCENARIO))
x0, p = sc.initial_state(), sc.params()
mods = {name: kernels.import_module_file(Path(path)) for name, path in MODULES.items()}
opts = integrate.IntegrationOptions(dt=0.01, t_final=60.0, record_every=10**6)
per = {name: [] for name in mods}
for _ in range(ROUNDS):  # interleaved rounds: the load of the moment falls on every module alike
    for name, mod in mods.items():
        c0 = time.process_time()
        tr = integrate.integrate(mod, x0, p, target=sc.target, target_radius=sc.target_radius, options=opts)
        per[name].append((time.process_time() - c0) / (tr.steps_accepted + tr.steps_rejected))
print(json.dumps({name: sorted(v)[len(v) // 2] for name, v in per.items()}))
"""


MARK = "## 7. Cold compile"


def section(out: dict, command: str) -> str:
    """The BENCHMARKS.md section: each lever's compile CPU/wall time and step time, as ratios to ``before``."""
    rows, m = out["rows"], out["machine"]
    base = rows.get("before")
    n, q, mm = out["shape"]
    lines = [f"{MARK}: where the time goes, and what each lever saves (n={n}, q={q}, m={mm})", "",
             "Each row is a fresh process with an empty numba cache (`NUMBA_CACHE_DIR`, `XDG_CACHE_HOME` fresh) "
             "compiling the run path (the first `integrate.integrate`: the only entry point a run compiles; "
             "`evaluate`, `barriers` and the `_accurate` functions compile only if called), then timing the "
             "guarded RK4 step of what it compiled (CPU time per step, median of the rounds, 6,000 steps from the "
             "scenario start); the rows with numba's default settings are then timed again side by side in one "
             "process, interleaved (the figure shown; *own process* where a setting is process-wide). "
             "*LLVM* is the wall time spent under numba's LLVM lock (optimiser and code emission); the "
             "rest of the compile is numba's own passes (bytecode analysis, type inference, numba-IR inlining, "
             "lowering to LLVM IR). CPU time is the figure to compare on a loaded machine; each row is one "
             "process, and on a shared machine one module's compile CPU time varies by up to ~20% between "
             "runs, so ratios under 0.8x or over 1.2x are the ones to trust.", "",
             "What the levers found (cProfile of a cold compile and numba's pass times): numba's own passes, not "
             "LLVM, take most of it (opt0: LLVM -O0 saves a minority and makes the step several times slower); "
             "`inline='always'` on the barrier kernels deep-copies each callee's numba IR at its call site (about a "
             "third of the compile), while a plain call (noinline) makes the step slower because the kernel's 16-32 "
             "results go through memory: writing the kernel bodies in place of the calls (codegen.inline) keeps "
             "the step and drops the copies; a callee called with integer literals is compiled once per literal "
             "(the side number of the exact segment test: 4 compiles); every slice assignment in the RK loop "
             "compiled a shape-mismatch error helper of its own; numba's type inference resolves every operator "
             "call site anew in each round of its fixed point (about 7,000 resolutions of a few dozen distinct "
             "signatures here), which the typing memo (ntrailer_sym.typecache) answers from the first resolution. "
             "numba's SSA reconstruction renames every reassigned name of the generated code, for nothing here "
             "(a name holds one kind of value), and its other passes look for closures, with-blocks, constant "
             "branches and array expressions the code does not have, so the modules compile with a pipeline "
             "without them "
             "(the pipeline row: numba's own). LLVM at -O2 in place of -O3 computes the same bits in the same "
             "step time (the o3 row). What remains is mostly lowering and type inference of the one large "
             "`_evaluate` and numba's fixed cost per compiled function.", "",
             "| lever | what it changes | compile CPU | vs before | compile wall | LLVM (wall) | overloads compiled "
             "| guarded step (CPU) | vs before | run (vs before) |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for name, r in rows.items():
        ratio = f"{r['compile_cpu_s'] / base['compile_cpu_s']:.2f}x" if base else ""
        step = r.get("step_side_by_side_s", r["step_cpu_s"])
        bstep = base.get("step_side_by_side_s", base["step_cpu_s"]) if base else None
        sratio = f"{step / bstep:.3f}x" if base else ""
        where = "" if "step_side_by_side_s" in r else " (own process)"
        same = ""
        if base:
            rel = max(abs(a - b) / max(abs(b), 1e-300) for a, b in zip(r["x_end"], base["x_end"]))
            same = (f"{r['outcome']}, {r['steps']} steps, end state rel. diff {rel:.1e}")
        lines.append(f"| {name} | {r['what']} | {r['compile_cpu_s']:.2f} s | {ratio} | {r['compile_wall_s']:.1f} s "
                     f"| {r['llvm_lock_wall_s']:.1f} s | {sum(r['overloads'].values())} | "
                     f"{step * 1e6:.2f} us{where} | {sratio} | {same} |")
    target, cur = TARGETS.get(tuple(out["shape"])), rows.get("current")
    if target and cur:
        met = "met" if cur["compile_cpu_s"] <= target else "**not met**"
        lines += ["", f"Target: cold compile of this shape's run path <= {target:g} s: {met} (current: "
                  f"{cur['compile_cpu_s']:.1f} s CPU, {cur['compile_wall_s']:.1f} s wall on the machine "
                  "below)."]
    loads = "; ".join(f"{k}: {v['load']}" for k, v in rows.items())
    lines += ["", f"*Machine: {m.get('cpu', '')}, {m.get('cores', '')} cores, Python {m.get('python', '')}, "
              f"numba {m.get('numba', '')}. Command: `{command}`. Date: {out['date']}; load average (1/5/15 min) "
              f"per row: {loads}.*", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shape", default="4,8,4", help="n,q,m of a committed module (default 4,8,4)")
    ap.add_argument("--only", default=",".join(LEVERS), help="comma-separated levers: " + ", ".join(LEVERS))
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--from-json", action="store_true", help="rewrite the section from --json, measure nothing")
    ap.add_argument("--no-write", action="store_true", help="print the section, do not touch BENCHMARKS.md")
    ap.add_argument("--json", type=Path, default=None, help="raw results (default bench/compile_last_run_N-Q-M.json)")
    args = ap.parse_args(argv)
    shape = tuple(int(v) for v in args.shape.split(","))
    args.json = args.json or common.BENCH / "compile_last_run_{}-{}-{}.json".format(*shape)
    if args.from_json:
        out = json.loads(args.json.read_text())
    else:
        out = measure(shape, args.only.split(","), args.rounds)
        out["command"] = " ".join(["python bench/compile_bench.py", *(argv if argv is not None else sys.argv[1:])])
        args.json.write_text(json.dumps(out, indent=1))
    text = section(out, out.get("command", "python bench/compile_bench.py"))
    print(text)
    if not args.no_write:
        path = common.ROOT / "BENCHMARKS.md"
        old = path.read_text() if path.exists() else "# Benchmarks\n"
        shape_tag = "(n={}, q={}, m={})".format(*out["shape"])  # one section per shape
        path.write_text(common.merge_sections(old, text, lambda h: h.startswith(MARK) and shape_tag in h,
                                              own_preamble=False))
    rows = out["rows"].items()
    print(json.dumps({k: {"cpu": v["compile_cpu_s"], "step_us": v["step_cpu_s"] * 1e6} for k, v in rows}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
