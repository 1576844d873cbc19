"""Fixed source included in every several-trains module (the RK loop adapted from ``templates``)."""

PAIR = '''

@njit(cache=True, nogil=True, error_model='numpy', inline='always')
def _sides(X, Y, c, s, A, B, scr, base):
    """Sides k = 0..3 (short sgn -1, +1, long sgn -1, +1) as start, direction, 1/|d|^2 into scr."""
    for k in range(4):
        sgn = -1.0 if k % 2 == 0 else 1.0
        if k < 2:
            scr[base + 5 * k] = X - sgn * A * c
            scr[base + 5 * k + 1] = Y - sgn * A * s
            scr[base + 5 * k + 2] = 2.0 * B * s
            scr[base + 5 * k + 3] = -2.0 * B * c
            scr[base + 5 * k + 4] = 0.25 / (B * B)
        else:
            scr[base + 5 * k] = X + sgn * B * s
            scr[base + 5 * k + 1] = Y - sgn * B * c
            scr[base + 5 * k + 2] = 2.0 * A * c
            scr[base + 5 * k + 3] = 2.0 * A * s
            scr[base + 5 * k + 4] = 0.25 / (A * A)


@njit(cache=True, nogil=True, error_model='numpy', inline='always')
def _pair(X1, Y1, c1, s1, A1, B1, X2, Y2, c2, s2, A2, B2, scr):
    """D = half the squared distance between two disjoint protective rectangles: the least of
    the 32 vertex-side terms (each vertex of one against each side of the other), with its
    derivatives in (X1, Y1, TH1, X2, Y2, TH2).

    The least term is found with plain values (sides precomputed in scr); the SymPy-derived
    kernel then gives its value and derivatives (the closest side parameter is held fixed:
    envelope theorem).
    """
    _sides(X2, Y2, c2, s2, A2, B2, scr, 0)
    _sides(X1, Y1, c1, s1, A1, B1, scr, 20)
    best = np.inf
    reach = np.inf  # (circumradius + sqrt(best))^2 of the rectangle whose sides are tested
    w_dir = 0
    w_lat = 1.0
    w_lon = 1.0
    w_side = 0
    for dirn in range(2):
        base = 0 if dirn == 0 else 20
        if dirn == 0:
            cx, cy, radius = X2, Y2, sqrt(A2 * A2 + B2 * B2)
        else:
            cx, cy, radius = X1, Y1, sqrt(A1 * A1 + B1 * B1)
        if best < np.inf:
            reach = (radius + sqrt(best)) ** 2
        for corner in range(4):
            lat = -1.0 if corner % 2 == 0 else 1.0
            lon = -1.0 if corner < 2 else 1.0
            if dirn == 0:
                px = X1 + lat * B1 * s1 + lon * A1 * c1
                py = Y1 - lat * B1 * c1 + lon * A1 * s1
            else:
                px = X2 + lat * B2 * s2 + lon * A2 * c2
                py = Y2 - lat * B2 * c2 + lon * A2 * s2
            # exact pruning: every point of the other rectangle lies within radius of its centre,
            # so this vertex cannot beat best if it is farther than radius + sqrt(best) from it
            if (px - cx) ** 2 + (py - cy) ** 2 >= reach:
                continue
            for side in range(4):
                o = base + 5 * side
                rx = px - scr[o]
                ry = py - scr[o + 1]
                dx = scr[o + 2]
                dy = scr[o + 3]
                t = _clamp((rx * dx + ry * dy) * scr[o + 4], -0.5, 0.5)
                ex = rx - t * dx
                ey = ry - t * dy
                v = ex * ex + ey * ey
                if v < best or v != v:
                    best = v
                    reach = (radius + sqrt(best)) ** 2 if best == best else np.inf
                    w_dir = dirn
                    w_lat = lat
                    w_lon = lon
                    w_side = side
    w_kind = 0 if w_side < 2 else 1
    w_sgn = -1.0 if w_side % 2 == 0 else 1.0
    if w_dir == 0:
        if w_kind == 0:
            v, d0, d1, d2, d3, d4, d5 = _vs_short(X1, Y1, c1, s1, A1, B1, X2, Y2, c2, s2, A2, B2, w_lat, w_lon, w_sgn)
        else:
            v, d0, d1, d2, d3, d4, d5 = _vs_long(X1, Y1, c1, s1, A1, B1, X2, Y2, c2, s2, A2, B2, w_lat, w_lon, w_sgn)
        return v, d0, d1, d2, d3, d4, d5
    if w_kind == 0:
        v, d0, d1, d2, d3, d4, d5 = _vs_short(X2, Y2, c2, s2, A2, B2, X1, Y1, c1, s1, A1, B1, w_lat, w_lon, w_sgn)
    else:
        v, d0, d1, d2, d3, d4, d5 = _vs_long(X2, Y2, c2, s2, A2, B2, X1, Y1, c1, s1, A1, B1, w_lat, w_lon, w_sgn)
    return v, d3, d4, d5, d0, d1, d2'''

