"""Fixed (shape-independent) source included in every generated module.

Kept as text because the integrator loop must live in the same ``cache=True`` module as
the kernels it calls: numba cannot cache a function that receives another jitted
function as an argument reliably, and a module-level call is inlined by LLVM.
"""

from dataclasses import dataclass

HELPERS = '''

@njit(cache=True, nogil=True, error_model='numpy', inline='always')
def _clamp(t, lo, hi):
    return lo if t < lo else (hi if t > hi else t)


@njit(cache=True, nogil=True, error_model='numpy', inline='always')
def _inside(t, lo, hi):
    return 1.0 if (t > lo and t < hi) else 0.0


@njit(cache=True, nogil=True, error_model='numpy', inline='always')
def _at_or_below(a, b):
    return 1.0 if a <= b else 0.0


@njit(cache=True, nogil=True, error_model='numpy', inline='always')
def _gdiv(num, den):
    # den vanishes only when a side and a segment are parallel; the clamp that follows
    # makes any value in [0, 1] correct there (errata, eqs 9-10), so return 0 and keep
    # every derivative finite.
    return 0.0 if abs(den) < 1e-100 else num / den


# Exact segment-crossing test for the segment barriers (R, R*).  Rounding can leave R a
# tiny positive number (4.4e-34 was seen) where a side properly crosses a segment, so the
# kernel sets R = 0 whenever the side, with the floating-point endpoints computed by
# _side_end below, meets the segment.  Orientation signs are exact: Shewchuk's filter,
# then an error-free expansion (Dekker products, Knuth sums) when the filter cannot decide.
# Exact as long as no product of two coordinates underflows (|product| > 2^-969 or 0).
# Not inlined and compiled without fastmath, so no FMA contraction can alter the
# error-free transformations.

@njit(cache=True, nogil=True, error_model='numpy')
def _two_sum(a, b):
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


@njit(cache=True, nogil=True, error_model='numpy')
def _two_prod(a, b):
    p = a * b
    t = 134217729.0 * a
    ah = t - (t - a)
    al = a - ah
    t = 134217729.0 * b
    bh = t - (t - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


@njit(cache=True, nogil=True, error_model='numpy')
def _orient_exact(ax, ay, bx, by, cx, cy):
    # (b - a) x (c - a) = bx cy - bx ay - ax cy - by cx + by ax + ay cx, summed exactly
    terms = np.empty(12)
    terms[0], terms[1] = _two_prod(bx, cy)
    terms[2], terms[3] = _two_prod(-bx, ay)
    terms[4], terms[5] = _two_prod(-ax, cy)
    terms[6], terms[7] = _two_prod(-by, cx)
    terms[8], terms[9] = _two_prod(by, ax)
    terms[10], terms[11] = _two_prod(ay, cx)
    h = np.zeros(12)  # Shewchuk's grow-expansion: nonoverlapping, increasing magnitude
    for i in range(12):
        q = terms[i]
        for j in range(i):
            q, h[j] = _two_sum(q, h[j])
        h[i] = q
    for j in range(11, -1, -1):
        if h[j] != 0.0:
            return 1.0 if h[j] > 0.0 else -1.0
    return 0.0


@njit(cache=True, nogil=True, error_model='numpy')
def _orient(ax, ay, bx, by, cx, cy):
    """Exact sign of the orientation of (a, b, c): +1 counter-clockwise, -1 clockwise, 0 collinear."""
    left = (ax - cx) * (by - cy)
    right = (ay - cy) * (bx - cx)
    det = left - right
    if left > 0.0:
        if right <= 0.0:
            return 1.0 if det > 0.0 else (-1.0 if det < 0.0 else 0.0)
        detsum = left + right
    elif left < 0.0:
        if right >= 0.0:
            return 1.0 if det > 0.0 else (-1.0 if det < 0.0 else 0.0)
        detsum = -left - right
    else:
        return _orient_exact(ax, ay, bx, by, cx, cy)
    if abs(det) >= 3.3306690738754716e-16 * detsum:  # Shewchuk's ccwerrboundA = (3 + 16 eps) eps
        return 1.0 if det > 0.0 else -1.0
    return _orient_exact(ax, ay, bx, by, cx, cy)


@njit(cache=True, nogil=True, error_model='numpy')
def _segments_meet(px, py, qx, qy, ax, ay, bx, by):
    """Whether the closed segments pq and ab share a point (exact for these floats)."""
    if max(px, qx) < min(ax, bx) or max(ax, bx) < min(px, qx):
        return False
    if max(py, qy) < min(ay, by) or max(ay, by) < min(py, qy):
        return False
    d1 = _orient(ax, ay, bx, by, px, py)
    d2 = _orient(ax, ay, bx, by, qx, qy)
    if d1 * d2 > 0.0:
        return False
    d3 = _orient(px, py, qx, qy, ax, ay)
    d4 = _orient(px, py, qx, qy, bx, by)
    # collinear (all four 0): the bounding boxes overlap, so the segments do
    return d3 * d4 <= 0.0


@njit(cache=True, nogil=True, error_model='numpy')
def _side_end(X, Y, c, s, A, B, k, end):
    """Endpoint end (+1 or -1) of side k of a body's rectangle: k = 0, 1 short sides j = 1, 2
    (centre C - (-1)^j A u), k = 2, 3 long sides j = 1, 2 (centre C + (-1)^j B m)."""
    sgn = -1.0 if k % 2 == 0 else 1.0
    if k < 2:
        cx = X - sgn * (A * c)
        cy = Y - sgn * (A * s)
        hx = B * s
        hy = -(B * c)
    else:
        cx = X + sgn * (B * s)
        cy = Y - sgn * (B * c)
        hx = A * c
        hy = A * s
    return cx + end * hx, cy + end * hy


@njit(cache=True, nogil=True, error_model='numpy', inline='always')
def _may_meet(X, Y, c, s, A, B, a1, b1, a2, b2):
    """False only if no side of the rectangle can meet the segment: the segment's bounding
    box misses the rectangle's, widened by a bound on the rounding of _side_end."""
    ex = A * abs(c) + B * abs(s)
    ey = A * abs(s) + B * abs(c)
    pad = 1e-15 * (abs(X) + abs(Y) + A + B) + 1e-300
    if min(a1, a2) > X + ex + pad or max(a1, a2) < X - ex - pad:
        return False
    return not (min(b1, b2) > Y + ey + pad or max(b1, b2) < Y - ey - pad)


@njit(cache=True, nogil=True, error_model='numpy')
def _side_meets_segment(X, Y, c, s, A, B, k, a1, b1, a2, b2):
    px, py = _side_end(X, Y, c, s, A, B, k, 1.0)
    qx, qy = _side_end(X, Y, c, s, A, B, k, -1.0)
    return _segments_meet(px, py, qx, qy, a1, b1, a2, b2)'''

