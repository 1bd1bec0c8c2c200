"""Sweeps over the mesh-nonlinearity parameters: the library and the FMU give the same rows, and a
solver that cannot take a nonlinear mesh is an error row naming the parameter."""
import numpy as np

from fracgear.tooling.sweep import sweep

RESULTS = ("theta_in", "omega_in", "delta_1", "delta_2", "F_mesh_1", "F_mesh_2", "peak_F_mesh_1", "peak_F_mesh_2")


def test_backlash_sweep_library_equals_fmu(fmu2):
    """backlash_1 = 0 and 20 µm, 0.5 ms from rest (the gap closes, opens and closes again): the
    FMU's rows equal the library's to 1e-10 of each column's scale, and the backlash changes the run."""
    kw = dict(grid={"backlash_1": [0.0, 20e-6]}, fixed={"stiffness_ratio_2": 1.5}, t_end=5e-4, step=1e-5,
              tau_in=100.0, tau_out=-258.4, workers=0)
    lib = sweep(**kw)
    fmu = sweep(**kw, fmu=fmu2)
    assert (lib["error"] == "").all() and (fmu["error"] == "").all(), list(fmu["error"])
    for col in RESULTS:
        scale = np.max(np.abs(lib[col]))
        assert np.max(np.abs(fmu[col] - lib[col])) <= 1e-10 * scale, col
    assert abs(lib["F_mesh_1"][1] - lib["F_mesh_1"][0]) > 1e-3 * abs(lib["F_mesh_1"][0])


def test_modal_sweep_of_a_nonlinear_mesh_is_an_error_row():
    table = sweep(grid={"backlash_1": [0.0, 1e-5]}, t_end=1e-4, solver="modal", workers=0)
    assert table["error"][0] == ""
    assert table["error"][1].startswith("ValueError: solver = 'modal' supports only the linear mesh")
    assert "backlash_1 = 1e-05" in table["error"][1]
