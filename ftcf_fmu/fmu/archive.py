"""A built FMU's archive: written reproducibly, rewritten with some entries replaced, and
its Linux binary linked to this interpreter's libpython (``ftcf build --link-libpython``).

One zip writer for every FMU the project makes (the native FMUs of ``native/build.py``,
the post-processing of the pythonfmu FMUs in ``build.py``): names sorted, one fixed date,
fixed modes, so a rebuild from the same sources gives the same bytes.
"""

from __future__ import annotations

import sysconfig
import tempfile
import zipfile
from pathlib import Path

from ftcf_fmu.errors import FtcfError

__all__ = ["link_libpython_into", "rewrite_fmu", "write_fmu"]

#: The paper's publication date, every entry's date (reproducible zips).
_ZIP_DATE = (2024, 12, 2, 0, 0, 0)


def write_fmu(path: Path, files: dict[str, bytes], modes: dict[str, int] | None = None) -> Path:
    """Zip ``files`` (archive name -> bytes) into ``path`` reproducibly (sorted names, a
    fixed date; an entry's mode from ``modes``, else 0755 for a binary and 0644 for the
    rest) and atomically (a temporary file, then a rename)."""
    modes = modes or {}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp_path = path.with_suffix(".tmp")
    with zipfile.ZipFile(tmp_path, "w", zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(files):
            zi = zipfile.ZipInfo(name, date_time=_ZIP_DATE)
            zi.compress_type = zipfile.ZIP_DEFLATED
            default = (0o755 if name.endswith(".so") else 0o644) << 16
            zi.external_attr = modes.get(name) or default
            zf.writestr(zi, files[name])
    tmp_path.replace(path)
    return path


def rewrite_fmu(fmu: Path, entries, replaced: dict[str, bytes]) -> None:
    """Write ``fmu`` again from ``entries`` (``(ZipInfo, bytes)`` pairs) with ``replaced``
    names swapped or added, each kept entry with its own mode (0644 where it has none)."""
    files = {i.filename: d for i, d in entries} | replaced
    modes = {i.filename: i.external_attr or (0o644 << 16) for i, _ in entries}
    modes |= {name: modes.get(name) or (0o644 << 16) for name in replaced}
    write_fmu(fmu, files, modes)


PYGLOBAL_DIR = Path(__file__).resolve().parent / "pythonfmu"  # pyglobal.c
_SHIM = "libftcf_pyglobal.so"


def _link_tools() -> tuple[str, str, str, str]:
    """What --link-libpython needs: ``(libpython's soname, its folder, cc, patchelf)``; an
    FtcfError names what is missing."""
    soname = sysconfig.get_config_var("INSTSONAME")
    libdir = sysconfig.get_config_var("LIBDIR")
    if not sysconfig.get_config_var("Py_ENABLE_SHARED") or not soname or not libdir:
        raise FtcfError("--link-libpython needs a Python built with a shared libpython")
    from ftcf_fmu.compiled.toolchain import find_tool  # deferred: 2 ms at start-up

    cc = find_tool("cc") or find_tool("gcc")
    patchelf = find_tool("patchelf")
    if cc is None:
        raise FtcfError("--link-libpython needs a C compiler (cc or gcc) on PATH")
    if patchelf is None:
        raise FtcfError(
            "--link-libpython needs patchelf, on PATH or in this Python's "
            "scripts folder (pip install patchelf)"
        )
    return soname, libdir, cc, patchelf


def link_libpython_into(fmu: Path) -> None:
    """Make the FMU's Linux binary load libpython itself, so a C host needs no LD_PRELOAD.

    Adds this interpreter's libpython (``INSTSONAME``, found through an RPATH to its
    ``LIBDIR``) and a small library whose constructor makes libpython's symbols global
    (``pythonfmu/pyglobal.c``, compiled here with the system C compiler) as DT_NEEDED
    entries of ``binaries/linux64/<id>.so``, with patchelf. The FMU is then tied to
    this Python (same version and prefix): build it for the host that will load it.

    Raises
    ------
    FtcfError
        No C compiler, no patchelf, or no shared libpython for this interpreter.
    """
    import subprocess  # deferred: 6 ms at start-up

    soname, libdir, cc, patchelf = _link_tools()
    with zipfile.ZipFile(fmu) as zf:
        entries = [(i, zf.read(i.filename)) for i in zf.infolist()]
    target = next(
        (
            i.filename
            for i, _ in entries
            if i.filename.startswith("binaries/linux64/")
            and i.filename.endswith(".so")
            and not i.filename.endswith(_SHIM)
        ),
        None,
    )
    if target is None:
        raise FtcfError(f"{fmu.name} has no Linux binary to link")
    with tempfile.TemporaryDirectory(prefix="ftcf_link_") as tmp:
        so = Path(tmp) / "fmu.so"
        shim = Path(tmp) / _SHIM
        so.write_bytes(dict((i.filename, d) for i, d in entries)[target])
        subprocess.run(
            [
                cc,
                "-shared",
                "-fPIC",
                "-O2",
                f'-DLIBPYTHON="{soname}"',
                "-o",
                str(shim),
                str(PYGLOBAL_DIR / "pyglobal.c"),
                "-ldl",
            ],
            check=True,
            capture_output=True,
        )
        subprocess.run(
            [
                patchelf,
                "--add-needed",
                soname,
                "--add-needed",
                _SHIM,
                "--set-rpath",
                f"$ORIGIN:{libdir}",
                str(so),
            ],
            check=True,
            capture_output=True,
        )
        replaced = {target: so.read_bytes(), f"binaries/linux64/{_SHIM}": shim.read_bytes()}
    rewrite_fmu(fmu, entries, replaced)
