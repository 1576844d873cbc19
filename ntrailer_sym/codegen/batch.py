"""The batched closed loop of a single-train static module: ``_rhs_batch`` over BATCH_LANES runs at once.

Structure of arrays: every per-run quantity is a row of BATCH_LANES lanes in a flat array
(state ``xb[k * BATCH_LANES + b]``, parameters ``pb``, gradient ``gb``, x' ``db``, outputs ``ob``),
and the body-obstacle barriers, 95% of an evaluation's work, run in loops whose innermost loop
is over the lanes, so LLVM puts one run in each SIMD lane (AVX2: 4 doubles).  numba has no
vector sin/cos, so the trigonometry of the state angles and the O(n) unrolled parts run lane by
lane in scalar loops before and after; the exact segment-crossing test (branches and calls) too.

Every lane computes exactly the expressions of the one-run ``_evaluate``/``_rhs`` in the same
order (the same CSE'd text, rewritten to lane rows), in strict IEEE arithmetic (printer.JIT: no
FMA contraction), so each run's results are the one-run results bit for bit, compiled or loaded
from numba's cache in any order (tests/test_batch.py, tests/test_reproducible.py).  The lane
loops read and write only constant rows (the current body's inputs and accumulators are copied
in and out around its obstacle loops), so the vectoriser needs no runtime alias checks beyond
one between ``pb`` and the scratch ``wb``.
"""

from __future__ import annotations

import re

from .. import layout
from ..layout import Shape
from .barriers import TermKernel, written_in
from .printer import JIT, Block
from .state import state_unpack
from .train import P_SHARES, angle_differences, shares_sum

BATCH_LANES = 8  # runs per batch: a multiple of the vector width times LLVM's interleave (4 x 2)
_ROW = re.compile(r"(?<![\w.])(x|p|work|grad|dx)\[(\d+)\]")
_ARRAY = {"x": "xb", "p": "pb", "work": "wb", "grad": "gb", "dx": "db"}


def lanes(line: str) -> str:
    """A one-run line with its constant subscripts rewritten to lane b's element of each row."""
    return _ROW.sub(lambda m: f"{_ARRAY[m.group(1)]}[{int(m.group(2)) * BATCH_LANES} + b]", line)


def scratch_rows(shape: Shape) -> dict[str, int]:
    """Rows of the scratch ``wb``: the one-run ``work`` rows 0..6nb-1 (poses, pose gradients), then
    cos and sin of every angle, then the current body's inputs, accumulators and crossing flags."""
    nb = shape.bodies
    cur = 8 * nb
    names = ("X", "Y", "c", "s", "A", "B", "P", "minb", "argmin", "gX", "gY", "gT", "z0", "z1", "z2", "z3")
    return {"cos": 6 * nb, "sin": 7 * nb, **{name: cur + k for k, name in enumerate(names)}, "size": cur + len(names)}


def _row(rows: dict[str, int], name: str) -> str:
    return f"wb[{rows[name] * BATCH_LANES} + b]"


