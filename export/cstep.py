"""The controlled step of an export (``export.controlled``: a system that brings its own
controller) in-process through ctypes, for the SIL: ``<p>_step_reset`` / ``<p>_step`` on a
context the caller owns, exactly as firmware would call them.

``CStep.build(export_dir)`` compiles the network, the controller and the step (with the same
warning flags as every other build) into a shared library under ``build/cstep/<hash>/``, cached
by the hash of the sources and the compiler command. The context's size comes from the C
(``sizeof``), so nothing here knows the controller's layout.
"""
from __future__ import annotations

import ctypes
import json
import re
from pathlib import Path

import numpy as np

from export.cgen import c_files
from export.controlled import step_files, step_units
from export.cpolicy import HOST_CC, REPO, cached_library
from export.network import ExportError
from export.target import WARNINGS

CACHE = REPO / "build" / "cstep"
SHIM = """/* the context's size, for the caller that owns it (export/cstep.py) */
#include "PFX_step.h"
unsigned int cstep_ctx_size(void) { return (unsigned int)sizeof(PFX_ctl_ctx_t); }
"""
_F = ctypes.POINTER(ctypes.c_float)


class CStep:
    """One loaded build; ``reset``/``step`` hold one controller's context."""

    def __init__(self, lib: ctypes.CDLL, prefix: str, n_state: int, n_out: int):
        self.lib, self.prefix, self.n_state, self.n_out = lib, prefix, n_state, n_out
        lib.cstep_ctx_size.restype = ctypes.c_uint
        self._ctx = ctypes.create_string_buffer(int(lib.cstep_ctx_size()))
        self._reset = getattr(lib, f"{prefix}_step_reset")
        self._reset.argtypes, self._reset.restype = [ctypes.c_void_p, _F], None
        self._step = getattr(lib, f"{prefix}_step")
        self._step.argtypes, self._step.restype = [ctypes.c_void_p, _F, _F], ctypes.c_int
        self._self_test = getattr(lib, f"{prefix}_step_self_test")
        self._self_test.argtypes, self._self_test.restype = [], ctypes.c_float

    @classmethod
    def build(cls, export_dir: Path, cc: str = HOST_CC, opt: str = "-O2",
              defines: tuple[str, ...] = ()) -> "CStep":
        """``defines``: -D flags, e.g. TP_FUSED_MADD (the Cortex-M4F's fused multiply-adds)."""
        export_dir = Path(export_dir)
        try:
            manifest = json.loads((export_dir / "export.json").read_text())
        except (OSError, json.JSONDecodeError):
            raise ExportError(f"{export_dir}: not an export directory (no export.json)") from None
        if not manifest.get("controller"):
            raise ExportError(f"{export_dir}: not the export of a system with its own controller "
                              "(no <prefix>_step.h)")
        p = manifest["prefix"]
        names = c_files(p) + step_files(p)
        try:
            sources = [(export_dir / f).read_bytes() for f in names]
        except OSError as exc:
            raise ExportError(f"{export_dir}: incomplete export ({exc.strerror}: "
                              f"{Path(exc.filename).name})") from None
        shim = SHIM.replace("PFX", p)
        cmd = [cc, opt, "-fPIC", "-shared", *WARNINGS, *(f"-D{d}" for d in defines)]
        lib_path = cached_library(export_dir, dict(zip(names, sources)), shim, cmd,
                                  [f"{p}.c", *step_units(p)], f"lib{p}_step.so",
                                  CACHE)
        header = (export_dir / f"{p}_ctl.h").read_text()
        dims = {k: int(v) for k, v in re.findall(rf"#define {p.upper()}_CTL_(\w+)_DIM (\d+)",
                                                 header)}
        return cls(ctypes.CDLL(str(lib_path)), p, dims["STATE"], dims["OUT"])

    def reset(self, state) -> None:
        s = np.ascontiguousarray(state, dtype=np.float32).reshape(self.n_state)
        self._reset(self._ctx, s.ctypes.data_as(_F))

    def step(self, state) -> tuple[int, np.ndarray]:
        """(rc, outputs) of one ``<p>_step`` on the measured state (n_state,)."""
        s = np.ascontiguousarray(state, dtype=np.float32).reshape(self.n_state)
        out = np.zeros(self.n_out, np.float32)
        rc = self._step(self._ctx, s.ctypes.data_as(_F), out.ctypes.data_as(_F))
        return int(rc), out

    def self_test(self) -> float:
        """``<p>_step_self_test()``: worst |out - expected| over the stored ticks."""
        return float(self._self_test())
