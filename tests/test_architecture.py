"""The package tree is the pipeline: a stage imports only the stages below it."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

import margnet

PKG = Path(margnet.__file__).parent

#: Pipeline stages in the order data flows (DEVELOPERS.md / docs/ARCHITECTURE.md).
LAYERS = ["core", "io", "trajectories", "sim", "filters", "features", "dataset", "nn", "export",
          "metrics", "real", "paper", "cli"]
RANK = {name: i for i, name in enumerate(LAYERS)}
#: Libraries loaded only by the functions that need them (function-level imports, marked ``# lazy:``),
#: so that ``margnet --help`` and plain package imports stay fast.
HEAVY = ("torch", "dask", "distributed", "matplotlib", "onnx", "onnxruntime")


def _imports(path: Path) -> list[tuple[int, str]]:
    """Every ``margnet.*`` module a file imports (module level and inside functions)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    pkg = parts[:-1] if parts[-1] != "__init__" else parts[:-1]
    if parts[-1] == "__init__":
        pkg = parts[:-1]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "margnet"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg[: len(pkg) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "margnet":
                continue
            if mod == "margnet":  # from margnet import stage
                out += [(node.lineno, f"margnet.{a.name}") for a in node.names]
            else:
                out.append((node.lineno, mod))
    return out


def _stage(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def test_every_module_belongs_to_a_stage():
    loose = sorted(p.name for p in PKG.glob("*.py") if p.name != "__init__.py")
    assert loose == [], f"modules outside the stage packages: {loose}"
    stages = sorted(p.name for p in PKG.iterdir() if p.is_dir() and (p / "__init__.py").exists())
    assert stages == sorted(LAYERS)


def test_layers_import_only_layers_below():
    bad = []
    for path in sorted(PKG.rglob("*.py")):
        if path == PKG / "__init__.py":
            continue  # the front door re-exports from every stage, lazily
        here = path.relative_to(PKG).parts[0]
        for line, mod in _imports(path):
            there = _stage(mod)
            if there is None or there not in RANK:
                continue
            if RANK[there] > RANK[here]:
                bad.append(f"{path.relative_to(PKG.parent)}:{line} ({here}) imports {mod} ({there})")
    assert bad == [], "lower stage imports a higher one:\n" + "\n".join(bad)


@pytest.mark.parametrize("path", sorted(PKG.rglob("*.py")), ids=lambda p: str(p.relative_to(PKG)))
def test_no_python_file_over_600_lines(path):
    n = len(path.read_text().splitlines())
    assert n <= 600, f"{path.relative_to(PKG.parent)} has {n} lines; split it at its seams"


def test_layering_check_catches_an_upward_import(tmp_path):
    # the checker itself must be able to fail: an io module importing the nn stage
    fake = PKG / "io" / "_probe_upward.py"
    try:
        fake.write_text("from margnet.nn import Estimator\n")
        found = [mod for _, mod in _imports(fake)]
        assert found == ["margnet.nn"]
        assert RANK[_stage(found[0])] > RANK["io"]
    finally:
        fake.unlink()


def test_package_imports_load_no_heavy_library():
    # the front door, the CLI and every stage package's __init__, in one fresh interpreter; which of
    # them pulled a heavy library is reported per package (resolving the front door's names is
    # checked by tests/test_front_door.py::test_import_margnet_is_light)
    packages = ["margnet", "margnet.cli", *(f"margnet.{stage}" for stage in LAYERS if stage != "cli")]
    code = ("import importlib, json, sys\n"
            f"heavy, pulled = {HEAVY!r}, {{}}\n"
            f"for name in {packages!r}:\n"
            "    before = {m for m in heavy if m in sys.modules}\n"
            "    importlib.import_module(name)\n"
            "    pulled[name] = sorted(m for m in heavy if m in sys.modules and m not in before)\n"
            "print(json.dumps(pulled))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    pulled = json.loads(out)
    assert list(pulled) == packages
    assert {name: mods for name, mods in pulled.items() if mods} == {}
