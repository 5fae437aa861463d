"""Writing, building and running the generated C: gcc builds, self-test, timing, object sizes.

Every build uses :data:`STRICT_FLAGS` (the issue's flags) plus the caller's; the host
compiler is ``gcc`` (or ``$CC``), the Cortex-M4 one ``arm-none-eabi-gcc`` with
:data:`CORTEX_M4`. Failures raise :class:`~margnet.export.csource.ExportError` with the
compiler's first lines of output.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

from margnet.core.provenance import write_text_atomic
from margnet.export.c_model import MODEL_C, NET_RTOL, SELFTEST_C
from margnet.export.csource import ExportError

#: The flags the issue prescribes; every test build uses them (plus :data:`PEDANTIC`).
STRICT_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2")
#: Extra warnings the generated code is also clean under: strict ISO C99, no silent
#: float -> double promotion (software double on a Cortex-M4), no implicit conversions.
PEDANTIC = ("-pedantic", "-Wdouble-promotion", "-Wconversion", "-Wshadow", "-Wstrict-prototypes")
#: Target flags of the Cortex-M4 build (single-precision FPU, hard-float ABI).
CORTEX_M4 = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard")


def find_cc(name: str = "gcc") -> str | None:
    """Path of the C compiler ``name`` (or ``$CC``), None when absent."""
    return shutil.which(os.environ.get("CC", name)) if name == "gcc" else shutil.which(name)


def compile_c(sources, out: Path, include: Path | None = None, cc: str | None = None, flags=(),
              shared: bool = False, objects_only: bool = False, libs=("-lm",)) -> Path:
    """Compile ``sources`` with ``cc`` and :data:`STRICT_FLAGS` (+ ``flags``) into ``out``.

    ``shared`` builds a ``.so`` (``-shared -fPIC``) for ctypes; ``objects_only`` compiles
    one source to an object file (``-c``). Raises :class:`ExportError` with the compiler's
    first lines of output when it fails.
    """
    cc = cc or find_cc()
    if cc is None:
        raise ExportError("no C compiler found (gcc); install gcc or set CC")
    cmd = [cc, *STRICT_FLAGS, *flags]
    if include is not None:
        cmd.append(f"-I{include}")
    if shared:
        cmd += ["-shared", "-fPIC"]
    if objects_only:
        cmd.append("-c")
    cmd += [str(s) for s in sources]
    cmd += ["-o", str(out)]
    if not objects_only:
        cmd += list(libs)
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if p.returncode != 0:
        msg = " | ".join((p.stderr or p.stdout).strip().splitlines()[:4])
        raise ExportError(f"C build failed ({' '.join(cmd[:1] + list(STRICT_FLAGS))} ...): {msg}")
    return Path(out)


def write_files(files: dict[str, str], out_dir: str | Path) -> list[Path]:
    """Write generated files into ``out_dir`` atomically (each file appears whole or not at all)."""
    d = Path(out_dir)
    if d.exists() and not d.is_dir():
        raise ExportError("C output path exists and is not a directory", d)
    paths = []
    for name, text in files.items():
        p = d / name
        write_text_atomic(p, text)
        paths.append(p)
    return paths


def run_selftest(c_dir: str | Path, cc: str | None = None, flags=PEDANTIC) -> float:
    """Build and run ``margnet_selftest.c`` from ``c_dir``; returns its max relative error.

    Raises :class:`ExportError` when the build fails or the error is above :data:`NET_RTOL`.
    """
    c_dir = Path(c_dir)
    with tempfile.TemporaryDirectory(prefix="margnet-selftest-") as tmp:
        exe = compile_c([c_dir / SELFTEST_C, c_dir / MODEL_C], Path(tmp) / "selftest", c_dir, cc, flags)
        p = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    m = re.search(r"max_rel_err (\S+)", p.stdout)
    if m is None:
        raise ExportError(f"self-test printed no result ({p.stdout.strip()[:80]!r}, exit {p.returncode})")
    err = float(m.group(1))
    if p.returncode != 0:
        raise ExportError(f"C network differs from Python: max relative error {err:.3e} > {NET_RTOL:g}")
    return err


def object_sizes(obj: Path, size_tool: str = "size") -> dict[str, int]:
    """Section sizes (bytes) of an object file from ``size -A``: text, rodata, data, bss."""
    p = subprocess.run([size_tool, "-A", str(obj)], capture_output=True, text=True, timeout=60)
    if p.returncode != 0:
        raise ExportError(f"{size_tool} failed on {obj}: {p.stderr.strip()[:120]}")
    out = {"text": 0, "rodata": 0, "data": 0, "bss": 0}
    for line in p.stdout.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[1].isdigit():
            name = parts[0]
            for key in out:
                if name == f".{key}" or name.startswith(f".{key}."):
                    out[key] += int(parts[1])
    return out


def measure(c_dir: str | Path, bench_source: str, cc: str | None = None, iterations: int = 200000,
            reps: int = 5, extra_files: dict[str, str] | None = None) -> dict[str, float]:
    """Compile the timing harness ``bench_source`` (with every ``.c`` of ``c_dir``) at -O2 and run it.

    ``extra_files`` (name -> text) are built with it without being exported (the filters when
    the chain is not written). The harness prints ``key value`` lines (ns per call, state
    bytes); they are returned as floats.
    """
    c_dir = Path(c_dir)
    with tempfile.TemporaryDirectory(prefix="margnet-bench-") as tmp:
        b = Path(tmp) / "margnet_bench.c"
        b.write_text(bench_source)
        srcs = [b] + sorted(p for p in c_dir.glob("*.c") if p.name != SELFTEST_C)
        for name, text in (extra_files or {}).items():
            (Path(tmp) / name).write_text(text)
            if name.endswith(".c") and not (c_dir / name).exists():
                srcs.append(Path(tmp) / name)
        exe = compile_c(srcs, Path(tmp) / "bench", c_dir, cc, (*PEDANTIC, f"-I{tmp}"))
        p = subprocess.run([str(exe), str(int(iterations)), str(int(reps))], capture_output=True, text=True,
                           timeout=300)
    if p.returncode != 0:
        raise ExportError(f"timing harness failed (exit {p.returncode}): {p.stderr.strip()[:160]}")
    res = {}
    for line in p.stdout.splitlines():
        k, _, v = line.partition(" ")
        if v:
            res[k] = float(v)
    return res


def _tool(cc: str, name: str) -> str | None:
    """Binutils ``name`` (``size``, ``nm``) of the toolchain of ``cc`` (arm-none-eabi-gcc -> arm-none-eabi-size)."""
    base = Path(cc).name
    prefix = base[: -len("gcc")] if base.endswith("gcc") else ""
    return shutil.which(prefix + name) or (shutil.which(name) if not prefix else None)


def object_report(c_dir: str | Path, cc: str | None = None, flags=PEDANTIC,
                  groups: dict[str, list[str]] | None = None) -> dict:
    """Compile every ``.c`` of ``c_dir`` (self-test excluded) to objects and measure them.

    Returns, per group of files (default ``model`` = margnet_model.c, ``chain`` = the rest):
    ``text``, ``rodata``, ``data``, ``bss`` bytes; plus ``mutable_globals`` (symbols in
    .data/.bss/common: must be none), ``double_helpers`` (software-double calls such as
    ``__aeabi_dmul``: none on a single-precision target) and ``undefined`` (external symbols).
    """
    c_dir = Path(c_dir)
    cc = cc or find_cc()
    if cc is None:
        raise ExportError("no C compiler found (gcc); install gcc or set CC")
    srcs = sorted(p.name for p in c_dir.glob("*.c") if p.name != SELFTEST_C)
    groups = groups or {"model": [n for n in srcs if n == MODEL_C], "chain": [n for n in srcs if n != MODEL_C]}
    size_tool, nm_tool = _tool(cc, "size"), _tool(cc, "nm")
    if size_tool is None or nm_tool is None:
        raise ExportError(f"binutils (size, nm) for {cc} not found")
    out: dict = {"cc": cc, "flags": list(STRICT_FLAGS) + list(flags)}
    undefined: set[str] = set()
    defined: set[str] = set()
    mutable: list[str] = []
    with tempfile.TemporaryDirectory(prefix="margnet-obj-") as tmp:
        for g, names in groups.items():
            tot = {"text": 0, "rodata": 0, "data": 0, "bss": 0}
            for n in names:
                obj = compile_c([c_dir / n], Path(tmp) / (n + ".o"), c_dir, cc, flags, objects_only=True)
                for k, v in object_sizes(obj, size_tool).items():
                    tot[k] += v
                p = subprocess.run([nm_tool, str(obj)], capture_output=True, text=True, timeout=60)
                for line in p.stdout.splitlines():
                    parts = line.split()
                    if len(parts) >= 2 and parts[-2] == "U":
                        undefined.add(parts[-1])
                    elif len(parts) == 3:
                        defined.add(parts[2])
                    if len(parts) == 3 and parts[1] in ("D", "d", "B", "b", "C", "G", "g", "S", "s"):
                        mutable.append(f"{n}:{parts[2]}")
            if names:
                out[g] = tot
    undefined -= defined
    out["undefined"] = sorted(undefined)
    out["mutable_globals"] = mutable
    out["double_helpers"] = sorted(s for s in undefined if re.match(r"__aeabi_(d|f2d|l2d|i2d|ui2d)", s)
                                   or re.match(r"__(add|sub|mul|div|extendsf)df", s))
    return out
