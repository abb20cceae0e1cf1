"""The text of a Surface Evolver dump: logical lines, sections, elements.

:func:`_logical_lines` drops comments and joins continued lines;
:func:`_parse` reads the header and the ``vertices``, ``edges``, ``faces`` and
``bodies`` sections into a :class:`_Dump` keyed by Surface Evolver id, with
the line number of every element for error messages. What the dump means as a
tissue is built by :mod:`tfminfer.io.evolver`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from tfminfer.errors import InputError

_SECTIONS = {"vertices": "vertices", "edges": "edges", "faces": "faces", "facets": "faces",
             "bodies": "bodies"}  # fmt: skip
_ORDER = ["vertices", "edges", "faces", "bodies"]
_SINGULAR = {"vertices": "vertex", "edges": "edge", "faces": "face", "bodies": "body"}
_UNSUPPORTED = {
    "SOAPFILM": "a SOAPFILM (surface) model",
    "TORUS": "a periodic (TORUS) domain",
    "TORUS_FILLED": "a periodic (TORUS_FILLED) domain",
    "PERIODS": "a periodic domain (PERIODS)",
    "SYMMETRY_GROUP": "a SYMMETRY_GROUP quotient space",
    "QUADRATIC": "the QUADRATIC model (curved edges with midpoints)",
    "LAGRANGE": "the LAGRANGE model (curved edges)",
    "LAGRANGE_ORDER": "the LAGRANGE model (curved edges)",
    "SIMPLEX_REPRESENTATION": "the simplex representation",
}

_SCAN = re.compile(
    r"""
    (?P<block>/\*.*?\*/)
  | (?P<open>/\*)
  | (?P<comment>//[^\n]*)
  | (?P<string>"[^"\n]*")
  | (?P<conteof>\\[ \t]*(?:\n[ \t]*)?\Z)
  | (?P<cont>\\[ \t]*\n)
  | (?P<nl>\n)
  | (?P<text>[^/"\\\n]+|.)
    """,
    re.S | re.X,
)



def _logical_lines(text, path):
    """``(line number, tokens)`` of every non-empty logical line up to ``read``.

    Comments are dropped, continued lines joined (numbered by their first
    physical line), quoted strings kept as one token. Returns the lines and
    whether a ``read`` line was met.
    """
    text = text.replace("\r\n", "\n").replace("\r", "\n")
    out = []
    buf = []
    lineno = start = 1

    def flush():
        tokens = "".join(buf).split()
        buf.clear()
        if tokens:
            out.append((start, tokens))
        return tokens

    for m in _SCAN.finditer(text):
        kind = m.lastgroup
        if kind == "nl":
            tokens = flush()
            lineno += 1
            start = lineno
            if tokens and tokens[0].lower() == "read":
                out.pop()
                return out, True
        elif kind == "block":
            buf.append(" ")
            lineno += m.group().count("\n")
        elif kind == "open":
            raise InputError(
                f"{path}: line {lineno}: a /* comment is never closed; the file is "
                "truncated or damaged. Close the comment with */ or re-dump the file."
            )
        elif kind == "cont":
            buf.append(" ")
            lineno += 1
        elif kind == "conteof":
            raise InputError(
                f"{path}: line {lineno}: the file ends with a continuation '\\'; it is "
                "truncated. Re-dump the file."
            )
        elif kind != "comment":
            buf.append(m.group())
    tokens = flush()
    if tokens and tokens[0].lower() == "read":
        out.pop()
        return out, True
    return out, False


@dataclass
class _Dump:
    """Parsed elements, keyed by Surface Evolver id, with their line numbers."""

    vertices: dict
    edges: dict
    faces: dict
    bodies: dict
    sections: set
    metadata: dict


def _parse(scanned, path):
    lines, found_read = scanned
    header = []
    section = None
    sections = set()
    elements = {"vertices": {}, "edges": {}, "faces": {}, "bodies": {}}
    for lineno, tokens in lines:
        key = tokens[0].lower()
        if key in _SECTIONS:
            section = _SECTIONS[key]
            if section in sections:
                raise InputError(
                    f"{path}: line {lineno}: a second `{tokens[0]}` section; a dump has one "
                    "of each. Merge the two sections."
                )
            sections.add(section)
            if len(tokens) > 1:
                raise InputError(
                    f"{path}: line {lineno}: unexpected text after `{tokens[0]}`: "
                    f"{' '.join(tokens[1:4])!r}; the section keyword stands alone on its line."
                )
            continue
        if section is None:
            header.append((lineno, tokens))
            continue
        where = f"{path}: {section} section, line {lineno}"
        try:
            ident = int(tokens[0])
        except ValueError:
            raise InputError(
                f"{where}: expected an element id (a positive integer) at the start of the "
                f"line, got {tokens[0]!r}; the file is damaged or not a Surface Evolver dump."
            ) from None
        if ident <= 0:
            raise InputError(f"{where}: element ids must be positive integers, got {ident}.")
        table = elements[section]
        if ident in table:
            raise InputError(
                f"{where}: {_SINGULAR[section]} id {ident} is "
                f"defined twice (first on line {table[ident][-1]}); ids must be unique."
            )
        table[ident] = _PARSERS[section](tokens, where) + (lineno,)
    metadata = _check_header(header, path)
    for name in ("vertices", "edges", "faces"):
        if name not in sections:
            raise InputError(
                f"{path}: no `{name}` section; the file is truncated or not a Surface "
                "Evolver dump. Re-dump it with Surface Evolver's `dump` command."
            )
        if not elements[name]:
            raise InputError(f"{path}: the `{name}` section is empty; there is no tissue to read.")
    if not found_read and any(t[0].lower() == "vertices_predicted" for _, t in header):
        raise InputError(
            f"{path}: the dump has no `read` line after its {max(sections, key=_ORDER.index)} "
            "section; Surface Evolver dumps end with one, so the file is truncated. Re-dump it "
            "(or append a line `read` if the file was cut on purpose)."
        )
    return _Dump(
        vertices=elements["vertices"],
        edges=elements["edges"],
        faces=elements["faces"],
        bodies=elements["bodies"],
        sections=sections,
        metadata=metadata,
    )


def _check_header(header, path):
    words = {}
    for lineno, tokens in header:
        words.setdefault(tokens[0].upper(), (lineno, tokens))
    for word, what in _UNSUPPORTED.items():
        if word in words:
            raise InputError(
                f"{path}: line {words[word][0]}: the file uses {what}; only the plain 2D "
                "STRING model (SPACE_DIMENSION 2, LINEAR) is supported."
            )
    if "STRING" not in words:
        raise InputError(
            f"{path}: no `STRING` keyword before the `vertices` section; only 2D string "
            "models (cells as faces bounded by edges) can be read as a tissue."
        )
    metadata = {"model": "STRING"}
    if "SPACE_DIMENSION" in words:
        lineno, tokens = words["SPACE_DIMENSION"]
        value = tokens[1] if len(tokens) > 1 else ""
        if value != "2":
            raise InputError(
                f"{path}: line {lineno}: SPACE_DIMENSION {value or '(missing)'}; only "
                "SPACE_DIMENSION 2 is supported."
            )
        metadata["space_dimension"] = 2
    else:
        metadata["space_dimension"] = "2 (assumed: no SPACE_DIMENSION line)"
    return metadata


def _number(token, where, name):
    try:
        value = float(token)
    except ValueError:
        raise InputError(f"{where}: {name}: expected a number, got {token!r}.") from None
    if not np.isfinite(value):
        raise InputError(f"{where}: {name}: expected a finite number, got {token!r}.")
    return value


def _attribute(tokens, names, where):
    """Value of the first keyword of ``names`` in ``tokens`` (any case), else None."""
    for k, tok in enumerate(tokens):
        if tok.lower() in names:
            if k + 1 >= len(tokens):
                raise InputError(f"{where}: `{tok}` has no value; expected a number after it.")
            return _number(tokens[k + 1], where, tok)
    return None


def _leading_ints(tokens):
    out = []
    for tok in tokens:
        try:
            out.append(int(tok))
        except ValueError:
            break
    return out


def _parse_vertex(tokens, where):
    if len(tokens) < 3:
        raise InputError(
            f"{where}: expected `id x y [attributes]`, got {' '.join(tokens)!r}; "
            "the line is truncated."
        )
    x = _number(tokens[1], where, "x")
    y = _number(tokens[2], where, "y")
    rest = tokens[3:]
    if rest:
        try:
            float(rest[0])
        except ValueError:
            pass
        else:
            raise InputError(
                f"{where}: a third coordinate {rest[0]!r}; only SPACE_DIMENSION 2 files "
                "(two coordinates per vertex) are supported."
            )
    words = {tok.lower() for tok in rest}
    if "boundary" in words:
        raise InputError(
            f"{where}: vertex on a parametric BOUNDARY; its numbers are boundary "
            "parameters, not coordinates. Re-dump without boundaries or use constraints."
        )
    pinned = "fixed" in words or "constraint" in words or "constraints" in words
    return (x, y, pinned)


def _parse_edge(tokens, where):
    ends = _leading_ints(tokens[1:3])
    if len(ends) < 2:
        raise InputError(
            f"{where}: expected `id v1 v2 [density D] ...` with integer vertex ids, got "
            f"{' '.join(tokens)!r}."
        )
    rest = tokens[3:]
    if rest and rest[0] in {"*", "+", "-", "+*", "-*", "*+", "*-", "++", "--", "+-", "-+"}:
        raise InputError(
            f"{where}: edge has torus wrap signs {rest[0]!r}; periodic files are not supported."
        )
    if ends[0] == ends[1]:
        raise InputError(f"{where}: edge joins vertex {ends[0]} to itself.")
    density = _attribute(rest, {"density", "tension"}, where)
    return (ends[0], ends[1], density)


def _parse_face(tokens, where):
    loop = _leading_ints(tokens[1:])
    if not loop:
        raise InputError(
            f"{where}: face {tokens[0]} lists no edges; expected `id e1 e2 ...` (signed edge ids)."
        )
    if 0 in loop:
        raise InputError(f"{where}: face {tokens[0]} lists edge 0; edge ids start at 1.")
    return (loop,)


def _parse_body(tokens, where):
    faces = _leading_ints(tokens[1:])
    if not faces or 0 in faces:
        raise InputError(
            f"{where}: body {tokens[0]} lists no faces; expected `id f1 [f2 ...] "
            "[volume V] [lagrange_multiplier P]` (signed face ids)."
        )
    rest = tokens[1 + len(faces) :]
    volume = _attribute(rest, {"volume"}, where)
    multiplier = _attribute(rest, {"lagrange_multiplier"}, where)
    prescribed = _attribute(rest, {"pressure"}, where)
    return (faces, volume, multiplier, prescribed)


_PARSERS = {
    "vertices": _parse_vertex,
    "edges": _parse_edge,
    "faces": _parse_face,
    "bodies": _parse_body,
}
