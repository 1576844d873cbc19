"""Show that the property tests of tests/test_model_physics.py fail on a broken module.

Usage (from the project root; a minute or so: the mutated copy is compiled in a temporary folder):

    .venv/bin/python tests/module_mutation.py KIND 'OLD' 'NEW'

replaces the first OLD in the generated module of KIND (a key of test_model_physics.KINDS) by NEW
in a copy, and runs the four property tests on the good module and on the copy (the trajectory
tests start from a run made with the good module).  Mutations that each fail the test named:

    trains-moving     'k2 = chain1*sin(s_theta0 - s_theta1)/p[1]' 'k2 = chain1*sin(s_theta1 - s_theta0)/p[1]'
                      (a trailer's heading rate with the wrong sign: both no-slip tests)
    one-train-moving  '_clamp(t11*(Y*t2 + o1*t4 - t5 - t6 + t8), -0.5, 0.5)'
                      '_clamp(t11*(Y*t2 + o1*t4 - t5 - t6 + t8), -1.0, 1.0)'
                      (a side's parameter clamped to [-1, 1]: barriers by name)
    trains            'dP_v -= kk * dS0_s_v' 'dP_v += kk * dS0_s_v'
                      (the speed barrier's gradient with the wrong sign: the L-dot identity)
    one-train-moving  'Pt -= work[' 'Pt += work['
                      (dL/dt of an obstacle's share with the wrong sign: the L-dot identity)

Not a test (pytest does not collect it): the model-level mutations are ``make mutation-check``.
"""

from __future__ import annotations

import sys
import tempfile
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import test_model_physics as physics  # noqa: E402

from ntrailer_sym import kernels, runner, scenario  # noqa: E402

TESTS = (physics.test_no_slip_kinematics_at_random_states, physics.test_no_slip_kinematics_along_trajectories,
         physics.test_every_barrier_by_name_matches_independent_geometry,
         physics.test_ldot_identity_along_trajectories)


def main(argv: list[str]) -> int:
    if len(argv) != 4 or argv[1] not in physics.KINDS:
        print(__doc__, file=sys.stderr)
        return 2
    name, old, new = argv[1:4]
    path = physics.KINDS[name]
    doc = scenario.read_toml(path)
    doc.setdefault("integration", {}).update(t_final=physics.RUN_SECONDS, record_every=1)
    doc["escape"] = {"enabled": False}
    sc = scenario.parse(doc, path.name)
    good = runner.kernels_for(sc, quiet=True)
    run = runner.run(sc, module=good).trajectory
    source = Path(good.__file__).read_text()
    if old not in source:
        print(f"{old!r} is not in {good.__file__}", file=sys.stderr)
        return 2
    copy = Path(tempfile.mkdtemp(prefix="ntrailer-mutation-")) / Path(good.__file__).name
    copy.write_text(source.replace(old, new, 1))
    bad = kernels.import_module_file(copy)
    print(f"{name}: {Path(good.__file__).name}: first {old!r} -> {new!r}")
    caught, good_failed = False, False
    for label, module in (("good module", good), ("mutated", bad)):
        for test in TESTS:
            try:
                test(physics.Kind(name, sc, module, run))
                print(f"  {label}: {test.__name__}: passed")
            except AssertionError as err:
                caught |= module is bad
                good_failed |= module is good
                print(f"  {label}: {test.__name__}: FAILED: {str(err).splitlines()[0][:160]}")
            except Exception:  # noqa: BLE001 - reported, counted as not caught
                print(f"  {label}: {test.__name__}: ERROR {traceback.format_exc().splitlines()[-1][:160]}")
    return 0 if caught and not good_failed else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
