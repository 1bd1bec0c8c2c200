"""The gear FMU in libcosim against independent exact solutions (tests/exact/).

dist/GearTransmission.fmu runs alone in a libcosim execution (libcosimpy): the torques start as
libcosim initial values and change at a communication point through libcosim's override
manipulator, so the inputs are piecewise constant, exactly what ``exact.train_response`` solves
(residues + branch cut, independent of fracgear). Error measure: max over the grid of
|FMU − exact| divided by the largest |exact| of each quantity (θ, ω, δ, F); bound 1e-6 (the
memory solver at its default tolerance), 1e-8 at tolerance 1e-9.
"""
import exact
import numpy as np
import pytest

from fracgear import GearTrain

H_NS = 10_000            # libcosim step, ns (1e-5 s)
N = 200                  # 2 ms
T_SWITCH = 100           # the torques change after this many steps (1 ms)
OUTPUTS = ("theta_in", "theta_mid", "theta_out", "omega_in", "omega_mid", "omega_out",
           "delta_1", "delta_2", "F_mesh_1", "F_mesh_2")
GROUPS = {"theta": slice(0, 3), "omega": slice(3, 6), "delta": slice(6, 8), "force": slice(8, 10)}

CASES = {
    "table1": dict(params={}, tau0=(100.0, 0.0, -300.0), tau1=(50.0, 10.0, -542.4)),
    "mixed_orders_moving": dict(params={"alpha_1": 0.3, "alpha_2": 0.8, "c_alpha_2": 4e5, "J_4": 0.02,
                                        "omega_in_0": 20.0, "omega_mid_0": 20.0 * 51 / 72,
                                        "omega_out_0": 20.0 * 51 / 72 * 19 / 73},
                                tau0=(-80.0, 0.0, 200.0), tau1=(120.0, 0.0, -650.0)),
    "tight_tolerance": dict(params={"tolerance": 1e-9}, tau0=(100.0, 0.0, -542.4), tau1=(0.0, 0.0, 0.0)),
}


def run_in_libcosim(fmu, params, tau0, tau1):
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(step_size=H_NS)
    idx = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu), instance_name="gear"))
    vr = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
    for name, value in params.items():
        ex.real_initial_value(idx, vr[name], float(value))
    inputs = [vr[n] for n in ("tau_in", "tau_mid", "tau_out")]
    for ref, value in zip(inputs, tau0):
        ex.real_initial_value(idx, ref, value)
    override = CosimManipulator.create_override()
    ex.add_manipulator(override)
    obs = CosimObserver.create_time_series(buffer_size=N + 2)
    ex.add_observer(obs)
    for name in OUTPUTS:
        obs.start_time_series(idx, vr[name], CosimVariableType.REAL)
    assert ex.step(step_count=T_SWITCH)
    assert override.slave_real_values(idx, inputs, list(tau1))
    assert ex.step(step_count=N - T_SWITCH)
    cols = []
    for name in OUTPUTS:
        times, steps, values = obs.time_series_real_samples(idx, vr[name], from_step=1, sample_count=N)
        assert list(steps) == list(range(1, N + 1))
        cols.append(values)
    return np.array(times) * 1e-9, np.column_stack(cols)


@pytest.mark.parametrize("case", sorted(CASES))
def test_gear_fmu_in_libcosim_matches_the_exact_solution(fmu2, case):
    c = CASES[case]
    params = dict(c["params"])
    t, got = run_in_libcosim(fmu2, params, c["tau0"], c["tau1"])
    np.testing.assert_allclose(t, np.arange(1, N + 1) * 1e-5, rtol=1e-12)
    gear = GearTrain(**{k: v for k, v in params.items() if not k.startswith(("omega_", "theta_", "tol"))})
    omega0 = tuple(params.get(f"omega_{k}_0", 0.0) for k in ("in", "mid", "out"))
    ref = exact.train_response([gear.J_1, gear.J_2, gear.J_3, gear.J_4], gear.base_radii, gear.stiffnesses,
                               gear.c_alphas, gear.alphas, t,
                               [(0.0, c["tau0"]), (T_SWITCH * 1e-5, c["tau1"])], omega0=omega0)
    bound = 1e-8 if params.get("tolerance", 1e-6) <= 1e-9 else 1e-6
    errors = {q: float(np.max(np.abs(got[:, s] - ref[q])) / np.max(np.abs(ref[q]))) for q, s in GROUPS.items()}
    assert max(errors.values()) <= bound, errors
