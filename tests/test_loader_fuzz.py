"""Property tests of the scenario loader: mutated valid files of every kind (one train or several,
static or moving obstacles), and mutated changes through ``with_changes``, never raise anything but
a one-line ScenarioError, and whatever is accepted is a valid Scenario within the documented limits."""

from __future__ import annotations

import copy
import datetime as dt
import math
import tempfile
import tomllib
import warnings
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ntrailer_sym import integrate, layout, scenario
from ntrailer_sym.kernels import PROJECT_ROOT

SOURCES = [*(PROJECT_ROOT / "scenarios" / f"scenario{i}.toml" for i in (1, 2)),
           PROJECT_ROOT / "tests" / "data" / "moving_small.toml", PROJECT_ROOT / "tests" / "data" / "trains_small.toml",
           PROJECT_ROOT / "scenarios" / "trains" / "crossing_moving.toml"]
DOCS = [tomllib.loads(p.read_text()) for p in SOURCES]
TEXTS = [p.read_bytes() for p in SOURCES]


def _paths(node, prefix=()):  # noqa: ANN001, ANN202
    """Every (container path, key) in a document, keys of tables and indices of lists."""
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for key, value in items:
        yield prefix + (key,)
        if isinstance(value, (dict, list)):
            yield from _paths(value, prefix + (key,))


PATHS = [sorted(_paths(doc), key=str) for doc in DOCS]

EXTREMES = [0, -1, 1, 2**31, 2**63, 2**70, 10**30, 10**400, 0.0, -0.0, 1e308, -1e308, 5e-324, 1e-300,
            1e6, 1e7, 1e9, math.inf, -math.inf, math.nan, True, False]
leaf = st.one_of(
    st.sampled_from(EXTREMES),
    st.booleans(),
    st.integers(min_value=-(10**6), max_value=10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=6),
    st.datetimes(min_value=dt.datetime(1900, 1, 1), max_value=dt.datetime(2100, 1, 1)),
)
value = st.recursive(leaf, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                   st.dictionaries(st.text(max_size=6), inner, max_size=3)),
                     max_leaves=8)


def _container(doc, path):  # noqa: ANN001, ANN202
    node = doc
    for key in path[:-1]:
        node = node[key]
    return node


@st.composite
def mutated_documents(draw):  # noqa: ANN001, ANN202
    which = draw(st.integers(0, len(DOCS) - 1))
    doc = copy.deepcopy(DOCS[which])
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(PATHS[which]))
        try:
            node = _container(doc, path)
            key = path[-1]
            current = node[key]
        except (KeyError, IndexError, TypeError):
            continue  # an earlier mutation removed or replaced part of the path
        op = draw(st.sampled_from(["delete", "replace", "wrap", "scale", "lengthen"]))
        if op == "delete":
            del node[key]
        elif op == "replace":
            node[key] = draw(value)
        elif op == "wrap":
            node[key] = [current]
        elif op == "scale" and isinstance(current, (int, float)) and not isinstance(current, bool):
            node[key] = current * draw(st.sampled_from([1e-300, 1e300, -1.0, 0.0, 1e6, 1 + 1e-15, 10**20]))
        elif op == "lengthen" and isinstance(current, list):
            node[key] = current + current
    return doc


def _assert_valid(sc: scenario.Scenario) -> None:
    v = sc.variant
    assert 1 <= len(v.trains) <= scenario.MAX_TRAINS and max(v.trains) <= scenario.MAX_TRAILERS
    assert v.q <= scenario.MAX_ELLIPSES and v.m <= scenario.MAX_LINES
    p = sc.params()
    sizes = [layout.param_size(layout.Shape(n, v.q, v.m)) for n in v.trains]
    assert p.shape == (sum(sizes) + (len(sizes) > 1),) and np.all(np.isfinite(p))
    x0 = sc.initial_state()
    assert x0.shape == (v.state_size,) and np.all(np.isfinite(x0))
    eta1, eta2 = sc.workspace
    for train in sc.trains:
        assert abs(train.start_position[0]) <= eta1 and abs(train.target[1]) <= eta2
        assert np.all(train.control.alpha > 0) and train.control.alpha.dtype == np.float64
        assert 0.0 < train.limits.theta_max < math.pi
    assert sc.integration.records_bound <= integrate.MAX_RECORDS
    assert sc.integration.dt_min <= sc.integration.dt <= sc.integration.t_final <= integrate.MAX_T_FINAL
    assert np.all(np.isfinite(sc.motion_vector()))


def _check(load) -> None:  # noqa: ANN001
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow warnings on the way either
        try:
            sc = load()
        except scenario.ScenarioError as err:
            msg = str(err)
            assert "\n" not in msg and msg.startswith("fuzz.toml: ") and len(msg) < 400, msg
            return
    _assert_valid(sc)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_documents())
def test_mutated_documents_give_a_scenario_or_one_line(doc):
    _check(lambda: scenario.parse(doc, "fuzz.toml"))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, len(TEXTS) - 1), st.lists(st.tuples(st.floats(0, 1), st.binary(max_size=6),
                                                          st.integers(0, 8)), min_size=1, max_size=4))
def test_junk_bytes_give_a_scenario_or_one_line(which, edits):
    raw = bytearray(TEXTS[which])
    for where, junk, cut in edits:  # replace `cut` bytes at a relative position by junk
        at = int(where * len(raw))
        raw[at: at + cut] = junk
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "fuzz.toml"
        path.write_bytes(bytes(raw))

        def load() -> scenario.Scenario:
            try:
                return scenario.parse(scenario.read_toml(path), "fuzz.toml")
            except scenario.ScenarioError as err:  # read_toml names the real path: rename for the check
                raise scenario.ScenarioError(str(err).replace(str(path), "fuzz.toml")) from None

        _check(load)


def _dotted(path: tuple) -> str:
    out = ""
    for step in path:
        out += f"[{step}]" if isinstance(step, int) else (f".{step}" if out else str(step))
    return out


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, len(DOCS) - 1), st.data())
def test_mutated_changes_give_a_scenario_or_one_line(which, data):
    """``with_changes`` with any field path of the file (or a near miss) and any value: the
    loader's answer, never a traceback."""
    sc = SCENES[which]
    keys = [_dotted(path) for path in PATHS[which] if all(isinstance(k, (str, int)) for k in path)]
    key = data.draw(st.one_of(st.sampled_from(keys), st.text(max_size=12),
                              st.sampled_from(keys).map(lambda k: k[:-1] + "x"), st.just("trains[0].start.position")))
    changes = {key: data.draw(value)}

    def change() -> scenario.Scenario:
        try:
            return sc.with_changes(changes)
        except scenario.ScenarioError as err:
            raise scenario.ScenarioError(str(err).replace(sc.source, "fuzz.toml", 1)) from None

    _check(change)


SCENES = [scenario.parse(copy.deepcopy(doc), str(path)) for doc, path in zip(DOCS, SOURCES)]
