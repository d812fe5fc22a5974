"""Drivers of the Eigen C++ variant of a controlled step (``<p>_step_eigen.hpp``, rendered by
``export.eigen.step_header``): the host parity driver and the M4F compile check.
"""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np

from export.eigen import ARM_CXX_FLAGS, CXX_FLAGS
from export.fastmath import RUNTIME_NAME
from export.network import ExportError


DRIVER = r"""// Parity driver for PFX_step_eigen.hpp (export/measure/stepeigen.py). stdin: sequences of
// (int32 n, n measured states); stdout: the self-test, then n outputs and rc per tick.
#include <cstdio>
#include "PFX_step_eigen.hpp"

int main()
{
    using namespace PFX_eigen::step;
    const float worst = self_test();
    std::fwrite(&worst, sizeof worst, 1, stdout);
    int n;
    while (std::fread(&n, sizeof n, 1, stdin) == 1) {
        Ctx ctx;
        for (int t = 0; t < n; ++t) {
            float row[kStateDim];
            if (std::fread(row, sizeof row, 1, stdin) != 1) {
                return 1;
            }
            const Eigen::Map<const StateVec> s(row);
            if (t == 0) {
                reset(ctx, s);
            }
            TargetVec y;
            const float rc = static_cast<float>(step(ctx, s, y));
            std::fwrite(y.data(), sizeof(float), kTargetDim, stdout);
            std::fwrite(&rc, sizeof rc, 1, stdout);
        }
    }
    return 0;
}
"""


def _copy(export_dir: Path, workdir: Path, p: str) -> None:
    from export.controlled import step_files

    workdir.mkdir(parents=True, exist_ok=True)
    for f in (f"{p}_eigen.hpp", f"{p}_step_eigen.hpp", RUNTIME_NAME, *step_files(p)):
        shutil.copy(export_dir / f, workdir / f)


def _run(cmd: list[str], cwd: Path, what: str) -> None:
    res = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if res.returncode != 0:
        raise ExportError(f"{what} failed: {(res.stderr or res.stdout).strip().splitlines()[0]}")


def build_driver(export_dir: Path, workdir: Path, p: str = "policy", cxx: str = "g++",
                 cc: str = "gcc") -> Path:
    """The host parity driver: the header's step (C++, assertions on) linked with the
    controller built as C99 with the export's warning flags."""
    from export.measure.target import WARNINGS

    export_dir, workdir = Path(export_dir), Path(workdir)
    _copy(export_dir, workdir, p)
    (workdir / "driver.cpp").write_text(DRIVER.replace("PFX", p))
    _run([cc, "-O2", *WARNINGS, "-c", f"{p}_ctl.c", "-o", "ctl.o"], workdir, "controller build")
    _run([cxx, *CXX_FLAGS, "driver.cpp", "ctl.o", "-o", "driver"], workdir, "Eigen step driver")
    return workdir / "driver"


def run_driver(exe: Path, sequences: np.ndarray, n_out: int) -> tuple[float, np.ndarray,
                                                                         np.ndarray]:
    """(self-test, outputs (n, ticks, n_out), rc (n, ticks)) for sequences (n, ticks, n_state),
    each from its own reset."""
    seqs = np.ascontiguousarray(sequences, dtype=np.float32)
    blob = b"".join(np.int32(len(s)).tobytes() + s.tobytes() for s in seqs)
    raw = np.frombuffer(subprocess.run([str(exe)], input=blob, capture_output=True,
                                       check=True).stdout, np.float32)
    body = raw[1:].reshape(seqs.shape[0], seqs.shape[1], n_out + 1)
    return float(raw[0]), body[..., :n_out], body[..., n_out].astype(int)


def arm_compile(export_dir: Path, workdir: Path, p: str = "policy") -> dict:
    """The header's step and self-test in one translation unit with arm-none-eabi-g++ for the
    M4F; returns its undefined symbols (the controller's functions, nothing that allocates)."""
    export_dir, workdir = Path(export_dir), Path(workdir)
    _copy(export_dir, workdir, p)
    (workdir / "use.cpp").write_text(f"""#include "{p}_step_eigen.hpp"
extern "C" int eigen_step(const float *in, float *out);
int eigen_step(const float *in, float *out)
{{
    using namespace {p}_eigen::step;
    Ctx ctx;
    TargetVec y;
    reset(ctx, StateVec::Map(in));
    const int rc = step(ctx, StateVec::Map(in), y);
    out[0] = y[0];
    return rc + (self_test() > 1e-5f);
}}
""")
    _run(["arm-none-eabi-g++", *ARM_CXX_FLAGS, "-c", "use.cpp", "-o", "use.o"], workdir,
         "arm-none-eabi-g++ build of the Eigen step")
    nm = subprocess.run(["arm-none-eabi-nm", "-u", "use.o"], cwd=workdir, capture_output=True,
                        text=True, check=True).stdout.split()
    return {"undefined": sorted(s for s in nm if s != "U")}
