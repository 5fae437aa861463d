"""FLOPs of generated C, counted from its source text (the network's ``margnet_forward``).

Every ``+ - * /`` (binary, unary minus, compound assignment) and every libm call of
:data:`MATH_CALLS` outside array subscripts, times the trip counts of the enclosing
``for`` loops. Loop headers and subscripts are integer work and not counted; constructs
that would make the count data-dependent raise :class:`~margnet.export.csource.ExportError`.
"""

from __future__ import annotations

import re

from margnet.export.csource import ExportError

_TOKEN_RE = re.compile(r"""
    (?P<num>(?:\d+\.\d*|\.\d+|\d+)(?:[eE][+-]?\d+)?[fFuUlL]*)
  | (?P<id>[A-Za-z_]\w*)
  | (?P<op>\+\+|--|\+=|-=|\*=|/=|==|!=|<=|>=|&&|\|\||->|[-+*/=<>!(){}\[\];,?:&|%.~^])
  | (?P<ws>\s+)
""", re.VERBOSE)
#: Calls counted as FLOPs: libm functions as one each (the paper counts exp as one), and the exported
#: network's ``margnet_logsig`` as the 4 of ``1 / (1 + exp(-z))`` in that convention (negate, exp, add,
#: divide; its polynomial exp executes more, see docs/export.md).
MATH_CALLS = {"expf": 1, "sqrtf": 1, "atan2f": 1, "fabsf": 1, "exp": 1, "sqrt": 1, "margnet_logsig": 4}
_UNARY_AFTER = {None, "(", "=", ",", "+=", "-=", "*=", "/=", "+", "-", "*", "/", "return", "?", ":", "[", "{", ";"}


def _tokens(src: str) -> list[str]:
    src = re.sub(r"/\*.*?\*/", " ", src, flags=re.S)
    src = re.sub(r"//[^\n]*", " ", src)
    src = re.sub(r"^\s*#[^\n]*", " ", src, flags=re.M)
    out, pos = [], 0
    while pos < len(src):
        m = _TOKEN_RE.match(src, pos)
        if m is None:
            raise ExportError(f"FLOP counter: cannot tokenise {src[pos:pos + 20]!r}")
        if m.lastgroup != "ws":
            out.append(m.group())
        pos = m.end()
    return out


def _ops_in_statement(toks: list[str]) -> int:
    """Floating-point operations of one expression statement (array subscripts excluded)."""
    flat, depth = [], 0
    for t in toks:  # drop subscripts: index arithmetic is integer work, not FLOPs
        if t == "[":
            depth += 1
            if depth == 1:
                flat.append("[]")
            continue
        if t == "]":
            depth -= 1
            continue
        if depth == 0:
            flat.append(t)
    n = 0
    prev = None
    for i, t in enumerate(flat):
        if t in ("+=", "-=", "*=", "/="):
            n += 1
        elif t in ("*", "/"):
            n += 1
        elif t in ("+", "-"):
            if prev in _UNARY_AFTER and t == "+":
                pass  # unary plus does nothing
            else:
                n += 1  # binary add/sub, or unary minus (a negation)
        elif t in ("++", "--", "%", "<<", ">>"):
            raise ExportError(f"FLOP counter: unexpected integer operator {t!r} outside a loop header")
        elif t in MATH_CALLS and i + 1 < len(flat) and flat[i + 1] == "(":
            n += MATH_CALLS[t]
        prev = t
    return n


def count_flops(src: str, function: str, defines: dict[str, int] | None = None) -> int:
    """Floating-point operations of one call of ``function`` in C source ``src``.

    Counts, in the function's body, every ``+ - * /`` (binary, unary minus, compound
    assignment) and every call of :data:`MATH_CALLS` outside array subscripts, each times
    the trip counts of the enclosing ``for (int v = A; v < B; ++v)`` (or ``v += K``) loops (``A``,
    ``B``, ``K`` integer literals or names in ``defines``). Loop headers are integer work and not
    counted. Anything else that would make the count ambiguous (``while``, ``if``, ``goto``,
    calls of other functions) raises :class:`ExportError`, so the count cannot silently
    be wrong for the code :mod:`margnet.export.c_model` emits.
    """
    toks = _tokens(src)
    defines = dict(defines or {})
    try:
        i = next(k for k in range(len(toks) - 1) if toks[k] == function and toks[k + 1] == "(")
    except StopIteration:
        raise ExportError(f"FLOP counter: function {function!r} not found") from None
    while toks[i] != "{":
        if toks[i] == ";":  # a prototype: look further
            return count_flops(" ".join(toks[i + 1:]), function, defines)
        i += 1

    def value(t: str) -> int:
        if t.isdigit():
            return int(t)
        if t in defines:
            return int(defines[t])
        raise ExportError(f"FLOP counter: loop bound {t!r} is not an integer constant")

    def statement(i: int) -> tuple[int, int]:
        """Count the statement starting at token i; returns (flops, index after it)."""
        t = toks[i]
        if t == "{":
            total, i = 0, i + 1
            while toks[i] != "}":
                n, i = statement(i)
                total += n
            return total, i + 1
        if t == "for":
            # for ( int v = A ; v < B ; ++ v )
            hdr_end = i + 1
            depth = 0
            while True:
                if toks[hdr_end] == "(":
                    depth += 1
                elif toks[hdr_end] == ")":
                    depth -= 1
                    if depth == 0:
                        break
                hdr_end += 1
            hdr = toks[i + 2:hdr_end]
            try:
                s1 = hdr.index(";")
                s2 = hdr.index(";", s1 + 1)
            except ValueError:
                raise ExportError("FLOP counter: malformed for header") from None
            init, cond, step = hdr[:s1], hdr[s1 + 1:s2], hdr[s2 + 1:]
            if init[:1] == ["int"]:
                init = init[1:]
            var = init[0] if init else None
            plus = len(step) == 3 and step[:2] == [var, "+="]
            stride = value(step[2]) if plus else 1
            if (len(init) != 3 or init[1] != "=" or len(cond) != 3 or cond[0] != var or cond[1] != "<"
                    or not (plus or step in (["++", var], [var, "++"])) or stride < 1):
                raise ExportError(f"FLOP counter: loop {' '.join(hdr)!r} is not 'v = A; v < B; ++v' (or v += K)")
            trips = max(0, -(-(value(cond[2]) - value(init[2])) // stride))
            n, j = statement(hdr_end + 1)
            return trips * n, j
        if t in ("if", "while", "do", "goto", "switch", "return"):
            raise ExportError(f"FLOP counter: {t!r} in {function} makes the count data-dependent")
        j = i
        while toks[j] != ";":
            j += 1
        stmt = toks[i:j]
        for k in range(len(stmt) - 1):
            if (re.fullmatch(r"[A-Za-z_]\w*", stmt[k]) and stmt[k + 1] == "(" and stmt[k] not in MATH_CALLS
                    and (k == 0 or stmt[k - 1] not in ("float", "int"))):
                raise ExportError(f"FLOP counter: call of {stmt[k]!r} in {function} is not counted")
        return _ops_in_statement(stmt), j + 1

    n, _ = statement(i)
    return n
