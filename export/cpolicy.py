"""The generated C in-process through ctypes, for tests, the parity bench and the SIL harness.

``CPolicy.build(export_dir)`` compiles ``policy.c`` (with the same warning flags as every other
build) plus a small batch/timing shim into a shared library under ``build/cpolicy/<hash>/``,
cached by the hash of the sources and the compiler command. ``step`` has exactly the semantics
of ``policy_step``: raw state in, clipped command out, the context's previous action updated.
"""
from __future__ import annotations

import ctypes
import hashlib
import json
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from export.cgen import c_files
from export.network import ExportError
from export.target import WARNINGS

REPO = Path(__file__).resolve().parents[1]
CACHE = REPO / "build" / "cpolicy"
HOST_CC = os.environ.get("CC", "cc")

SHIM = r"""/* Batch and timing helpers around the generated policy (export/cpolicy.py). */
#define _POSIX_C_SOURCE 199309L
#include <time.h>
#include "PFX.h"

void cpolicy_infer_batch(const float *in, float *out, int *rc, unsigned int n)
{
    unsigned int i;
    for (i = 0u; i < n; ++i) {
        rc[i] = PFX_infer(in + i * PFXU_IN_DIM, out + i * PFXU_OUT_DIM);
    }
}
"""

SHIM_FULL = r"""
void cpolicy_act_batch(const float *state, const float *prev, float *action, int *rc,
                       unsigned int n)
{
    unsigned int i;
    for (i = 0u; i < n; ++i) {
        rc[i] = PFX_act(state + i * PFXU_STATE_DIM, prev + i * PFXU_OUT_DIM,
                        action + i * PFXU_OUT_DIM);
    }
}

/* Seconds per control step (PFX_step) over n steps cycling through m states. */
double cpolicy_time_step(const float *state, unsigned int m, unsigned int n)
{
    struct timespec t0, t1;
    PFX_ctx_t ctx;
    float command[PFXU_OUT_DIM];
    volatile float sink = 0.0f;
    unsigned int i;
    PFX_init(&ctx);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (i = 0u; i < n; ++i) {
        (void)PFX_step(&ctx, state + (i % m) * PFXU_STATE_DIM, command);
        sink += command[0];
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    (void)sink;
    return ((double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec)) / n;
}
"""

_F = ctypes.POINTER(ctypes.c_float)
_I = ctypes.POINTER(ctypes.c_int)


def _fp(a: np.ndarray):
    return a.ctypes.data_as(_F)


def cached_library(export_dir: Path, files: dict[str, bytes], shim: str, cmd: list[str],
                   units: list[str], lib_name: str, cache: Path) -> Path:
    """Build ``units`` + the ctypes ``shim`` of an export into a shared library, once per content:
    the cache key is every source, the shim and the command, so a re-export rebuilds. The
    library appears whole (built in a temporary folder, then renamed)."""
    key = hashlib.sha256(b"\0".join([*files.values(), shim.encode(), " ".join(cmd).encode()]))
    out = cache / key.hexdigest()[:16]
    lib_path = out / lib_name
    if not lib_path.is_file():
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=out.parent))
        for name, text in files.items():
            (tmp / name).write_bytes(text)
        (tmp / "shim.c").write_text(shim)
        res = subprocess.run(cmd + [*units, "shim.c", "-o", lib_name, "-lm"], cwd=tmp,
                             capture_output=True, text=True)
        if res.returncode != 0:
            raise ExportError(f"host build of {export_dir} failed: "
                              f"{(res.stderr or res.stdout).strip().splitlines()[0]}")
        try:
            os.replace(tmp, out)
        except OSError:  # another process built it first
            pass
    return lib_path


