"""The native FMUs' binaries for every platform they carry, each run on its platform: a
portable C host (tests/c_host/loop_host.c) built for Linux x86-64, for Windows x86-64
(run under wine) and for ARM Linux (run under qemu-aarch64) runs the closed loop of
ex2_case1 with the native controller, plant and reference of that platform, FMI 2.0
and 3.0, co-simulation and Model Exchange (the host's own Euler loop), and checks a
state round trip, a damaged state, a NaN input and a bad parameter. Its output must
equal the Linux x86-64 run's. A platform whose cross compiler or emulator is missing
is skipped with the Debian package named (.ci/run installs them)."""

from __future__ import annotations

import os
import shutil
import subprocess
import zipfile

import numpy as np
import pytest
from ci_skips import needs
from conftest import load
from fmpy import read_model_description

from ftcf_fmu.engines.cosim import scenario_system
from ftcf_fmu.fmu.native.build import (
    FMI3_DIR,
    PLATFORMS,
    _fmi_headers,
    buildable_platforms,
    native_unavailable,
)

WHY = native_unavailable()
pytestmark = pytest.mark.needs(
    "casadi" if WHY and "CasADi" in WHY else "cc",
    lambda: WHY is None,
    f"native FMUs not built: {WHY}",
)
HOST_C = os.path.join(os.path.dirname(__file__), "c_host", "loop_host.c")
STEPS, H = 2000, 1e-3  # 2 s of ex2_case1
#: How each platform's host runs here: the runner prefix and the Debian package.
RUNNERS = {
    "x86_64-linux": ([], None),
    "x86_64-windows": (["wine"], "wine wine64"),
    "aarch64-linux": (["qemu-aarch64", "-L", "/usr/aarch64-linux-gnu"], "qemu-user"),
}
#: The cross toolchain a platform's binaries need (tests/ci_skips.py).
CROSS = {"x86_64-windows": "mingw", "aarch64-linux": "aarch64", "x86_64-linux": "cc"}
KINDS = [(2, "cs"), (3, "cs"), (2, "me"), (3, "me")]


@pytest.fixture(scope="module")
def platform_fmus(built_fmus):
    """The session's native FMUs (built for every platform a compiler here can build)."""
    return built_fmus


def _skip_unless_runnable(platform: str) -> list[str]:
    if platform not in buildable_platforms([platform]):
        needs(
            CROSS[platform],
            f"no {PLATFORMS[platform].compilers[0]} (apt-get install {PLATFORMS[platform].package})",
        )
    runner, package = RUNNERS[platform]
    if runner and shutil.which(runner[0]) is None:
        needs(
            "wine" if "wine" in runner else "qemu",
            f"no {runner[0]} to run {platform} binaries (apt-get install {package})",
        )
    return runner


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    """The host, compiled for each platform that can be built here."""
    out, made = tmp_path_factory.mktemp("hosts"), {}
    for name in buildable_platforms():
        p = PLATFORMS[name]
        cc = shutil.which(p.compilers[0]) if p.compilers else (shutil.which("cc") or "gcc")
        exe = out / f"loop_host-{name}{'.exe' if p.extension == '.dll' else ''}"
        libs = [] if p.extension == ".dll" else ["-ldl", "-lm"]
        static = ["-static"] if p.extension == ".dll" else []
        subprocess.run(
            [
                cc,
                "-std=c99",
                "-O2",
                "-Wall",
                "-Wextra",
                "-Werror",
                "-I",
                str(_fmi_headers()),
                "-o",
                str(exe),
                HOST_C,
                *static,
                *libs,
            ],
            check=True,
            capture_output=True,
            text=True,
        )
        made[name] = exe
    return made


