"""Write docs/fmu-variables.md: every variable of every FMU the project builds.

    python docs/fmu_variables.py [FMU_FOLDER] [--out docs/fmu-variables.md]

Reads the modelDescription.xml of each pythonfmu FMU in FMU_FOLDER (default:
build/fmus, built by `python build_fmus.py`); the native twins have the same
variables and after them their continuous states and derivatives (Model Exchange),
listed from ``ftcf_fmu.fmu.native.build.state_names``. tests/test_docs.py checks that
the committed file is what this writes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from fmpy import read_model_description

ORDER = (
    "FtcfController2",
    "FtcfController3",
    "FtcfPid2",
    "FtcfAdrc2",
    "FtcfPlantVanDerPol",
    "FtcfPlantPulledCar",
    "FtcfPlantTunnelDiode",
    "FtcfReference",
)


def _cell(v) -> str:
    return "" if v is None else str(v).replace("|", "\\|")


def render(folder: Path) -> str:
    lines = [
        "# Variables of the FMUs",
        "",
        "Written by `python docs/fmu_variables.py build/fmus` from the FMUs' modelDescription.xml",
        "(the native twins `<Name>Native.fmu` have the same variables, value references and",
        "start values, and after them their continuous states; see the last section). The",
        "start values are the scenarios' (`docs/fmus.md`). A unit is given",
        "where the plant has one; the controller, the baselines and the reference are",
        "unit-free (`docs/decisions.md`, decision 21).",
    ]
    for name in ORDER:
        md = read_model_description(str(folder / f"{name}.fmu"))
        de = md.defaultExperiment
        lines += ["", f"## {name}", "", md.description or "", ""]
        lines.append(
            f"DefaultExperiment: startTime {de.startTime}, stopTime {de.stopTime}, stepSize "
            f"{de.stepSize} (in the FMU's time unit); {len(md.modelVariables)} variables."
        )
        lines += [
            "",
            "| name | vr | causality | variability | type | start | unit | description |",
            "|---|---:|---|---|---|---|---|---|",
        ]
        for v in md.modelVariables:
            unit = v.unit or (v.declaredType.unit if v.declaredType is not None else None)
            lines.append(
                f"| `{v.name}` | {v.valueReference} | {v.causality} | {v.variability} | {v.type} "
                f"| {_cell(v.start)} | {_cell(unit)} | {_cell(v.description)} |"
            )
    lines += _native_states(folder)
    return "\n".join(lines) + "\n"


def _native_states(folder: Path) -> list[str]:
    """The continuous states the native twins add (local variables after the others)."""
    from ftcf_fmu.fmu.native.build import _kind, state_names

    lines = [
        "",
        "## Continuous states of the native FMUs (Model Exchange)",
        "",
        "Each native FMU has, after the variables above (value references going on from",
        "the last one), a local continuous variable `state.*` per continuous state and its",
        "derivative `der(state.*)`, in the order of `fmi2GetContinuousStates`",
        '(docs/fmus.md, "Model Exchange"). The reference has none. The FMI 3.0 twins',
        "`fmi3/<Name>NativeFmi3.fmu` have the native FMUs' variables and value references",
        "(Float64, Int32 and Boolean for Real, Integer and Boolean) and the independent",
        'variable `time` with the next value reference (docs/fmus.md, "FMI 3.0").',
        "",
        "| FMU | states | names |",
        "|---|---:|---|",
    ]
    for name in ORDER:
        if name.startswith(("FtcfPid", "FtcfAdrc")):
            continue
        import xml.etree.ElementTree as ET
        import zipfile

        with zipfile.ZipFile(folder / f"{name}.fmu") as zf:
            root = ET.fromstring(zf.read("modelDescription.xml"))
        states = state_names(_kind(root, name))
        names = ", ".join(f"`{n}`" for n, _ in states) or "(none)"
        lines.append(f"| {name}Native | {len(states)} | {names} |")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("fmus", nargs="?", type=Path, default=Path("build/fmus"))
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("fmu-variables.md"))
    args = ap.parse_args()
    args.out.write_text(render(args.fmus))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
