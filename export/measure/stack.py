"""Worst-case stack depth from GCC's call graph: the one analyser of the project.

The export bounds one control step of the policy object (``export.measure.target.stack_bound``); the
firmware bounds its whole ELF from the reset handler (``firmware.m4_report``).

Frames and calls of our code come from ``-fstack-usage -fcallgraph-info=su`` (``*.ci`` files);
functions linked from a library (newlib's ``expm1f``, ``memcpy``, ...) have none, so where an
ELF is at hand their frames are read from the prologue of their disassembly (push / vpush /
sub sp) and their callees from ``bl`` / ``b.w``. Tail calls are counted as calls (an
over-estimate). Recursion, an indirect call or a dynamic frame is an error.
"""
from __future__ import annotations

import re
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

from export.errors import ExportError

_NODE = re.compile(r'node: \{ title: "([^"]+)" label: "([^"]*)"')
_EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')
_BYTES = re.compile(r"\\n(\d+) bytes \((static|dynamic|dynamic,bounded)\)")
_FUNC = re.compile(r"^([0-9a-f]+) <([^>]+)>:$")
_INSN = re.compile(r"^\s*[0-9a-f]+:\s+(\S+)\s*(.*)$")


class StackError(ExportError):
    """The stack is not bounded (recursion, indirect call, dynamic frame) or too deep."""


@dataclass
class Function:
    frame: int = 0
    callees: set[str] = field(default_factory=set)
    source: str = "disassembly"


def _plain(title: str) -> str:
    """'dir/file.c:name' (a static function in the .ci files) -> 'name'.

    >>> _plain("/src/policy.c:policy_network"), _plain("policy.c:tp_elu"), _plain("main")
    ('policy_network', 'tp_elu', 'main')
    """
    return re.sub(r"^.*\.c:", "", title)


def read_callgraph(obj_dir: Path) -> dict[str, Function]:
    """Frames and callees of every function GCC compiled with -fcallgraph-info under obj_dir
    (callees without a frame of their own are external: a library or another file)."""
    funcs: dict[str, Function] = {}
    for ci in sorted(Path(obj_dir).rglob("*.ci")):
        text = ci.read_text()
        for title, label in _NODE.findall(text):
            m = _BYTES.search(label)
            if m is None:
                continue  # an external callee: defined in another file or in the library
            if m.group(2) == "dynamic":
                raise StackError(f"{_plain(title)}: dynamic stack frame ({ci.name})")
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
    """Registers in a {r4, r5, lr} / {s16-s21} list.

    >>> _count_regs("{r4, r5, r6, lr}"), _count_regs("{s16-s27}")
    (4, 12)
    """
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
    """Frames (from prologues) and direct callees of every function in an ELF."""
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
    """Deepest (frame sum, path) from root, by iterative DFS; recursion is an error. Callees
    not in ``funcs`` count 0 (see external_calls)."""
    best: dict[str, tuple[int, list[str]]] = {}
    stack: list[tuple[str, int]] = [(root, 0)]
    on_path: list[str] = []
    while stack:
        name, state = stack.pop()
        if state == 0:
            if name in best:
                continue
            if name in on_path:
                raise StackError(f"recursion through {name}: {' -> '.join(on_path)}")
            if name == "<indirect>":
                raise StackError(f"indirect call below {on_path[-1]}: stack not bounded")
            on_path.append(name)
            stack.append((name, 1))
            for callee in sorted(funcs.get(name, Function()).callees):
                if callee != name and (callee in funcs or callee == "<indirect>"):
                    stack.append((callee, 0))
                elif callee == name:
                    raise StackError(f"recursion: {name} calls itself")
        else:
            on_path.pop()
            f = funcs.get(name, Function())
            deepest = max((best[c] for c in f.callees if c in best), default=(0, []),
                          key=lambda t: t[0])
            best[name] = (f.frame + deepest[0], [name] + deepest[1])
    return best[root]


def external_calls(funcs: dict[str, Function], root: str) -> list[str]:
    """Callees reachable from root that have no frame in ``funcs`` (library calls)."""
    seen, todo, external = set(), [root], set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        for callee in funcs.get(name, Function()).callees:
            (todo.append if callee in funcs else external.add)(callee)
    return sorted(external)