def _setup(tmp_path, fmus: dict, platform: str, version: int):
    """Unzip the three FMUs, write the host's setup file; returns its path."""
    sc = load("ex2_case1")
    comps, _, _ = scenario_system(sc, fmus["FtcfController2"].parent, native=True)
    p = PLATFORMS[platform]
    folder = p.fmi2 if version == 2 else p.fmi3
    key = {"controller": "c", "plant": "p", "reference": "r"}
    lines = [f"n {sc.n}"]
    nx = {}
    for comp in comps:
        path = (
            comp.fmu if version == 2 else comp.fmu.parent / FMI3_DIR / (comp.fmu.stem + "Fmi3.fmu")
        )
        md = read_model_description(str(path))
        mid = (md.coSimulation or md.modelExchange).modelIdentifier
        unzip = tmp_path / f"{mid}-{platform}"
        with zipfile.ZipFile(path) as zf:
            zf.extractall(unzip)
        binary = unzip / "binaries" / folder / f"{mid}{p.extension}"
        assert binary.is_file(), binary
        token = md.guid if version == 2 else md.instantiationToken
        k = key[comp.name]
        lines.append(f"fmu {k} {binary} {mid} {token}")
        var = {v.name: v for v in md.modelVariables}
        nx[k] = md.numberOfContinuousStates
        for name, value in comp.start_values.items():
            v = var[name]
            t = {"Real": "R", "Float64": "R", "Integer": "I", "Int32": "I"}.get(v.type, "B")
            lines.append(f"start {k} {t} {v.valueReference} {float(value)!r}")
        names = {
            "c": [f"x[{m}]" for m in range(1, sc.n + 1)] + ["xd", "xd_dot", "u", "substeps"],
            "p": [f"x[{m}]" for m in range(1, sc.n + 1)] + ["u"],
            "r": ["xd", "xd_dot"],
        }[k]
        for name in names:
            lines.append(
                f"vr {k} {name.replace('[', '').replace(']', '')} {var[name].valueReference}"
            )
    lines.append(f"nx {nx['c']} {nx['p']}")
    f = tmp_path / f"setup-{platform}-{version}.txt"
    f.write_text("\n".join(lines) + "\n")
    return f


def _numbers(out: str):
    """The "t,x1,u" rows the host printed, then x1(T) and max |e| as rows, an array."""
    rows = [line.split(",") for line in out.splitlines() if line[:1].isdigit()]
    for key in ("x1(T)=", "max|e|="):
        value = next(line for line in out.splitlines() if line.startswith(key))[len(key) :]
        rows.append([0.0, value, 0.0])
    return np.array(rows, dtype=float)


