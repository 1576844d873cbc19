#!/usr/bin/env bash
# Mutation check: three deliberate mistakes in the model must each fail at least one
# default-suite test other than the golden regeneration diff.  Not part of the test suite:
# run with `make mutation-check` (about 2-4 minutes per mutation on 2 cores: regeneration and
# numba's first compile of the scratch copy's modules dominate).
#
#   a  kinematics sign:    sin(theta_{i-1} - theta_i) -> sin(theta_i - theta_{i-1})   (symbolic/kinematics.py)
#   b  ellipse clamp:      side parameter clamp [-1/2, 1/2] -> [-1, 1]               (symbolic/terms.py)
#   c  barrier names:      hitch barrier names shifted by one                         (layout.py)
#
# Each mutation is applied to a scratch copy of the project; the kernels there are regenerated
# (which also rewrites generated/ and so the golden files: the golden test alone cannot catch it),
# then the test files below run with the golden test deselected, up to the first failure (-x).  The
# script fails if a mutation is not applied (the pattern no longer exists) or if no test fails.
#
# Usage: tests/mutation_check.sh [a|b|c ...]      (default: all three)
#        PYTHON=/path/to/python tests/mutation_check.sh
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
PYTHON="${PYTHON:-python3}"
TESTS=(tests/test_model_physics.py tests/test_failure_reports.py tests/test_geometry.py tests/test_scenarios.py tests/test_integrator.py)
GOLDEN="tests/test_codegen.py::test_regeneration_matches_committed_files"

mutate() {  # mutate LETTER DIR: apply one mutation in DIR, exit 3 if its pattern is gone
    local dir=$2 file old new
    case $1 in
        a) file=ntrailer_sym/symbolic/kinematics.py; old='sp.sin(thetas[i - 1] - thetas[i])'; new='sp.sin(thetas[i] - thetas[i - 1])' ;;
        b) file=ntrailer_sym/symbolic/terms.py; old='clamp(raw, -HALF, HALF)'; new='clamp(raw, -1, 1)' ;;
        c) file=ntrailer_sym/layout.py; old='        i = index - 1'; new='        i = index' ;;
        *) echo "unknown mutation $1" >&2; exit 2 ;;
    esac
    "$PYTHON" - "$dir/$file" "$old" "$new" <<'EOF'
import sys
path, old, new = sys.argv[1:]
text = open(path).read()
if text.count(old) != 1:
    sys.exit(f"mutation pattern {old!r} found {text.count(old)} times in {path}: update tests/mutation_check.sh")
open(path, "w").write(text.replace(old, new))
EOF
    echo "mutation $1: $file: '$old' -> '$new'"
}

status=0
for letter in "${@:-a b c}"; do
  for m in $letter; do
    scratch="$(mktemp -d /tmp/ntrailer-mutation-$m.XXXXXX)"
    # the project without its git metadata and caches
    (cd "$ROOT" && tar --exclude=.git --exclude=__pycache__ --exclude=.pytest_cache --exclude=out -cf - .) \
        | (cd "$scratch" && tar -xf -)
    mutate "$m" "$scratch" || exit 3
    (cd "$scratch" && env -u NTRAILER_GENERATED_DIR PYTHONPATH="$scratch" "$PYTHON" -m ntrailer_sym.regenerate >/dev/null)
    log="$scratch/pytest.log"
    echo "  running: (cd $scratch && PYTHONPATH=. $PYTHON -m pytest -q -x -p no:cacheprovider --deselect $GOLDEN ${TESTS[*]})"
    if (cd "$scratch" && PYTHONPATH="$scratch" "$PYTHON" -m pytest -q -x -p no:cacheprovider -rf \
            --deselect "$GOLDEN" "${TESTS[@]}" >"$log" 2>&1); then
        echo "  NOT CAUGHT: every test passed with mutation $m (log: $log)"
        status=1
    else
        echo "  caught by:"
        grep -E '^FAILED' "$log" | sed -E 's/^FAILED ([^ ]+).*/    \1/' | sort -u
        grep -E '^[0-9]+ (failed|passed)|^=+ .*(failed|passed)' "$log" | tail -1 | sed 's/^/  /'
        rm -rf "$scratch"
    fi
  done
done
exit $status
