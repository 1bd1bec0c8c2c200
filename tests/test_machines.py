"""The drive and load models of fracgear.model.machines: laws, exact stepping of the drive for a held speed
(against an independent fine integration), validation, state save/restore."""
import math
from dataclasses import fields

import numpy as np
import pytest

from fracgear.model.machines import (
    DC_SHUNT,
    DRIVE_PARAMETERS,
    IMPACTS,
    LOAD_PARAMETERS,
    NO_FLUCTUATION,
    SINE,
    ElectricDrive,
    LoadTorque,
)
from fracgear.parameters import Switch


@pytest.mark.parametrize("cls, params", [(ElectricDrive, DRIVE_PARAMETERS), (LoadTorque, LOAD_PARAMETERS)])
def test_defaults_are_the_parameter_metadata(cls, params):
    assert [f.name for f in fields(cls)] == [p.name for p in params]
    obj = cls()
    for p in params:
        assert getattr(obj, p.name) == p.default, p.name
        assert p.description and (isinstance(p, Switch) or p.integer or p.unit), p.name   # selectors: no unit


@pytest.mark.parametrize("cls, kwargs, words", [
    (ElectricDrive, {"s_breakdown": 0.0}, ["s_breakdown", "0.0", "(0, 1]"]),
    (ElectricDrive, {"T_max": -5.0}, ["T_max", "-5.0", "(0, inf)"]),
    (ElectricDrive, {"characteristic": 3}, ["characteristic", "3", "integer in [1, 2]"]),
    (ElectricDrive, {"omega_ref": math.nan}, ["omega_ref", "nan"]),
    (ElectricDrive, {"speed_control": "maybe"}, ["speed_control", "maybe", "true, false"]),
    (LoadTorque, {"k_quadratic": -0.1}, ["k_quadratic", "-0.1", "[0, inf)"]),
    (LoadTorque, {"fluctuation": 5}, ["fluctuation", "5", "[0, 2]"]),
    (LoadTorque, {"impact_duration": 0.1, "f_fluct": 20.0}, ["impact_duration", "0.1", "1/f_fluct"]),
])
def test_invalid_parameters_raise_naming_parameter_value_and_range(cls, kwargs, words):
    with pytest.raises(ValueError) as e:
        cls(**kwargs)
    assert all(w in str(e.value) for w in words), str(e.value)


def test_unknown_parameter_names():
    with pytest.raises(ValueError, match="unknown ElectricDrive parameter.*K_d"):
        ElectricDrive.from_dict({"K_d": 1.0})
    assert LoadTorque.from_dict({"T_mean": 10.0}).T_mean == 10.0


def test_kloss_characteristic():
    d = ElectricDrive()
    w0, sb, tb = d.omega_0, d.s_breakdown, d.T_breakdown
    assert d.characteristic_torque(w0) == 0.0
    assert d.characteristic_torque(w0 * (1 - sb)) == pytest.approx(tb, rel=1e-14)       # breakdown
    assert d.characteristic_torque(w0 * (1 + sb)) == pytest.approx(-tb, rel=1e-14)      # generator
    s = 0.03
    assert d.characteristic_torque(w0 * (1 - s)) == pytest.approx(2 * tb / (s / sb + sb / s), rel=1e-14)
    w = d.nominal_slip_speed(100.0)                     # inverse on the stable branch
    assert w0 * (1 - sb) < w < w0 and d.characteristic_torque(w) == pytest.approx(100.0, rel=1e-12)
    assert d.steady_torque(0.0) == pytest.approx(2 * tb / (1 / sb + sb))                 # starting torque
    dc = ElectricDrive(characteristic=DC_SHUNT, T_stall=2000.0, T_max=5000.0)
    assert dc.characteristic_torque(0.5 * w0) == pytest.approx(1000.0)
    assert ElectricDrive(characteristic=DC_SHUNT, T_stall=2000.0).steady_torque(0.0) == 250.0   # current limit


def _reference_drive(d: ElectricDrive, omega, t_end, dt=1e-6):
    """Independent fine integration of the PI + limit + lag equations (for the tests): the demand
    at the middle of each substep drives the exact lag over the substep (second order where smooth)."""
    tau, z = d.tau_0, d.tau_i_0
    e = d.omega_ref - omega
    for _ in range(int(round(t_end / dt))):
        if d.speed_control:
            u = d.K_p * e + z
            integrating = not ((u >= d.T_max and e > 0) or (u <= -d.T_max and e < 0))
            rate = d.K_i * e if integrating else 0.0
            dem = max(-d.T_max, min(d.T_max, u + 0.5 * rate * dt))
            z_new = z + rate * dt
            for lim in (d.T_max, -d.T_max):      # entering the limit within the substep: stop there
                if (u - lim) * (d.K_p * e + z_new - lim) < 0 and abs(u) <= d.T_max:
                    z_new = lim - d.K_p * e
            z = z_new
        else:
            dem = d.steady_torque(omega)
        tau = dem + (tau - dem) * math.exp(-dt / d.T_e) if d.T_e > 0 else dem
    if d.T_e == 0 and d.speed_control:
        tau = max(-d.T_max, min(d.T_max, d.K_p * e + z))     # no lag: the demand at the end
    return tau, z


