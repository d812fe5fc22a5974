"""The drop-in C library around an export: ``CMakeLists.txt`` and ``README.md`` beside the
generated files, so that a firmware project (CMake, or an IDE that is given the same two
files and flags) needs nothing from this repository.

The CMake file builds one static library target, ``<prefix>``, from ``<prefix>.c`` with C99
and the include directory public; it stops at configure time when the compiler flags (or the
directory's compile options, from ``add_compile_options`` before ``add_subdirectory``) ask for
-ffast-math, -Ofast or one of the unsafe-math flags (the headers also refuse the macros those
flags define with ``#error``, for every other build system and for per-target flags:
``export.stages.FAST_MATH_GUARD`` says which compiler defines what).
"""
from __future__ import annotations

from common import templates
from export import cgen
from export.network import Network

UNSAFE_MATH_FLAGS = ("-ffast-math", "-Ofast", "-ffinite-math-only", "-funsafe-math-optimizations",
                     "-fassociative-math", "-freciprocal-math", "-fno-signed-zeros",
                     "-fno-honor-nans", "-fno-honor-infinities")
"""refused at configure time; none is a substring of its -fno-/-f opposite"""
FAST_MATH_RE = "|".join(UNSAFE_MATH_FLAGS)


def cmake_lists(p: str, uses_libm: bool, banner: cgen.Banner,
                sources: list[str] | None = None) -> str:
    """``sources``: the .c files of the library (default ``<p>.c``; a system with its own
    controller adds the controller's and the chaining step's)."""
    text = banner.text("CMakeLists.txt").replace("/*\n", "").replace(" */\n", "")
    comment = "".join(f"#{line[2:]}\n" for line in text.splitlines())
    libm = f"target_link_libraries({p} PUBLIC m)\n" if uses_libm else ""
    return templates.render("export/CMakeLists.txt.in", comment=comment, p=p,
                            fast_math_re=FAST_MATH_RE,
                            sources=" ".join(sources or [f"{p}.c"]), libm=libm)


CORTEX_M = {"cortex-m4f": ("Cortex-M4F (STM32F4, nRF52, ...: single-precision FPU, hard float)",
                         "-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard"),
            "cortex-m0plus": ("Cortex-M0+ (STM32G0, RP2040, SAMD21, ...: no FPU, soft float)",
                              "-mcpu=cortex-m0plus -mthumb -mfloat-abi=soft")}
"""the toolchain files written beside the library: name -> (the part, its compiler flags)"""


def toolchain_name(cpu: str) -> str:
    return f"toolchain-{cpu}.cmake"


def toolchain_file(cpu: str) -> str:
    """A CMake toolchain file for arm-none-eabi-gcc (from PATH) on one Cortex-M core."""
    part, flags = CORTEX_M[cpu]
    return templates.render("export/toolchain.cmake.in", part=part, flags=flags)


def toolchain_files() -> dict[str, str]:
    """Every Cortex-M toolchain file, by file name."""
    return {toolchain_name(cpu): toolchain_file(cpu) for cpu in CORTEX_M}


def readme(net: Network, full: cgen.FullPolicy | None, opt: cgen.Options,
           banner: cgen.Banner) -> str:
    p, P = opt.prefix, opt.prefix.upper()
    stages = []
    if net.input_stage is not None:
        stages.append(f"- input stage: {net.input_stage.what}, folded in: feed raw observations.")
    if net.output_stage is not None:
        stages.append(f"- output stage: {net.output_stage.what}, applied in `{p}_infer`.")
    if full is not None:
        call = templates.render("export/README_call_system.md.in", p=p, P=P,
                                state_names=", ".join(full.system.state_names))
    else:
        call = templates.render("export/README_call_bare.md.in", p=p, P=P, n_in=net.n_in,
                                n_out=net.n_out)
    libm = ("; link libm (`-lm`)" if opt.math == "libm"
            else "; no libm needed (`--math fast`)")
    no_stages = ("- no normalisation or action bounds stages: the input is the network's input "
                 "as trained.")
    return templates.render(
        "export/README.md.in", p=p, P=P, source=banner.name, checkpoint=banner.checkpoint,
        sha256_head=banner.checkpoint_sha256[:16], toolchain_m4f=toolchain_name("cortex-m4f"),
        toolchain_m0plus=toolchain_name("cortex-m0plus"), libm=libm, call=call,
        stages="\n".join(stages) if stages else no_stages)


def step_section(p: str, system_name: str, group: str, n_ticks: int | None) -> str:
    """The README's part about the step API (``export.step``), appended to it: ``n_ticks``, the
    stored ticks of a system with its own controller (export.controlled); None for the trivial
    controller of ``<p>.c``."""
    P = p.upper()
    if n_ticks is None:
        what = f"""`{p}_step.h/.c` give this export the step API every export of a system has (the
same names for every plant, what a firmware calls): here over `{p}_step` of `{p}.c`, whose
controller is the trivial one (wrap, scale, augment, clip). Build `{p}.c` and `{p}_step.c` (the
CMake target does)."""
        boot = f"{p}_step_self_test() is {p}_self_test(): the network's vectors and the step's"
        send = "apply out (the actuator command)"
    else:
        what = f"""This system brings its own controller: `{p}_ctl.h/.c` (its pre- and post-processing: state
machine, observation, augmentations, filter, outputs) and `{p}_step.h/.c`, which chain it
around `{p}_infer`; `{p}_step_vectors.h` holds the step's self-test. Build all three `.c` files
(the CMake target does). `{p}_step_eigen.hpp` is the same step with the network on Eigen
(C++17, `{p}_eigen.hpp`; the controller is the same C, link `{p}_ctl.c`)."""
        boot = (f"the network alone, then the whole tick: {n_ticks} stored measured states "
                f"replayed\n     * through a context of its own, against the deployable "
                f"policy's outputs")
        send = "send out (joint position targets for a legged robot)"
    return templates.render("export/README_step.md.in", p=p, P=P, system=system_name,
                            group=group, what=what, boot=boot, send=send)
