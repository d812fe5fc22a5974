"""The generated C at the standard of the project's cantools-generated codec: Doxygen on every
public function and type, upper-case prefixed macros, short lines, hex-float literals only."""
from __future__ import annotations

import re

import pytest

from export import cgen, fastmath
from tests.export.test_export_cgen import _variants

VARIANTS = dict(_variants())
C_FILES = [(v, f) for v, files in VARIANTS.items() for f in files
           if (v == "full-fast" or f != fastmath.RUNTIME_NAME)
           and f.endswith((".c", ".h", ".hpp"))]  # not the drop-in CMakeLists.txt / README.md


def code_only(text: str) -> str:
    """The text without comments and string literals (kept: line structure)."""
    def blank(m: re.Match) -> str:
        return re.sub(r"[^\n]", " ", m.group(0))
    return re.sub(r'/\*.*?\*/|//[^\n]*|"(?:\\.|[^"\\\n])*"', blank, text, flags=re.S)


def test_code_only_strips_comments_and_strings():
    assert code_only('a = 1.5f; /* 2.5 */ s("3.5");').split() == ["a", "=", "1.5f;", "s(", ");"]


@pytest.mark.parametrize("variant,name", C_FILES)
def test_lines_at_most_100_columns(variant, name):
    for n, line in enumerate(VARIANTS[variant][name].splitlines(), 1):
        assert len(line) <= cgen.LINE_MAX, f"{name}:{n} has {len(line)} columns"


DECIMAL_FLOAT = re.compile(r"(?<![\w.])(\d+\.\d*|\.\d+|\d+[eE][-+]?\d+)")


@pytest.mark.parametrize("variant,name", C_FILES)
def test_every_float_literal_is_hex(variant, name):
    """No decimal float literal in the code (comments may say 0.33): a hex float is the exact
    value, with no decimal-to-binary rounding left to the compiler."""
    for n, line in enumerate(code_only(VARIANTS[variant][name]).splitlines(), 1):
        m = DECIMAL_FLOAT.search(line)
        assert m is None, f"{name}:{n}: decimal literal {m.group(0)!r} in {line.strip()!r}"


def test_decimal_literal_check_would_fail():
    assert DECIMAL_FLOAT.search(code_only("x = 0.0002F*y; z = 3e38f;"))
    assert not DECIMAL_FLOAT.search(code_only("x = 0x1.a36e2ep-13f*y; /* 0.0002 */"))


@pytest.mark.parametrize("variant,name", C_FILES)
def test_macros_upper_case_with_prefix(variant, name):
    """Every macro is upper-case and carries its file's prefix: TP_ in the runtime, the export
    prefix in the model files (no policy_MADD beside POLICY_VLDM)."""
    prefix = "TP_" if name == fastmath.RUNTIME_NAME else name.split("_")[0].split(".")[0].upper()
    for macro in re.findall(r"^\s*#\s*define\s+(\w+)", VARIANTS[variant][name], re.M):
        assert macro == macro.upper(), f"{name}: macro {macro} is not upper-case"
        assert macro.startswith((prefix, "TINYPOLICY_")), f"{name}: {macro} lacks {prefix}"


PROTOTYPE = re.compile(r"^(?:static inline )?(?:const )?\w+[\s*]+(\w+)\(([^;{)]*)\)\s*[;{]", re.M)


def _doc_before(text: str, pos: int) -> str | None:
    """The /** ... */ block that ends right before ``pos`` (blank space between), or None."""
    head = text[:pos].rstrip()
    if not head.endswith("*/"):
        return None
    start = head.rfind("/**")
    return head[start:] if start >= 0 and "*/" not in head[start:-2] else None


def _documented(text: str, what: str) -> list[str]:
    """What is missing from the Doxygen of each public function in ``text``."""
    missing = []
    for m in PROTOTYPE.finditer(text):
        name, params = m.group(1), m.group(2)
        doc = _doc_before(text, m.start())
        if doc is None or "@brief" not in doc:
            missing.append(f"{what}: {name} has no /** @brief */")
            continue
        for p in params.split(","):
            pname = re.findall(r"(\w+)\s*(?:\[[^\]]*\])?\s*$", p.strip())
            if pname and pname[0] != "void" and not re.search(rf"@param \S*\b{pname[0]}\b", doc):
                missing.append(f"{what}: {name} lacks @param {pname[0]}")
        if not m.group(0).startswith(("void", "static inline void")) and "@return" not in doc:
            missing.append(f"{what}: {name} lacks @return")
    return missing


@pytest.mark.parametrize("variant", ["full-fast", "bare-relu"])
def test_public_header_is_documented(variant):
    """Every function declared in policy.h, and every type, has Doxygen: @brief, a @param per
    parameter and @return; so has every function of the runtime."""
    files = VARIANTS[variant]
    header = files["policy.h"]
    assert len(PROTOTYPE.findall(header)) >= 2
    missing = _documented(header, "policy.h") + _documented(files[fastmath.RUNTIME_NAME],
                                                            fastmath.RUNTIME_NAME)
    for m in re.finditer(r"^typedef", header, re.M):
        if _doc_before(header, m.start()) is None:
            missing.append(f"policy.h: typedef at {m.start()} has no /** @brief */")
    assert not missing, "\n".join(missing)


def test_doxygen_check_would_fail():
    bad = "/** @brief f */\nint f(int a, int b);\n/* plain */\nvoid g(void);\n"
    assert _documented(bad, "x") == ["x: f lacks @param a", "x: f lacks @param b", "x: f lacks "
                                     "@return", "x: g has no /** @brief */"]
