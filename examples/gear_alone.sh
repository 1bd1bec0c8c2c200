#!/usr/bin/env bash
# The gear FMU alone under the `fmpy simulate` command line, torques from a CSV file.
#
#   examples/gear_alone.sh [FMU] [OUTDIR]     (defaults: dist/GearTransmission.fmu, out/)
#
# The Table 1 train runs at 150 rad/s (1432 rpm) on the pinion, in the quasi-static state of a
# balanced pair of torques (90 N.m driving the pinion, -488.17 N.m = -90 N.m x 5.4241 resisting on
# the output shaft), when a 2 ms load impact (-700 N.m) hits the output shaft at t = 2 ms
# (examples/gear_alone_input.csv: a repeated time is a step). fmpy holds each input over a
# communication step (10 us). Writes OUTDIR/gear_alone.csv and prints a short summary.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(dirname "$HERE")"
FMU="${1:-$ROOT/dist/GearTransmission.fmu}"
OUT="${2:-$ROOT/out}"
PY="${PYTHON:-$ROOT/.venv/bin/python}"
[ -x "$PY" ] || PY=python3
FMPY=("$(dirname "$PY")/fmpy")               # the fmpy command of that Python (.venv/bin/fmpy) ...
[ -x "${FMPY[0]}" ] || FMPY=("$PY" -m fmpy.cli)   # ... or the same code through the Python
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}" OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
mkdir -p "$OUT"

W_IN=150.0                                   # rad/s, pinion
W_MID=$("$PY" -c "print(repr($W_IN * 51 / 72))")          # z_1/z_2
W_OUT=$("$PY" -c "print(repr($W_IN * 51 / 72 * 19 / 73))") # and z_3/z_4

set -x
"${FMPY[@]}" simulate "$FMU" \
    --input-file "$HERE/gear_alone_input.csv" \
    --stop-time 0.01 --output-interval 1e-5 \
    --start-values start_quasi_static true omega_in_0 "$W_IN" omega_mid_0 "$W_MID" omega_out_0 "$W_OUT" \
    --output-variables omega_in omega_out theta_in theta_out delta_1 delta_2 F_mesh_1 F_mesh_2 \
    --output-file "$OUT/gear_alone.csv"
set +x

"$PY" - "$OUT/gear_alone.csv" <<'PYEOF'
import sys
import numpy as np
d = np.genfromtxt(sys.argv[1], delimiter=",", names=True)
t = d["time"]
r1, r4 = 0.0336668374, 0.0760575461        # base radii of gears 1 and 4 (Table 1)
before, during = t < 0.002, (t > 0.002) & (t <= 0.004)
print(f"{len(t)} rows, t = {t[0]:g} ... {t[-1]:g} s")
print(f"before the impact: F_mesh_1 = {d['F_mesh_1'][before].mean():.1f} N (tau_in/r_1 = {90 / r1:.1f} N), "
      f"F_mesh_2 = {d['F_mesh_2'][before].mean():.1f} N (-tau_out/r_4 = {488.1733746 / r4:.1f} N)")
print(f"during the impact: F_mesh_2 up to {d['F_mesh_2'][during].max():.1f} N (700 N.m / r_4 = {700 / r4:.1f} N)")
print(f"speeds at the end: omega_in = {d['omega_in'][-1]:.3f} rad/s, omega_out = {d['omega_out'][-1]:.4f} rad/s, "
      f"ratio {d['omega_in'][-1] / d['omega_out'][-1]:.4f}")
PYEOF
