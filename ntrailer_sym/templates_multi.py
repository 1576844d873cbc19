"""Fixed source included in every several-trains module: the rectangle-distance pair kernel and the
public API (the RK loop is ``templates.rk_loop(templates.TRAINS_LOOP)``)."""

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
