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

from export.cgen import c_files
from export.network import ExportError
from export.stack import external_calls, read_callgraph, worst_stack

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
BUILD_TIMEOUT_S = 120
"""a compiler or size run that takes longer is an error (it never does for the networks the
size limit allows)"""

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
    call = ("#ifdef HARNESS_SELF_TEST\n"
            f"    harness_self_test = {p}_self_test();\n#endif\n") + call
    n_in = f"{P}_STATE_DIM" if full else f"{P}_IN_DIM"
    ctx = f"{p}_ctx_t harness_ctx;\n" if full else ""
    touch = " + harness_ctx.prev_action[0]" if full else ""
    return f"""/* Minimal bare-metal image around the policy (export/target.py). */
#include <stdint.h>
#include "{p}.h"

extern uint32_t _estack;
void harness_reset(void);

__attribute__((section(".isr_vector"), used))
void (*const harness_vectors[2])(void) = {{(void (*)(void))&_estack, harness_reset}};

/* The same variables in every image, so that image differences are the policy's alone. */
{ctx}float harness_input[{n_in}] = {{0.1f}};
volatile float harness_out[{P}_OUT_DIM];
volatile int harness_rc;
volatile float harness_self_test;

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
#else
    /* touch the same variables, so that they are in the empty image too */
    harness_out[0] = harness_input[0]{touch};
    harness_rc = 0;
    harness_self_test = 0.0f;
#endif
    for (;;) {{
    }}
}}
"""


@dataclass(frozen=True)
class Build:
    target: Target
    elf: Path
    """one control step after init (the policy module's step path)"""
    boot_elf: Path
    """the same plus the boot-time self-test (what a firmware would flash)"""
    empty_elf: Path
    """the harness alone"""
    obj: Path
    workdir: Path


def _run(cmd: list[str], cwd: Path) -> str:
    try:
        res = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
    except FileNotFoundError:
        raise ExportError(f"{cmd[0]} not found: install the packages in .ci/apt-packages.txt") from None
    except subprocess.TimeoutExpired:  # a capped build is a failure, not a slow success
        raise ExportError(f"{' '.join(cmd[:2])}... did not finish within {BUILD_TIMEOUT_S} s") from None
    if res.returncode != 0:
        first = (res.stderr or res.stdout).strip().splitlines()
        raise ExportError(f"{' '.join(cmd[:2])}... failed: {first[0] if first else res.returncode}")
    return res.stdout


def build(export_dir: Path, workdir: Path, target: Target, prefix: str, full: bool,
          defines: tuple[str, ...] = ()) -> Build:
    """Compile the policy and link the three images for ``target`` in ``workdir``
    (``defines``: extra -D flags for the policy object, e.g. TP_NO_VLDM)."""
    workdir.mkdir(parents=True, exist_ok=True)
    for f in c_files(prefix):
        shutil.copy(export_dir / f, workdir / f)
    (workdir / "link.ld").write_text(LINKER_SCRIPT)
    (workdir / "harness.c").write_text(harness_source(prefix, full))
    common = [ARM_GCC, *target.flags, OPT, "-ffunction-sections", "-fdata-sections"]
    _run(common + WARNINGS + [f"-D{d}" for d in defines] +
         ["-fstack-usage", "-fcallgraph-info=su", "-c", f"{prefix}.c",
                              "-o", f"{prefix}.o"], workdir)
    link = [ARM_GCC, *target.flags, "-nostartfiles", "--specs=nano.specs", "--specs=nosys.specs",
            "-Wl,--gc-sections", "-T", "link.ld"]
    for name, defs, with_policy in (("policy", [], True), ("boot", ["-DHARNESS_SELF_TEST"], True),
                                    ("empty", ["-DHARNESS_EMPTY"], False)):
        _run(common + defs + ["-std=c99", "-Wall", "-c", "harness.c", "-o", f"{name}_h.o"],
             workdir)
        objs = [f"{name}_h.o"] + ([f"{prefix}.o", "-lm"] if with_policy else [])
        _run(link + objs + ["-o", f"{name}.elf"], workdir)
    return Build(target, workdir / "policy.elf", workdir / "boot.elf", workdir / "empty.elf",
                 workdir / f"{prefix}.o", workdir)