def _run(runner, exe, setup, version, kind):
    env = {**os.environ, "WINEDEBUG": "-all"}
    proc = subprocess.run(
        [*runner, str(exe), str(setup), str(version), kind, str(STEPS), str(H)],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert proc.returncode == 0 and proc.stdout.rstrip().endswith("ok"), proc.stderr[-2000:]
    return proc.stdout.replace("\r\n", "\n")


@pytest.fixture(scope="module")
def reference_runs(platform_fmus, hosts, tmp_path_factory):
    """The Linux x86-64 host's output for each kind: what every platform must print."""
    d = tmp_path_factory.mktemp("ref")
    return {
        (v, k): _run([], hosts["x86_64-linux"], _setup(d, platform_fmus, "x86_64-linux", v), v, k)
        for v, k in KINDS
    }


def test_the_linux_host_runs_the_loop_and_its_checks(reference_runs):
    """The x86-64 run itself: the loop tracks (the paper's claim is for t >= 25 s; over
    2 s the error has come down from 0.1) and every check passed."""
    for (version, kind), out in reference_runs.items():
        lines = out.splitlines()
        x1 = float(next(line for line in lines if line.startswith("x1(T)=")).split("=")[1])
        assert 0.0 < x1 < 0.3, (version, kind, x1)
        if kind == "cs":
            checks = [line for line in lines if line.startswith("check ")]
            assert len(checks) >= 10 and all(line.endswith(": ok") for line in checks)


#: FMI 2.0 defines no ARM Linux platform: its FMUs carry no ARM binary (docs/fmus.md).
CASES = [
    (p, v, k)
    for p in ("x86_64-windows", "aarch64-linux")
    for v, k in KINDS
    if not (p == "aarch64-linux" and v == 2)
]


@pytest.mark.parametrize(("platform", "version", "kind"), CASES)
def test_each_platform_runs_the_loop_as_linux_x86_64_does(
    platform_fmus, hosts, reference_runs, tmp_path, platform, version, kind
):
    """The host's output on the platform against the Linux x86-64 run's: the checks
    alike, line for line; t, x1 and u every 0.1 s, x1(T) and max |e| (17 digits) equal
    bit for bit on ARM (glibc's libm on both) and within 1e-12 in x1 and 1e-9 of max |u|
    in u under Windows, whose msvcrt computes exp, sin and pow differently from glibc in
    the last bit (measured: 1.4e-17 in x1, 5.1e-13 in u, out of 49)."""
    runner = _skip_unless_runnable(platform)
    out = _run(
        runner, hosts[platform], _setup(tmp_path, platform_fmus, platform, version), version, kind
    )
    ref = reference_runs[(version, kind)]

    def words(text):
        return [line for line in text.splitlines() if line.startswith(("check ", "ok"))]

    assert words(out) == words(ref)
    got, want = _numbers(out), _numbers(ref)
    assert got.shape == want.shape == (STEPS // 100 + 3, 3)
    dx1, du = np.max(np.abs(got - want), axis=0)[1:]
    print(f"{platform} FMI {version} {kind}: max |dx1| = {dx1:.3g}, max |du| = {du:.3g}")
    if platform == "aarch64-linux":
        assert dx1 == 0 and du == 0
    else:
        assert dx1 < 1e-12 and du < 1e-9 * np.max(np.abs(want[:, 2]))


def test_the_fmus_carry_every_buildable_platform_and_validate(platform_fmus):
    from fmpy.validation import validate_fmu

    plats = buildable_platforms()
    for name, path in platform_fmus.items():
        if "Native" not in name:
            continue
        with zipfile.ZipFile(path) as zf:
            folders = {n.split("/")[1] for n in zf.namelist() if n.startswith("binaries/")}
        fmi3 = name.endswith("Fmi3")
        want = {PLATFORMS[p].fmi3 if fmi3 else PLATFORMS[p].fmi2 for p in plats} - {None}
        assert folders == want, name
        assert validate_fmu(str(path)) == []


def test_the_windows_dll_needs_only_what_windows_ships(platform_fmus, tmp_path):
    _skip_unless_runnable("x86_64-windows")
    objdump = shutil.which("x86_64-w64-mingw32-objdump")
    if objdump is None:
        needs("mingw", "no x86_64-w64-mingw32-objdump (apt-get install binutils-mingw-w64-x86-64)")
    for name in ("FtcfController2Native", "FtcfPlantPulledCarNative"):
        with zipfile.ZipFile(platform_fmus[name]) as zf:
            zf.extract(f"binaries/win64/{name}.dll", tmp_path)
        dump = subprocess.run(
            [objdump, "-p", str(tmp_path / "binaries" / "win64" / f"{name}.dll")],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        dlls = {line.split(":")[1].strip() for line in dump.splitlines() if "DLL Name:" in line}
        assert dlls == {"KERNEL32.dll", "msvcrt.dll"}, dlls
        exported = {line.split()[-1] for line in dump.splitlines() if "] fmi2" in line}
        assert {
            "fmi2Instantiate",
            "fmi2DoStep",
            "fmi2GetDerivatives",
            "fmi2GetRealStatus",
        } <= exported
        assert len(exported) == 44  # every FMI 2.0 function, CS and ME


@pytest.mark.parametrize("platform", list(PLATFORMS))
def test_a_rebuild_gives_the_same_bytes_in_another_folder(platform_fmus, platform, tmp_path):
    """The controller's binary compiled twice from the sources inside its FMU, in two
    folders of different names and lengths: the same bytes (the Windows DLL's image base
    once followed the random build folder)."""
    from ftcf_fmu.fmu.native.build import compile_binary

    if platform not in buildable_platforms([platform]):
        needs(
            CROSS[platform],
            f"no {PLATFORMS[platform].compilers[0]} (apt-get install {PLATFORMS[platform].package})",
        )
    name = "FtcfController2Native"
    with zipfile.ZipFile(platform_fmus[name]) as zf:
        members = [m for m in zf.namelist() if m.startswith("sources/")]
        zf.extractall(tmp_path / "fmu", members)
    src = tmp_path / "fmu" / "sources"
    sources = sorted(p.name for p in src.glob("*.c"))
    builds = []
    for folder in ("a", "a_much_longer_build_folder_name"):
        d = tmp_path / folder
        d.mkdir()
        out = d / f"{platform}-{name}{PLATFORMS[platform].extension}"
        compile_binary(src, sources, out, platform)
        builds.append(out.read_bytes())
    assert builds[0] == builds[1]


def test_a_rebuild_takes_each_binary_from_the_cache_of_what_it_is_compiled_from(
    platform_fmus, tmp_path, monkeypatch
):
    """fmu/native/bincache.py: a second build of the same FMU compiles nothing and gives
    the same FMU bytes; another compiler or other sources compile again; the cache keeps
    its KEEP most recently used binaries."""
    import ftcf_fmu.fmu.native.bincache as bc
    import ftcf_fmu.fmu.native.build as nb

    monkeypatch.setenv("FTCF_COMPILED_DIR", str(tmp_path / "cache"))
    calls, real = [], nb.compile_binary
    monkeypatch.setattr(nb, "compile_binary", lambda *a: calls.append(a[3]) or real(*a))
    host = ["x86_64-linux"]

    def build(name, folder):
        return nb.build_native(platform_fmus[name], tmp_path / folder, platforms=host)

    first = build("FtcfPlantPulledCar", "a").read_bytes()
    assert calls == host
    assert build("FtcfPlantPulledCar", "b").read_bytes() == first and calls == host
    kept = sorted((tmp_path / "cache" / "binaries").iterdir())
    assert [p.suffix for p in kept] == [".so"]
    with zipfile.ZipFile(tmp_path / "b" / "FtcfPlantPulledCarNative.fmu") as zf:
        assert zf.read("binaries/linux64/FtcfPlantPulledCarNative.so") == kept[0].read_bytes()
    monkeypatch.setattr(bc, "_compiler_id", lambda cc: "another gcc")
    assert build("FtcfPlantPulledCar", "c").read_bytes() == first and calls == host * 2
    monkeypatch.setattr(bc, "KEEP", 2)
    build("FtcfPlantVanDerPol", "d")  # other sources
    assert calls == host * 3
    assert len(list((tmp_path / "cache" / "binaries").iterdir())) == 2

    def unreadable(cc):
        raise PermissionError(cc)

    monkeypatch.setattr(bc, "_compiler_id", unreadable)  # no digest: compiled, not kept
    assert build("FtcfPlantPulledCar", "e").read_bytes() == first and calls == host * 4
    assert len(list((tmp_path / "cache" / "binaries").iterdir())) == 2


def test_a_missing_cross_compiler_skips_its_platform_with_one_line(monkeypatch):
    import ftcf_fmu.fmu.native.build as nb

    real = shutil.which
    monkeypatch.setattr(nb.shutil, "which", lambda c: None if "mingw" in c else real(c))
    lines = []
    assert nb.buildable_platforms(log=lines.append)[0] == "x86_64-linux"
    assert "x86_64-windows" not in nb.buildable_platforms()
    assert lines[0] == (
        "skipped the x86_64-windows binaries of the native FMUs: no "
        "x86_64-w64-mingw32-gcc (apt-get install gcc-mingw-w64-x86-64)"
    )
    with pytest.raises(ValueError, match="platform\\(s\\) 'win32' not one of x86_64-linux"):
        nb.buildable_platforms(["win32"])
