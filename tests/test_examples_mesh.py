"""examples/mesh_resonance.py --quick runs as a user runs it and writes a table that obeys the physics.

Quick mode: α = 0.3, stage 1 mesh frequency ramped 9 → 12 kHz (and back) in 10 ms after 2 ms held.
Checked against numbers derived here, not by the example: the mesh cycles of a ramp (z_1·Δθ_in/2π
of the commanded speed profile), the mesh frequency of each cycle (the speed controller tracks the
commanded ramp to 1 %), and
the force limit (with backlash the tooth force never pulls: dynamic factor ≥ 0, while the two-sided
linear mesh does pull near the resonance).
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "mesh_resonance.py"
ENV = {**os.environ, **{v: os.environ.get(v, "1") for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}}
F_FROM, F_TO, RAMP = 9000.0, 12000.0, 0.01    # Hz, Hz, s: the --quick settings


def test_mesh_resonance_quick(tmp_path):
    res = subprocess.run([sys.executable, str(EXAMPLE), "--quick", "--out", str(tmp_path)], capture_output=True,
                         text=True, env=ENV, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "alpha = 0.3: ramps up and down differ" in res.stdout
    table = pd.read_csv(tmp_path / "mesh_resonance.csv")
    assert set(table["alpha"]) == {0.3}
    # a linear ramp of the mesh frequency passes (F_FROM + F_TO)/2·RAMP = 105 mesh cycles; the table
    # drops the first and the last, which the ramp's ends cut
    cycles = (F_FROM + F_TO) / 2 * RAMP - 2
    for (backlash, direction), run in table.groupby(["backlash_1", "direction"]):
        f = run["mesh_frequency_1"].to_numpy()
        assert abs(len(run) - cycles) <= 1.5, (backlash, direction, len(run))
        start, end = (F_FROM, F_TO) if direction == "up" else (F_TO, F_FROM)
        # the commanded ramp f(t) = start + a·t has rolled N(t) = start·t + a·t²/2 cycles at f = √(start² + 2aN);
        # whole cycle k is centred at N = k + 1 ± 0.5
        a = (end - start) / RAMP
        commanded = np.sqrt(start ** 2 + 2 * a * (np.arange(len(f)) + 1.0))
        assert np.abs(f - commanded).max() <= 0.01 * min(start, end), (backlash, direction)
        if backlash > 0:
            assert run["least_dynamic_factor_1"].min() >= 0.0          # never pulls
            assert run["share_not_transmitting"].max() > 0.0          # the teeth do separate
    linear = table[table["backlash_1"] == 0]
    assert set(linear["direction"]) == {"up"}
    assert linear["least_dynamic_factor_1"].min() < 0.0               # the two-sided mesh pulls
    png = tmp_path / "mesh_resonance.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