def disassembly(elf: Path) -> dict[int, tuple[str, str]]:
    """address -> (mnemonic, operands) from objdump."""
    out = _run(["arm-none-eabi-objdump", "-d", "--no-show-raw-insn", str(elf)], elf.parent)
    table = {}
    for line in out.splitlines():
        m = re.match(r"^\s+([0-9a-f]+):\s+(\S+)\s*(.*)$", line)
        if m:
            table[int(m.group(1), 16)] = (m.group(2), m.group(3))
    return table


def _nregs(ops: str) -> int:
    """Registers in a {r4, r5, lr} / {s16-s21} list."""
    m = re.search(r"\{([^}]*)\}", ops)
    if not m:
        return 1
    n = 0
    for part in m.group(1).split(","):
        part = part.strip()
        r = re.match(r"[a-z]+(\d+)-[a-z]+(\d+)", part)
        n += int(r.group(2)) - int(r.group(1)) + 1 if r else 1
    return n


def cycle_estimate(trace: list[int], dis: dict[int, tuple[str, str]], target: Target
                   ) -> tuple[int, int]:
    """(low, high) cycle ESTIMATE of an executed address trace, from the per-instruction timings
    of the Cortex-M4 / M0+ technical reference manuals, zero wait-state memory assumed.
    M4: loads/stores 1-2 (pipelined or not), VFMA/VMLA 3, VDIV/VSQRT 14, taken branches 2-4.
    M0+: loads/stores 2, taken branches 2-3, MULS 1 or 32 (fast or small multiplier)."""
    low = high = 0
    m4 = target.hard_float
    for i, addr in enumerate(trace):
        mnem, ops = dis.get(addr, ("?", ""))
        base = mnem.split(".")[0]
        nxt = trace[i + 1] if i + 1 < len(trace) else None
        size = 2 if (nxt is not None and nxt == addr + 2) else 4
        taken = nxt is not None and nxt not in (addr + 2, addr + 4)
        lo = hi = 1
        if base in ("vfma", "vfms", "vfnma", "vfnms", "vmla", "vmls", "vnmla", "vnmls"):
            lo = hi = 3
        elif base in ("vdiv", "vsqrt"):
            lo = hi = 14
        elif base in ("ldm", "ldmia", "stm", "stmia", "stmdb", "push", "pop", "vldmia", "vstmia",
                      "vpush", "vpop", "vldmdb", "vstmdb"):
            lo = hi = 1 + _nregs(ops)
        elif base.startswith(("ldr", "str", "vldr", "vstr")):
            lo, hi = (1, 2) if m4 else (2, 2)
        elif base in ("muls", "mul") and not m4:
            lo, hi = 1, 32
        elif base in ("udiv", "sdiv"):
            lo, hi = 2, 12
        if taken and (base.startswith("b") or "pc" in ops.split(",")[0] or base == "pop"):
            lo, hi = lo + (1 if m4 else 1), hi + (3 if m4 else 2)
        del size
        low, high = low + lo, high + hi
    return low, high


def section_sizes(path: Path) -> dict[str, int]:
    """text, data, bss as ``arm-none-eabi-size`` (Berkeley format) reports them."""
    out = _run(["arm-none-eabi-size", "-B", str(path)], path.parent).splitlines()[1].split()
    return {"text": int(out[0]), "data": int(out[1]), "bss": int(out[2])}


def stack_bound(build: Build, entry: str) -> dict:
    """Worst stack depth from ``entry`` over the call graph GCC wrote (-fcallgraph-info=su),
    by the project's one analyser (export.stack).

    Calls leaving the module (libm, libgcc) have no recorded frame: they are listed, and the
    emulator's measured high-water mark covers them."""
    funcs = read_callgraph(build.workdir)
    depth, _ = worst_stack(funcs, entry)
    return {"bytes": depth, "external_calls": external_calls(funcs, entry)}
