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


# --- Cortex-M4: instructions and cycles of one forward pass, from the disassembly ------------------

#: Cycles per instruction class on the Cortex-M4 (ARM Cortex-M4 Technical Reference Manual r0p1,
#: §3.3.1 "Cortex-M4 instructions" and §7.2.3 "FPU instruction set" tables), zero-wait-state memory:
#: integer ALU / MOV / CMP / shifts 1, LDR 2, STR 2, LDM / STM / PUSH / POP 1 + N (+ P with pc), branch 1
#: not taken, 1 + P taken (pipeline refill P = 1..3, taken as 2), MUL 1, MLA 2, SDIV / UDIV 2..12 (12);
#: FPU VADD / VSUB / VMUL / VNEG / VABS / VCVT / VCMP / VMOV 1, VMLA / VMLS / VFMA / VFMS (and negated) 3,
#: VLDR 2, VSTR 2, VLDM / VSTM / VPUSH / VPOP 1 + N, VDIV / VSQRT 14. Not modelled: pipelining of
#: neighbouring loads (LDR, VLDR can take 1), FPU result stalls, flash wait states.
M4_REFILL = 2
_M4_FIXED = {"vdiv": 14, "vsqrt": 14, "vldr": 2, "vstr": 2, "ldr": 2, "ldrb": 2, "ldrh": 2, "ldrsb": 2, "ldrsh": 2,
             "str": 2, "strb": 2, "strh": 2, "ldrd": 3, "strd": 3, "mla": 2, "mls": 2, "sdiv": 12, "udiv": 12,
             "bl": 1 + M4_REFILL, "blx": 1 + M4_REFILL, "bx": 1 + M4_REFILL, "b": 1 + M4_REFILL}
_M4_FMA = {"vmla", "vmls", "vnmla", "vnmls", "vfma", "vfms", "vfnma", "vfnms"}
_COND = r"(eq|ne|cs|cc|hs|lo|mi|pl|vs|vc|hi|ls|ge|lt|gt|le)"


def _m4_cycles(mn: str, ops: str) -> int:
    """Cycles of one (not taken, for a conditional branch) instruction; see :data:`_M4_FIXED`."""
    base = mn.split(".")[0]
    regs = 0
    if "{" in ops:
        for r in ops[ops.index("{") + 1:ops.index("}")].split(","):
            a, _, b = r.strip().partition("-")
            regs += int(b[1:]) - int(a[1:]) + 1 if b else 1
    if base in _M4_FMA:
        return 3
    if re.fullmatch(r"(ldm|stm|vldm|vstm|push|pop|vpush|vpop)\w*", base):
        return 1 + regs + (M4_REFILL if "pc" in ops else 0)
    if re.fullmatch(r"b" + _COND, base) or re.fullmatch(r"cbn?z", base):
        return 1
    return _M4_FIXED.get(base, 1)


