"""Fixed (shape-independent) source included in the generated modules: the helpers of every module,
the obstacles' motion (moving obstacles) and the rectangle-distance pair kernel (several trains).

Kept as text because the integrator loop must live in the same ``cache=True`` module as
the kernels it calls: numba cannot cache a function that receives another jitted
function as an argument reliably, and a module-level call is inlined by LLVM.
"""

HELPERS = '''

try:  # numba's documented compiler-pipeline API (without it: numba's own pipeline)
    from numba.core import typed_passes, untyped_passes
    from numba.core.compiler import CompilerBase, DefaultPassBuilder
    from numba.core.compiler_machinery import PassManager
    PASSES = (untyped_passes.TranslateByteCode, untyped_passes.FixupArgs, untyped_passes.IRProcessing,
              untyped_passes.InlineInlinables, typed_passes.NopythonTypeInference,
              typed_passes.PreLowerStripPhis)
except (ImportError, AttributeError):
    PIPELINE = None
else:
    class PIPELINE(CompilerBase):
        """numba's nopython pipeline with only the passes this straight-line code needs: no SSA
        reconstruction (numba then gives a name one type for all its assignments; the code never
        mixes kinds in one name), no closure, with-block, literal-unroll or dead-branch passes and
        no rewrites (the code has none of their constructs: no array expressions, constant
        raises or closures). About a quarter of a cold compile saved (bench/compile_bench.py,
        the pipeline row), the same bits computed in the same step time."""

        def define_pipelines(self):
            self.state.flags.enable_ssa = False  # also for the IR of inlined callees
            pm = PassManager("ntrailer_nopython")
            for p in PASSES:
                pm.add_pass(p, p.__name__)
            for p, what in DefaultPassBuilder.define_nopython_lowering_pipeline(self.state).passes:
                pm.add_pass(p, what)
            pm.finalize()
            return [pm]


def njit(**options):
    """numba.njit with this module's pipeline."""
    return numba_njit(pipeline_class=PIPELINE, **options)


@njit(cache=True, nogil=True, error_model='numpy', inline='always')
def _clamp(t, lo, hi):
    return lo if t < lo else (hi if t > hi else t)


@njit(cache=True, nogil=True, error_model='numpy', inline='always')
def _inside(t, lo, hi):
    return 1.0 if (t > lo and t < hi) else 0.0


@njit(cache=True, nogil=True, error_model='numpy', inline='always')
def _at_or_below(a, b):
    return 1.0 if a <= b else 0.0


@intrinsic
def _fma(typingctx, a, b, c):
    """a * b + c with one rounding (llvm.fma): the printer writes it where a product meets a sum,
    the same in every copy of a kernel, which FMA contraction left to LLVM is not."""
    sig = nbtypes.float64(nbtypes.float64, nbtypes.float64, nbtypes.float64)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)
    return sig, codegen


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
    # one expression, no branch: the obstacle passes call it inside their vectorised loops
    return not ((min(a1, a2) > X + ex + pad) | (max(a1, a2) < X - ex - pad)
                | (min(b1, b2) > Y + ey + pad) | (max(b1, b2) < Y - ey - pad))


@njit(cache=True, nogil=True, error_model='numpy')
def _side_meets_segment(X, Y, c, s, A, B, k, a1, b1, a2, b2):
    px, py = _side_end(X, Y, c, s, A, B, k, 1.0)
    qx, qy = _side_end(X, Y, c, s, A, B, k, -1.0)
    return _segments_meet(px, py, qx, qy, a1, b1, a2, b2)'''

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
