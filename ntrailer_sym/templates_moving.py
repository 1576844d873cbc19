"""Fixed source included in every moving-obstacle module (time and the motion vector ``mo``
are kernel inputs). Kept apart from ``templates`` so the static modules stay byte-identical."""

MOTION = '''

@njit(cache=True, nogil=True, error_model='numpy')
def _pos(a):
    return a if a > 0.0 else 0.0


@njit(cache=True, nogil=True, error_model='numpy')
def _motion(t, mo, count, work, base):
    """Displacement and velocity of every obstacle at time t into work[base + 4k: base + 4k + 4].

    mo = [kappa, eps, (start, count, extrapolate) per obstacle, knots (t, dx, dy) ...]
    (moving.motion_vector). Linear between knots, right derivative at a knot; before the
    first and after the last knot the displacement is held (velocity 0) unless extrapolate.
    """
    for k in range(count):
        head = 2 + 3 * k
        start = int(mo[head])
        nk = int(mo[head + 1])
        extrapolate = mo[head + 2] > 0.5
        ox = 0.0
        oy = 0.0
        vx = 0.0
        vy = 0.0
        if nk == 1:
            ox = mo[start + 1]
            oy = mo[start + 2]
        elif nk >= 2:
            j = 0
            while j < nk - 2 and t >= mo[start + 3 * (j + 1)]:
                j += 1
            a = start + 3 * j
            b = a + 3
            sx = (mo[b + 1] - mo[a + 1]) / (mo[b] - mo[a])
            sy = (mo[b + 2] - mo[a + 2]) / (mo[b] - mo[a])
            if extrapolate or (t >= mo[a] and t < mo[b]):
                ox = mo[a + 1] + sx * (t - mo[a])
                oy = mo[a + 2] + sy * (t - mo[a])
                vx = sx
                vy = sy
            elif t < mo[a]:
                ox = mo[a + 1]
                oy = mo[a + 2]
            else:
                ox = mo[b + 1]
                oy = mo[b + 2]
        work[base + 4 * k] = ox
        work[base + 4 * k + 1] = oy
        work[base + 4 * k + 2] = vx
        work[base + 4 * k + 3] = vy'''

PUBLIC_API = '''

@njit(cache=True, nogil=True, error_model='numpy')
def evaluate(x, t, p, mo):
    """(L, L-dot, sigma1, sigma2, smallest barrier, its index, dL/dt) at state x = ({state_doc}), time t."""
    grad = np.empty({nx})
    dx = np.empty({nx})
    work = np.empty(WORK_SIZE)
    return _rhs(x, t, p, mo, grad, work, dx, np.empty(0))


@njit(cache=True, nogil=True, error_model='numpy')
def lyapunov(x, t, p, mo):
    """L(x, t): eq (15) with the obstacles at their positions at time t."""
    grad = np.empty({nx})
    work = np.empty(WORK_SIZE)
    return _evaluate(x, t, p, mo, grad, work, np.empty(0))[0]


@njit(cache=True, nogil=True, error_model='numpy')
def lyapunov_t(x, t, p, mo):
    """dL/dt at fixed x (the obstacles' motion only)."""
    grad = np.empty({nx})
    work = np.empty(WORK_SIZE)
    return _evaluate(x, t, p, mo, grad, work, np.empty(0))[6]


@njit(cache=True, nogil=True, error_model='numpy')
def gradient(x, t, p, mo):
    """dL/dx at time t in state order ({state_doc})."""
    grad = np.empty({nx})
    work = np.empty(WORK_SIZE)
    _evaluate(x, t, p, mo, grad, work, np.empty(0))
    return grad


@njit(cache=True, nogil=True, error_model='numpy')
def rhs(x, t, p, mo):
    """Closed-loop x' with the compensated controllers, state order ({state_doc})."""
    grad = np.empty({nx})
    dx = np.empty({nx})
    work = np.empty(WORK_SIZE)
    _rhs(x, t, p, mo, grad, work, dx, np.empty(0))
    return dx


@njit(cache=True, nogil=True, error_model='numpy')
def barriers(x, t, p, mo):
    """Every barrier value at time t in the order of layout.barrier_name (all must be > 0)."""
    grad = np.empty({nx})
    work = np.empty(WORK_SIZE)
    out = np.empty(N_BARRIERS)
    _evaluate(x, t, p, mo, grad, work, out)
    return out


@njit(cache=True, nogil=True, error_model='numpy')
def motion(t, mo):
    """(N_ELLIPSES + N_LINES, 4): displacement x, y and velocity x, y of every obstacle at t."""
    count = N_ELLIPSES + N_LINES
    work = np.empty(4 * count)
    _motion(t, mo, count, work, 0)
    return work.reshape((count, 4))'''

