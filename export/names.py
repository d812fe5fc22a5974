"""The C prefix of an export: every generated name and file starts with it, so it must not
shadow a standard header, collide with a keyword or use a name C reserves. Light (no torch), so
the command line is checked before anything heavy is imported."""
from __future__ import annotations

import re

from export.errors import ExportError

MAX_PREFIX = 24
"""C99 guarantees 31 significant characters of an external name; the longest generated suffix
(``_self_test_tol`` and the like) must fit after the prefix"""
_C_HEADERS = {  # C99/C11 standard headers: ``<prefix>.h`` would shadow <name.h> under -I
    "assert", "complex", "ctype", "errno", "fenv", "float", "inttypes", "iso646", "limits",
    "locale", "math", "setjmp", "signal", "stdalign", "stdarg", "stdatomic", "stdbool",
    "stddef", "stdint", "stdio", "stdlib", "stdnoreturn", "string", "tgmath", "threads",
    "time", "uchar", "wchar", "wctype"}
_CXX_HEADERS = {  # C++ headers the Eigen variant or a user's code may include
    "algorithm", "array", "atomic", "bitset", "cassert", "cfloat", "chrono", "climits",
    "cmath", "complex", "cstddef", "cstdint", "cstdio", "cstdlib", "cstring", "deque",
    "exception", "functional", "iomanip", "ios", "iosfwd", "iostream", "istream", "iterator",
    "limits", "list", "map", "memory", "new", "numeric", "ostream", "queue", "random",
    "ratio", "set", "sstream", "stack", "stdexcept", "streambuf", "string", "thread",
    "tuple", "type_traits", "typeinfo", "unordered_map", "unordered_set", "utility",
    "valarray", "vector", "eigen"}
_KEYWORDS = {  # C99 and C++ keywords
    "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else",
    "enum", "extern", "float", "for", "goto", "if", "inline", "int", "long", "register",
    "restrict", "return", "short", "signed", "sizeof", "static", "struct", "switch",
    "typedef", "union", "unsigned", "void", "volatile", "while", "bool", "class", "delete",
    "friend", "namespace", "new", "operator", "private", "protected", "public", "template",
    "this", "throw", "try", "catch", "typename", "using", "virtual", "true", "false"}


def check_prefix(prefix: str) -> str:
    """The C prefix of every generated name and file, or ExportError saying why not."""
    if not re.fullmatch(r"[a-z][a-z0-9_]*", prefix or ""):
        raise ExportError(f"--prefix {prefix!r}: must be a lower-case C identifier starting with "
                          f"a letter (a leading underscore is reserved in C)")
    if "__" in prefix or prefix.endswith("_"):
        raise ExportError(f"--prefix {prefix!r}: no double or trailing underscore (reserved "
                          f"in C++ once the generated suffixes are appended)")
    if len(prefix) > MAX_PREFIX:
        raise ExportError(f"--prefix {prefix!r}: longer than {MAX_PREFIX} characters")
    for names, what in ((_C_HEADERS, "a C standard header"), (_CXX_HEADERS, "a C++ header"),
                        (_KEYWORDS, "a C/C++ keyword")):
        if prefix in names or (prefix.endswith(("_vectors", "_eigen"))
                               and prefix.rsplit("_", 1)[0] in names):
            raise ExportError(f"--prefix {prefix!r}: the name of {what}; the generated "
                              f"{prefix}.h would shadow or clash with it")
    if re.match(r"(str|mem|wcs|is|to)[a-z]", prefix):
        raise ExportError(f"--prefix {prefix!r}: C reserves external names starting with "
                          f"str, mem, wcs, is or to and a lower-case letter for the library")
    return prefix
