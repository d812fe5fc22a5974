"""Run the real ARM ELF under unicorn and count executed instructions per call.

The image is loaded segment by segment at its run addresses (so ``.data`` is already in RAM),
the function is called with LR pointing at a stop address, and a code hook counts every
executed instruction; the stack area is painted so the high-water mark can be read afterwards.
unicorn has no Cortex-M0+ model: the M0+ build (ARMv6-M, the same instruction set) runs on its
Cortex-M0 model.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from export.network import ExportError
from export.measure.target import FLASH_BASE, RAM_BASE, RAM_SIZE, BlockTable, Target, disassembly

STOP_PAGE = 0x1000
"""mapped past the target's flash: calls return to it, so no image can overlap it"""
SCRATCH = RAM_BASE + 0x10000  # arguments live here, well away from .data/.bss
STACK_TOP = RAM_BASE + RAM_SIZE
STACK_PAINT = 0x4000
PAINT = 0xA5
MAX_INSTRUCTIONS = 200_000_000
"""a call that has not returned after this many instructions is an error, not a measurement
(a soft-float 48-128-128-12 self-test is about 20M)"""


class EmulationError(ExportError):
    """A call that did not return normally: it ran into the instruction cap, faulted, or used
    the whole painted stack (so its high-water mark is not known)."""


@dataclass
class Call:
    instructions: int
    blocks: list
    """executed basic blocks, (address, size) in order"""
    stack_bytes: int
    r0: int
    s0: float
    table: object = None

    @property
    def trace(self) -> list[int]:
        """Every executed instruction's address, in order (expanded from the blocks)."""
        return [a for addr, size in self.blocks for a in self.table.insns(addr, size)]


class Machine:
    def __init__(self, elf: Path, target: Target):
        import unicorn
        from elftools.elf.elffile import ELFFile
        from unicorn import arm_const

        self.uc = unicorn.Uc(unicorn.UC_ARCH_ARM, unicorn.UC_MODE_THUMB | unicorn.UC_MODE_MCLASS)
        self.uc.ctl_set_cpu_model(getattr(arm_const, target.unicorn_cpu))
        self.arm = arm_const
        self.stop = FLASH_BASE + target.flash_bytes
        self.uc.mem_map(FLASH_BASE, target.flash_bytes + STOP_PAGE)
        self.uc.mem_map(RAM_BASE, RAM_SIZE)
        self.symbols: dict[str, int] = {}
        self.functions: list[tuple[int, int, str]] = []
        """(start, size, name) of every function in the image, for attributing counts"""
        with open(elf, "rb") as f:
            ef = ELFFile(f)
            for seg in ef.iter_segments():
                if seg["p_type"] == "PT_LOAD" and seg["p_filesz"]:
                    self.uc.mem_write(seg["p_vaddr"], seg.data())
            symtab = ef.get_section_by_name(".symtab")
            for sym in symtab.iter_symbols():
                if sym.name and sym["st_info"]["type"] in ("STT_FUNC", "STT_OBJECT"):
                    self.symbols[sym.name] = sym["st_value"]
                if sym.name and sym["st_info"]["type"] == "STT_FUNC" and sym["st_size"]:
                    self.functions.append((sym["st_value"] & ~1, sym["st_size"], sym.name))
        self.functions.sort()
        # a hook per basic block, not per instruction: the counts come from the disassembly
        self.table = BlockTable(disassembly(Path(elf)))
        self._blocks: list[tuple[int, int]] = []
        self.uc.hook_add(unicorn.UC_HOOK_BLOCK, self._hook)

    def _hook(self, uc, address, size, user_data):
        self._blocks.append((address, size))

    def _executed(self) -> int:
        count = self.table.count
        return sum(count(addr, size) for addr, size in self._blocks)

    def block_functions(self, call: Call) -> list[tuple[str, int]]:
        """(function, executed instructions) of each executed block of ``call``, in order (a
        block belongs to the function it starts in; "?" outside every function)."""
        import bisect

        starts = [f[0] for f in self.functions]
        out = []
        for addr, size in call.blocks:
            i = bisect.bisect_right(starts, addr) - 1
            start, fsize, name = self.functions[i] if i >= 0 else (0, 0, "?")
            out.append((name if addr < start + fsize else "?", self.table.count(addr, size)))
        return out

    def write_floats(self, addr: int, values) -> None:
        self.uc.mem_write(addr, np.asarray(values, dtype="<f4").tobytes())

    def read_floats(self, addr: int, n: int) -> np.ndarray:
        return np.frombuffer(bytes(self.uc.mem_read(addr, 4 * n)), dtype="<f4").copy()

    def call(self, name: str, *args: int, max_instructions: int = MAX_INSTRUCTIONS) -> Call:
        """Call function ``name`` with integer/pointer arguments; count what it executes.
        Only a call that returned is measured: hitting the cap, a fault or a stack that used the
        whole painted area raise EmulationError."""
        import unicorn

        a = self.arm
        self.uc.mem_write(STACK_TOP - STACK_PAINT, bytes([PAINT]) * STACK_PAINT)
        for reg, value in zip((a.UC_ARM_REG_R0, a.UC_ARM_REG_R1, a.UC_ARM_REG_R2,
                               a.UC_ARM_REG_R3), args):
            self.uc.reg_write(reg, value)
        self.uc.reg_write(a.UC_ARM_REG_SP, STACK_TOP)
        self.uc.reg_write(a.UC_ARM_REG_LR, self.stop | 1)
        self._blocks = []
        if name not in self.symbols:
            raise EmulationError(f"{name}: no such function in the image")
        try:
            self.uc.emu_start(self.symbols[name] | 1, self.stop, count=max_instructions)
        except unicorn.UcError as exc:
            raise EmulationError(f"{name} faulted under emulation after {self._executed()} "
                                 f"instructions ({exc})") from None
        pc = self.uc.reg_read(a.UC_ARM_REG_PC) & ~1
        if pc != self.stop:
            raise EmulationError(f"{name} did not return within {max_instructions:,} emulated "
                                 f"instructions (stopped at {pc:#x}): the network is too large "
                                 f"to measure; lower --max-width or export with --no-cost")
        painted = bytes(self.uc.mem_read(STACK_TOP - STACK_PAINT, STACK_PAINT))
        used = next((STACK_PAINT - i for i, b in enumerate(painted) if b != PAINT), 0)
        if used >= STACK_PAINT:
            raise EmulationError(f"{name} used the whole {STACK_PAINT}-byte painted stack: its "
                                 f"stack depth is not known")
        r0 = self.uc.reg_read(a.UC_ARM_REG_R0)
        s0 = struct.unpack("<f", struct.pack("<I", self.uc.reg_read(a.UC_ARM_REG_S0)))[0] \
            if hasattr(a, "UC_ARM_REG_S0") else float("nan")
        return Call(self._executed(), self._blocks, used, r0, s0, self.table)

    def float_result(self, call: Call, hard_float: bool) -> float:
        """A float return value: s0 under the hard-float ABI, r0 under soft float."""
        return call.s0 if hard_float else struct.unpack("<f", struct.pack("<I", call.r0))[0]

    @staticmethod
    def signed(r0: int) -> int:
        return r0 - (1 << 32) if r0 & 0x80000000 else r0
