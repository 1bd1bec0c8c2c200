"""The drive–gear–load system: components, connections, SSP and OSP system structure files.

One definition of the co-simulation system used by ``build_fmu.py`` (which writes
``dist/DriveGearLoad.ssp`` and ``dist/OspSystemStructure.xml``), by the example masters and by
the tests:

    drive.tau      → gear.tau_in        gear.omega_in  → drive.omega
    gear.omega_out → load.omega         load.tau       → gear.tau_out

Components ``drive`` (DriveMotor.fmu), ``gear`` (GearTransmission.fmu, FMI 2.0) and ``load``
(LoadMachine.fmu). :data:`SCENARIO` holds the parameter values the system files bind: the
Table 1 gear (its defaults) between a speed-controlled drive (reference 150 rad/s) and the
default crusher load, starting from rest. Every output of that system is zero at t = 0, so the
first step sees the same inputs in every importer (fmpy.ssp starts its connections at 0; libcosim
propagates the initial outputs).

Only Real, Integer and Boolean values are bound: ``fmpy.ssp`` cannot set String variables, and it
ignores inline ParameterBindings anyway, so :func:`fmpy_parameter_set` turns the bindings of an SSP
into the typed ``ParameterSet`` that ``fmpy.ssp.simulate_ssp(..., parameter_set=...)`` expects.
(Parsing the bindings with fmpy would give strings, and fmpy sets a Boolean "false" as true.)

No FMI runtime here: this module writes and reads XML; fmpy is imported only by
:func:`fmpy_parameter_set`.
"""
from __future__ import annotations

import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET
from xml.sax.saxutils import escape, quoteattr

from ..solvers.base import OUTPUT_NAMES

SYSTEM_NAME = "DriveGearLoad"
SYSTEM_DESCRIPTION = "electric drive - two-stage gear train with fractional tooth coupling - crusher load"
SSP_FILE = f"{SYSTEM_NAME}.ssp"
OSP_FILE = "OspSystemStructure.xml"

#: component name -> FMU file name
COMPONENTS: dict[str, str] = {
    "drive": "DriveMotor.fmu",
    "gear": "GearTransmission.fmu",
    "load": "LoadMachine.fmu",
}

#: (source component, output, target component, input)
CONNECTIONS: tuple[tuple[str, str, str, str], ...] = (
    ("drive", "tau", "gear", "tau_in"),
    ("gear", "omega_in", "drive", "omega"),
    ("gear", "omega_out", "load", "omega"),
    ("load", "tau", "gear", "tau_out"),
)

#: connectors each component exposes in the SSD (kind, names). The gear exposes all its outputs so
#: that fmpy.ssp, which records connector values only, returns them, but only its *connected*
#: inputs: fmpy 0.3.32 wires an unconnected input connector to the source of the input listed
#: before it (``get_connections`` keeps the previous ``start_p``), so ``tau_mid`` is left out.
CONNECTORS: dict[str, tuple[tuple[str, str], ...]] = {
    "drive": (("input", "omega"), ("output", "tau")),
    "gear": (("input", "tau_in"), ("input", "tau_out")) + tuple(("output", n) for n in OUTPUT_NAMES),
    "load": (("input", "omega"), ("output", "tau")),
}

#: parameter values bound in the system files (component -> name -> value)
SCENARIO: dict[str, dict[str, object]] = {
    "drive": {"speed_control": True, "omega_ref": 150.0, "K_p": 1.5, "K_i": 250.0, "T_max": 250.0,
              "T_e": 1e-3, "tau_0": 0.0, "tau_i_0": 0.0},
    "gear": {},
    "load": {"T_mean": 300.0, "k_quadratic": 0.25, "fluctuation": 2, "T_fluct": 100.0, "f_fluct": 20.0,
             "impact_duration": 5e-3, "t_fluct_start": 0.0},
}

STEP_SIZE = 1e-5      # s: about 10 steps per period of the fastest gear mode (10.5 kHz)
STOP_TIME = 0.1       # s: start-up (~30 ms) and a few load impacts


# =================================================================================================
# writing
# =================================================================================================
def _value_element(prefix: str, value) -> str:
    """<{prefix}Real value=.../> etc. for a Python value (bool before int: bool is an int)."""
    if isinstance(value, bool):
        return f'<{prefix}Boolean value="{"true" if value else "false"}"/>'
    if isinstance(value, int):
        return f'<{prefix}Integer value="{value}"/>'
    if isinstance(value, float):
        return f'<{prefix}Real value="{value!r}"/>'
    raise TypeError(f"only Real, Integer and Boolean values can be bound, not {type(value).__name__} "
                    f"({value!r}): fmpy.ssp cannot set String variables")