def emit_rhs_batch(shape: Shape, blocks: dict[str, Block], coord_blocks: dict[str, Block], offs: dict[str, int],
                   kernels: list[TermKernel], suffix: str) -> list[str]:
    """``_rhs_batch{suffix}(xb, pb, gb, wb, db, ob)``: ``_rhs{suffix}`` of every lane; ob rows: L, L-dot,
    sigma1, sigma2, smallest barrier, its index (as a float)."""
    n, q, m, nb = shape.n, shape.q, shape.m, shape.bodies
    nx = shape.state_size
    bpb = layout.barriers_per_body(shape)
    rows = scratch_rows(shape)
    lanes_loop = "for b in range(nl):"  # a runtime count (always BATCH_LANES): a constant one is unrolled
    # before the loop vectoriser runs, and the SLP vectoriser cannot check the arrays apart
    by_name = {k.name: k for k in kernels}
    unpack = [lanes(line) for line in state_unpack(shape, coord_blocks)]
    accurate = "speeds" in coord_blocks
    out = ["", "", JIT,
           f"def _rhs_batch{suffix}(xb, pb, gb, wb, db, ob):",
           f'    """_rhs{suffix} of each of the BATCH_LANES runs (lane b: row r at r * BATCH_LANES + b of each array).',
           "",
           "    ob rows: L, L-dot, sigma1, sigma2, smallest barrier, its index (a float).",
           '    """',
           "    nl = ob.shape[0] // 6",
           f"    {lanes_loop}"]
    pad = "        "
    out += [pad + line for line in unpack]
    out += [pad + lanes(line) for line in blocks["poses"].lines]
    for i in range(nb):
        out += [f"{pad}wb[{(rows['cos'] + i) * BATCH_LANES} + b] = cos(s_theta{i})",
                f"{pad}wb[{(rows['sin'] + i) * BATCH_LANES} + b] = sin(s_theta{i})"]
    out += [f"{pad}{_row(rows, 'P')} = 0.0", f"{pad}{_row(rows, 'minb')} = np.inf",
            f"{pad}{_row(rows, 'argmin')} = -1.0"]
    L = BATCH_LANES
    out += [f"    for i in range({nb}):",
            f"        {lanes_loop}",
            f"            {_row(rows, 'X')} = wb[i * {L} + b]",
            f"            {_row(rows, 'Y')} = wb[({nb} + i) * {L} + b]",
            f"            {_row(rows, 'c')} = wb[({rows['cos']} + i) * {L} + b]",
            f"            {_row(rows, 's')} = wb[({rows['sin']} + i) * {L} + b]",
            f"            {_row(rows, 'A')} = pb[({offs['half_length']} + i) * {L} + b]",
            f"            {_row(rows, 'B')} = pb[({offs['half_width']} + i) * {L} + b]",
            f"            {_row(rows, 'gX')} = 0.0",
            f"            {_row(rows, 'gY')} = 0.0",
            f"            {_row(rows, 'gT')} = 0.0",
            f"        base = {2 + n} + i * {bpb}"]
    pose = [f"X = {_row(rows, 'X')}", f"Y = {_row(rows, 'Y')}", f"c = {_row(rows, 'c')}", f"s = {_row(rows, 's')}",
            f"A = {_row(rows, 'A')}", f"B = {_row(rows, 'B')}"]
    acc_in = [f"P = {_row(rows, 'P')}", f"minb = {_row(rows, 'minb')}", f"argmin = {_row(rows, 'argmin')}",
              f"gX = {_row(rows, 'gX')}", f"gY = {_row(rows, 'gY')}", f"gT = {_row(rows, 'gT')}"]
    acc_out = [f"{_row(rows, name)} = {name}" for name in ("P", "minb", "argmin", "gX", "gY", "gT")]

    def accumulate(k: int, idx: str, weight: str) -> list[str]:
        # the one-run "if v < minb or v != v" as selects (no branch in the lane loop), barrier k's
        # terms; ``shares`` adds them up per 4 barriers as the one-run passes do
        j = k % 4
        return [f"bi = float({idx})",
                f"hit = (v{k} < minb) | (v{k} != v{k})",
                f"minb = v{k} if hit else minb",
                "argmin = bi if hit else argmin",
                f"inv{j} = 1.0 / v{k}",
                f"cw{j} = {weight} * inv{j}",
                f"kk{j} = cw{j} * inv{j}"]

    def shares(a: int) -> list[str]:
        """P and the pose gradient after barriers a..a+3 (``train.emit_evaluate``'s order)."""
        return [f"P += {P_SHARES}"] + [
            f"{g} -= {shares_sum(tuple(f'{f}{a + k}' for k in range(4)))}"
            for g, f in (("gX", "dx"), ("gY", "dy"), ("gT", "dt"))]

    def obstacle_loop(var: str, count: int, field: str, names: tuple[str, ...], kernel: str, first: int,
                      weights: tuple[str, str], crossing: bool) -> list[str]:
        if not count:
            return []
        inner = " " * 16
        lines = [f"        for {var} in range({count}):"]
        load = [f"{nm} = pb[({offs[field]} + 4 * {var} + {c}) * {L} + b]" for c, nm in enumerate(names)]
        if crossing:  # the exact crossing test, lane by lane: flags z_k for the lane loop below
            lines += [f"            {lanes_loop}", *(inner + line for line in pose + load)]
            lines += [f"{inner}{_row(rows, f'z{k}')} = 0.0" for k in range(4)]
            lines += [f"{inner}if _may_meet(X, Y, c, s, A, B, a1, b1, a2, b2):"]
            for k in range(4):
                lines += [f"{inner}    if _side_meets_segment(X, Y, c, s, A, B, {k}.0, a1, b1, a2, b2):",
                          f"{inner}        {_row(rows, f'z{k}')} = 1.0"]
        lines += [f"            {lanes_loop}", *(inner + line for line in pose + load)]
        lines += written_in(by_name[kernel], f"X, Y, c, s, A, B, {', '.join(names)}", inner)
        if crossing:
            lines += [f"{inner}v{k} = 0.0 if {_row(rows, f'z{k}')} > 0.0 else v{k}" for k in range(4)]
        lines += [inner + line for line in acc_in]
        for k in range(4):
            wname, j = (weights[0], k) if k < 2 else (weights[1], k - 2)
            offset = f"{first} + " if first else ""
            weight = f"pb[({offs[wname]} + (i * 2 + {j}) * {count} + {var}) * {L} + b]"
            lines += [inner + line for line in accumulate(k, f"base + {offset}4 * {var} + {k}", weight)]
        lines += [inner + line for line in shares(0) + acc_out]
        return lines

    out += obstacle_loop("l", q, "ellipses", ("o1", "o2", "ea", "eb"), "_ellipse", 0, ("xi", "xi_star"), False)
    out += obstacle_loop("k", m, "lines", ("a1", "b1", "a2", "b2"), "_line", 4 * q, ("varsigma", "varsigma_star"),
                         True)
    inner = " " * 12
    eta = [f"eta1 = pb[{offs['workspace'] * L} + b]", f"eta2 = pb[{(offs['workspace'] + 1) * L} + b]"]
    out += [f"        {lanes_loop}", *(inner + line for line in pose + eta)]
    out += written_in(by_name["_walls"], "X, Y, c, s, A, B, eta1, eta2", inner)
    out += [inner + line for line in acc_in]
    for k in range(8):
        corner, star = divmod(k, 2)
        wname = "chi_star" if star else "chi"
        out += [inner + line for line in accumulate(k, f"base + {4 * q + 4 * m + k}",
                                                    f"pb[({offs[wname]} + i * 4 + {corner}) * {L} + b]")]
        if k % 4 == 3:
            out += [inner + line for line in shares(k - 3)]
    out += [inner + line for line in acc_out]
    out += [f"            wb[({3 * nb} + i) * {L} + b] = {_row(rows, 'gX')}",
            f"            wb[({4 * nb} + i) * {L} + b] = {_row(rows, 'gY')}",
            f"            wb[({5 * nb} + i) * {L} + b] = {_row(rows, 'gT')}"]
    # the unrolled O(n) rest of _evaluate and _rhs, lane by lane
    out += [f"    {lanes_loop}"]
    out += [pad + line for line in unpack]
    out += [f"{pad}P = {_row(rows, 'P')}", f"{pad}minb = {_row(rows, 'minb')}",
            f"{pad}argmin = int({_row(rows, 'argmin')})"]
    out += [pad + lanes(line) for line in blocks["chain"].lines]
    out += [f"{pad}dP_v = 0.0", f"{pad}dP_omega = 0.0"]
    s_lines = list(coord_blocks["s_terms"].lines)
    kept = [line for k, line in enumerate(s_lines)
            if line != "if store:" and not (k and s_lines[k - 1] == "if store:")]
    out += [pad + lanes(line) for line in kept]
    out += [pad + lanes(line) for line in coord_blocks["assemble"].lines]
    trig = lambda f, i: f"wb[{(rows[f] + i) * BATCH_LANES} + b]"  # noqa: E731
    out += [pad + lanes(angle_differences(line, trig)) for line in coord_blocks["kinematics"].lines]
    if accurate:
        out += [f"{pad}db[{(nx - 2) * L} + b] = sigma1 / dv_du", f"{pad}db[{(nx - 1) * L} + b] = sigma2 / dw_dr"]
    else:
        out += [f"{pad}db[{(nx - 2) * L} + b] = sigma1", f"{pad}db[{(nx - 1) * L} + b] = sigma2"]
    out += [f"{pad}ldot = 0.0",
            f"{pad}for k in range({nx}):",
            f"{pad}    ldot += gb[k * {L} + b] * db[k * {L} + b]"]
    for r, name in enumerate(("L", "ldot", "sigma1", "sigma2", "minb", "float(argmin)")):
        out.append(f"{pad}ob[{r * L} + b] = {name}")
    return out


