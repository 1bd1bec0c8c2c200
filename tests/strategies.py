"""Hypothesis strategies and settings shared by the property tests (library and in-process slaves).

The examples are derandomised (the same every run, so the suite is deterministic); set
FRACGEAR_HYPOTHESIS_RANDOM=1 to explore new ones (and FRACGEAR_HYPOTHESIS_EXAMPLES=n for more).
"""
from __future__ import annotations

import math
import os

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

RANDOM = bool(os.environ.get("FRACGEAR_HYPOTHESIS_RANDOM"))
EXAMPLES = int(os.environ.get("FRACGEAR_HYPOTHESIS_EXAMPLES", "0"))


def examples(n):
    return settings(max_examples=EXAMPLES or n, deadline=None, derandomize=not RANDOM, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


# --- strategies ----------------------------------------------------------------------------------
def log_uniform(lo, hi):
    return st.floats(math.log10(lo), math.log10(hi)).map(lambda e: 10.0 ** e)


@st.composite
def gear_parameters(draw, proportional=False):
    """A physically plausible valid parameter set (a few decades around Table 1)."""
    p = {f"J_{i}": draw(log_uniform(2e-5, 5e-2)) for i in range(1, 5)}
    p.update({f"z_{i}": draw(st.integers(12, 120)) for i in range(1, 5)})
    p["m_12"], p["m_34"] = draw(log_uniform(5e-4, 5e-3)), draw(log_uniform(5e-4, 5e-3))
    p["pressure_angle"] = draw(st.floats(0.25, 0.45))
    p["c_1"], p["c_2"] = draw(log_uniform(1e8, 1e10)), draw(log_uniform(1e8, 1e10))
    p["alpha_1"] = draw(st.floats(0.0, 1.0))
    p["c_alpha_1"] = draw(st.one_of(st.just(0.0), log_uniform(1e3, 1e7)))
    if proportional:
        p["alpha_2"] = p["alpha_1"]
        p["c_alpha_2"] = p["c_alpha_1"] * p["c_2"] / p["c_1"]
    else:
        p["alpha_2"] = draw(st.floats(0.0, 1.0))
        p["c_alpha_2"] = draw(st.one_of(st.just(0.0), log_uniform(1e3, 1e7)))
    return p


torque = st.floats(-2000.0, 2000.0)
STEPS = (1e-6, 1e-5, 4e-5)


@st.composite
def histories(draw, min_size=3, max_size=20, constant_step=False):
    """[(h, (tau_in, tau_mid, tau_out)), ...]: step sizes from a small set, torques held per step."""
    n = draw(st.integers(min_size, max_size))
    h0 = draw(st.sampled_from(STEPS))
    out = []
    for _ in range(n):
        h = h0 if constant_step else draw(st.sampled_from(STEPS))
        out.append((h, (draw(torque), draw(st.one_of(st.just(0.0), torque)), draw(torque))))
    return out
