"""C source basics shared by the export modules: the error type, C literals, templates.

The C text lives in package data, ``margnet/export/templates/``: fixed files are read as
they are (:func:`template`); files with per-model values are rendered (:func:`render`)
with ``string.Template`` placeholders, ``${name}``. One extra rule, for code that comes
and goes with the model: a line holding only a placeholder whose value is a *list* of
lines is replaced by those lines, and disappears when the list is empty.
"""

from __future__ import annotations

import re
import string
from functools import cache
from importlib.resources import files

import numpy as np

from margnet.core.errors import MargnetError


class ExportError(MargnetError):
    """A model that cannot be exported as asked, or a C build that failed."""


# --- templates -----------------------------------------------------------------------------


@cache
def template(name: str) -> str:
    """Text of the template file ``name`` (``margnet/export/templates/<name>``), unchanged."""
    return (files("margnet.export") / "templates" / name).read_text(encoding="utf-8")


def render(name: str, **values: str | int | list[str]) -> str:
    """Template ``name`` with every ``${key}`` replaced by ``values[key]``.

    Parameters
    ----------
    name : template file name
    values : ``str`` / ``int`` values are substituted in place; a ``list`` of lines must stand
        alone on its line (indentation included in the lines themselves) and replaces that
        line, the line is dropped when the list is empty

    Raises
    ------
    KeyError
        For a placeholder without a value.
    ValueError
        For a value no placeholder uses, or a list placeholder that is not alone on its line.
    """
    text = template(name)
    used = set(re.findall(r"\$\{(\w+)\}", text))
    unused = sorted(set(values) - used)
    if unused:
        raise ValueError(f"template {name}: no placeholder for {', '.join(unused)}")
    inline: dict[str, str] = {}
    for key, v in values.items():
        if isinstance(v, list):
            block = re.compile(rf"^\$\{{{key}\}}\n", re.M)
            if len(block.findall(text)) != text.count(f"${{{key}}}"):
                raise ValueError(f"template {name}: list placeholder ${{{key}}} must stand alone on its line")
            # "$" in the inserted lines is C text, not a placeholder: escaped for string.Template
            text = block.sub(lambda _m, v=v: "".join(line.replace("$", "$$") + "\n" for line in v), text)
        else:
            inline[key] = str(v)
    return string.Template(text).substitute(inline)


def render_lines(name: str, **values: str | int | list[str]) -> list[str]:
    """:func:`render` split into lines (no line ends), to splice into generated code."""
    return render(name, **values).splitlines()


# --- literals and arrays ---------------------------------------------------------------------


def flit(v) -> str:
    """C float literal of ``float32(v)``: shortest decimal that parses back to the same float32."""
    x = np.float32(v)
    if not np.isfinite(x):
        raise ExportError(f"cannot export the non-finite constant {v!r}")
    s = np.format_float_scientific(x, unique=True, trim="0", exp_digits=2)
    return s + "f"


def dlit(v) -> str:
    """C double literal that parses back to the same float64 (Python's shortest repr)."""
    x = float(v)
    if not np.isfinite(x):
        raise ExportError(f"cannot export the non-finite constant {v!r}")
    r = repr(x)
    return r if any(c in r for c in ".e") else r + ".0"


def c_array(name: str, a: np.ndarray, ctype: str = "float", per_line: int = 6, indent: str = "    ") -> str:
    """``static const <ctype> name[...] = {...};`` for a 1-D or 2-D array (row-major)."""
    a = np.asarray(a)
    fmt = {"float": flit, "double": dlit}.get(ctype, lambda v: str(int(v)))
    dims = "".join(f"[{n}]" for n in a.shape)

    def row(vals, ind: str) -> str:
        items = [fmt(v) for v in vals]
        lines = [", ".join(items[i:i + per_line]) for i in range(0, len(items), per_line)]
        return (",\n" + ind).join(lines)

    if a.ndim == 1:
        body = f"{{\n{indent}{row(a, indent)}\n}}"
    elif a.ndim == 2:
        rows = [f"{indent}{{ {row(r, indent + indent)} }}" for r in a]
        body = "{\n" + ",\n".join(rows) + "\n}"
    else:
        raise ValueError("only 1-D and 2-D arrays are emitted")
    return f"static const {ctype} {name}{dims} = {body};\n"
