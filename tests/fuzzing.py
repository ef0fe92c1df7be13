"""Mutated text for the readers' fuzz tests (``hypothesis``): a valid file with a few of its
tokens replaced by values a reader must refuse or take (NaN, infinities, huge and tiny
numbers, negative ones, text, booleans, nulls, arrays, tables), deleted or duplicated,
or with a line dropped or repeated.

A reader under test takes each mutation and either returns a valid object or raises its
own error type; anything else it raises fails the test.
"""

from __future__ import annotations

import re

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
"""Kept small: each reader meets 60 mutations per run (CI time)."""

_TOKEN = re.compile(r'"[^"\n]*"|[-+]?\d[\w.+-]*|[A-Za-z_]\w*|\s+|.', re.DOTALL)
REPLACEMENTS = (
    "nan", "-nan", "inf", "-inf", "NaN", "Infinity", "-1", "0", "-0.0", "1e308", "-1e308",
    "5e-324", "1e999", "99999999999999999999999", "true", "false", "null", '"x"', '""', "[]",
    "[1, 2]", "[[1, 2]]", "{}", "{ a = 1 }", '{"a": 1}', "", ",", "=", "[", "]", "\n",
)  # fmt: skip


_NUMBER = st.from_regex(r"-?[0-9]{1,4}(\.[0-9]{1,3})?", fullmatch=True)


@st.composite
def mutated(draw: st.DrawFn, text: str) -> str:
    """``text`` with one to four of its tokens (not its blanks) or lines changed."""
    tokens = _TOKEN.findall(text)
    for _ in range(draw(st.integers(1, 4))):
        how = draw(st.sampled_from(["replace", "replace", "delete", "repeat", "line"]))
        if how == "line":
            lines = "".join(tokens).splitlines(keepends=True)
            if lines:
                i = draw(st.integers(0, len(lines) - 1))
                lines[i : i + 1] = draw(st.sampled_from([[], [lines[i], lines[i]]]))
            tokens = _TOKEN.findall("".join(lines))
            continue
        solid = [i for i, token in enumerate(tokens) if not token.isspace()]
        if not solid:
            break
        i = draw(st.sampled_from(solid))
        if how == "replace":
            tokens[i] = draw(st.sampled_from(REPLACEMENTS) | _NUMBER)
        elif how == "delete":
            del tokens[i]
        else:
            tokens.insert(i, tokens[i])
    return "".join(tokens)
