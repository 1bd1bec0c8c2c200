"""`fracgear` command line: the mesh-nonlinearity parameters as options (from train.MESH_PARAMETERS)."""
import json

import pytest

from fracgear.model.train import MESH_PARAMETERS
from fracgear.tooling import cli


@pytest.mark.parametrize("command", ["modes", "figures"])
def test_every_mesh_parameter_is_an_option(capsys, command):
    with pytest.raises(SystemExit):
        cli.main([command, "--help"])
    out = capsys.readouterr().out
    assert "mesh-nonlinearity parameters" in out
    for p in MESH_PARAMETERS:
        assert f"--{p.name}" in out and f"--{p.name.replace('_', '-')}" in out, p.name


def test_modes_take_mesh_options_and_say_they_do_not_enter(capsys):
    """The linear modes use the mean stiffness: the same table with a stiffness wave and backlash,
    and a note on stderr naming what does not enter."""
    assert cli.main(["modes", "--json"]) == 0
    plain = capsys.readouterr()
    assert cli.main(["modes", "--json", "--stiffness-ratio-1", "1.5", "--backlash_2", "1e-5"]) == 0
    mesh = capsys.readouterr()
    plain_table, mesh_table = json.loads(plain.out), json.loads(mesh.out)
    assert (mesh_table["parameters"]["stiffness_ratio_1"], mesh_table["parameters"]["backlash_2"]) == (1.5, 1e-5)
    del plain_table["parameters"], mesh_table["parameters"]
    assert mesh_table == plain_table and plain.err == ""
    assert "stiffness_ratio_1 = 1.5, backlash_2 = 1e-05 do not enter" in mesh.err


@pytest.mark.parametrize("argv, text", [
    (["--backlash_1", "-1"], "backlash_1 = '-1' is out of range; valid range [0, 0.001] m"),
    (["--contact-ratio-2", "3"], "contact_ratio_2 = '3' is out of range; valid range [1, 2]"),
    (["--mesh_phase_1", "1"], "mesh_phase_1 = '1' is out of range; valid range [0, 1)"),
])
def test_invalid_mesh_option_exits_2_with_the_range(capsys, argv, text):
    with pytest.raises(SystemExit) as exc:
        cli.main(["modes", *argv])
    assert exc.value.code == 2 and text in capsys.readouterr().err
