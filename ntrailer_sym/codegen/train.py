"""The code of one train: ``_evaluate`` (L, grad L, barriers; with moving obstacles also dL/dt),
``_rhs`` (closed loop) for a single-train module, and the per-train pieces a several-trains module
calls (``_evaluate_t{a}``, ``_chain_t{a}``, ``_kin_t{a}``)."""

from __future__ import annotations

import re
from collections.abc import Callable

from .. import layout
from ..layout import Shape
from .barriers import TermKernel, written_in
from .printer import JIT, Block
from .state import state_names, state_unpack

# Per obstacle of an obstacle pass, the rows its branch-free loop writes for the ordered pass: each
# barrier's value, the smallest of the four (NaN first), the obstacle's share of P and of the pose
# gradient (and of dP/dt where obstacles move); the segments also keep the may-meet flag for the
# exact crossing test, which sets a value to 0 and then that obstacle's shares again: P's from the
# values (+inf), the gradient's NaN (L is +inf there; a state with a zero barrier is never accepted).
_SUMS = ("m", "P", "gX", "gY", "gT")
SPEEDS = 8  # room for what the accurate coordinates' "speeds" block assigns (v, omega, dv/du, ...)
LANES = 4  # the obstacle loops run over a multiple of this many (AVX2: 4 doubles), no scalar remainder


def pass_rows(crossing: bool, timed: bool) -> tuple[str, ...]:
    """The names of the rows one obstacle kind's branch-free loop writes per body (see above)."""
    rows = [f"v{k}" for k in range(4)]
    if crossing:
        rows.append("flag")
    rows += [*_SUMS, *(("Pt",) if timed else ())]
    return tuple(rows)


