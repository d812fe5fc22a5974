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
    return f"""{comment}# A static library: add_subdirectory(<this folder> {p}) and
# target_link_libraries(app {p}).
cmake_minimum_required(VERSION 3.13)
project({p} LANGUAGES C)

get_directory_property(COMPILE_OPTIONS_OF_DIRECTORY COMPILE_OPTIONS)
foreach(flags IN ITEMS CMAKE_C_FLAGS CMAKE_C_FLAGS_RELEASE CMAKE_C_FLAGS_RELWITHDEBINFO
                       CMAKE_C_FLAGS_MINSIZEREL CMAKE_C_FLAGS_DEBUG COMPILE_OPTIONS_OF_DIRECTORY)
  if("${{${{flags}}}}" MATCHES "{FAST_MATH_RE}")
    message(FATAL_ERROR "{p}: ${{flags}} has -ffast-math or a flag like it: the policy needs "
      "IEEE float semantics (its NaN/Inf input checks and clip are folded away under it, so a "
      "NaN input would return OK with a NaN output). Remove it for this library.")
  endif()
endforeach()

add_library({p} STATIC {" ".join(sources or [f"{p}.c"])})
target_include_directories({p} PUBLIC ${{CMAKE_CURRENT_SOURCE_DIR}})
set_target_properties({p} PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
# Contracting a*b+c into one fused multiply-add changes the last bits: the self-test tolerance
# (1e-5) covers it, the checks in {p}.c do not depend on it. No other flag is needed.
{libm}"""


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
    return f"""# CMake toolchain file: {part}, with arm-none-eabi-gcc from PATH.
#   cmake -S <your project> -B build -DCMAKE_TOOLCHAIN_FILE=<this file> && cmake --build build
# Written by tinypolicy export, the same in every export.
set(CMAKE_SYSTEM_NAME Generic)
set(CMAKE_SYSTEM_PROCESSOR arm)
set(CMAKE_C_COMPILER arm-none-eabi-gcc)
set(CMAKE_CXX_COMPILER arm-none-eabi-g++)
set(CMAKE_ASM_COMPILER arm-none-eabi-gcc)
# configure-time test programs are not linked: a bare-metal link needs your startup code and
# linker script
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY)
set(CMAKE_C_FLAGS_INIT "{flags}")
set(CMAKE_CXX_FLAGS_INIT "{flags}")
set(CMAKE_ASM_FLAGS_INIT "{flags}")
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE ONLY)
"""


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
        s = full.system
        call = f"""```c
#include "{p}.h"

static {p}_ctx_t ctx;

void controller_boot(void)
{{
    if (!({p}_self_test() < {P}_SELF_TEST_TOL)) {{
        /* wrong build (e.g. -ffast-math slipped through) or corrupted flash: do not run */
    }}
    {p}_init(&ctx);
}}

void controller_tick(const float state[{P}_STATE_DIM]) /* {", ".join(s.state_names)}, SI */
{{
    float command[{P}_OUT_DIM];
    if ({p}_step(&ctx, state, command) != {P}_OK) {{
        /* command is 0: count the fault, apply 0 */
    }}
    /* apply command */
}}
```"""
    else:
        call = f"""```c
#include "{p}.h"

/* at boot */
if (!({p}_self_test() < {P}_SELF_TEST_TOL)) {{ /* do not run the policy */ }}

/* each step: in = the network input ({net.n_in} floats), out = the action ({net.n_out}) */
float in[{P}_IN_DIM], out[{P}_OUT_DIM];
int rc = {p}_infer(in, out); /* out is 0 unless rc == {P}_OK */
```"""
    libm = ("; link libm (`-lm`)" if opt.math == "libm"
            else "; no libm needed (`--math fast`)")
    return f"""# {p}: generated policy library

Generated by tinypolicy export from `{banner.name}` (checkpoint `{banner.checkpoint}`, sha256
`{banner.checkpoint_sha256[:16]}…`). Do not edit; re-export instead.

Files: `{p}.h` (the API), `{p}.c` and `{p}_vectors.h` (weights and self-test vectors; C99, no
heap, no recursion, no mutable globals), `tinypolicy_runtime.h` (the shared math and checks),
`{p}_eigen.hpp` (the same policy in C++17/Eigen, optional), `CMakeLists.txt` (static library
target `{p}`), `toolchain-*.cmake` (CMake toolchain files for arm-none-eabi-gcc).

## Build

CMake: `add_subdirectory(path/to/this/folder {p})` then `target_link_libraries(app {p})` (the
second argument names the library's build folder, so this folder may lie outside your source
tree). A Cortex-M build of your project with arm-none-eabi-gcc, from its folder:

```sh
cmake -S . -B build -DCMAKE_TOOLCHAIN_FILE=path/to/this/folder/{toolchain_name("cortex-m4f")}
cmake --build build
```

(`{toolchain_name("cortex-m0plus")}` for a Cortex-M0+; your project brings its startup code and
linker script.) Other build systems: compile `{p}.c` as C99 with this folder on the include path. Never with
`-ffast-math`/`-Ofast` or the unsafe-math flags (`-ffinite-math-only`,
`-funsafe-math-optimizations`, `-fassociative-math`, `-freciprocal-math`, `-fno-signed-zeros`): the
headers stop the build with `#error` where the compiler says so by a macro, and the CMake file
at configure time (the NaN/Inf checks and the clip need IEEE semantics){libm}.

## Call it

{call}

{chr(10).join(stages) if stages else "- no normalisation or action bounds stages: the input is the network's input as trained."}

## Return codes

| code | meaning | output |
|---|---|---|
| `{P}_OK` (0) | success | the action |
| `{P}_ERR_INPUT_NONFINITE` (-1) | an input is NaN or Inf | 0 |
| `{P}_ERR_OUTPUT_NONFINITE` (-2) | finite input, but the network output is not finite (overflow) | 0 |

`{p}_self_test()` replays the embedded vectors and returns the worst absolute difference
(3e38 if a vector returned an error): run it at boot and refuse to run the policy unless it is
below `{P}_SELF_TEST_TOL` (1e-5). It catches a miscompiled build (wrong float flags) and
corrupted weights.
"""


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
    return f"""
## The whole control tick: `{p}_step` ({system_name}, "{group}" augmentations)

{what}

```c
#include "{p}_step.h"

static {p}_step_ctx_t ctx;

int controller_boot(const float first_state[{P}_STEP_STATE_DIM])
{{
    /* {boot} */
    if (!({p}_step_self_test() <= {P}_SELF_TEST_TOL)) {{
        return -1; /* wrong build (e.g. -ffast-math) or corrupted flash: do not run */
    }}
    {p}_step_reset(&ctx, first_state);
    return 0;
}}

void controller_tick(const float state[{P}_STEP_STATE_DIM]) /* the measured state, SI units */
{{
    float out[{P}_STEP_OUT_DIM];
    if ({p}_step(&ctx, state, out) != {P}_OK) {{
        /* count the fault: see the return codes */
    }}
    /* {send} */
}}
```

`{p}_step_self_test()` returns the worst of the network's self-test and the step's (|out -
expected| over its stored vectors), or `{P}_SELF_TEST_FAILED` if one returned an error; it does
not touch the caller's context.
"""
