#!/usr/bin/env bash
# Set up (if needed) and run the test suite. Extra arguments go to pytest, e.g.
#   bash scripts/test.sh -m slow        # the slow tests only
#   bash scripts/test.sh -m "slow or not slow"   # everything
# Without arguments a second, short pass follows (~1.5 min): the golden, real-cutout and
# intent-abstain tests again with the vector paths of a plain AVX2 CPU (docs/reproducibility.md);
# RANGEBENCH_SKIP_EMULATION=1 leaves it out. Either pass failing fails the script.
set -uo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh || exit 1
.venv/bin/ruff check rangebench tests scripts || exit 1  # lint, import order, complexity cap

# pytest's exit 5 (no tests collected) is not a failure
pytest_pass() {
  "$@"
  local rc=$?
  if [ $rc -eq 5 ]; then
    echo "no tests were collected" >&2
    return 0
  fi
  return $rc
}

pytest_pass .venv/bin/python -m pytest -q "$@"
rc=$?
if [ $# -gt 0 ] || [ "${RANGEBENCH_SKIP_EMULATION:-0}" = "1" ]; then
  exit $rc
fi

if ! .venv/bin/python scripts/cpu_emulation.py --has-avx2; then
  echo "second pass skipped: this CPU has no AVX2, the paths it would emulate" >&2
  exit $rc
fi

# Another CPU, emulated: torch's and oneDNN's AVX2 kernels, NumPy without the AVX-512
# dispatch targets this CPU has (none on an AVX2 machine: then the variable is empty),
# OpenBLAS's Haswell kernels, llvmpipe's 256-bit vectors and OpenVINO at f32.
npy_disable=$(.venv/bin/python scripts/cpu_emulation.py --npy-disable) || exit 1
emulate=(env ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2 NPY_DISABLE_CPU_FEATURES="$npy_disable"
         OPENBLAS_CORETYPE=Haswell MKL_ENABLE_INSTRUCTIONS=AVX2 LP_NATIVE_VECTOR_WIDTH=256
         RANGEBENCH_OV_PRECISION=f32)
echo "second pass, a plain AVX2 CPU emulated: $("${emulate[@]}" .venv/bin/python scripts/cpu_emulation.py --report)"
start=$SECONDS
pytest_pass "${emulate[@]}" .venv/bin/python -m pytest -q -p no:cacheprovider \
  tests/test_golden.py tests/place/test_real_cutouts.py tests/intent/test_intent_abstain.py
rc2=$?
echo "second pass (AVX2 emulated): exit $rc2 in $((SECONDS - start)) s"
if [ $rc -ne 0 ]; then
  exit $rc
fi
exit $rc2