class CPolicy:
    """One loaded build of an export directory; ``step``/``reset`` hold one controller's state."""

    def __init__(self, lib: ctypes.CDLL, manifest: dict, sizes: dict[str, int]):
        self.lib, self.manifest = lib, manifest
        self.prefix = manifest["prefix"]
        self.full = bool(manifest["full_policy"])
        self.n_in, self.n_out = sizes["in"], sizes["out"]
        self.n_state = sizes.get("state", 0)
        p = self.prefix
        self._infer = getattr(lib, f"{p}_infer")
        self._infer.argtypes, self._infer.restype = [_F, _F], ctypes.c_int
        self._self_test = getattr(lib, f"{p}_self_test")
        self._self_test.argtypes, self._self_test.restype = [], ctypes.c_float
        lib.cpolicy_infer_batch.argtypes = [_F, _F, _I, ctypes.c_uint]
        if self.full:
            # policy_ctx_t is exactly float prev_action[OUT_DIM]
            self._ctx = (ctypes.c_float * self.n_out)()
            self._step = getattr(lib, f"{p}_step")
            self._step.argtypes, self._step.restype = [ctypes.c_void_p, _F, _F], ctypes.c_int
            self._init = getattr(lib, f"{p}_init")
            self._init.argtypes = [ctypes.c_void_p]
            lib.cpolicy_act_batch.argtypes = [_F, _F, _F, _I, ctypes.c_uint]
            lib.cpolicy_time_step.argtypes = [_F, ctypes.c_uint, ctypes.c_uint]
            lib.cpolicy_time_step.restype = ctypes.c_double
            self.reset()

    # -- building ----------------------------------------------------------------------------
    @classmethod
    def build(cls, export_dir: Path, cc: str = HOST_CC, opt: str = "-O2",
              defines: tuple[str, ...] = ()) -> "CPolicy":
        """``defines``: -D flags for policy.c, e.g. TP_FUSED_MADD (an FMA target's math)."""
        export_dir = Path(export_dir)
        try:
            manifest = json.loads((export_dir / "export.json").read_text())
        except (OSError, json.JSONDecodeError):
            raise ExportError(f"{export_dir}: not an export directory (no export.json)") from None
        p = manifest["prefix"]
        shim = SHIM + (SHIM_FULL if manifest["full_policy"] else "")
        shim = shim.replace("PFXU_", p.upper() + "_").replace("PFX", p)
        names = c_files(p)
        sources = [(export_dir / f).read_bytes() for f in names]
        cmd = [cc, opt, "-fPIC", "-shared", *WARNINGS, *(f"-D{d}" for d in defines)]
        lib_path = cached_library(export_dir, dict(zip(names, sources)), shim, cmd, [f"{p}.c"],
                                  f"lib{p}.so", CACHE)
        sizes = {"in": manifest["sizes"][0], "out": manifest["sizes"][-1]}
        if manifest["full_policy"]:
            sizes["state"] = _state_dim(export_dir / f"{p}.h", p)
        return cls(ctypes.CDLL(str(lib_path)), manifest, sizes)

    # -- policy_step semantics ---------------------------------------------------------------
    def reset(self) -> None:
        """policy_init: previous action = 0."""
        self._init(ctypes.byref(self._ctx))

    @property
    def prev_action(self) -> np.ndarray:
        return np.array(self._ctx[:], dtype=np.float32)

    def step(self, state) -> tuple[int, np.ndarray]:
        """(rc, command) of one policy_step on raw state (n_state,)."""
        s = np.ascontiguousarray(state, dtype=np.float32).reshape(self.n_state)
        cmd = np.zeros(self.n_out, np.float32)
        rc = self._step(ctypes.byref(self._ctx), _fp(s), _fp(cmd))
        return int(rc), cmd

    # -- stateless, batched ------------------------------------------------------------------
    def act(self, state, prev_action) -> tuple[np.ndarray, np.ndarray]:
        """(rc (N,), action (N, n_out)) of policy_act for each row."""
        s = np.ascontiguousarray(state, dtype=np.float32).reshape(-1, self.n_state)
        p = np.ascontiguousarray(prev_action, dtype=np.float32).reshape(len(s), self.n_out)
        a = np.zeros((len(s), self.n_out), np.float32)
        rc = np.zeros(len(s), np.intc)
        self.lib.cpolicy_act_batch(_fp(s), _fp(p), _fp(a), rc.ctypes.data_as(_I), len(s))
        return rc, a

    def infer(self, x) -> tuple[np.ndarray, np.ndarray]:
        """(rc (N,), out (N, n_out)) of policy_infer for each row of x."""
        x = np.ascontiguousarray(x, dtype=np.float32).reshape(-1, self.n_in)
        y = np.zeros((len(x), self.n_out), np.float32)
        rc = np.zeros(len(x), np.intc)
        self.lib.cpolicy_infer_batch(_fp(x), _fp(y), rc.ctypes.data_as(_I), len(x))
        return rc, y

    def self_test(self) -> float:
        return float(self._self_test())

    def seconds_per_step(self, states: np.ndarray, n: int) -> float:
        """Host latency of policy_step measured by a compiled C loop (no ctypes per call)."""
        s = np.ascontiguousarray(states, dtype=np.float32)
        return float(self.lib.cpolicy_time_step(_fp(s), len(s), n))


def _state_dim(header: Path, prefix: str) -> int:
    import re

    m = re.search(rf"#define {prefix.upper()}_STATE_DIM (\d+)u", header.read_text())
    return int(m.group(1))
