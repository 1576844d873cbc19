"""The guarded explicit Runge-Kutta loop emitted into every module (one text, shaped by the Variant)."""

import re
from dataclasses import dataclass

from ..variant import Variant
from .state import COORDINATE_SUFFIX


@dataclass(frozen=True)
class LoopVariant:
    """What one kind of module's guarded RK loop differs in (``rk_loop``).

    outputs: what ``_rhs`` returns, in order; ``index`` is the smallest barrier's index, every
    other output is recorded (with the step used right after ``minb``). timed: ``_rhs`` takes the
    time after the state and ``mo`` after ``p`` (moving obstacles), each stage is evaluated at its
    own time and L may rise by about h L-dot. trains: a target per train, all must arrive.
    """

    outputs: tuple[str, ...]
    doc: str
    timed: bool = False
    trains: bool = False


_STATIC_DOC = """Guarded explicit Runge-Kutta with step halving (tableau tab_a, tab_b).

    A step is accepted only if every stage and the new state are inside the admissible
    domain (all barriers > 0 and finite) and L has not risen by more than
    l_rtol |L| + l_atol; otherwise it is retried with half the step, down to dt_min.
    After an accepted step the step doubles back towards dt.
    With arrive_without_stopping > 0, reaching target_radius ends the run as converged
    whatever the speed (a leg of a route ends there and the next one starts moving).

    rec_s columns: L, L-dot, sigma1, sigma2, smallest barrier, step used.
    counters out: accepted, rejected, records, status (0 converged, 1 left-domain,
    2 stalled, 3 timeout, 4 record buffer full), failing barrier index, t_end, failure
    kind (0 barrier, 1 non-finite, 2 L increase), L increase at failure; with 16 entries
    also the carry [9..12] = t, h, next record time, slow-since.  Status 4 stops right
    after a record filled the buffer; called again with x_init = that state, counters[8] = 1
    and the carry in place, it continues into fresh buffers exactly as if never stopped.
    """

_MOVING_DOC = """Guarded explicit Runge-Kutta with step halving, time-dependent obstacles.

    Stage s is evaluated at time t + c_s h (c_s = row sums of tab_a), so the barriers are
    tested with the obstacles where they are at each stage. A step is accepted only if
    every stage and the new state are admissible (all barriers > 0 and finite) and L has not
    risen by more than l_rtol |L| + l_atol + 2 h max(0, largest L-dot over the stages and the
    new state): L may rise where dL/dt does, by about h L-dot; a rise far beyond that is a
    numerical error. With static obstacles (L-dot <= 0) this is the static rule.

    rec_s columns: L, L-dot, sigma1, sigma2, smallest barrier, step used, dL/dt.
    counters, status 4 (record buffer full) and the resume with the carry as in the static loop.
    """

_TRAINS_DOC = """Guarded explicit Runge-Kutta with step halving for several trains (tableau tab_a, tab_b).

    Train a's state is x[xoff[a]:xoff[a+1]]; it has arrived when its tractor is within radii[a]
    of targets[a] with |v|, |omega| below the tolerances. Converged: every train arrived;
    stalled: every train stopped, not all arrived, for stall_time.

    A step is accepted only if every stage and the new state are inside the admissible
    domain (all barriers > 0 and finite) and L has not risen by more than
    l_rtol |L| + l_atol; otherwise it is retried with half the step, down to dt_min.
    After an accepted step the step doubles back towards dt.

    rec_s columns: L, L-dot, smallest barrier, step used.
    counters, status 4 (record buffer full) and the resume with the carry as in the static loop.
    """

_TIMED_TRAINS_DOC = """Guarded explicit Runge-Kutta with step halving for several trains among moving obstacles.

    Train a's state is x[xoff[a]:xoff[a+1]]; it has arrived when its tractor is within radii[a]
    of targets[a] with |v|, |omega| below the tolerances. Converged: every train arrived;
    stalled: every train stopped, not all arrived, for stall_time.

    Stage s is evaluated at time t + c_s h (c_s = row sums of tab_a). A step is accepted only if
    every stage and the new state are admissible (all barriers > 0 and finite) and L has not
    risen by more than l_rtol |L| + l_atol + 2 h max(0, largest L-dot over the stages and the
    new state), as for one train among moving obstacles.

    rec_s columns: L, L-dot, smallest barrier, step used, dL/dt.
    counters, status 4 (record buffer full) and the resume with the carry as in the static loop.
    """


def loop_variant(variant: Variant) -> LoopVariant:
    """What the loop of ``variant`` differs in: _rhs's outputs are the record columns with the
    smallest barrier's index where the step used is recorded."""
    outputs = tuple("index" if c == "h" else c for c in variant.record_columns)
    doc = {(False, False): _STATIC_DOC, (True, False): _MOVING_DOC, (False, True): _TRAINS_DOC,
           (True, True): _TIMED_TRAINS_DOC}[(variant.timed, variant.several)]
    return LoopVariant(outputs, doc, timed=variant.timed, trains=variant.several)

