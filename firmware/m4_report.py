"""Flash, RAM, heap symbols and worst-case stack of the Cortex-M4F firmware ELF.

    python -m firmware.m4_report build/firmware/<policy>/m4 [--stack-limit 4096] [--json FILE]

Worst-case stack: the call graph and frame sizes of our code come from GCC's
``-fstack-usage -fcallgraph-info=su`` files (``*.su``, ``*.ci``) beside the objects; functions
linked from newlib (``expm1f``, ``memcpy``, ...) have none, so their frames are read from the
prologue of their disassembly (push / vpush / sub sp) and their callees from ``bl`` / ``b.w``.
Tail calls are counted as calls (an over-estimate). Recursion or a dynamic frame is an error.
The result adds the exception entry frame with FPU state (104 bytes), as a fault handler may
run on top of the deepest call.
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

HEAP_SYMBOLS = ("malloc", "free", "calloc", "realloc", "_malloc_r", "_free_r", "_calloc_r",
                "_realloc_r", "_sbrk", "_sbrk_r")
EXCEPTION_FRAME_FPU = 104  # 26 words: R0-R3, R12, LR, PC, xPSR, S0-S15, FPSCR, reserved
ROOTS = ("Reset_Handler",)

_NODE = re.compile(r'node: \{ title: "([^"]+)" label: "([^"]*)"')
_EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')
_BYTES = re.compile(r"\\n(\d+) bytes \((static|dynamic|dynamic,bounded)\)")
_FUNC = re.compile(r"^([0-9a-f]+) <([^>]+)>:$")
_INSN = re.compile(r"^\s*[0-9a-f]+:\s+(\S+)\s*(.*)$")


class ReportError(RuntimeError):
    """A property the firmware must have and does not (heap symbol, recursion, stack)."""


@dataclass
class Function:
    frame: int = 0
    callees: set[str] = field(default_factory=set)
    source: str = "disassembly"


def _plain(title: str) -> str:
    """'file.c:name' (a static function in the .ci files) -> 'name'."""
    return title.rsplit(":", 1)[-1] if ":" in title and "/" in title else title


def read_callgraph(obj_dir: Path) -> dict[str, Function]:
    funcs: dict[str, Function] = {}
    for ci in sorted(obj_dir.rglob("*.ci")):
        text = ci.read_text()
        for title, label in _NODE.findall(text):
            m = _BYTES.search(label)
            if m is None:
                continue  # an external callee: defined in another file or in the library
            if m.group(2) == "dynamic":
                raise ReportError(f"{_plain(title)}: dynamic stack frame ({ci.name})")
            funcs.setdefault(_plain(title), Function()).frame = int(m.group(1))
            funcs[_plain(title)].source = "-fstack-usage"
        for src, dst in _EDGE.findall(text):
            funcs.setdefault(_plain(src), Function()).callees.add(_plain(dst))
    return funcs


def _prologue_frame(insns: list[tuple[str, str]]) -> int:
    frame = 0
    for op, args in insns[:8]:
        if op.startswith("push") or op.startswith("stmdb") and "sp!" in args:
            frame += 4 * _count_regs(args)
        elif op.startswith("vpush"):
            regs = _count_regs(args)
            frame += (8 if "d" in args.split("{")[1][:2] else 4) * regs
        elif op.startswith("sub") and args.replace(" ", "").startswith("sp,"):
            m = re.search(r"#(\d+)", args)
            frame += int(m.group(1)) if m else 0
    return frame


def _count_regs(args: str) -> int:
    inside = args[args.find("{") + 1: args.find("}")]
    n = 0
    for part in inside.split(","):
        part = part.strip()
        if "-" in part:
            a, b = part.split("-")
            n += int(re.sub(r"\D", "", b)) - int(re.sub(r"\D", "", a)) + 1
        elif part:
            n += 1
    return n


def read_disassembly(elf: Path, objdump: str) -> dict[str, Function]:
    out = subprocess.run([objdump, "-d", "--no-show-raw-insn", str(elf)], check=True,
                         capture_output=True, text=True).stdout
    funcs: dict[str, Function] = {}
    name, insns = None, []
    for line in out.splitlines() + [""]:
        m = _FUNC.match(line.strip())
        if m or not line.strip():
            if name is not None:
                f = Function(frame=_prologue_frame(insns))
                for op, args in insns:
                    if op in ("bl", "b.w", "b", "blx"):
                        callee = re.search(r"<([^>+]+)>", args)  # a function start, not a label
                        if callee and callee.group(1) != name:
                            f.callees.add(callee.group(1))
                    if op == "blx" and "<" not in args:
                        f.callees.add("<indirect>")
                funcs[name] = f
                name, insns = None, []
            if m:
                name = m.group(2)
            continue
        im = _INSN.match(line)
        if im and name is not None:
            insns.append((im.group(1), im.group(2)))
    return funcs


def worst_stack(funcs: dict[str, Function], root: str) -> tuple[int, list[str]]:
    """Deepest (frame sum, path) from root, by iterative DFS; recursion is an error."""
    best: dict[str, tuple[int, list[str]]] = {}
    stack: list[tuple[str, int]] = [(root, 0)]
    on_path: list[str] = []
    while stack:
        name, state = stack.pop()
        if state == 0:
            if name in best:
                continue
            if name in on_path:
                raise ReportError(f"recursion through {name}: {' -> '.join(on_path)}")
            if name == "<indirect>":
                raise ReportError(f"indirect call below {on_path[-1]}: stack not bounded")
            on_path.append(name)
            stack.append((name, 1))
            for callee in sorted(funcs.get(name, Function()).callees):
                if callee != name and (callee in funcs or callee == "<indirect>"):
                    stack.append((callee, 0))
                elif callee == name:
                    raise ReportError(f"recursion: {name} calls itself")
        else:
            on_path.pop()
            f = funcs.get(name, Function())
            deepest = max((best[c] for c in f.callees if c in best), default=(0, []),
                          key=lambda t: t[0])
            best[name] = (f.frame + deepest[0], [name] + deepest[1])
    return best[root]


def sizes(elf: Path, size_tool: str) -> dict[str, int]:
    out = subprocess.run([size_tool, "-A", str(elf)], check=True, capture_output=True,
                         text=True).stdout
    sec = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0].startswith("."):
            sec[parts[0]] = int(parts[1])
    flash = sum(sec.get(s, 0) for s in (".isr_vector", ".text", ".ARM.exidx", ".data"))
    ram = sec.get(".data", 0) + sec.get(".bss", 0)
    return {"flash_bytes": flash, "ram_static_bytes": ram,
            "stack_reserved_bytes": sec.get(".stack", 0)}


def heap_symbols(elf: Path, nm: str) -> list[str]:
    out = subprocess.run([nm, str(elf)], check=True, capture_output=True, text=True).stdout
    names = {line.split()[-1] for line in out.splitlines() if line.split()}
    return sorted(names & set(HEAP_SYMBOLS))


def report(m4_dir: Path, stack_limit: int, prefix: str = "arm-none-eabi-") -> dict:
    elf = m4_dir / "firmware.elf"
    if not elf.is_file():
        raise ReportError(f"{elf}: no such ELF; run make firmware-m4 first")
    heap = heap_symbols(elf, prefix + "nm")
    if heap:
        raise ReportError(f"{elf}: heap symbols linked: {', '.join(heap)}")
    funcs = read_disassembly(elf, prefix + "objdump")
    ours = read_callgraph(m4_dir)
    for name, f in ours.items():
        if name in funcs or f.source == "-fstack-usage":
            funcs[name] = f
    depth, path = worst_stack(funcs, ROOTS[0])
    total = depth + EXCEPTION_FRAME_FPU
    result = {**sizes(elf, prefix + "size"), "heap_symbols": heap,
              "stack_worst_bytes": total, "stack_worst_path": path,
              "stack_limit_bytes": stack_limit,
              "stack_from_disassembly": sorted(n for n in path if funcs[n].source != "-fstack-usage")}
    if total > stack_limit:
        raise ReportError(f"worst-case stack {total} B exceeds the {stack_limit} B reserved: "
                          f"{' -> '.join(path)}")
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("m4_dir", type=Path, help="folder with firmware.elf and the .su/.ci files")
    parser.add_argument("--stack-limit", type=int, default=4096, help="bytes reserved for stack")
    parser.add_argument("--json", type=Path, help="also write the report here")
    args = parser.parse_args()
    try:
        r = report(args.m4_dir, args.stack_limit)
    except (ReportError, subprocess.CalledProcessError) as exc:
        sys.exit(f"m4_report: {exc}")
    print(f"Cortex-M4F firmware ({args.m4_dir / 'firmware.elf'}):")
    print(f"  flash {r['flash_bytes']} B, static RAM {r['ram_static_bytes']} B "
          f"(+ {r['stack_reserved_bytes']} B stack reserved), no heap symbols")
    print(f"  worst-case stack {r['stack_worst_bytes']} B of {r['stack_limit_bytes']} B "
          f"(incl. {EXCEPTION_FRAME_FPU} B exception frame): {' -> '.join(r['stack_worst_path'])}")
    if args.json:
        args.json.write_text(json.dumps(r, indent=2) + "\n")


if __name__ == "__main__":
    main()
