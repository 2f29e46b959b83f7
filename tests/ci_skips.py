"""In CI a test that skips for want of a tool the product needs is a failure.

Many tests skip where a C compiler, a cross compiler, wine, qemu (or CasADi, which traces
the law into C) is missing: right on a
developer's laptop, wrong in CI, where ``.ci/platform-tools`` installs them and a green run
with those tests skipped would say nothing of the native FMUs. With ``CI`` set (``true``,
``1``, ``yes``), :func:`verdict` turns such a skip into a failure unless the platform truly
lacks the tool:

- the Debian cross toolchains, wine and qemu-user exist only on Linux;
- wine64 runs x86-64 Windows binaries only on an x86-64 host;
- ``FTCF_NO_COMPILED`` turns the compiled paths off on purpose (docs/testing.md);
- ``FTCF_CI_PLATFORM_LACKS`` (comma-separated tool names of :data:`TOOLS`) declares any
  other lack, and the run's summary says which.

A test declares what it needs by skipping through :func:`needs` (``needs("cc", why)``),
which writes the tool's name into the reason as ``needs <tool>: <why>``; :func:`tool_of`
reads that declaration, never the free text, so a skip whose words happen to name a
tool is not mistaken for one, and one that lacks a tool cannot hide behind other words.
A skip for another reason (not a git checkout) is left alone.
"""

from __future__ import annotations

import os
import platform
import re
import sys
from collections.abc import Mapping

#: The tools a test may declare it needs (:func:`needs`), each with what it is.
TOOLS: dict[str, str] = {
    "wine": "wine64, to run the win64 binaries",
    "qemu": "qemu-user, to run the aarch64 binaries",
    "mingw": "the x86_64-w64-mingw32 cross compiler and binutils",
    "aarch64": "the aarch64-linux-gnu cross compiler",
    "cmake": "cmake, for fmpy compile",
    "casadi": "CasADi, which traces the law into C",
    "cc": "a C compiler (the native FMUs, the compiled law and loops)",
}


_DECLARED = re.compile(r"^needs (?P<tool>[a-z0-9]+): ")


def needs(tool: str, why: str):
    """Skip the calling test for want of ``tool`` (a name of :data:`TOOLS`), saying why:
    in CI that skip fails unless the platform truly lacks the tool (:func:`verdict`)."""
    import pytest

    if tool not in TOOLS:
        raise ValueError(f"needs({tool!r}): the tools are {', '.join(TOOLS)}")
    pytest.skip(f"needs {tool}: {why}")


def needs_native(why: str):
    """:func:`needs` for ``native_unavailable()``'s reason: CasADi's where it names
    CasADi (the tracer), else the C compiler's."""
    needs("casadi" if "CasADi" in why else "cc", why)


def in_ci(env: Mapping[str, str] | None = None) -> bool:
    env = os.environ if env is None else env
    return env.get("CI", "").strip().lower() in ("true", "1", "yes")


def platform_lacks(
    env: Mapping[str, str] | None = None,
    *,
    system: str | None = None,
    machine: str | None = None,
) -> dict[str, str]:
    """The tools this platform truly lacks, each with why."""
    env = os.environ if env is None else env
    system = sys.platform if system is None else system
    machine = platform.machine() if machine is None else machine
    lacks: dict[str, str] = {}
    if not system.startswith("linux"):
        for tool in ("mingw", "aarch64", "wine", "qemu"):
            lacks[tool] = f"a Debian package, and this platform is {system}"
    elif machine.lower() not in ("x86_64", "amd64"):
        lacks["wine"] = f"wine64 runs x86-64 binaries only on an x86-64 host, not {machine}"
    if env.get("FTCF_NO_COMPILED"):
        lacks["cc"] = "FTCF_NO_COMPILED is set: the compiled paths are off on purpose"
    for tool in filter(None, (t.strip() for t in env.get("FTCF_CI_PLATFORM_LACKS", "").split(","))):
        if tool not in TOOLS:
            raise ValueError(
                f"FTCF_CI_PLATFORM_LACKS names {tool!r}; the tools are {', '.join(TOOLS)}"
            )
        lacks.setdefault(tool, "declared in FTCF_CI_PLATFORM_LACKS")
    return lacks


def tool_of(reason: str) -> str | None:
    """The tool a skip reason declares it needs (:func:`needs`), or None."""
    m = _DECLARED.match(reason)
    return m["tool"] if m and m["tool"] in TOOLS else None


def verdict(
    reason: str,
    env: Mapping[str, str] | None = None,
    *,
    system: str | None = None,
    machine: str | None = None,
) -> str | None:
    """The failure message for a skip with this reason, or None where the skip stands."""
    env = os.environ if env is None else env
    if not in_ci(env):
        return None
    tool = tool_of(reason)
    if tool is None or tool in platform_lacks(env, system=system, machine=machine):
        return None
    return (
        f"skipped in CI for want of {tool} ({reason}): CI must test the product where the "
        f"platform has it (.ci/platform-tools installs it); if this platform truly lacks it, "
        f"set FTCF_CI_PLATFORM_LACKS={tool}"
    )


def skip_reason(report) -> str | None:
    """The reason of a skipped pytest report, or None."""
    if not report.skipped or hasattr(report, "wasxfail"):
        return None
    longrepr = report.longrepr
    if isinstance(longrepr, tuple) and len(longrepr) == 3:
        return str(longrepr[2]).removeprefix("Skipped: ")
    return str(longrepr)