# What each output of _rhs is called where the loop unpacks it: at the start, in a stage, at the
# new state and at the final state ("_" where the loop does not use it).
_NAMES = {
    "start": {"L": "L", "ldot": "ldot", "s1": "s1", "s2": "s2", "minb": "minb", "index": "am", "lt": "lt"},
    "stage": {"minb": "mb", "index": "ai"},
    "new": {"L": "Ln", "ldot": "ldn", "s1": "s1n", "s2": "s2n", "minb": "mbn", "index": "ain", "lt": "ltn"},
    "final": {"L": "Lf", "ldot": "ldf", "s1": "s1f", "s2": "s2f", "minb": "mbf", "lt": "ltf"},
}

_STAGE_TIMES = """
    c = np.zeros(ns)
    for st in range(ns):
        for jj in range(st):
            c[st] += tab_a[st, jj]"""

_ARRIVAL_ONE = """
        dist = sqrt((x[0] - target_x) ** 2 + (x[1] - target_y) ** 2)
        slow = abs(x[nx - 2]) < v_tol and abs(x[nx - 1]) < w_tol
        if dist <= target_radius and (slow or arrive_without_stopping > 0.0):"""

_ARRIVAL_TRAINS = """
        slow = True
        arrived = True
        for a in range(radii.shape[0]):
            o = xoff[a]
            e = xoff[a + 1]
            dist = sqrt((x[o] - targets[a, 0]) ** 2 + (x[o + 1] - targets[a, 1]) ** 2)
            slow_a = abs(x[e - 2]) < v_tol and abs(x[e - 1]) < w_tol
            slow = slow and slow_a
            arrived = arrived and slow_a and dist <= radii[a]
        if arrived:"""


def rk_loop(variant: Variant, coordinates: str = "direct") -> str:
    """The guarded RK loop (``_record``, ``_all_finite``, ``integrate``) of ``variant``'s module.

    One text serves every variant; all of them grow their record buffer by the same
    stop-and-resume protocol (status 4, carry in counters[9:13]). For "accurate" coordinates
    every function it defines and the kernels it calls get the suffix "_accurate".
    """
    text = _loop_text(loop_variant(variant))
    suffix = COORDINATE_SUFFIX[coordinates]
    if not suffix:
        return text
    names = re.findall(r"^def (\w+)\(", text, flags=re.M) + ["_rhs", "_evaluate"]
    pattern = re.compile(r"(?<![\w.])(" + "|".join(map(re.escape, names)) + r")\(")
    return pattern.sub(lambda match: f"{match.group(1)}{suffix}(", text)


