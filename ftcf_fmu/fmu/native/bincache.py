"""The native FMUs' binaries kept by what they are compiled from, so a build compiles
only what changed.

A native FMU's binary is a function of its sources (the generated C, ``model.h``, the
wrapper and its headers, fmpy's FMI headers), the compiler and the flags; the build is
byte-reproducible (``tests/test_platforms.py``). The FMU folder is built again whenever
any of the package's Python changes (its source stamp), which recompiled some 50
binaries for three platforms, 60 s of a 72 s ``ftcf build``. This cache keeps each
binary under a digest of all of those inputs in the compiled cache folder
(``FTCF_COMPILED_DIR``, by default ``build/compiled`` next to ``build/fmus``), in
``binaries/``, and the build copies it from there when the digest is there.

The digest covers every file of the sources folder, fmpy's FMI headers, the platform's
flags, the compiler's executable (its resolved path, size and modification time: a new
compiler is a new digest) and the code that writes the command (``build.py``,
``toolchain.py``). ``compile_binary`` itself never reads the cache (the
reproducibility test compiles twice). The folder keeps the :data:`KEEP` most recently
used binaries.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from pathlib import Path

from ftcf_fmu.compiled.cache import _cache_dir

__all__ = ["KEEP", "cached_binary"]

#: How many binaries the cache keeps (the least recently used go first): about five
#: builds' worth (one build of every FMU for three platforms keeps 50, 5.1 MB).
KEEP = 256


def _compiler_id(cc: str) -> str:
    exe = Path(shutil.which(cc) or cc).resolve()
    st = exe.stat()
    return f"{exe}:{st.st_size}:{st.st_mtime_ns}"


def _key(src: Path, sources: list[str], platform: str, cc: str, flags: tuple) -> str:
    from ftcf_fmu.compiled.toolchain import _fmi_headers  # deferred: 1 ms at start-up

    h = hashlib.sha256()
    h.update(repr((platform, tuple(sources), flags, _compiler_id(cc))).encode())
    here = Path(__file__).parent  # the compile command's flags are written there
    files = sorted(src.iterdir()) + sorted(_fmi_headers().rglob("*.h"))
    for f in [*files, here / "build.py", here / "toolchain.py"]:
        if f.is_file():
            h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:32]


def _folder() -> Path:

    return _cache_dir() / "binaries"


def cached_binary(src: Path, sources: list[str], out: Path, platform: str, compile_) -> None:
    """``out``: the binary of ``sources`` in ``src`` for ``platform``, from the cache when
    its digest is there, else ``compile_(src, sources, out, platform)`` (``compile_binary``)
    and kept. A cache that cannot be written (a read-only folder) only costs the copy."""
    from ftcf_fmu.compiled.toolchain import (  # deferred: 1 ms at start-up
        PLATFORMS,
        _platform_compiler,
    )

    p = PLATFORMS[platform]
    cc = _platform_compiler(p)
    if cc is None:  # compile_ says what is missing
        compile_(src, sources, out, platform)
        return
    try:
        key = _key(src, sources, platform, cc, (p.compile_flags, p.link_flags))
    except OSError:  # the compiler's executable cannot be read: compile, keep nothing
        compile_(src, sources, out, platform)
        return
    kept = _folder() / f"{key}{p.extension}"
    if kept.is_file():
        shutil.copyfile(kept, out)
        os.utime(kept)  # recently used
        return
    compile_(src, sources, out, platform)
    tmp = None
    try:
        kept.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=kept.parent, prefix=".part_")
        os.close(fd)
        shutil.copyfile(out, tmp)
        os.replace(tmp, kept)  # atomic: parallel builds never read half a file
        tmp = None
        _prune(kept.parent)
    except OSError:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)


def _prune(folder: Path) -> None:
    entries = []
    for f in folder.iterdir():
        if not f.name.startswith("."):
            try:
                entries.append((f.stat().st_mtime_ns, f))
            except OSError:
                continue
    for _, f in sorted(entries, reverse=True)[KEEP:]:
        f.unlink(missing_ok=True)