RK_LOOP = '''

@njit(cache=True, nogil=True, error_model='numpy')
def _record(rec_t, rec_x, rec_s, i, t, x, L, ldot, s1, s2, minb, h, lt):
    rec_t[i] = t
    rec_x[i, :] = x
    rec_s[i, 0] = L
    rec_s[i, 1] = ldot
    rec_s[i, 2] = s1
    rec_s[i, 3] = s2
    rec_s[i, 4] = minb
    rec_s[i, 5] = h
    rec_s[i, 6] = lt


@njit(cache=True, nogil=True, error_model='numpy')
def _all_finite(v):
    for k in range(v.shape[0]):
        if not np.isfinite(v[k]):
            return False
    return True


@njit(cache=True, nogil=True, error_model='numpy')
def integrate(x_init, p, mo, tab_a, tab_b, dt, t_final, dt_min, record_dt, l_rtol, l_atol,
              target_x, target_y, target_radius, v_tol, w_tol, stall_time, max_steps,
              rec_t, rec_x, rec_s, counters):
    """Guarded explicit Runge-Kutta with step halving, time-dependent obstacles.

    Stage s is evaluated at time t + c_s h (c_s = row sums of tab_a), so the barriers are
    tested with the obstacles where they are at each stage. A step is accepted only if
    every stage and the new state are admissible (all barriers > 0 and finite) and L has not
    risen by more than l_rtol |L| + l_atol + 2 h max(0, largest L-dot over the stages and the
    new state): L may rise where dL/dt does, by about h L-dot; a rise far beyond that is a
    numerical error. With static obstacles (L-dot <= 0) this is the static rule.

    rec_s columns: L, L-dot, sigma1, sigma2, smallest barrier, step used, dL/dt.
    counters as in the static loop.
    """
    nx = x_init.shape[0]
    ns = tab_b.shape[0]
    k = np.zeros((ns, nx))
    c = np.zeros(ns)
    for st in range(ns):
        for jj in range(st):
            c[st] += tab_a[st, jj]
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
    t = 0.0
    L, ldot, s1, s2, minb, am, lt = _rhs(x, t, p, mo, grad, work, k[0], nobar)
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
    _record(rec_t, rec_x, rec_s, 0, t, x, L, ldot, s1, s2, minb, dt, lt)
    nrec = 1
    next_rec = record_dt
    h = dt
    slow_since = -1.0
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
        bad = -1
        ldot_max = ldot if ldot > 0.0 else 0.0
        for st in range(1, ns):
            for q in range(nx):
                acc = x[q]
                for jj in range(st):
                    acc += hh * tab_a[st, jj] * k[jj, q]
                xs[q] = acc
            _, lds, _, _, mb, ai, _ = _rhs(xs, t + c[st] * hh, p, mo, grad, work, k[st], nobar)
            if not (mb > 0.0):
                ok = False
                bad = ai
                break
            if not _all_finite(k[st]):
                ok = False
                kind = 1
                break
            if lds > ldot_max:
                ldot_max = lds
        rise = 0.0
        if ok:
            for q in range(nx):
                acc = x[q]
                for jj in range(ns):
                    acc += hh * tab_b[jj] * k[jj, q]
                xn[q] = acc
            Ln, ldn, s1n, s2n, mbn, ain, ltn = _rhs(xn, t + hh, p, mo, grad, work, knew, nobar)
            if ldn > ldot_max:
                ldot_max = ldn
            if not (mbn > 0.0):
                ok = False
                bad = ain
            elif not (np.isfinite(Ln) and _all_finite(knew)):
                ok = False
                kind = 1
            elif Ln - L > l_rtol * abs(L) + l_atol + 2.0 * hh * ldot_max:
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
        L = Ln
        ldot = ldn
        t += hh
        accepted += 1
        h = min(2.0 * hh, dt)
        if t >= next_rec - 1e-9 * dt and nrec < cap:
            _record(rec_t, rec_x, rec_s, nrec, t, x, Ln, ldn, s1n, s2n, mbn, hh, ltn)
            nrec += 1
            while next_rec <= t + 1e-9 * dt:
                next_rec += record_dt
        dist = sqrt((x[0] - target_x) ** 2 + (x[1] - target_y) ** 2)
        slow = abs(x[nx - 2]) < v_tol and abs(x[nx - 1]) < w_tol
        if slow and dist <= target_radius:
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
    # always keep the final state
    if nrec < cap and rec_t[nrec - 1] != t:
        Lf, ldf, s1f, s2f, mbf, _, ltf = _rhs(x, t, p, mo, grad, work, knew, nobar)
        _record(rec_t, rec_x, rec_s, nrec, t, x, Lf, ldf, s1f, s2f, mbf, h, ltf)
        nrec += 1
    counters[0] = accepted
    counters[1] = rejected
    counters[2] = nrec
    counters[3] = status
    counters[4] = fail_index
    counters[5] = t
    counters[6] = fail_kind
    counters[7] = fail_rise'''
