"""`fracgear` command line: --version/--help, `modes [--json]`, `figures --out DIR`, the parameters of
the train and of the mesh nonlinearity (train.MESH_PARAMETERS) as options."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from fracgear import __version__
from fracgear.model.train import MESH_PARAMETERS, PARAMETERS
from fracgear.tooling import cli


def run(capsys, *argv):
    code = cli.main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_version_and_help_via_entry_point():
    res = subprocess.run([sys.executable, "-m", "fracgear.tooling.cli", "--version"], capture_output=True, text=True)
    assert res.returncode == 0 and res.stdout.strip() == f"fracgear {__version__}"
    res = subprocess.run([sys.executable, "-m", "fracgear.tooling.cli", "--help"], capture_output=True, text=True)
    assert res.returncode == 0 and "modes" in res.stdout and "figures" in res.stdout


def test_no_command_prints_help(capsys):
    code, out, _ = run(capsys)
    assert code == 0 and "usage: fracgear" in out


def test_every_parameter_is_an_option(capsys):
    with pytest.raises(SystemExit):
        cli.main(["modes", "--help"])
    out = capsys.readouterr().out
    for p in PARAMETERS:
        assert f"--{p.name}" in out


def test_modes_json_numbers(capsys):
    code, out, _ = run(capsys, "modes", "--json")
    assert code == 0
    d = json.loads(out)
    f = d["frequencies_hz"]
    assert len(f) == 3 and f[0] == 0.0
    assert f[1] == pytest.approx(5632.8, abs=0.1) and f[2] == pytest.approx(10513.1, abs=0.1)
    assert np.allclose(d["u"], [0.0, 0.58842, 2.04978], atol=5e-6)
    A = np.array(d["mode_shapes"])
    assert A.shape == (3, 3) and np.allclose(A[:, 0], 1.0)

    # independent check: the rows solve (K − ω_s² M) A_s = 0 with K, M built here from Table 1
    r = np.array([1.405e-3 * 51, 1.405e-3 * 72, 2.2175e-3 * 19, 2.2175e-3 * 73]) * math.cos(math.radians(20)) / 2
    g1, g2 = np.array([r[0], -r[1], 0]), np.array([0, r[2], -r[3]])
    K = 3.45e9 * (np.outer(g1, g1) + np.outer(g2, g2))
    M = np.diag([0.001837, 0.003837 + 0.000071, 0.01740])
    for s in range(3):
        w2 = (2 * math.pi * f[s]) ** 2
        assert np.linalg.norm((K - w2 * M) @ A[s]) < 1e-9 * np.linalg.norm(K) * np.linalg.norm(A[s])
    assert np.allclose(A[0], [1, r[0] / r[1], r[0] * r[2] / (r[1] * r[3])])
    assert np.allclose(np.array(d["omega_rad_s"]) / (2 * math.pi), f)
    assert np.allclose(d["omega_alpha2"], 2.5e6 / 3.45e9 * np.square(d["omega_rad_s"]), rtol=1e-9)
    shares = d["strain_energy_share"]
    assert shares[0] == [None, None]
    assert sum(shares[1]) == pytest.approx(1.0) and sum(shares[2]) == pytest.approx(1.0)
    assert d["proportional"] is True


def test_modes_text(capsys):
    code, out, _ = run(capsys, "modes")
    assert code == 0
    for snippet in ("5632.75", "10513.11", "0.58842", "2.04978", "rigid", "proportional"):
        assert snippet in out


def test_modes_parameter_options(capsys):
    code, out, _ = run(capsys, "modes", "--json", "--c_1", "3.45e8", "--c-2", "3.45e8", "--alpha_2", "0.3")
    d = json.loads(out)
    assert np.allclose(d["frequencies_hz"], [0, 1781.233, 3324.538], atol=1e-3)
    assert d["proportional"] is False and d["parameters"]["c_2"] == 3.45e8
    code, out, _ = run(capsys, "modes", "--z_3", "20", "--json")
    assert json.loads(out)["parameters"]["z_3"] == 20


@pytest.mark.parametrize("argv, word", [(["--J_1", "-1"], "J_1"), (["--z_1", "2.5"], "z_1"),
                                        (["--alpha_1", "1.5"], "alpha_1"), (["--c_1", "abc"], "c_1")])
def test_modes_rejects_invalid_parameters(capsys, argv, word):
    with pytest.raises(SystemExit) as exc:
        cli.main(["modes", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert word in err and "range" in err


@pytest.mark.slow
def test_figures_quick(tmp_path, capsys):
    from PIL import Image

    code, out, _ = run(capsys, "figures", "--out", str(tmp_path / "figs"), "--quick", "--no-progress", "--dpi", "50")
    assert code == 0
    pngs = sorted((tmp_path / "figs").glob("*.png"))
    assert len(pngs) >= 6
    assert {p.name for p in pngs} >= {"fig2_eigen_amplitudes.png", "fig3_time_components.png", "fig4_mode1.png",
                                     "fig5_mode2.png", "fig6_mode0_rigid.png", "fig7_surfaces.png"}
    assert sorted(out.split()) == sorted(str(p) for p in pngs)
    for p in pngs:
        assert p.stat().st_size > 5000
        with Image.open(p) as im:
            assert im.format == "PNG" and im.width >= 300 and im.height >= 200
            px = np.asarray(im.convert("RGB"), dtype=float)
        assert px.std() > 10                       # not blank
        assert len(np.unique(px.reshape(-1, 3), axis=0)) > 20   # lines, text and colours


def test_figures_only_and_errors(tmp_path, capsys):
    code, out, _ = run(capsys, "figures", "--out", str(tmp_path), "--only", "2", "--no-progress", "--dpi", "40")
    assert code == 0 and [p.name for p in tmp_path.glob("*.png")] == ["fig2_eigen_amplitudes.png"]
    with pytest.raises(SystemExit) as exc:
        cli.main(["figures", "--out", str(tmp_path), "--only", "9"])
    assert exc.value.code == 2 and "unknown figure" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["figures", "--out", str(tmp_path), "--scaling", "fixed", "--c_alpha_2", "1e6", "--only", "4"])
    assert "proportional" in capsys.readouterr().err


# --- the mesh-nonlinearity parameters ----------------------------------------------------------------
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


@pytest.mark.parametrize("command, module, extra", [(["figures", "--out", "figs", "--quick"], "matplotlib", "plot"),
                                                     (["sweep", "--param", "alpha_1=0.3", "--t-end", "1e-4",
                                                       "--workers", "0", "--out", "s.csv"], "pandas", "sweep")])
def test_a_missing_extra_is_named_with_its_pip_command(command, module, extra, monkeypatch, tmp_path, capsys):
    """Without the optional packages of a command (here: made unimportable), the command says which
    extra installs them, with exit status 1, instead of a traceback."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setitem(sys.modules, module, None)     # `import module` now raises ModuleNotFoundError
    assert cli.main(command) == 1
    err = capsys.readouterr().err
    assert f"needs the package '{module}'" in err and f'pip install "fracgear[{extra}]"' in err, err
