"""Builds of the generated C for microcontrollers, and what they cost.

For each target (Cortex-M4F, Cortex-M0+): the policy object with ``-fstack-usage`` and
``-fcallgraph-info`` (stack bound), and two minimal bare-metal firmware images linked with
newlib-nano and ``--gc-sections``: one that calls the policy once and one that does not. Their
difference is the policy module with all the math it pulls in (libm, libgcc's soft float).
The images are run under unicorn by ``export.emulate``.
"""
from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from export.network import ExportError

ARM_GCC = "arm-none-eabi-gcc"
WARNINGS = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wdouble-promotion", "-Wconversion",
            "-Werror"]
"""the flags the generated C must compile clean with, on every compiler"""


@dataclass(frozen=True)
class Target:
    name: str
    flags: tuple[str, ...]
    unicorn_cpu: str
    """unicorn.arm_const CPU model used to run it"""
    hard_float: bool


TARGETS = {
    "cortex-m4f": Target("cortex-m4f", ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16",
                                        "-mfloat-abi=hard"), "UC_CPU_ARM_CORTEX_M4", True),
    "cortex-m0plus": Target("cortex-m0plus", ("-mcpu=cortex-m0plus", "-mthumb",
                                              "-mfloat-abi=soft"), "UC_CPU_ARM_CORTEX_M0", False),
}
OPT = "-O2"

LINKER_SCRIPT = """/* Minimal image: vector table + code + constants in flash, data and bss in RAM. */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x08000000, LENGTH = 512K
    RAM (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
}
ENTRY(harness_reset)
SECTIONS
{
    .isr_vector : { KEEP(*(.isr_vector)) } > FLASH
    .text : { *(.text*) *(.rodata*) *(.glue_7*) *(.eh_frame*) } > FLASH
    .ARM.exidx : { *(.ARM.exidx*) } > FLASH
    .data : { *(.data*) } > RAM AT > FLASH
    .bss : { *(.bss*) *(COMMON) } > RAM
    _estack = ORIGIN(RAM) + LENGTH(RAM);
}
"""
FLASH_BASE, RAM_BASE, RAM_SIZE = 0x08000000, 0x20000000, 128 * 1024


def harness_source(prefix: str, full: bool) -> str:
    """A minimal firmware: reset handler that runs one control step (unless HARNESS_EMPTY)."""
    p, P = prefix, prefix.upper()
    call = (f"    {p}_init(&harness_ctx);\n"
            f"    harness_rc = {p}_step(&harness_ctx, harness_input, out);\n") if full else (
            f"    harness_rc = {p}_infer(harness_input, out);\n")
    n_in = f"{P}_STATE_DIM" if full else f"{P}_IN_DIM"
    ctx = f"static {p}_ctx_t harness_ctx;\n" if full else ""
    return f"""/* Minimal bare-metal image around the policy (export/target.py). */
#include <stdint.h>
#include "{p}.h"

extern uint32_t _estack;
void harness_reset(void);

__attribute__((section(".isr_vector"), used))
void (*const harness_vectors[2])(void) = {{(void (*)(void))&_estack, harness_reset}};

#ifndef HARNESS_EMPTY
{ctx}float harness_input[{n_in}] = {{0.1f}};
volatile float harness_out[{P}_OUT_DIM];
volatile int harness_rc;
#endif

void harness_reset(void)
{{
#ifndef HARNESS_EMPTY
    float out[{P}_OUT_DIM];
    unsigned int k;
#if defined(__ARM_FP)
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20; /* CPACR: enable the FPU */
#endif
{call}    for (k = 0u; k < {P}_OUT_DIM; ++k) {{
        harness_out[k] = out[k];
    }}
#endif
    for (;;) {{
    }}
}}
"""


@dataclass(frozen=True)
class Build:
    target: Target
    elf: Path
    empty_elf: Path
    obj: Path
    workdir: Path


def _run(cmd: list[str], cwd: Path) -> str:
    try:
        res = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=120)
    except FileNotFoundError:
        raise ExportError(f"{cmd[0]} not found: install the packages in .ci/apt-packages.txt") from None
    if res.returncode != 0:
        first = (res.stderr or res.stdout).strip().splitlines()
        raise ExportError(f"{' '.join(cmd[:2])}... failed: {first[0] if first else res.returncode}")
    return res.stdout


def build(export_dir: Path, workdir: Path, target: Target, prefix: str, full: bool) -> Build:
    """Compile the policy and link both images for ``target`` in ``workdir``."""
    workdir.mkdir(parents=True, exist_ok=True)
    for f in (f"{prefix}.c", f"{prefix}.h", f"{prefix}_vectors.h"):
        shutil.copy(export_dir / f, workdir / f)
    (workdir / "link.ld").write_text(LINKER_SCRIPT)
    (workdir / "harness.c").write_text(harness_source(prefix, full))
    common = [ARM_GCC, *target.flags, OPT, "-ffunction-sections", "-fdata-sections"]
    _run(common + WARNINGS + ["-fstack-usage", "-fcallgraph-info=su", "-c", f"{prefix}.c",
                              "-o", f"{prefix}.o"], workdir)
    _run(common + ["-std=c99", "-Wall", "-c", "harness.c", "-o", "harness.o"], workdir)
    _run(common + ["-DHARNESS_EMPTY", "-std=c99", "-c", "harness.c", "-o", "empty.o"], workdir)
    link = [ARM_GCC, *target.flags, "-nostartfiles", "--specs=nano.specs", "--specs=nosys.specs",
            "-Wl,--gc-sections", "-T", "link.ld"]
    _run(link + ["harness.o", f"{prefix}.o", "-lm", "-o", "policy.elf"], workdir)
    _run(link + ["empty.o", "-o", "empty.elf"], workdir)
    return Build(target, workdir / "policy.elf", workdir / "empty.elf", workdir / f"{prefix}.o",
                 workdir)


def section_sizes(path: Path) -> dict[str, int]:
    """text, data, bss as ``arm-none-eabi-size`` (Berkeley format) reports them."""
    out = _run(["arm-none-eabi-size", "-B", str(path)], path.parent).splitlines()[1].split()
    return {"text": int(out[0]), "data": int(out[1]), "bss": int(out[2])}


def stack_bound(build: Build, entry: str) -> dict:
    """Worst stack depth from ``entry`` over the call graph GCC wrote (-fcallgraph-info=su).

    Calls leaving the module (libm, libgcc) have no recorded frame: they are listed, and the
    emulator's measured high-water mark covers them."""
    ci = next(build.workdir.glob("*.ci")).read_text()
    frames: dict[str, int] = {}
    for title, label in re.findall(r'node: \{ title: "([^"]+)" label: "([^"]*)"', ci):
        m = re.search(r"(\d+) bytes", label)
        frames[title] = int(m.group(1)) if m else -1
    edges: dict[str, list[str]] = {}
    for src, dst in re.findall(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"', ci):
        edges.setdefault(src, []).append(dst)
    external: set[str] = set()

    def depth(fn: str, seen: tuple[str, ...]) -> int:
        if fn in seen:
            raise ExportError(f"recursion through {fn} in the generated code")
        own = frames.get(fn, -1)
        if own < 0:
            external.add(fn.split(":")[-1])
            return 0
        return own + max((depth(c, seen + (fn,)) for c in edges.get(fn, [])), default=0)

    key = next((t for t in frames if t == entry or t.endswith(":" + entry)), entry)
    return {"bytes": depth(key, ()), "external_calls": sorted(external)}
