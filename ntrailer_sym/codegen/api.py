"""The public functions of a generated module, one template for every variant.

Every module has ``evaluate``, ``lyapunov``, ``gradient``, ``rhs``, ``lyapunov_dot`` and
``barriers``; a single-train module also ``controls``; with moving obstacles every function
takes (x, t, p, mo) instead of (x, p), and ``lyapunov_t`` and ``motion`` are added. A single
static train gets the set once per state coordinate system (suffix "" and "_accurate").
"""

from __future__ import annotations

from ..variant import Variant

_OUTPUT_NAMES = {"L": "L", "ldot": "L-dot", "s1": "sigma1", "s2": "sigma2", "minb": "smallest barrier",
                 "index": "its index", "lt": "dL/dt"}

_API = '''

@njit(cache=True, nogil=True, error_model='numpy')
def evaluate{suffix}({args}):
    """({outputs}) at state x = ({state_doc}){when}."""
    grad = np.empty({nx})
    dx = np.empty({nx})
    work = np.empty(WORK_SIZE)
    return _rhs{suffix}({args}, grad, work, dx, np.empty(0))


@njit(cache=True, nogil=True, error_model='numpy')
def lyapunov{suffix}({args}):
    """{lyapunov_doc}"""
    grad = np.empty({nx})
    work = np.empty(WORK_SIZE)
    return _evaluate{suffix}({args}, grad, work, np.empty(0))[0]


@njit(cache=True, nogil=True, error_model='numpy')
def gradient{suffix}({args}):
    """dL/dx in state order ({state_doc}), {coordinates} coordinates{when}."""
    grad = np.empty({nx})
    work = np.empty(WORK_SIZE)
    _evaluate{suffix}({args}, grad, work, np.empty(0))
    return grad


@njit(cache=True, nogil=True, error_model='numpy')
def rhs{suffix}({args}):
    """Closed-loop x' ({closed_loop}), state order ({state_doc})."""
    grad = np.empty({nx})
    dx = np.empty({nx})
    work = np.empty(WORK_SIZE)
    _rhs{suffix}({args}, grad, work, dx, np.empty(0))
    return dx{controls}


@njit(cache=True, nogil=True, error_model='numpy')
def lyapunov_dot{suffix}({args}):
    """{ldot_doc}"""
    return evaluate{suffix}({args})[1]


@njit(cache=True, nogil=True, error_model='numpy')
def barriers{suffix}({args}):
    """{barriers_doc}"""
    grad = np.empty({nx})
    work = np.empty(WORK_SIZE)
    out = np.empty(N_BARRIERS)
    _evaluate{suffix}({args}, grad, work, out)
    return out{timed}'''

_CONTROLS = '''


@njit(cache=True, nogil=True, error_model='numpy')
def controls{suffix}({args}):
    """(sigma1, sigma2), eq (18) with denominators 1 + alpha F / S^2{compensated}."""
    out = evaluate{suffix}({args})
    return out[2], out[3]'''

_TIMED = '''


@njit(cache=True, nogil=True, error_model='numpy')
def lyapunov_t(x, t, p, mo):
    """dL/dt at fixed x (the obstacles' motion only)."""
    grad = np.empty({nx})
    work = np.empty(WORK_SIZE)
    return _evaluate(x, t, p, mo, grad, work, np.empty(0))[{lt_index}]


@njit(cache=True, nogil=True, error_model='numpy')
def motion(t, mo):
    """(N_ELLIPSES + N_LINES, 4): displacement x, y and velocity x, y of every obstacle at t."""
    count = N_ELLIPSES + N_LINES
    work = np.empty(4 * count)
    _motion(t, mo, count, work, 0)
    return work.reshape((count, 4))'''


def public_api(variant: Variant, state_doc: str, nx: int, suffix: str = "", coordinates: str = "direct") -> str:
    """The public functions for ``variant`` (``state_doc``: the state's names, ``nx`` its size)."""
    timed, several = variant.timed, variant.several
    outputs = [c if c != "h" else "index" for c in variant.record_columns]
    if several:
        lyapunov_doc = "Joint L(x, t), obstacles at time t (docs/trains.md)." if timed else "Joint L (docs/trains.md)."
        closed_loop = "every train: eq 1 with the controllers of eq 18 from the joint gradient" + (
            " and the compensation of its own dL_a/dt" if timed else "")
        barriers_doc = ("Every barrier: each train's (its own order), then D_ij per pair of trains"
                        + (", at time t." if timed else "."))
        ldot_doc = ("L-dot = grad L . x' + dL/dt (should equal the sum over trains of the one-train identity, "
                    "docs/trains.md)." if timed else
                    "grad L . x' (should equal sum_a (-delta1_a v_a^2 - delta2_a omega_a^2)).")
    elif timed:
        lyapunov_doc = "L(x, t): eq (15) with the obstacles at their positions at time t."
        closed_loop = "eq 1 with the controllers of eq 18 and the dL/dt compensation"
        barriers_doc = "Every barrier value at time t in the order of layout.barrier_name (all must be > 0)."
        ldot_doc = "L-dot = grad L . x' + dL/dt under the compensated controllers (docs/moving_obstacles.md)."
    else:
        lyapunov_doc = "L(x), eq (15)."
        closed_loop = "eq 1 with the controllers of eq 18"
        barriers_doc = "Every barrier value in the order of layout.barrier_name (all must be > 0)."
        ldot_doc = "grad L . x' under the generated controllers (should equal -delta1 v^2 - delta2 omega^2)."
    args = "x, t, p, mo" if timed else "x, p"
    fields = dict(suffix=suffix, args=args, nx=nx, state_doc=state_doc, coordinates=coordinates,
                  when=", time t" if timed else "", outputs=", ".join(_OUTPUT_NAMES[o] for o in outputs),
                  lyapunov_doc=lyapunov_doc, closed_loop=closed_loop, barriers_doc=barriers_doc, ldot_doc=ldot_doc,
                  compensated=", plus the dL/dt compensation" if timed else "",
                  lt_index=3 if several else 6)
    fields["controls"] = "" if several else _CONTROLS.format(**fields)
    fields["timed"] = _TIMED.format(**fields) if timed else ""
    return _API.format(**fields)
