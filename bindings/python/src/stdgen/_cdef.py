"""Turns the shipped C header (include/stdgen.h) into declarations cffi's ``cdef`` accepts.

The header is the one source of truth for every struct, constant and function: nothing here repeats a
layout. cffi's parser takes C declarations without a preprocessor, so this drops what only a C compiler
needs (the include guard, ``#include`` lines, the ``STDGEN_API`` visibility block and the ``extern "C"``
lines of C++) and rewrites ``#define NAME <expression>`` constants, which cffi accepts only as plain
integer literals, into anonymous enums, whose values cffi does evaluate (``(1 << 0) | ...``).
"""

from __future__ import annotations

import re

_COMMENT = re.compile(r"/\*.*?\*/|//[^\n]*", re.S)
_DEFINE = re.compile(r"^#\s*define\s+([A-Za-z_]\w*)\s*(.*)$")
_INT_LITERAL = re.compile(r"^(0[xX][0-9a-fA-F]+|\d+)[uUlL]*$")
# Names from <stdint.h> that constant expressions may use, with their values.
_STDINT_CONSTANTS = {"UINT32_MAX": "0xFFFFFFFF"}


def cdef_source(header: str) -> str:
    """The declarations of ``header`` (the text of stdgen.h) in the form cffi's ``cdef`` parses."""
    text = _COMMENT.sub("", header)
    out = []
    depth = 0  # nesting of #if/#ifdef/#ifndef blocks; the include guard is depth 1
    for raw in text.splitlines():
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            directive = line[1:].lstrip()
            if directive.startswith("if"):
                depth += 1
            elif directive.startswith("endif"):
                depth -= 1
            elif directive.startswith("define") and depth <= 1:
                m = _DEFINE.match(line)
                if m is None:
                    raise ValueError(f"stdgen.h: cannot read the define {line!r}")
                name, value = m.group(1), m.group(2).strip()
                if not value or name == "STDGEN_H":
                    continue  # the include guard
                out.append(_constant(name, value))
            # #include, #else, #elif, #error and defines inside conditional blocks are for C compilers.
            continue
        if depth > 1:
            continue  # inside #ifndef STDGEN_API or #ifdef __cplusplus
        out.append(re.sub(r"\bSTDGEN_API\b", "", raw))
    return "\n".join(out) + "\n"


# Floating-point constants (cffi's cdef takes integer constants only): kept here, by name, as Python floats.
FLOAT_CONSTANTS: dict = {}
_FLOAT_LITERAL = re.compile(r"^[-+]?(\d+\.\d*|\.\d+)([eE][-+]?\d+)?[fF]?$")


def _constant(name: str, value: str) -> str:
    if _FLOAT_LITERAL.match(value):
        FLOAT_CONSTANTS[name] = float(value.rstrip("fF"))
        return ""
    if _INT_LITERAL.match(value):
        return f"#define {name} {value.rstrip('uUlL')}"
    for std, literal in _STDINT_CONSTANTS.items():
        value = re.sub(rf"\b{std}\b", literal, value)
    return f"enum {{ {name} = {value} }};"
