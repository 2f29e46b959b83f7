"""``ftcf export-ssp``: a scenario as an SSP 1.0 package.

The package holds ``SystemStructure.ssd`` (the reference, controller and plant
components, their connections, every start value of the scenario as inline
ParameterBindings, and the DefaultExperiment) and the three FMUs under
``resources/``. The SSD validates against the SSP 1.0 schema that fmpy ships.

fmpy's ``simulate_ssp`` does not apply an SSD's ParameterBindings by itself, has
defaults of 1 s for the stop time and stop/100 for the step, and converts Boolean
parameters with ``value != 0.0`` (so the literal "false" would become true):
:func:`ssp_parameter_set` gives it the bindings as a ParameterSet with numeric
values, and the caller passes the scenario's stop time and step.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from ftcf_fmu.errors import ScenarioError
from ftcf_fmu.scenario import Scenario

__all__ = ["export_ssp", "ssp_parameter_set", "SSD_NS"]

SSD_NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
for _p, _u in SSD_NS.items():
    ET.register_namespace(_p, _u)


def _q(prefix: str, tag: str) -> str:
    return f"{{{SSD_NS[prefix]}}}{tag}"


def _value_element(parent, var_type: str, value) -> None:
    if var_type == "Real":
        ET.SubElement(parent, _q("ssv", "Real"), {"value": repr(float(value))})
    elif var_type in ("Integer", "Enumeration"):
        ET.SubElement(parent, _q("ssv", "Integer"), {"value": str(int(value))})
    elif var_type == "Boolean":
        ET.SubElement(parent, _q("ssv", "Boolean"), {"value": "true" if value else "false"})
    else:  # pragma: no cover - the project's FMUs have no string parameters
        ET.SubElement(parent, _q("ssv", "String"), {"value": str(value)})


def export_ssp(sc: Scenario, path, *, fmus: Path | None = None, native: bool = False) -> Path:
    """Write the scenario ``sc`` as an SSP 1.0 file at ``path``; returns the path.
    ``native``: with the native FMUs (no Python needed by the SSP's host)."""
    from fmpy import read_model_description  # deferred: fmpy, 44 ms at start-up

    from ftcf_fmu.engines.cosim import (  # deferred: 13 ms at start-up
        require_cosimulation_plant,
        scenario_system,
    )
    from ftcf_fmu.fmu.build import ensure_fmus, ensure_plant_fmus  # deferred: 9 ms at start-up

    require_cosimulation_plant(sc, "the SSP package")
    fmus = Path(fmus) if fmus else ensure_fmus((sc.n,))
    ensure_plant_fmus(sc, fmus)  # a plant from equations: its FMUs, built on demand
    components, connections, _ = scenario_system(sc, fmus, native=native)
    path = Path(path)
    if path.suffix != ".ssp":
        raise ScenarioError(f"{path}: an SSP file name must end in .ssp")
    if not path.parent.is_dir():
        raise ScenarioError(f"{path}: the folder {path.parent} does not exist (it is not created)")
    root = ET.Element(_q("ssd", "SystemStructureDescription"), {"version": "1.0", "name": sc.name})
    system = ET.SubElement(root, _q("ssd", "System"), {"name": "closed_loop"})
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    used = {}
    for c in connections:
        (si, sv), (di, dv) = c.split()
        used.setdefault(si, {})[sv] = "output"
        used.setdefault(di, {})[dv] = "input"
    for comp in components:
        md = read_model_description(str(comp.fmu))
        types = {v.name: v.type for v in md.modelVariables}
        el = ET.SubElement(
            elements,
            _q("ssd", "Component"),
            {
                "name": comp.name,
                "type": "application/x-fmu-sharedlibrary",
                "source": f"resources/{comp.fmu.name}",
            },
        )
        conns = ET.SubElement(el, _q("ssd", "Connectors"))
        for var, kind in used.get(comp.name, {}).items():
            cn = ET.SubElement(conns, _q("ssd", "Connector"), {"name": var, "kind": kind})
            ET.SubElement(cn, _q("ssc", "Real"))
        bindings = ET.SubElement(el, _q("ssd", "ParameterBindings"))
        binding = ET.SubElement(bindings, _q("ssd", "ParameterBinding"))
        values = ET.SubElement(binding, _q("ssd", "ParameterValues"))
        pset = ET.SubElement(
            values, _q("ssv", "ParameterSet"), {"version": "1.0", "name": comp.name}
        )
        params = ET.SubElement(pset, _q("ssv", "Parameters"))
        for name, value in comp.start_values.items():
            if name not in types:
                raise ScenarioError(f"{comp.fmu.name} has no variable {name!r}")
            p = ET.SubElement(params, _q("ssv", "Parameter"), {"name": name})
            _value_element(p, types[name], value)
    cons = ET.SubElement(system, _q("ssd", "Connections"))
    for c in connections:
        (si, sv), (di, dv) = c.split()
        ET.SubElement(
            cons,
            _q("ssd", "Connection"),
            {"startElement": si, "startConnector": sv, "endElement": di, "endConnector": dv},
        )
    e = sc.experiment
    ET.SubElement(
        root,
        _q("ssd", "DefaultExperiment"),
        {"startTime": repr(e.start_time), "stopTime": repr(e.stop_time)},
    )
    ET.indent(root, space="  ")
    ssd = ET.tostring(root, encoding="unicode", xml_declaration=False)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", '<?xml version="1.0" encoding="UTF-8"?>\n' + ssd)
        for comp in components:
            zf.write(comp.fmu, f"resources/{comp.fmu.name}")
    return path


def ssp_parameter_set(path):
    """The SSD's ParameterBindings as one fmpy ParameterSet for ``simulate_ssp``.

    Names are ``component.variable``; values are numbers (Booleans as 1.0 or 0.0,
    which ``simulate_ssp`` turns into booleans correctly).
    """
    from fmpy.ssp.ssd import (  # deferred: fmpy, 63 ms at start-up
        Parameter,
        ParameterSet,
        find_components,
        read_ssd,
    )

    ssd = read_ssd(str(path))
    out = ParameterSet(name="bindings", parameters=[])
    for comp in find_components(ssd.system):
        for binding in comp.parameterBindings:
            for pset in binding.parameterValues:
                for p in pset.parameters:
                    if p.type == "Boolean":
                        value = 1.0 if p.value == "true" else 0.0
                    elif p.type == "Integer":
                        value = int(p.value)
                    else:
                        value = float(p.value)
                    out.parameters.append(
                        Parameter(name=f"{comp.name}.{p.name}", type=p.type, value=value)
                    )
    return out