def padded(count: int) -> int:
    """``count`` rounded up to a multiple of LANES: the trip count of a branch-free obstacle loop
    (a constant LLVM vectorises only when no scalar remainder and no runtime alias check is needed)."""
    return -(-count // LANES) * LANES


def evaluate_work(shape: Shape, timed: bool = False) -> dict[str, int]:
    """Where ``_evaluate`` keeps what in ``work``: rows 0..6nb-1 poses and pose gradients, then (moving
    obstacles) every obstacle's displacement and velocity, the cos and sin of every body's angle,
    the values of the "speeds" block (accurate coordinates; _rhs reads them), the obstacles'
    coordinates (and velocities) one row per coordinate, padded (``padded``) with copies
    of the last obstacle, the obstacle barriers' weights as p holds them (xi, xi*, varsigma,
    varsigma*, one block) and LANES zeros (a padded loop's last lanes read them), then the scratch
    of the obstacle passes (per body and obstacle kind, the rows ``pass_rows`` names, each
    ``padded`` long); ``size`` in all."""
    nb, q, m = shape.bodies, shape.q, shape.m
    qp, mp = padded(q), padded(m)
    coords = 6 if timed else 4
    motion = 6 * nb
    trig = motion + (4 * (q + m) if timed else 0)
    speeds = trig + 2 * nb
    ellipses = speeds + SPEEDS
    lines = ellipses + coords * qp
    weights = lines + coords * mp
    scratch = weights + 4 * nb * (q + m) + LANES
    line_rows = len(pass_rows(False, timed)) * qp
    per_body = line_rows + len(pass_rows(True, timed)) * mp
    return {"motion": motion, "cos": trig, "sin": trig + nb, "speeds": speeds, "ellipses": ellipses, "lines": lines,
            "xi": weights, "xi_star": weights + 2 * nb * q, "varsigma": weights + 4 * nb * q,
            "varsigma_star": weights + 4 * nb * q + 2 * nb * m, "scratch": scratch, "line_rows": line_rows,
            "per_body": per_body, "size": scratch + nb * per_body}


def emit_evaluate(shape: Shape, blocks: dict[str, Block], coord_blocks: dict[str, Block], offs: dict[str, int],
                  name: str, kernels: dict[str, TermKernel], timed: bool = False) -> list[str]:
    """``name(x, p, grad, work, bar_out)`` -> L, F, S0, S1, minb, argmin; ``timed``: ``name(x, t, p, mo, ...)``
    with every obstacle at its written pose plus its displacement at t (``_motion`` into
    work[6 nb:]) and dL/dt = F sum_k -w_k (dB_k/dt) / B_k^2 returned last.

    Each body's obstacles of one kind go through two loops: a branch-free one (no calls, no early
    exit, reading work only: LLVM vectorises it over the obstacles) that writes each barrier's value
    and each obstacle's smallest barrier and shares of P and of the pose gradient (w / B and
    w / B^2 times the derivatives, 4 barriers summed pairwise) into work, then ordered ones: the
    segments' exact crossing test, only where the bounding boxes may meet, then in obstacle order
    the smallest barrier (an obstacle's four values are looked at only where its smallest beats
    the smallest so far, so the index is the first of the smallest as one barrier at a time would
    find it) and one addition of each share to the sums. The walls' 8 barriers follow per body.
    The order of every sum is fixed by the shape (codegen.batch sums in the same order)."""
    n, q, m, nb = shape.n, shape.q, shape.m, shape.bodies
    bpb = layout.barriers_per_body(shape)
    where = evaluate_work(shape, timed)
    motion, scratch = where["motion"], where["scratch"]
    ind = "    "
    if timed:
        out = ["", "", JIT,
               f"def {name}(x, t, p, mo, grad, work, bar_out):",
               '    """L, grad L (into grad), smallest barrier and its index, dL/dt, with the obstacles at time t."""',
               "    store = bar_out.shape[0] > 0",
               "    minb = np.inf",
               "    argmin = -1",
               f"    _motion(t, mo, {q + m}, work, {motion})"]
    else:
        out = ["", "", JIT,
               f"def {name}(x, p, grad, work, bar_out):",
               '    """L, grad L (into grad), smallest barrier and its index; barriers into bar_out if sized."""',
               "    store = bar_out.shape[0] > 0",
               "    minb = np.inf",
               "    argmin = -1"]
    out += [ind + line for line in state_unpack(shape, coord_blocks)]
    out += [f"{ind}work[{where['speeds'] + j}] = {name}" for j, name in enumerate(speed_names(coord_blocks))]
    out += [ind + "# body centres, eq (2)"] + [ind + line for line in blocks["poses"].lines]
    for i in range(nb):
        out.append(f"{ind}work[{2 * nb + i}] = s_theta{i}")
    for i in range(nb):  # the same calls as in the poses: computed once
        out += [f"{ind}work[{where['cos'] + i}] = cos(s_theta{i})", f"{ind}work[{where['sin'] + i}] = sin(s_theta{i})"]
    copy_at = len(out)  # the obstacles' rows (``copies``) and every body's branch-free passes go here
    pose = [f"    for i in range({nb}):",
            "        X = work[i]",
            f"        Y = work[{nb} + i]",
            f"        c = work[{where['cos']} + i]",
            f"        s = work[{where['sin']} + i]",
            f"        A = p[{offs['half_length']} + i]",
            f"        B = p[{offs['half_width']} + i]"]
    out += ["    P = 0.0"] + (["    Pt = 0.0"] if timed else []) + pose + [
        "        gX = 0.0",
        "        gY = 0.0",
        "        gT = 0.0",
        f"        base = {2 + n} + i * {bpb}",
    ]

    def smallest(indices: list[str], pad: str, bars: bool = True) -> list[str]:
        """The smallest barrier (NaN first) and (``bars``) bar_out over barriers v0, v1, ... with these
        indices, as one barrier at a time would take them; the test is a branch rarely taken, so the
        loop carries no chain through minb."""
        ks = range(len(indices))
        lines = [f"{pad}if {' | '.join(f'(v{k} < minb) | (v{k} != v{k})' for k in ks)}:"]
        for k, idx in zip(ks, indices):
            lines += [f"{pad}    if v{k} < minb or v{k} != v{k}:", f"{pad}        minb = v{k}",
                      f"{pad}        argmin = {idx}"]
        if bars:
            lines += [f"{pad}if store:"] + [f"{pad}    bar_out[{idx}] = v{k}" for k, idx in zip(ks, indices)]
        return lines

    def accumulate(group: range, weight, pad: str) -> list[str]:  # noqa: ANN001
        """P and the body's pose gradient after the 4 wall barriers k in ``group`` (weights ``weight(k)``):
        their shares summed pairwise apart, then one addition to each running sum."""
        a, b, c, e = group
        lines = []
        for k in group:
            j = k % 4
            lines += [f"{pad}inv{j} = 1.0 / v{k}", f"{pad}cw{j} = {weight(k)} * inv{j}", f"{pad}kk{j} = cw{j} * inv{j}"]
        lines.append(f"{pad}P += {P_SHARES}")
        for total, f in (("gX", "dx"), ("gY", "dy"), ("gT", "dt")):
            lines.append(f"{pad}{total} -= {shares_sum(tuple(f'{f}{k}' for k in group))}")
        return lines

    def unpack(kernel: str, count: int, call_args: str, pad: str) -> list[str]:
        names = ", ".join(f"v{k}, dx{k}, dy{k}, dt{k}" for k in range(count))
        return [f"{pad}({names}) = {kernel}({call_args})"]

    def copies(var: str, count: int, field: str, names: tuple[str, ...], first_obstacle: int) -> list[str]:
        """The obstacles' coordinates (moving: plus the displacement at t) and velocities into their rows."""
        if not count:
            return []
        row0 = where[field]
        lines = [f"    for {var} in range({padded(count)}):", f"        r = {var} if {var} < {count} else {count - 1}"]
        shifts = ("", "", "", "")
        if timed:
            mot = f"{motion} + 4 * ({first_obstacle} + r)" if first_obstacle else f"{motion} + 4 * r"
            shifts = (" + ox", " + oy", "", "") if field == "ellipses" else (" + ox", " + oy", " + ox", " + oy")
            lines += [f"        ox = work[{mot}]", f"        oy = work[{mot} + 1]"]
        for c in range(len(names)):
            lines.append(f"        work[{row0 + c * padded(count)} + {var}] = p[{offs[field]} + 4 * r"
                         f"{f' + {c}' if c else ''}]{shifts[c]}")
        if timed:
            lines += [f"        work[{row0 + (4 + c) * padded(count)} + {var}] = work[{mot} + {2 + c}]"
                      for c in range(2)]
        return lines

    def nanmin(a: str, b: str) -> str:
        """The smaller of a and b, NaN if either is (one select, no branch)."""
        return f"{a} if ({a} < {b}) | ({a} != {a}) else {b}"

    def shares(pad: str, wt, d) -> list[str]:  # noqa: ANN001
        """One obstacle's shares of P, of the pose gradient (and of dP/dt) and its smallest barrier (NaN
        first) from its values v0..v3, weights ``wt(k)`` and derivatives ``d(f, k)`` (None: the
        gradient's shares are NaN), into the rows ``d(f)`` (a padded loop's last lanes write rows
        the ordered loop never reads)."""
        lines = []
        for k in range(4):
            lines += [f"{pad}inv{k} = 1.0 / v{k}", f"{pad}cw{k} = {wt(k)} * inv{k}"]
            lines += [f"{pad}kk{k} = cw{k} * inv{k}"] if d("dx", 0) is not None else []
        lines += [f"{pad}mn01 = {nanmin('v0', 'v1')}", f"{pad}mn23 = {nanmin('v2', 'v3')}"]
        sums = {"m": nanmin("mn01", "mn23"), "P": P_SHARES}
        for name, f in (("gX", "dx"), ("gY", "dy"), ("gT", "dt"), *((("Pt", "dw"),) if timed else ())):
            sums[name] = shares_sum(tuple(d(f, k) for k in range(4))) if d(f, 0) is not None else "np.nan"
        return lines + [f"{pad}{d(name)} = {value}" for name, value in sums.items()]

    def weight_copies() -> list[str]:
        """The obstacle barriers' weights from p into work, one contiguous block (then LANES zeros): the
        branch-free loops read work only, so LLVM vectorises them without a runtime alias check (and
        one copy loop costs a quarter of four)."""
        names = ("xi", "xi_star", "varsigma", "varsigma_star")
        size = 4 * nb * (q + m)
        assert all(offs[nm] - offs["xi"] == where[nm] - where["xi"] for nm in names), "weights not one block"
        copy = [f"    for j in range({size}):", f"        work[{where['xi']} + j] = p[{offs['xi']} + j]"]
        zeros = [f"    for j in range({LANES}):", f"        work[{where['xi'] + size} + j] = 0.0"]
        return (copy if size else []) + zeros

    def obstacle_loop(var: str, count: int, field: str, names: tuple[str, ...], kernel: str, first: int,
                      weights: tuple[str, str]) -> tuple[list[str], list[str]]:
        """Both passes over one obstacle kind, its 4 barriers (sides j = 1, 2 short, then long) per obstacle,
        each inside a loop over the bodies: the branch-free one (kernel, each obstacle's shares of the
        sums and smallest barrier into ``pass_rows``) and the ordered one: the exact crossing test where
        the bounding boxes may meet, then per obstacle in order the smallest barrier (its four values
        looked at only where it beats the smallest so far) and the shares added to the body's sums."""
        if not count:
            return [], []
        pad = " " * 12
        crossing = bool(kernels[kernel].post)
        trip = padded(count)
        at = scratch + (where["line_rows"] if crossing else 0)
        fields = pass_rows(crossing, timed)

        def row(f: str) -> str:
            return f"work[{at + fields.index(f) * trip} + i * {where['per_body']} + {var}]"

        def wt(k: int) -> str:
            name, j = (weights[0], k) if k < 2 else (weights[1], k - 2)
            return f"work[{where[name]} + (i * 2 + {j}) * {count} + {var}]"

        coords = (*names, "u1", "u2") if timed else names
        load = [f"{nm} = work[{where[field] + c * trip} + {var}]" for c, nm in enumerate(coords)]
        args = f"X, Y, c, s, A, B, {', '.join(coords)}"
        vector = [f"        for {var} in range({trip}):  # branch-free, work only: vectorised over the obstacles"]
        vector += [pad + line for line in load]
        vector += written_in(kernels[kernel], args, pad)
        if crossing:  # may a side meet the segment? decided exactly in the ordered pass
            vector.append(f"{pad}{row('flag')} = 1.0 if _may_meet(X, Y, c, s, A, B, {', '.join(names)}) else 0.0")
        vector += [f"{pad}{row(f'v{k}')} = v{k}" for k in range(4)]
        vector += shares(pad, wt, lambda f, k=None: f"{f}{k}" if k is not None else row(f))
        lines = []
        if crossing:
            lines += [f"        for {var} in range({count}):  # in order: the exact crossing test where boxes meet",
                      f"{pad}if {row('flag')} > 0.0:"] + [pad + "    " + line for line in load[:4]]
            lines.append(f"{pad}    hit = False")
            for k in range(4):
                lines += [f"{pad}    if _side_meets_segment(X, Y, c, s, A, B, {k}.0, {', '.join(names)}):",
                          f"{pad}        {row(f'v{k}')} = 0.0", f"{pad}        hit = True"]
            lines.append(f"{pad}    if hit:  # this obstacle's shares again: P +inf, the gradient NaN")
            lines += [f"{pad}        v{k} = {row(f'v{k}')}" for k in range(4)]
            lines += shares(pad + "        ", wt, lambda f, k=None: None if k is not None else row(f))
        offset = f"{first} + " if first else ""
        lines += [f"        for {var} in range({count}):  # in order: smallest barrier, sums",
                  f"{pad}mv = {row('m')}",
                  f"{pad}if (mv < minb) | (mv != mv):  # one of its barriers is the smallest so far (or NaN)"]
        lines += [f"{pad}    v{k} = {row(f'v{k}')}" for k in range(4)]
        lines += smallest([f"base + {offset}4 * {var} + {k}" for k in range(4)], pad + "    ", bars=False)
        lines += [f"{pad}P += {row('P')}", f"{pad}gX -= {row('gX')}", f"{pad}gY -= {row('gY')}",
                  f"{pad}gT -= {row('gT')}"] + ([f"{pad}Pt -= {row('Pt')}"] if timed else [])
        lines += ["        if store:", f"            for {var} in range({count}):"]
        lines += [f"{pad}    bar_out[base + {offset}4 * {var} + {k}] = {row(f'v{k}')}" for k in range(4)]
        return vector, lines

    ellipses = obstacle_loop("l", q, "ellipses", ("o1", "o2", "ea", "eb"), "_ellipse_t" if timed else "_ellipse", 0,
                             ("xi", "xi_star"))
    lines = obstacle_loop("k", m, "lines", ("a1", "b1", "a2", "b2"), "_line_t" if timed else "_line", 4 * q,
                          ("varsigma", "varsigma_star"))
    # every body's branch-free passes first (independent of each other: the CPU overlaps them), then
    # the ordered passes body by body
    vector = ellipses[0] + lines[0]
    out[copy_at:copy_at] = (copies("l", q, "ellipses", ("o1", "o2", "ea", "eb"), 0)
                            + copies("k", m, "lines", ("a1", "b1", "a2", "b2"), q)
                            + weight_copies()
                            + (pose + vector if vector else []))
    out += ellipses[1] + lines[1]
    eta1, eta2 = f"p[{offs['workspace']}]", f"p[{offs['workspace'] + 1}]"
    out += unpack("_walls", 8, f"X, Y, c, s, A, B, {eta1}, {eta2}", "        ")
    out += smallest([f"base + {4 * q + 4 * m + k}" for k in range(8)], "        ")

    def wall_weight(k: int) -> str:
        corner, star = divmod(k, 2)
        return f"p[{offs['chi_star' if star else 'chi']} + i * 4 + {corner}]"

    for group in (range(4), range(4, 8)):
        out += accumulate(group, wall_weight, "        ")
    out += [f"        work[{3 * nb} + i] = gX",
            f"        work[{4 * nb} + i] = gY",
            f"        work[{5 * nb} + i] = gT",
            "    # chain rule from body poses to the state (suffix sums over later bodies)"]
    out += [ind + line for line in blocks["chain"].lines]
    out += ["    dP_v = 0.0", "    dP_omega = 0.0",
            "    # artificial obstacles S1, S2, S_{2+i} (eqs 11-12)"]
    out += [ind + line for line in coord_blocks["s_terms"].lines]
    if timed:
        out += ["    # L = V + F P (eq 15) and its gradient; dL/dt = F dP/dt (V and F do not depend on t)"]
        out += [ind + line for line in coord_blocks["assemble"].lines]
        out += ["    return L, F, S0, S1, minb, argmin, F * Pt"]
    else:
        out += ["    # L = V + F P (eq 15) and its gradient"]
        out += [ind + line for line in coord_blocks["assemble"].lines]
        out += ["    return L, F, S0, S1, minb, argmin"]
    return out


def compensation_lines(comp: Block, offs: dict[str, int], kappa: str, eps: str) -> list[str]:
    """sigma1c, sigma2c from sigma1, sigma2, F, S0, S1 and Lt (``state.compensation_block``)."""
    return ["# dL/dt compensation (symbolic.compensation; kappa = 0: the paper's controllers)",
            f"kappa = {kappa}", f"eps = {eps}",
            f"alpha1 = p[{offs['alpha']}]", f"alpha2 = p[{offs['alpha'] + 1}]", *comp.lines]


def emit_rhs(shape: Shape, blocks: dict[str, Block], suffix: str, comp: Block | None = None,
             offs: dict[str, int] | None = None, evaluation: list[str] | None = None) -> list[str]:
    """``_rhs``: the closed loop of a single-train module; with ``comp`` (moving obstacles) at time t
    with the dL/dt compensation, returning dL/dt last and L-dot = grad L . x' + dL/dt.

    ``evaluation``: the static ``_evaluate``'s text (``emit_evaluate``), written in place of the call:
    the run path's one function then takes its arrays once (numba's reference counting of a call's
    arrays costs about 4% of a step) and ``_evaluate`` compiles only where the API calls it."""
    accurate = "speeds" in blocks
    names = state_names(shape.n, "accurate" if accurate else "direct")
    where = evaluate_work(shape, comp is not None)
    speeds = speed_names(blocks)
    unpack = [_stored(line, where, speeds) for line in state_unpack(shape, blocks)]
    kinematics = [_stored(line, where, speeds) for line in blocks["kinematics"].lines]
    nx = len(names)
    if comp is not None:
        out = ["", "", JIT,
               "def _rhs(x, t, p, mo, grad, work, dx, bar_out):",
               f'    """Closed loop x\' at time t into dx; state order ({", ".join(names)}).',
               "",
               "    Returns L, L-dot = grad L . x' + dL/dt, sigma1, sigma2, smallest barrier, its index, dL/dt.",
               '    """',
               "    L, F, S0, S1, minb, argmin, Lt = _evaluate(x, t, p, mo, grad, work, bar_out)"]
        out += ["    " + line for line in unpack + kinematics]
        out += ["    " + line for line in compensation_lines(comp, offs, "mo[0]", "mo[1]")]
        out += [f"    dx[{nx - 2}] = sigma1c", f"    dx[{nx - 1}] = sigma2c",
                "    ldot = Lt",
                f"    for k in range({nx}):",
                "        ldot += grad[k] * dx[k]",
                "    return L, ldot, sigma1c, sigma2c, minb, argmin, Lt"]
        return out
    out = ["", "", JIT,
           f"def _rhs{suffix}(x, p, grad, work, dx, bar_out):",
           f'    """Closed loop x\' (eq 1 with 18) into dx; state order ({", ".join(names)}).',
           "",
           "    Returns L, L-dot, sigma1, sigma2 (v' and omega'), smallest barrier, its index.",
           '    """',
           f"    L, F, S0, S1, minb, argmin = _evaluate{suffix}(x, p, grad, work, bar_out)"]
    if evaluation is not None:  # its body in place of the call (a one-line docstring, then the body)
        assert evaluation[3].startswith(f"def _evaluate{suffix}(x, p, grad, work, bar_out):"), evaluation[3]
        assert evaluation[-1] == "    return L, F, S0, S1, minb, argmin", evaluation[-1]
        out[-1:] = ["    # _evaluate's body (train.emit_evaluate)", *evaluation[5:-1], "    # the closed loop"]
    out += ["    " + line for line in unpack + kinematics]
    if accurate:
        out += [f"    dx[{nx - 2}] = sigma1 / dv_du", f"    dx[{nx - 1}] = sigma2 / dw_dr"]
    else:
        out += [f"    dx[{nx - 2}] = sigma1", f"    dx[{nx - 1}] = sigma2"]
    out += ["    ldot = 0.0",
            f"    for k in range({nx}):",
            "        ldot += grad[k] * dx[k]",
            "    return L, ldot, sigma1, sigma2, minb, argmin"]
    return out


def speed_names(coord_blocks: dict[str, Block]) -> list[str]:
    """The names the accurate coordinates' "speeds" block assigns (none in direct coordinates)."""
    names = [line.split(" = ", 1)[0] for line in coord_blocks["speeds"].lines] if "speeds" in coord_blocks else []
    assert len(names) <= SPEEDS, names
    return names


P_SHARES = "(cw0 + cw1) + (cw2 + cw3)"  # four barriers' shares of P, summed pairwise (one text everywhere)


def shares_sum(derivs: tuple[str, str, str, str]) -> str:
    """Four barriers' shares kk_j * d_j of one gradient component, summed pairwise with fused
    multiply-adds: the one text of every obstacle pass and of the batch lanes (the same bits)."""
    d0, d1, d2, d3 = derivs
    return f"(_fma(kk1, {d1}, kk0 * {d0}) + _fma(kk3, {d3}, kk2 * {d2}))"


def angle_differences(line: str, trig: Callable[[str, int], str]) -> str:
    """``line`` with cos and sin of every angle difference s_theta{a} - s_theta{b} written by the
    difference identities from ``trig("cos" | "sin", i)`` (the text of cos / sin of s_theta{i}): no
    calls, a rounding or two from the direct call. The one-run and the batched closed loops both
    use it, so their results stay equal bit for bit."""
    def difference(m: re.Match) -> str:
        ca, sa, cb, sb = (trig(f, int(m.group(g))) for g in (2, 3) for f in ("cos", "sin"))
        return f"({ca}*{cb} + {sa}*{sb})" if m.group(1) == "cos" else f"({sa}*{cb} - {ca}*{sb})"

    return re.sub(r"\b(cos|sin)\(s_theta(\d+) - s_theta(\d+)\)", difference, line)


def _stored(line: str, where: dict[str, int], speeds: list[str]) -> str:
    """A line of _rhs with what _evaluate left in work read from there: the cos and sin of the body
    angles (the same doubles, without the calls) and of the angle differences (``angle_differences``
    from them), and the speeds."""
    line = angle_differences(line, lambda f, i: f"work[{where[f] + i}]")
    line = re.sub(r"\b(cos|sin)\(s_theta(\d+)\)", lambda m: f"work[{where[m.group(1)] + int(m.group(2))}]", line)
    name, sep, _ = line.partition(" = ")
    if sep and name in speeds:
        return f"{name} = work[{where['speeds'] + speeds.index(name)}]"
    return line


def emit_chain(a: int, shape: Shape, blocks: dict[str, Block]) -> list[str]:
    """``_chain_t{a}``: grad += scale * (chain rule of the pose gradients in work[3nb:6nb] to the state)."""
    names = layout.state_names(shape.n)
    out = ["", "", JIT, f"def _chain_t{a}(x, p, work, scale, grad):",
           "    \"\"\"grad += scale * (chain rule of the pose gradients in work[3nb:6nb] to this train's state).\"\"\""]
    out += ["    " + line for line in state_unpack(shape, {})]
    out += ["    " + line for line in blocks["chain"].lines]
    for k, nm in enumerate(names[:-2]):
        out.append(f"    grad[{k}] += scale * dP_{nm}")
    return out


def emit_kin(a: int, shape: Shape, blocks: dict[str, Block], comp: Block | None = None,
             offs: dict[str, int] | None = None) -> list[str]:
    """``_kin_t{a}``: kinematics (1) and controllers (18) of train a from the joint gradient; with
    ``comp`` (moving obstacles) plus the compensation of its own dL_a/dt."""
    nx = shape.state_size
    if comp is None:
        out = ["", "", JIT, f"def _kin_t{a}(x, p, grad, F, S0, S1, dx):",
               "    \"\"\"Kinematics (1) and controllers (18) of this train from the joint gradient.\"\"\""]
    else:
        out = ["", "", JIT, f"def _kin_t{a}(x, p, grad, F, S0, S1, Lt, kappa, eps, dx):",
               "    \"\"\"Kinematics (1) and controllers (18) of this train from the joint gradient, plus the\n"
               "    compensation of its own dL_a/dt.\"\"\""]
    out += ["    " + line for line in state_unpack(shape, {})]
    out += ["    " + line for line in blocks["kinematics"].lines]
    if comp is None:
        out += [f"    dx[{nx - 2}] = sigma1", f"    dx[{nx - 1}] = sigma2", "    return sigma1, sigma2"]
    else:
        out += ["    " + line for line in compensation_lines(comp, offs, "kappa", "eps")[:1] +
                compensation_lines(comp, offs, "kappa", "eps")[3:]]
        out += [f"    dx[{nx - 2}] = sigma1c", f"    dx[{nx - 1}] = sigma2c", "    return sigma1c, sigma2c"]
    return out
