"""The export as a drop-in C library: tests/export/cmake/ (a consumer project) builds the
exported folder with cmake as its README says and runs the boot self-test; -ffast-math is
refused with the reason, at configure time and, where the flag bypasses the check, at compile
time through the headers' #error."""
from __future__ import annotations

import re
import shlex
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


def test_a_build_that_assumes_no_nans_fails_its_self_test(export_dir, tmp_path):
    """clang's -fno-honor-nans defines no macro, so the headers cannot refuse it; it folds the
    NaN input check away (a NaN input returned OK and a NaN output, the self-test read 4.8e-7).
    The self-test probes a NaN through the same check and reports the failure value."""
    if shutil.which("clang") is None:
        pytest.skip("clang not installed")
    exe = tmp_path / "boot_check"
    subprocess.run(["clang", "-std=c99", "-O2", "-fno-honor-nans", f"-I{export_dir}",
                    str(export_dir / "policy.c"), str(CONSUMER / "boot_check.c"), "-lm", "-o",
                    str(exe)], check=True, capture_output=True)
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert run.returncode != 0 and run.stdout.startswith("self-test 3e+38"), run.stdout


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


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                    reason="arm-none-eabi-gcc not installed (Debian: gcc-arm-none-eabi)")
@pytest.mark.parametrize("cpu,arch", [("cortex-m4f", "v7E-M"), ("cortex-m0plus", "v6S-M")])
def test_the_readme_recipe_cross_builds_from_outside_the_source_tree(export_dir, tmp_path, cpu,
                                                                       arch):
    """Issue 20 item 13: the README's add_subdirectory line and its two-line recipe, with the
    export's own toolchain file, build the library for the Cortex-M part from a project whose
    source tree does not hold the export folder."""
    readme = (export_dir / "README.md").read_text()
    sub = re.search(r"`(add_subdirectory\(path/to/this/folder \w+\))`", readme)
    recipe = re.search(r"```sh\n(cmake -S [^\n]*)\n(cmake --build [^\n]*)\n```", readme)
    assert sub and recipe, "the README has no add_subdirectory(DIR BINARY_DIR) or no recipe"
    app = tmp_path / "app"
    app.mkdir()
    (app / "CMakeLists.txt").write_text(
        "cmake_minimum_required(VERSION 3.13)\nproject(app LANGUAGES C)\n"
        + sub.group(1).replace("path/to/this/folder", str(export_dir)) + "\n"
        "add_library(app STATIC app.c)\ntarget_link_libraries(app PRIVATE policy)\n")
    (app / "app.c").write_text('#include "policy.h"\nfloat boot(void);\n'
                               "float boot(void) { return policy_self_test(); }\n")
    for line in recipe.groups():
        line = line.replace("path/to/this/folder", str(export_dir)).replace("cortex-m4f", cpu)
        res = subprocess.run(shlex.split(line), cwd=app, capture_output=True, text=True,
                             timeout=300)
        assert res.returncode == 0, res.stdout[-1500:] + res.stderr[-1500:]
    attrs = subprocess.run(["arm-none-eabi-readelf", "-A", str(app / "build/policy/libpolicy.a")],
                           capture_output=True, text=True).stdout
    assert f"Tag_CPU_arch: {arch}" in attrs, attrs
    assert ("Tag_ABI_VFP_args: VFP registers" in attrs) == (cpu == "cortex-m4f"), attrs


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