def ssd_xml(scenario: dict | None = None, *, step_size: float = STEP_SIZE, stop_time: float = STOP_TIME) -> str:
    """SystemStructure.ssd (SSP 1.0) of the system, FMUs under resources/, parameters bound inline."""
    scenario = SCENARIO if scenario is None else scenario
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           '<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"',
           '    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"',
           '    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"',
           '    xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations"',
           f'    version="1.0" name="{SYSTEM_NAME}">',
           f'  <ssd:System name="{SYSTEM_NAME}" description={quoteattr(SYSTEM_DESCRIPTION)}>',
           '    <ssd:Elements>']
    for comp, fmu in COMPONENTS.items():
        out.append(f'      <ssd:Component name="{comp}" type="application/x-fmu-sharedlibrary" '
                   f'source="resources/{fmu}">')
        out.append('        <ssd:Connectors>')
        for kind, name in CONNECTORS[comp]:
            out.append(f'          <ssd:Connector name="{name}" kind="{kind}"><ssc:Real/></ssd:Connector>')
        out.append('        </ssd:Connectors>')
        params = scenario.get(comp) or {}
        if params:
            out += ['        <ssd:ParameterBindings>', '          <ssd:ParameterBinding>',
                    '            <ssd:ParameterValues>',
                    f'              <ssv:ParameterSet version="1.0" name="{comp}-parameters">',
                    '                <ssv:Parameters>']
            for name, value in params.items():
                out.append(f'                  <ssv:Parameter name="{escape(name)}">'
                           f'{_value_element("ssv:", value)}</ssv:Parameter>')
            out += ['                </ssv:Parameters>', '              </ssv:ParameterSet>',
                    '            </ssd:ParameterValues>', '          </ssd:ParameterBinding>',
                    '        </ssd:ParameterBindings>']
        out.append('      </ssd:Component>')
    out.append('    </ssd:Elements>')
    out.append('    <ssd:Connections>')
    for a, ca, b, cb in CONNECTIONS:
        out.append(f'      <ssd:Connection startElement="{a}" startConnector="{ca}" '
                   f'endElement="{b}" endConnector="{cb}"/>')
    out.append('    </ssd:Connections>')
    out.append('  </ssd:System>')
    out += [f'  <ssd:DefaultExperiment startTime="0.0" stopTime="{stop_time!r}">',
            '    <ssd:Annotations>',
            '      <ssc:Annotation type="com.opensimulationplatform">',
            f'        <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="{step_size!r}"/></osp:Algorithm>',
            '      </ssc:Annotation>',
            '    </ssd:Annotations>',
            '  </ssd:DefaultExperiment>',
            '</ssd:SystemStructureDescription>', '']
    return "\n".join(out)