PUBLIC_API = '''

@njit(cache=True, nogil=True, error_model='numpy')
def evaluate(x, p):
    """(L, L-dot, smallest barrier, its index) of the joint system at x (every train's state in order)."""
    grad = np.empty({nx})
    dx = np.empty({nx})
    work = np.zeros(WORK_SIZE)
    return _rhs(x, p, grad, work, dx, np.empty(0))


@njit(cache=True, nogil=True, error_model='numpy')
def lyapunov(x, p):
    """Joint L."""
    grad = np.empty({nx})
    work = np.zeros(WORK_SIZE)
    return _evaluate(x, p, grad, work, np.empty(0))[0]


@njit(cache=True, nogil=True, error_model='numpy')
def gradient(x, p):
    """Joint dL/dx."""
    grad = np.empty({nx})
    work = np.zeros(WORK_SIZE)
    _evaluate(x, p, grad, work, np.empty(0))
    return grad


@njit(cache=True, nogil=True, error_model='numpy')
def rhs(x, p):
    """Closed-loop x' of every train (controllers from the joint gradient)."""
    grad = np.empty({nx})
    dx = np.empty({nx})
    work = np.zeros(WORK_SIZE)
    _rhs(x, p, grad, work, dx, np.empty(0))
    return dx


@njit(cache=True, nogil=True, error_model='numpy')
def barriers(x, p):
    """Every barrier: each train's (its own order), then D_ij per pair of trains."""
    grad = np.empty({nx})
    work = np.zeros(WORK_SIZE)
    out = np.empty(N_BARRIERS)
    _evaluate(x, p, grad, work, out)
    return out'''

RK_LOOP = '''

@njit(cache=True, nogil=True, error_model='numpy')
def _record(rec_t, rec_x, rec_s, i, t, x, L, ldot, minb, h):
    rec_t[i] = t
    rec_x[i, :] = x
    rec_s[i, 0] = L
    rec_s[i, 1] = ldot
    rec_s[i, 2] = minb
    rec_s[i, 3] = h


@njit(cache=True, nogil=True, error_model='numpy')
def _all_finite(v):
    for k in range(v.shape[0]):
        if not np.isfinite(v[k]):
            return False
    return True


@njit(cache=True, nogil=True, error_model='numpy')
def integrate(x_init, p, tab_a, tab_b, dt, t_final, dt_min, record_dt, l_rtol, l_atol,
              xoff, targets, radii, v_tol, w_tol, stall_time, max_steps,
              rec_t, rec_x, rec_s, counters):
    """Guarded explicit Runge-Kutta with step halving for several trains (tableau tab_a, tab_b).

    Train a's state is x[xoff[a]:xoff[a+1]]; it has arrived when its tractor is within radii[a]
    of targets[a] with |v|, |omega| below the tolerances. Converged: every train arrived;
    stalled: every train stopped, not all arrived, for stall_time.

    A step is accepted only if every stage and the new state are inside the admissible
    domain (all barriers > 0 and finite) and L has not risen by more than
    l_rtol |L| + l_atol; otherwise it is retried with half the step, down to dt_min.
    After an accepted step the step doubles back towards dt.

    rec_s columns: L, L-dot, smallest barrier, step used.
    counters out: accepted, rejected, records, status (0 converged, 1 left-domain,
    2 stalled, 3 timeout), failing barrier index, t_end, failure kind (0 barrier,
    1 non-finite, 2 L increase), L increase at failure.
    """
    nx = x_init.shape[0]
    ns = tab_b.shape[0]
    k = np.zeros((ns, nx))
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
    L, ldot, minb, am = _rhs(x, p, grad, work, k[0], nobar)
    t = 0.0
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
    _record(rec_t, rec_x, rec_s, 0, t, x, L, ldot, minb, dt)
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
        for st in range(1, ns):
            for q in range(nx):
                acc = x[q]
                for jj in range(st):
                    acc += hh * tab_a[st, jj] * k[jj, q]
                xs[q] = acc
            _, _, mb, ai = _rhs(xs, p, grad, work, k[st], nobar)
            if not (mb > 0.0):
                ok = False
                bad = ai
                break
            if not _all_finite(k[st]):
                ok = False
                kind = 1
                break
        rise = 0.0
        if ok:
            for q in range(nx):
                acc = x[q]
                for jj in range(ns):
                    acc += hh * tab_b[jj] * k[jj, q]
                xn[q] = acc
            Ln, ldn, mbn, ain = _rhs(xn, p, grad, work, knew, nobar)
            if not (mbn > 0.0):
                ok = False
                bad = ain
            elif not (np.isfinite(Ln) and _all_finite(knew)):
                ok = False
                kind = 1
            elif Ln - L > l_rtol * abs(L) + l_atol:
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
        t += hh
        accepted += 1
        h = min(2.0 * hh, dt)
        if t >= next_rec - 1e-9 * dt and nrec < cap:
            _record(rec_t, rec_x, rec_s, nrec, t, x, Ln, ldn, mbn, hh)
            nrec += 1
            while next_rec <= t + 1e-9 * dt:
                next_rec += record_dt
        slow = True
        arrived = True
        for a in range(radii.shape[0]):
            o = xoff[a]
            e = xoff[a + 1]
            dist = sqrt((x[o] - targets[a, 0]) ** 2 + (x[o + 1] - targets[a, 1]) ** 2)
            slow_a = abs(x[e - 2]) < v_tol and abs(x[e - 1]) < w_tol
            slow = slow and slow_a
            arrived = arrived and slow_a and dist <= radii[a]
        if arrived:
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
        Lf, ldf, mbf, _ = _rhs(x, p, grad, work, knew, nobar)
        _record(rec_t, rec_x, rec_s, nrec, t, x, Lf, ldf, mbf, h)
        nrec += 1
    counters[0] = accepted
    counters[1] = rejected
    counters[2] = nrec
    counters[3] = status
    counters[4] = fail_index
    counters[5] = t
    counters[6] = fail_kind
    counters[7] = fail_rise'''
