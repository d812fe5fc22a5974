"""The export as a drop-in C library: tests/export/cmake/ (a consumer project) builds the
exported folder with cmake as its README says and runs the boot self-test; -ffast-math is
refused with the reason, at configure time and, where the flag bypasses the check, at compile
time through the headers' #error."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

CONSUMER = Path(__file__).with_name("cmake")
pytestmark = pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake not installed")


@pytest.fixture(scope="module")
def export_dir(run_dir, tmp_path_factory):
    from export.pipeline import export
    from export.sources import load_run

    return export(load_run(run_dir), tmp_path_factory.mktemp("dropin") / "policy",
                  cost=False).out_dir


def _cmake(build: Path, export_dir: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(["cmake", "-S", str(CONSUMER), "-B", str(build),
                           f"-DPOLICY_DIR={export_dir}", *extra],
                          capture_output=True, text=True, timeout=300)


def _build(build: Path) -> subprocess.CompletedProcess:
    return subprocess.run(["cmake", "--build", str(build)], capture_output=True, text=True,
                          timeout=300)


def test_cmake_builds_and_self_test_passes(export_dir, tmp_path):
    assert (export_dir / "CMakeLists.txt").is_file() and (export_dir / "README.md").is_file()
    assert _cmake(tmp_path, export_dir, "-DCMAKE_C_FLAGS=-Wall -Wextra -Werror").returncode == 0
    res = _build(tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr
    run = subprocess.run([str(tmp_path / "boot_check")], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 0, run.stdout
    assert "nan-rc -1" in run.stdout and "step command0" in run.stdout


def test_fast_math_refused_at_configure(export_dir, tmp_path):
    res = _cmake(tmp_path, export_dir, "-DCMAKE_C_FLAGS=-O2 -ffast-math")
    assert res.returncode != 0 and "IEEE float semantics" in res.stderr


def test_fast_math_fails_at_compile_time(export_dir, tmp_path):
    """A per-target -ffast-math (past the configure check), and a plain cc build: #error."""
    assert _cmake(tmp_path, export_dir, "-DFORCE_FAST_MATH=ON").returncode == 0
    res = _build(tmp_path)
    assert res.returncode != 0 and "built with -ffast-math" in res.stdout + res.stderr
    cc = subprocess.run(["cc", "-std=c99", "-O2", "-ffast-math", "-c", "policy.c", "-o",
                         str(tmp_path / "p.o")], cwd=export_dir, capture_output=True, text=True)
    assert cc.returncode != 0 and "needs IEEE float semantics" in cc.stderr


HEADER_REFUSES = {
    "gcc": ["-ffast-math", "-Ofast", "-ffinite-math-only", "-funsafe-math-optimizations",
            "-freciprocal-math", "-fno-signed-zeros",
            "-fassociative-math -fno-signed-zeros -fno-trapping-math"],
    "arm-none-eabi-gcc": ["-ffast-math", "-Ofast", "-ffinite-math-only",
                          "-funsafe-math-optimizations", "-freciprocal-math", "-fno-signed-zeros",
                          "-fassociative-math -fno-signed-zeros -fno-trapping-math"],
    "clang": ["-ffast-math", "-Ofast", "-ffinite-math-only"],
}
"""the flags each compiler reveals by a macro (gcc -dM -E; export.stages.FAST_MATH_GUARD)"""
ARCH = {"arm-none-eabi-gcc": ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16",
                              "-mfloat-abi=hard"]}


@pytest.mark.parametrize("cc", sorted(HEADER_REFUSES))
def test_unsafe_math_flags_fail_at_compile_time(export_dir, tmp_path, cc):
    """Issue 20 item 10: every unsafe-math flag the compiler reveals by a macro stops a plain
    build of policy.c with the headers' #error, -ffinite-math-only included (it used to compile,
    and a NaN input returned OK)."""
    if shutil.which(cc) is None:
        pytest.skip(f"{cc} not installed")
    for flags in HEADER_REFUSES[cc]:
        res = subprocess.run([cc, *ARCH.get(cc, []), "-std=c99", "-O2", *flags.split(), "-c",
                              "policy.c", "-o", str(tmp_path / "p.o")], cwd=export_dir,
                             capture_output=True, text=True)
        assert res.returncode != 0 and "#error" in res.stderr, (cc, flags, res.stderr[-300:])
        assert "needs IEEE float semantics" in res.stderr, (cc, flags)
    plain = subprocess.run([cc, *ARCH.get(cc, []), "-std=c99", "-O2", "-fno-math-errno",
                            "-fno-trapping-math", "-c", "policy.c", "-o", str(tmp_path / "p.o")],
                           cwd=export_dir, capture_output=True, text=True)
    assert plain.returncode == 0, plain.stderr  # the harmless ones pass


@pytest.mark.parametrize("flag", ["-ffinite-math-only", "-funsafe-math-optimizations",
                                  "-fassociative-math", "-freciprocal-math", "-fno-signed-zeros",
                                  "-fno-honor-nans", "-fno-honor-infinities"])
def test_unsafe_math_flags_refused_at_configure(export_dir, tmp_path, flag):
    """Each unsafe-math flag, in CMAKE_C_FLAGS or by add_compile_options before
    add_subdirectory, stops the configure with the reason: the route that also catches what
    clang defines no macro for (-fno-honor-* are clang's: gcc refuses them itself)."""
    compiler = []
    if "honor" in flag:
        if shutil.which("clang") is None:
            pytest.skip("clang not installed")
        compiler = ["-DCMAKE_C_COMPILER=clang"]
    res = _cmake(tmp_path / "flags", export_dir, f"-DCMAKE_C_FLAGS=-O2 {flag}", *compiler)
    assert res.returncode != 0 and "IEEE float semantics" in res.stderr, res.stderr[-500:]
    res = _cmake(tmp_path / "dir", export_dir, f"-DDIRECTORY_OPTIONS={flag}", *compiler)
    assert res.returncode != 0 and "IEEE float semantics" in res.stderr, res.stderr[-500:]


def test_controlled_system_library_builds(tmp_path):
    """A system with its own controller (the quadruped): its controller and chaining step are
    sources of the same library, which builds and self-tests."""
    import torch
    from torch import nn

    from export.pipeline import export
    from export.sources import load_torch_module

    torch.manual_seed(0)
    torch.save(nn.Sequential(nn.Linear(85, 16), nn.ELU(), nn.Linear(16, 12)), tmp_path / "q.pt")
    out = export(load_torch_module(tmp_path / "q.pt"), tmp_path / "q", cost=False,
                 system="quadruped", augmentation_group="none").out_dir
    assert "policy.c policy_ctl.c policy_step.c" in (out / "CMakeLists.txt").read_text()
    assert _cmake(tmp_path / "b", out, "-DCMAKE_C_FLAGS=-Wall -Wextra -Werror").returncode == 0
    res = _build(tmp_path / "b")
    assert res.returncode == 0, res.stdout + res.stderr
    run = subprocess.run([str(tmp_path / "b" / "boot_check")], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 0, run.stdout