def write_ssp(path, fmu_dir, scenario: dict | None = None, **kwargs) -> Path:
    """Write the SSP archive: SystemStructure.ssd + the three FMUs from fmu_dir under resources/."""
    path, fmu_dir = Path(path), Path(fmu_dir)
    missing = [f for f in COMPONENTS.values() if not (fmu_dir / f).exists()]
    if missing:
        raise FileNotFoundError(f"FMU(s) {', '.join(missing)} not found in {fmu_dir}")
    tmp = path.with_name(path.name + ".part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ssd_xml(scenario, **kwargs))
        for fmu in dict.fromkeys(COMPONENTS.values()):
            z.write(fmu_dir / fmu, f"resources/{fmu}")
    tmp.replace(path)
    return path


def osp_xml(scenario: dict | None = None, *, step_size: float = STEP_SIZE, stop_time: float | None = STOP_TIME,
            sources: dict | None = None) -> str:
    """OspSystemStructure.xml for libcosim; FMU paths relative to the file (default: same folder)."""
    scenario = SCENARIO if scenario is None else scenario
    sources = {**COMPONENTS, **(sources or {})}
    out = ['<?xml version="1.0" encoding="utf-8"?>',
           '<OspSystemStructure xmlns="http://opensimulationplatform.com/MSMI/OSPSystemStructure" version="0.1">',
           '    <StartTime>0.0</StartTime>']
    if stop_time is not None:
        out.append(f'    <EndTime>{stop_time!r}</EndTime>')
    out += [f'    <BaseStepSize>{step_size!r}</BaseStepSize>', '    <Algorithm>fixedStep</Algorithm>',
            '    <Simulators>']
    for comp in COMPONENTS:
        params = scenario.get(comp) or {}
        src = escape(str(sources[comp]))
        if not params:
            out.append(f'        <Simulator name="{comp}" source="{src}"/>')
            continue
        out.append(f'        <Simulator name="{comp}" source="{src}">')
        out.append('            <InitialValues>')
        for name, value in params.items():
            out.append(f'                <InitialValue variable="{escape(name)}">'
                       f'{_value_element("", value)}</InitialValue>')
        out.append('            </InitialValues>')
        out.append('        </Simulator>')
    out += ['    </Simulators>', '    <Connections>']
    for a, ca, b, cb in CONNECTIONS:
        out.append(f'        <VariableConnection><Variable simulator="{a}" name="{ca}"/>'
                   f'<Variable simulator="{b}" name="{cb}"/></VariableConnection>')
    out += ['    </Connections>', '</OspSystemStructure>', '']
    return "\n".join(out)


def write_osp(path, scenario: dict | None = None, **kwargs) -> Path:
    path = Path(path)
    path.write_text(osp_xml(scenario, **kwargs), encoding="utf-8")
    return path


# =================================================================================================
# reading
# =================================================================================================
_NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
       "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}


def _typed(element) -> object:
    tag = element.tag.split("}")[-1]
    text = element.get("value")
    if tag == "Real":
        return float(text)
    if tag in ("Integer", "Enumeration"):
        return int(text)
    if tag == "Boolean":
        if text.strip().lower() not in ("true", "false", "1", "0"):
            raise ValueError(f"bad Boolean value {text!r}")
        return text.strip().lower() in ("true", "1")
    return text


def read_parameters(ssp_path) -> dict[str, dict[str, object]]:
    """Inline ParameterBindings of an SSP (or a bare .ssd): component -> name -> typed value."""
    ssp_path = Path(ssp_path)
    if zipfile.is_zipfile(ssp_path):
        with zipfile.ZipFile(ssp_path) as z:
            root = ET.fromstring(z.read("SystemStructure.ssd"))
    else:
        root = ET.parse(ssp_path).getroot()
    out: dict[str, dict[str, object]] = {}
    for comp in root.iterfind("ssd:System/ssd:Elements/ssd:Component", _NS):
        values = out.setdefault(comp.get("name"), {})
        for p in comp.iterfind("ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/"
                               "ssv:ParameterSet/ssv:Parameters/ssv:Parameter", _NS):
            values[p.get("name")] = _typed(p[0])
    return out


def fmpy_parameter_set(parameters):
    """fmpy.ssp ParameterSet (names "component.variable", typed values) from an SSP path or a dict."""
    from fmpy.ssp.ssd import Parameter, ParameterSet

    if not isinstance(parameters, dict):
        parameters = read_parameters(parameters)
    ps = ParameterSet(name="bindings")
    for comp, values in parameters.items():
        for name, value in values.items():
            if isinstance(value, str):
                raise TypeError(f"{comp}.{name}: fmpy.ssp cannot set String variables")
            kind = "Boolean" if isinstance(value, bool) else "Integer" if isinstance(value, int) else "Real"
            p = Parameter(name=f"{comp}.{name}")
            p.type, p.value = kind, value
            ps.parameters.append(p)
    return ps


def plot_run(path, col: dict, train, title: str) -> None:
    """Figure of a drive-gear-load run (both co-simulation examples): speeds, the torques referred to
    the pinion shaft, tooth forces (with the static references tau_in/r_1, -tau_out/r_4 when the
    columns ``gear.tau_in``/``gear.tau_out`` are there); `col` maps "component.variable" and "time"
    to arrays; written to `path` (PNG)."""
    import math

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = col["time"] * 1e3
    rpm = 60.0 / (2.0 * math.pi)
    ratio = train.ratios[2]
    fig, ax = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    ax[0].plot(t, col["gear.omega_in"] * rpm, label="pinion speed omega_in")
    ax[0].plot(t, col["gear.omega_out"] * rpm * ratio, "--", label=f"output speed omega_out x {ratio:.4f}")
    ax[0].set_ylabel("speed (rpm)")
    ax[1].plot(t, col["drive.tau"], label="drive torque drive.tau (on the pinion)")
    ax[1].plot(t, -col["load.tau"] / ratio, label=f"resisting load -load.tau / {ratio:.4f} (referred to the pinion)")
    ax[1].set_ylabel("torque (N·m)")
    ax[2].plot(t, col["gear.F_mesh_1"] / 1e3, label="F_mesh_1")
    ax[2].plot(t, col["gear.F_mesh_2"] / 1e3, label="F_mesh_2")
    if "gear.tau_in" in col and "gear.tau_out" in col:
        r = train.base_radii
        ax[2].plot(t, col["gear.tau_in"] / r[0] / 1e3, ":", color="k", lw=0.8, label="tau_in / r_1")
        ax[2].plot(t, -col["gear.tau_out"] / r[3] / 1e3, "-.", color="k", lw=0.8, label="-tau_out / r_4")
    ax[2].set_ylabel("tooth force (kN)")
    ax[2].set_xlabel("time (ms)")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
