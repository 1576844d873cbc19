"""Textual inlining of the barrier kernels into their callers, so numba compiles each body once, fast.

The kernels' 16-32 results have to stay in registers (a call that returns them through memory
makes a guarded step about 16% slower), and ``inline='always'`` (numba-IR inlining) costs a
deep copy of the callee's IR per call site: about a third of a shape's cold compile (measured:
bench/compile_bench.py).  Writing the body in place of the call gives the caller the same
statements without either cost.  The kernel's definition stays in the module (callable on its
own, e.g. by tests); only the call sites change.
"""

from __future__ import annotations

import re

_ATOM = re.compile(r"^[A-Za-z_][\w]*(\[\d+\])?$")


def _kernel_parts(text: str, name: str) -> tuple[list[str], list[str], list[str]] | None:
    """(parameters, body lines without the docstring and the return, returned names) of ``def name``."""
    found = re.search(rf"^def {name}\(([^)]*)\):\n(.*?)^    return \(([^)]*)\)\n", text, flags=re.M | re.S)
    if found is None:
        return None
    body = re.sub(r'^    """.*?"""\n', "", found.group(2), count=1, flags=re.S)
    if re.search(r"^\s*return\b", body, flags=re.M):
        return None  # an early return cannot be written in place
    params = [a.strip() for a in found.group(1).split(",")]
    outs = [o.strip() for o in found.group(3).split(",")]
    return params, [line for line in body.splitlines() if line.strip()], outs


def inline_calls(text: str, names: list[str] | tuple[str, ...]) -> str:
    """``text`` with every ``(outs) = name(args)`` line replaced by the body of ``def name``.

    Parameters become the call's arguments (names or constant subscripts only; any other call
    is left alone), the returned names the call's targets, and every other name the body assigns
    gets the kernel's name as a prefix, so nothing in the caller is shadowed.
    """
    for name in names:
        parts = _kernel_parts(text, name)
        if parts is None:
            continue
        params, lines, outs = parts
        assigned = set(re.findall(r"^\s*([A-Za-z_]\w*) = ", "\n".join(lines), flags=re.M))
        temps = assigned - set(outs) - set(params)
        prefix = name.strip("_") + "_"
        call = re.compile(rf"^( *)\(([^()]*)\) = {name}\(([^()]*(?:\[\d+\][^()]*)*)\)$", flags=re.M)

        def write_in(match: re.Match, params=params, lines=lines, outs=outs, temps=temps, prefix=prefix) -> str:
            indent, targets = match.group(1), [t.strip() for t in match.group(2).split(",")]
            args = [a.strip() for a in match.group(3).split(",")]
            if len(args) != len(params) or len(targets) != len(outs) or not all(_ATOM.match(a) for a in args):
                return match.group(0)
            mapping = {**{t: prefix + t for t in temps}, **dict(zip(params, args)), **dict(zip(outs, targets))}
            mapping = {k: v for k, v in mapping.items() if k != v}
            if not mapping:
                return "\n".join(indent + line[4:] for line in lines)
            word = re.compile(r"(?<![\w.])(" + "|".join(map(re.escape, sorted(mapping, key=len, reverse=True)))
                              + r")(?!\w)")
            return "\n".join(indent + word.sub(lambda m: mapping[m.group(1)], line[4:]) for line in lines)

        text = call.sub(write_in, text)
    return text