def _loop_text(variant: LoopVariant) -> str:
    out = variant.outputs
    timed = variant.timed
    cut = out.index("index")
    stage_names = {**_NAMES["stage"], **({"ldot": "lds"} if timed else {})}

    def unpack(where: str) -> str:
        names = stage_names if where == "stage" else _NAMES[where]
        return ", ".join(names.get(o, "_") for o in out)

    def call(state: str, time: str, into: str) -> str:
        data = f"{time}, p, mo" if timed else "p"
        return f"_rhs({state}, {data}, grad, work, {into}, nobar)"

    def record(row: str, where: str, step: str) -> str:
        values = [_NAMES[where][o] for o in out[:cut]] + [step] + [_NAMES[where][o] for o in out[cut + 1:]]
        return f"_record(rec_t, rec_x, rec_s, {row}, t, x, {', '.join(values)})"

    columns = [*out[:cut], "h", *out[cut + 1:]]
    legs = not (timed or variant.trains)  # only static runs have escape legs (arrive_without_stopping)
    arrival = _ARRIVAL_TRAINS if variant.trains else _ARRIVAL_ONE
    if not legs:
        arrival = arrival.replace(" and (slow or arrive_without_stopping > 0.0):", " and slow:")
    # the moving-obstacle rule for a rise of L: track the largest L-dot over the step's stages
    extra = dict.fromkeys(("init", "stage", "new", "accept"), "")
    if timed:
        extra = {"init": "\n        ldot_max = ldot if ldot > 0.0 else 0.0",
                 "stage": "\n            if lds > ldot_max:\n                ldot_max = lds",
                 "new": "\n            if ldn > ldot_max:\n                ldot_max = ldn",
                 "accept": "\n        ldot = ldn"}
    record_body = "\n".join(f"    rec_s[i, {j}] = {name}" for j, name in enumerate(columns))
    if timed:  # the first evaluation is at the run's time (the carried one on resume)
        start = f"\n    t = counters[9] if resume else 0.0\n    {unpack('start')} = {call('x', 't', 'k[0]')}"
    else:
        start = f"\n    {unpack('start')} = {call('x', 't', 'k[0]')}\n    t = 0.0"
    return f"""

@njit(cache=True, nogil=True, error_model='numpy')
def _record(rec_t, rec_x, rec_s, i, t, x, {', '.join(columns)}):
    rec_t[i] = t
    for q in range(x.shape[0]):
        rec_x[i, q] = x[q]
{record_body}


@njit(cache=True, nogil=True, error_model='numpy')
def _all_finite(v):
    for k in range(v.shape[0]):
        if not np.isfinite(v[k]):
            return False
    return True


@njit(cache=True, nogil=True, error_model='numpy')
def integrate(x_init, {"p, mo" if timed else "p"}, tab_a, tab_b, dt, t_final, dt_min, record_dt, l_rtol, l_atol,
              {"xoff, targets, radii" if variant.trains else "target_x, target_y, target_radius"}, v_tol, w_tol, \
stall_time, max_steps,
              rec_t, rec_x, rec_s, counters{", arrive_without_stopping=0.0" if legs else ""}):
    \"\"\"{variant.doc}\"\"\"
    nx = x_init.shape[0]
    ns = tab_b.shape[0]
    k = np.zeros((ns, nx)){_STAGE_TIMES if timed else ""}
    x = x_init.copy()
    xs = np.empty(nx)
    xn = np.empty(nx)
    knew = np.empty(nx)
    grad = np.empty(nx)
    work = np.empty(WORK_SIZE)
    nobar = np.empty(0)
    cap = rec_t.shape[0]
    accepted = 0
    rejected = 0
    nrec = np.int64(0)  # not a literal 0: _record compiles once
    status = 3
    fail_index = -1
    fail_kind = -1
    fail_rise = 0.0
    resume = counters.shape[0] >= 16 and counters[8] > 0.0{start}
    if not (minb > 0.0) or not np.isfinite(L) or not _all_finite(k[0]):
        counters[0] = 0
        counters[1] = 0
        counters[2] = 0
        counters[3] = 1
        counters[4] = am
        counters[5] = 0.0
        counters[6] = 0 if not (minb > 0.0) else 1
        counters[7] = 0.0
        return
    {record("nrec", "start", "dt")}
    nrec = 1
    next_rec = record_dt
    h = dt
    slow_since = -1.0
    if resume:  # continue a run stopped by a full buffer: its state x is already recorded
        accepted, rejected = int(counters[0]), int(counters[1])
        t, h, next_rec, slow_since = counters[9], counters[10], counters[11], counters[12]
        nrec = 0
    t_start = t
    while True:
        if t >= t_final * (1.0 - 1e-14):
            status = 3
            break
        if accepted + rejected >= max_steps:
            status = 3
            break
        hh = min(h, t_final - t)
        ok = True
        kind = 0
        bad = -1{extra["init"]}
        for st in range(1, ns):
            for q in range(nx):
                acc = x[q]
                for jj in range(st):
                    acc += hh * tab_a[st, jj] * k[jj, q]
                xs[q] = acc
            {unpack("stage")} = {call("xs", "t + c[st] * hh", "k[st]")}
            if not (mb > 0.0):
                ok = False
                bad = ai
                break
            if not _all_finite(k[st]):
                ok = False
                kind = 1
                break{extra["stage"]}
        rise = 0.0
        if ok:
            for q in range(nx):
                acc = x[q]
                for jj in range(ns):
                    acc += hh * tab_b[jj] * k[jj, q]
                xn[q] = acc
            {unpack("new")} = {call("xn", "t + hh", "knew")}{extra["new"]}
            if not (mbn > 0.0):
                ok = False
                bad = ain
            elif not (np.isfinite(Ln) and _all_finite(knew)):
                ok = False
                kind = 1
            elif Ln - L > l_rtol * abs(L) + l_atol{" + 2.0 * hh * ldot_max" if timed else ""}:
                ok = False
                kind = 2
                rise = Ln - L
                bad = ain
        if not ok:
            rejected += 1
            h = 0.5 * hh
            if h < dt_min:
                status = 1
                fail_index = bad
                fail_kind = kind
                fail_rise = rise
                break
            continue
        for q in range(nx):
            x[q] = xn[q]
            k[0, q] = knew[q]
        L = Ln{extra["accept"]}
        t += hh
        accepted += 1
        h = min(2.0 * hh, dt)
        if t >= next_rec - 1e-9 * dt and nrec < cap:
            {record("nrec", "new", "hh")}
            nrec += 1
            while next_rec <= t + 1e-9 * dt:
                next_rec += record_dt{arrival}
            status = 0
            break
        if slow:
            if slow_since < 0.0:
                slow_since = t
            elif t - slow_since >= stall_time:
                status = 2
                break
        else:
            slow_since = -1.0
        if nrec == cap:
            status = 4
            break
    # always keep the final state
    if nrec < cap and (rec_t[nrec - 1] if nrec > 0 else t_start) != t:
        {unpack("final")} = {call("x", "t", "knew")}
        {record("nrec", "final", "h")}
        nrec += 1
    counters[0] = accepted
    counters[1] = rejected
    counters[2] = nrec
    counters[3] = status
    counters[4] = fail_index
    counters[5] = t
    counters[6] = fail_kind
    counters[7] = fail_rise
    if counters.shape[0] >= 16:
        counters[9] = t
        counters[10] = h
        counters[11] = next_rec
        counters[12] = slow_since"""
