"""Fixed source included in every moving-obstacle module (time and the motion vector ``mo``
are kernel inputs): the motion evaluation and the public API. Kept apart from ``templates`` so the
static modules stay byte-identical; the RK loop is ``templates.rk_loop(templates.MOVING_LOOP)``."""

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