_BATCH_LOOP = '''

@njit(cache=True, nogil=True, error_model='numpy')
def _record_lane{suffix}(rec_t, rec_x, rec_s, counters, b, xb, t, L, ldot, s1, s2, minb, h):
    i = int(counters[b, 2])
    rec_t[b, i] = t
    for q in range({nx}):
        rec_x[b, i, q] = xb[q * {lanes} + b]
    rec_s[b, i, 0] = L
    rec_s[b, i, 1] = ldot
    rec_s[b, i, 2] = s1
    rec_s[b, i, 3] = s2
    rec_s[b, i, 4] = minb
    rec_s[b, i, 5] = h
    counters[b, 2] = i + 1
    counters[b, 14] = t


@njit(cache=True, nogil=True, error_model='numpy')
def _finish_lane{suffix}(rec_t, rec_x, rec_s, counters, b, xb, cur, status, fail_index, kind, rise, t, h):
    """End lane b's run as integrate ends it: the outcome, and the final state recorded unless it is."""
    cap = rec_t.shape[1]
    if counters[b, 2] < cap and counters[b, 14] != t:
        _record_lane{suffix}(rec_t, rec_x, rec_s, counters, b, xb, t, cur[b], cur[{lanes} + b],
                             cur[{l2} + b], cur[{l3} + b], cur[{l4} + b], h)
    counters[b, 3] = status
    counters[b, 4] = fail_index
    counters[b, 5] = t
    counters[b, 6] = kind
    counters[b, 7] = rise
    counters[b, 9] = t
    counters[b, 10] = h
    counters[b, 13] = 2.0


@njit(cache=True, nogil=True, error_model='numpy')
def integrate_batch{suffix}(xb, pb, tab_a, tab_b, dt, t_final, dt_min, record_dt, l_rtol, l_atol, target_x,
                            target_y, target_radius, v_tol, w_tol, stall_time, max_steps, arrive,
                            rec_t, rec_x, rec_s, counters):
    """integrate{suffix} of BATCH_LANES runs in lockstep (lane b: xb[q * BATCH_LANES + b], pb likewise).

    Each lane keeps its own step, guard, halving, records and outcome: a lane whose step is
    rejected halves its own step while the others advance, and masks (not early exits) keep
    every lane's decisions exactly those of integrate{suffix} on its run alone.  Per-run inputs
    (target, radius, tolerances, arrive_without_stopping) are arrays of BATCH_LANES.

    counters[b]: as integrate's counters (0..12, the carry in 9..12), 13 the lane's state
    (0 new run, 1 running, 2 finished, 3 record buffer full, -1 idle), 14 the time of its last
    record.  Returns as soon as any lane finishes or fills its buffer (or none runs); the
    caller refills or empties the lane, sets its state, and calls again: a running lane
    resumes from its carry exactly as integrate{suffix} resumes from a full buffer.
    """
    nl = {lanes}
    ns = tab_b.shape[0]
    k = np.zeros((ns, {nx} * nl))
    xs = np.empty({nx} * nl)
    xn = np.empty({nx} * nl)
    knew = np.empty({nx} * nl)
    gb = np.empty({nx} * nl)
    wb = np.empty({rows} * nl)
    cur = np.empty(6 * nl)
    obs = np.empty(6 * nl)
    hh = np.zeros(nl)
    live = np.zeros(nl, dtype=np.bool_)
    ok = np.zeros(nl, dtype=np.bool_)
    kind = np.zeros(nl)
    bad = np.zeros(nl)
    cap = rec_t.shape[1]
    _rhs_batch{suffix}(xb, pb, gb, wb, k[0], cur)
    event = False
    for b in range(nl):
        if counters[b, 13] != 0.0:
            continue
        finite = True
        for q in range({nx}):
            if not np.isfinite(k[0, q * nl + b]):
                finite = False
        minb = cur[{l4} + b]
        if not (minb > 0.0) or not np.isfinite(cur[b]) or not finite:
            for j in range(13):
                counters[b, j] = 0.0
            counters[b, 3] = 1.0
            counters[b, 4] = cur[{l5} + b]
            counters[b, 6] = 0.0 if not (minb > 0.0) else 1.0
            counters[b, 13] = 2.0
            event = True
            continue
        for j in range(13):
            counters[b, j] = 0.0
        _record_lane{suffix}(rec_t, rec_x, rec_s, counters, b, xb, 0.0, cur[b], cur[nl + b], cur[{l2} + b],
                             cur[{l3} + b], minb, dt)
        counters[b, 10] = dt
        counters[b, 11] = record_dt
        counters[b, 12] = -1.0
        counters[b, 13] = 1.0
    while not event:
        active = 0
        for b in range(nl):
            hh[b] = 0.0
            live[b] = False
            if counters[b, 13] != 1.0:
                continue
            t = counters[b, 9]
            if t >= t_final * (1.0 - 1e-14) or counters[b, 0] + counters[b, 1] >= max_steps:
                _finish_lane{suffix}(rec_t, rec_x, rec_s, counters, b, xb, cur, 3.0, -1.0, -1.0, 0.0, t,
                                     counters[b, 10])
                event = True
                continue
            hh[b] = min(counters[b, 10], t_final - t)
            live[b] = True
            ok[b] = True
            kind[b] = 0.0
            bad[b] = -1.0
            active += 1
        if active == 0 or event:
            break
        for st in range(1, ns):
            for q in range({nx}):
                for b in range(nl):
                    acc = xb[q * nl + b]
                    for jj in range(st):
                        acc += hh[b] * tab_a[st, jj] * k[jj, q * nl + b]
                    xs[q * nl + b] = acc
            _rhs_batch{suffix}(xs, pb, gb, wb, k[st], obs)
            for b in range(nl):
                if not (live[b] and ok[b]):
                    continue
                if not (obs[{l4} + b] > 0.0):
                    ok[b] = False
                    bad[b] = obs[{l5} + b]
                    continue
                for q in range({nx}):
                    if not np.isfinite(k[st, q * nl + b]):
                        ok[b] = False
                        kind[b] = 1.0
        for q in range({nx}):
            for b in range(nl):
                acc = xb[q * nl + b]
                for jj in range(ns):
                    acc += hh[b] * tab_b[jj] * k[jj, q * nl + b]
                xn[q * nl + b] = acc
        _rhs_batch{suffix}(xn, pb, gb, wb, knew, obs)
        for b in range(nl):
            if not live[b]:
                continue
            t = counters[b, 9]
            step = hh[b]
            rise = 0.0
            if ok[b]:
                Ln = obs[b]
                finite = True
                for q in range({nx}):
                    if not np.isfinite(knew[q * nl + b]):
                        finite = False
                if not (obs[{l4} + b] > 0.0):
                    ok[b] = False
                    bad[b] = obs[{l5} + b]
                elif not (np.isfinite(Ln) and finite):
                    ok[b] = False
                    kind[b] = 1.0
                elif Ln - cur[b] > l_rtol * abs(cur[b]) + l_atol:
                    ok[b] = False
                    kind[b] = 2.0
                    rise = Ln - cur[b]
                    bad[b] = obs[{l5} + b]
            if not ok[b]:
                counters[b, 1] += 1.0
                h = 0.5 * step
                counters[b, 10] = h
                if h < dt_min:
                    _finish_lane{suffix}(rec_t, rec_x, rec_s, counters, b, xb, cur, 1.0, bad[b], kind[b], rise, t, h)
                    event = True
                continue
            for q in range({nx}):
                xb[q * nl + b] = xn[q * nl + b]
                k[0, q * nl + b] = knew[q * nl + b]
            for r in range(6):
                cur[r * nl + b] = obs[r * nl + b]
            t += step
            counters[b, 9] = t
            counters[b, 0] += 1.0
            h = min(2.0 * step, dt)
            counters[b, 10] = h
            next_rec = counters[b, 11]
            if t >= next_rec - 1e-9 * dt and counters[b, 2] < cap:
                _record_lane{suffix}(rec_t, rec_x, rec_s, counters, b, xb, t, cur[b], cur[nl + b], cur[{l2} + b],
                                     cur[{l3} + b], cur[{l4} + b], step)
                while next_rec <= t + 1e-9 * dt:
                    next_rec += record_dt
                counters[b, 11] = next_rec
            dist = sqrt((xb[b] - target_x[b]) ** 2 + (xb[nl + b] - target_y[b]) ** 2)
            slow = abs(xb[{vrow} + b]) < v_tol[b] and abs(xb[{wrow} + b]) < w_tol[b]
            if dist <= target_radius[b] and (slow or arrive[b] > 0.0):
                _finish_lane{suffix}(rec_t, rec_x, rec_s, counters, b, xb, cur, 0.0, -1.0, -1.0, 0.0, t, h)
                event = True
                continue
            if slow:
                if counters[b, 12] < 0.0:
                    counters[b, 12] = t
                elif t - counters[b, 12] >= stall_time:
                    _finish_lane{suffix}(rec_t, rec_x, rec_s, counters, b, xb, cur, 2.0, -1.0, -1.0, 0.0, t, h)
                    event = True
                    continue
            else:
                counters[b, 12] = -1.0
            if counters[b, 2] == cap:
                counters[b, 3] = 4.0
                counters[b, 13] = 3.0
                event = True
'''


def batch_loop(shape: Shape, suffix: str) -> list[str]:
    """``integrate_batch{suffix}``: the guarded RK loop of ``loop.rk_loop`` over BATCH_LANES runs."""
    nx, L = shape.state_size, BATCH_LANES
    text = _BATCH_LOOP.format(suffix=suffix, nx=nx, lanes=L, l2=2 * L, l3=3 * L, l4=4 * L, l5=5 * L,
                              rows=scratch_rows(shape)["size"], vrow=(nx - 2) * L, wrow=(nx - 1) * L)
    return text.splitlines()