# Emitted once per state coordinate system (codegen.COORDINATE_SUFFIX): suffix "" takes the state x
# in the paper's variables, suffix "_accurate" takes z = (x0 - tau1, y0 - tau2, theta..., u, r) with
# v = v_max tanh u, omega = omega_max tanh r.
PUBLIC_API = '''

@njit(cache=True, nogil=True, error_model='numpy')
def evaluate{suffix}(x, p):
    """(L, L-dot, sigma1, sigma2, smallest barrier, its index) at state x = ({state_doc})."""
    grad = np.empty({nx})
    dx = np.empty({nx})
    work = np.empty(WORK_SIZE)
    return _rhs{suffix}(x, p, grad, work, dx, np.empty(0))


@njit(cache=True, nogil=True, error_model='numpy')
def lyapunov{suffix}(x, p):
    """L(x), eq (15)."""
    grad = np.empty({nx})
    work = np.empty(WORK_SIZE)
    return _evaluate{suffix}(x, p, grad, work, np.empty(0))[0]


@njit(cache=True, nogil=True, error_model='numpy')
def gradient{suffix}(x, p):
    """dL/dx in state order ({state_doc}), {coordinates} coordinates."""
    grad = np.empty({nx})
    work = np.empty(WORK_SIZE)
    _evaluate{suffix}(x, p, grad, work, np.empty(0))
    return grad


@njit(cache=True, nogil=True, error_model='numpy')
def rhs{suffix}(x, p):
    """Closed-loop x' (eq 1 with the controllers of eq 18), state order ({state_doc})."""
    grad = np.empty({nx})
    dx = np.empty({nx})
    work = np.empty(WORK_SIZE)
    _rhs{suffix}(x, p, grad, work, dx, np.empty(0))
    return dx


@njit(cache=True, nogil=True, error_model='numpy')
def controls{suffix}(x, p):
    """(sigma1, sigma2), eq (18) with denominators 1 + alpha F / S^2."""
    out = evaluate{suffix}(x, p)
    return out[2], out[3]


@njit(cache=True, nogil=True, error_model='numpy')
def lyapunov_dot{suffix}(x, p):
    """grad L . x' under the generated controllers (should equal -delta1 v^2 - delta2 omega^2)."""
    return evaluate{suffix}(x, p)[1]


@njit(cache=True, nogil=True, error_model='numpy')
def barriers{suffix}(x, p):
    """Every barrier value in the order of layout.barrier_name (all must be > 0)."""
    grad = np.empty({nx})
    work = np.empty(WORK_SIZE)
    out = np.empty(N_BARRIERS)
    _evaluate{suffix}(x, p, grad, work, out)
    return out'''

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

STATIC_LOOP = LoopVariant(("L", "ldot", "s1", "s2", "minb", "index"), _STATIC_DOC)
MOVING_LOOP = LoopVariant(("L", "ldot", "s1", "s2", "minb", "index", "lt"), _MOVING_DOC, timed=True)
TRAINS_LOOP = LoopVariant(("L", "ldot", "minb", "index"), _TRAINS_DOC, trains=True)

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


def rk_loop(variant: LoopVariant) -> str:
    """The guarded RK loop (``_record``, ``_all_finite``, ``integrate``) of one kind of module.

    One text serves the static, moving-obstacle and several-train modules; all of them grow
    their record buffer by the same stop-and-resume protocol (status 4, carry in counters[9:13]).
    """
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
    rec_x[i, :] = x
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
    nrec = 0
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
    {record("0", "start", "dt")}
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
        x[:] = xn
        k[0, :] = knew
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


RK_LOOP = rk_loop(STATIC_LOOP)