@pytest.mark.parametrize("kwargs, omega", [
    (dict(speed_control=True), 110.0),                    # linear ramp, at the limit after 19 ms
    (dict(speed_control=True, K_i=2000.0, tau_i_0=400.0, tau_0=250.0), 160.0),  # beyond the limit, back in at 6.75 ms
    (dict(speed_control=True, K_i=4000.0, T_max=100.0), 145.0),    # at the limit after 4.6 ms
    (dict(speed_control=True, K_i=20000.0, tau_i_0=400.0), 160.0),  # +limit, across the band, -limit
    (dict(speed_control=True, T_e=0.0), 130.0),                    # no lag
    (dict(), 140.0),                                               # Kloss characteristic with lag
])
def test_drive_steps_exactly_for_a_held_speed(kwargs, omega):
    d = ElectricDrive(**kwargs)
    one = d.start()
    one.advance(0.02, omega)
    many = d.start()
    for _ in range(2000):
        many.advance(1e-5, omega)
    assert many.tau == pytest.approx(one.tau, rel=1e-11, abs=1e-9)   # independent of the subdivision
    assert many.z == pytest.approx(one.z, rel=1e-11, abs=1e-9)
    tau, z = _reference_drive(d, omega, 0.02)
    assert one.tau == pytest.approx(tau, rel=1e-5, abs=1e-4)
    assert one.z == pytest.approx(z, rel=1e-5, abs=1e-4)
    assert abs(one.tau) <= d.T_max * (1 + 1e-12)


def test_drive_state_and_input_checks():
    st = ElectricDrive(speed_control=True).start()
    st.advance(1e-3, 50.0)
    saved = st.get_state()
    st.advance(1e-3, 60.0)
    after = (st.tau, st.z, st.time)
    st.set_state(saved)
    st.advance(1e-3, 60.0)
    assert (st.tau, st.z, st.time) == after
    with pytest.raises(ValueError, match="omega"):
        st.advance(1e-3, math.nan)
    with pytest.raises(ValueError, match="step size"):
        st.advance(0.0, 1.0)
    assert (st.tau, st.z, st.time) == after
    with pytest.raises(ValueError, match="different parameters"):
        ElectricDrive(K_p=2.0).start().set_state(saved)


def test_load_torque_law():
    ld = LoadTorque(T_mean=300.0, k_linear=2.0, k_quadratic=0.25, omega_smooth=1.0, fluctuation=NO_FLUCTUATION)
    assert ld.torque(0.0, 20.0) == pytest.approx(-(300 + 2 * 20 + 0.25 * 400))
    assert ld.torque(0.0, -20.0) == pytest.approx(300 + 2 * 20 + 0.25 * 400)     # always resists
    assert ld.torque(0.0, 0.0) == 0.0 and ld.torque(0.0, 0.5) == pytest.approx(-(150 + 1 + 0.0625))
    imp = LoadTorque(fluctuation=IMPACTS, T_fluct=100.0, f_fluct=20.0, impact_duration=5e-3, t_fluct_start=0.01)
    assert imp.fluctuation_torque(0.005) == 0.0                     # before the start
    assert imp.fluctuation_torque(0.0125) == pytest.approx(100.0)   # middle of the first impact
    assert imp.fluctuation_torque(0.0625) == pytest.approx(100.0)   # ... and of the second
    assert imp.fluctuation_torque(0.02) == 0.0                      # between impacts
    t = np.linspace(0.0, 0.2, 200001)
    f = np.array([imp.fluctuation_torque(x) for x in t])
    assert np.max(np.abs(np.diff(f))) < 100.0 * math.pi / 5e-3 * 1e-6 * 1.01   # continuous (Lipschitz)
    period = (t >= 0.01) & (t < 0.06)
    assert f[period].mean() == pytest.approx(100.0 * 2 / math.pi * 5e-3 * 20.0, rel=1e-3)
    assert imp.steady_speed_torque(30.0) == pytest.approx(imp.resisting_torque(0.02, 30.0) + f[period].mean(), rel=1e-3)
    sine = LoadTorque(fluctuation=SINE, T_fluct=50.0, f_fluct=10.0)
    assert sine.fluctuation_torque(0.025) == pytest.approx(50.0)
    assert sine.torque(0.025, 10.0) == pytest.approx(-(300 + 50 + 25))
