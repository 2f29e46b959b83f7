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

A skip for another reason (not a git checkout, an optional Python package) is left alone.
"""

from __future__ import annotations

import os
import platform
import re
import sys
from collections.abc import Mapping

#: tool name -> the pattern of the skip reasons that say it is missing. Order matters: the
#: first match names the tool ("no qemu-aarch64 to run ..." is qemu's, not aarch64's).
TOOLS: dict[str, re.Pattern[str]] = {
    "wine": re.compile(r"\bwine", re.I),
    "qemu": re.compile(r"qemu", re.I),
    "mingw": re.compile(r"mingw|windows", re.I),
    "aarch64": re.compile(r"aarch64|arm64", re.I),
    "cmake": re.compile(r"\bcmake\b", re.I),
    "casadi": re.compile(r"CasADi", re.I),
    "cc": re.compile(r"C compiler|compiled|native FMUs", re.I),
}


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
    """The tool a skip reason says is missing, or None."""
    for tool, pattern in TOOLS.items():
        if pattern.search(reason):
            return tool
    return None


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