def _c_loops(c_text: str, function: str = "margnet_forward") -> list[dict]:
    """The ``for`` loops of ``function`` as emitted, as a tree (``trips``, ``children``; ``muls``: products per
    iteration of the statements directly inside, ``logsig``: one of them calls ``margnet_logsig``). A loop
    of one trip is no loop: its content belongs to the enclosing one."""
    body = c_text[c_text.index(f"void {function}("):]
    root: dict = {"trips": 1, "children": [], "muls": 0, "logsig": False}
    stack: list[dict | None] = []
    for line in body.splitlines():
        s = line.strip()
        m = re.match(r"for \(int (\w+) = (\d+); \1 < (\d+); (?:\+\+\1|\1 \+= (\d+))\) \{$", s)
        inner = next((x for x in reversed(stack) if x is not None), root)
        if m:
            trips = -(-(int(m.group(3)) - int(m.group(2))) // int(m.group(4) or 1))
            loop = {"trips": trips, "children": [], "muls": 0, "logsig": False} if trips > 1 else None
            if loop is not None:
                inner["children"].append(loop)
            stack.append(loop)
        elif s.endswith("{"):
            stack.append(None)
        elif s == "}":
            stack.pop()
            if not stack:
                break
        elif s.endswith(";"):
            flat = s
            while "[" in flat:  # subscripts hold integer products
                flat = re.sub(r"\[[^\[\]]*\]", "", flat)
            inner["muls"] += flat.count(" * ")
            inner["logsig"] |= "margnet_logsig(" in s
    return root["children"]


def _match_loops(cs: list[dict], asm: list[dict]) -> bool:
    """Pair the C loops ``cs`` with the disassembly's ``asm`` (same order and nesting), setting each asm
    loop's ``trips``; a C loop with no counterpart must have been unrolled completely (its children,
    ``trips`` times, take its place). An innermost pair must agree: one ``vmul`` per product of the
    statement (no fused multiply-add at -std=c99), a ``vdiv`` for the logsig."""
    if not cs:
        return not asm
    c, rest = cs[0], cs[1:]
    if asm:
        a = asm[0]
        leaf_ok = bool(c["children"]) == bool(a["children"]) and (
            c["children"] or (a["vdiv"] >= 1 if c["logsig"] else a["vmul"] == c["muls"]))
        if leaf_ok and _match_loops(c["children"], a["children"]):
            a["trips"] = c["trips"]
            if _match_loops(rest, asm[1:]):
                return True
    return _match_loops(c["children"] * c["trips"] + rest, asm) if c["children"] else _match_loops(rest, asm)


def m4_forward_cost(c_dir: str | Path, cc: str, flags=PEDANTIC + CORTEX_M4) -> dict:
    """Instructions and estimated cycles of one ``margnet_forward`` call on a Cortex-M4.

    ``margnet_model.c`` is compiled with ``cc`` (arm-none-eabi-gcc) and disassembled
    (arm-none-eabi-objdump); loops are the back edges of the disassembly, nested by address, and are
    matched one to one, in order, with the emitted C loops (same nesting; a leaf loop must hold as many
    ``vmul`` as its statement has products, or a ``vdiv`` for the logsig), which give the trip counts
    (every loop of the generated network has a constant trip count). A C loop with one trip, or an
    innermost one the compiler unrolled completely, has no loop in the disassembly. Each instruction
    then counts once per execution; cycles from :data:`_M4_FIXED` (taken back-edge branches + refill).

    Returns ``instructions`` (executed), ``cycles`` (estimate), ``static_instructions`` (in the function),
    ``calls`` (executed calls, whose callee is not counted: 0 for the exported network; the plain
    ``vectorised=False`` form calls libm's ``expf`` once per neuron).
    Raises :class:`ExportError` when the disassembly does not match the C loops.
    """
    c_dir = Path(c_dir)
    dump_tool = _tool(cc, "objdump")
    if dump_tool is None:
        raise ExportError(f"objdump for {cc} not found")
    loops_c = _c_loops((c_dir / MODEL_C).read_text())
    with tempfile.TemporaryDirectory(prefix="margnet-m4-") as tmp:
        obj = compile_c([c_dir / MODEL_C], Path(tmp) / "m.o", c_dir, cc, flags, objects_only=True)
        p = subprocess.run([dump_tool, "-d", "--no-show-raw-insn", str(obj)], capture_output=True, text=True,
                           timeout=60)
    if p.returncode != 0:
        raise ExportError(f"{dump_tool} failed: {p.stderr.strip()[:120]}")
    text = p.stdout[p.stdout.index("<margnet_forward>:"):]
    ins = []
    for line in text.splitlines()[1:]:
        m = re.match(r"\s+([0-9a-f]+):\t(\S+)\s*(.*)", line)
        if m is None:
            if ins and line.strip().endswith(">:"):
                break  # next function
            continue
        ins.append((int(m.group(1), 16), m.group(2), m.group(3).split("@")[0].strip()))
    spans: dict[int, int] = {}
    for a, mn, ops in ins:
        if re.fullmatch(rf"b({_COND})?(\.[nw])?", mn):
            target = int(ops.split()[0], 16)
            if target <= a:
                spans[target] = max(spans.get(target, a), a)
    loops_a: list[dict] = []
    tree: list[dict] = []
    for start, end in sorted(spans.items()):
        outer = [x for x in loops_a if x["start"] <= start and end <= x["end"]]
        body = [mn for a, mn, _ in ins if start <= a <= end]
        loop = {"start": start, "end": end, "children": [], "trips": 0,
                "vmul": sum(mn.startswith("vmul") for mn in body), "vdiv": sum(mn.startswith("vdiv") for mn in body)}
        (outer[-1]["children"] if outer else tree).append(loop)
        loops_a.append(loop)
    if not _match_loops(loops_c, tree):
        raise ExportError("M4 cycle estimate: the disassembly's loops do not match the C loops")
    n_ins = cycles = calls = 0
    for a, mn, ops in ins:
        inside = [x for x in loops_a if x["start"] <= a <= x["end"]]
        times = 1
        for x in inside:
            times *= x["trips"]
        n_ins += times
        cycles += times * _m4_cycles(mn, ops)
        calls += times if mn.split(".")[0] in ("bl", "blx") else 0
        back = [x for x in inside if x["end"] == a and re.fullmatch(rf"b({_COND})?(\.[nw])?", mn)]
        if back:  # the back edge: taken on all but the last trip (1 + P), once not taken (1)
            cycles += (times - times // back[0]["trips"]) * M4_REFILL
    return {"instructions": int(n_ins), "cycles": int(cycles), "static_instructions": len(ins), "calls": int(calls)}
