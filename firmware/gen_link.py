"""Generate a system's CAN link from its definition: the DBC, its cantools C codec and the config
header that the portable firmware core reads (sizes, per-signal decode table, action encoding).

    python -m firmware.gen_link --system cartpole --out build/link/cartpole
    python -m firmware.gen_link --policy-dir build/export/<run> --out DIR   (the export's system)

Writes DIR/tinypolicy.dbc, DIR/tpcan.{h,c} (cantools) and DIR/tplink.h. The message set is the
same for every system except its state and action frames: SIM_COMMAND (0x010), the state frames
from 0x100 (two signed 24-bit signals at 2^-16, SEQ8 and CRC per 8-byte frame), SIM_STEP right
after them, the action frames from 0x180 (SEQ, one float32, FAULTS, CRC) and FW_STATUS right after
them. The cartpole's output is committed (firmware/tinypolicy.dbc, firmware/gen/) and a test
diffs it against a fresh one, so its link stays bit for bit what it was.
"""
from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from common import cli
if TYPE_CHECKING:  # the plant layer (MuJoCo, sympy) loads when a link is made, not for --help
    from plants.link import Link

DBC_NAME = "tinypolicy.dbc"
STATE_BASE_ID, ACTION_BASE_ID, COMMAND_ID = 0x100, 0x180, 0x010
MAX_FRAMES = 0x80 - 1  # state frames + SIM_STEP below 0x180, actions + FW_STATUS below 0x200
SIGNALS_PER_FRAME, SIGNAL_BITS = 2, 24
SCALE_TEXT = "1.52587890625E-05"  # 2^-16 as the DBC writes it
RAW_NA = -(1 << 23)


def _num(v: float) -> str:
    return f"{v:g}"


class _Plan:
    """Names and ids of one system's frames."""

    def __init__(self, system_name: str):
        from plants.link import link_of

        self.system, self.link = link_of(system_name)
        link: Link = self.link
        n_frames = -(-self.system.n_state // SIGNALS_PER_FRAME)
        if n_frames > MAX_FRAMES or self.system.n_action > MAX_FRAMES:
            raise ValueError(f"system {system_name!r}: too many state or action signals for the link")
        if link.state_frames and len(link.state_frames) != n_frames:
            raise ValueError(f"system {system_name!r}: LINK names {len(link.state_frames)} state "
                             f"frames, the state needs {n_frames}")
        self.state_frames = [f.name for f in link.state_frames] or \
            [f"SIM_STATE_{i}" for i in range(n_frames)]
        self.state_ids = [STATE_BASE_ID + i for i in range(n_frames)]
        self.step_id = STATE_BASE_ID + n_frames
        n_act = self.system.n_action
        self.action_frames = ["FW_ACTION"] if n_act == 1 else [f"FW_ACTION_{j}" for j in range(n_act)]
        self.action_ids = [ACTION_BASE_ID + j for j in range(n_act)]
        self.status_id = ACTION_BASE_ID + n_act
        self.state_names = [n.upper() for n in self.system.state_names]
        self.limits = [float(v) for v in self.system.action_scale]

    def frame_of(self, i: int) -> int:
        return i // SIGNALS_PER_FRAME

    def raw_range(self, i: int) -> tuple[int, int]:
        sig = self.link.state[i]
        return round(sig.low * 2**16), round(sig.high * 2**16)


def dbc_text(system_name: str) -> str:
    """The DBC of ``system_name``'s link."""
    p = _Plan(system_name)
    link = p.link
    out = ['VERSION "tinypolicy-link 1"', "", "", "NS_ :", "", "BS_:", "", "BU_: SIM FW", "", ""]
    out += [f"BO_ {COMMAND_ID} SIM_COMMAND: 2 SIM",
            ' SG_ COMMAND : 0|8@1+ (1,0) [0|255] "" FW',
            ' SG_ CRC : 8|8@1+ (1,0) [0|255] "" FW', ""]
    for f, (name, fid) in enumerate(zip(p.state_frames, p.state_ids)):
        out.append(f"BO_ {fid} {name}: 8 SIM")
        for k, i in enumerate(i for i in range(p.system.n_state) if p.frame_of(i) == f):
            sig = link.state[i]
            out.append(f" SG_ {p.state_names[i]} : {k * SIGNAL_BITS}|{SIGNAL_BITS}@1- ({SCALE_TEXT},0) "
                       f'[{_num(sig.low)}|{_num(sig.high)}] "{sig.unit}" FW')
        out += [' SG_ SEQ8 : 48|8@1+ (1,0) [0|255] "" FW',
                ' SG_ CRC : 56|8@1+ (1,0) [0|255] "" FW', ""]
    out += [f"BO_ {p.step_id} SIM_STEP: 8 SIM",
            ' SG_ SEQ : 0|16@1+ (1,0) [0|65535] "" FW',
            ' SG_ SIM_TIME : 16|32@1+ (1,0) [0|4294967295] "us" FW',
            ' SG_ LOCKSTEP : 48|1@1+ (1,0) [0|1] "" FW',
            ' SG_ RESERVED : 49|7@1+ (1,0) [0|127] "" FW',
            ' SG_ CRC : 56|8@1+ (1,0) [0|255] "" FW', ""]
    for j, (name, fid) in enumerate(zip(p.action_frames, p.action_ids)):
        lim = _num(p.limits[j])
        out += [f"BO_ {fid} {name}: 8 FW",
                ' SG_ SEQ : 0|16@1+ (1,0) [0|65535] "" SIM',
                f' SG_ {link.actions[j].name} : 16|32@1- (1,0) [-{lim}|{lim}] "{link.actions[j].unit}" SIM',
                ' SG_ FAULTS : 48|8@1+ (1,0) [0|255] "" SIM',
                ' SG_ CRC : 56|8@1+ (1,0) [0|255] "" SIM', ""]
    out += [f"BO_ {p.status_id} FW_STATUS: 8 FW"] + [
        f' SG_ {n} : {s}|8@1+ (1,0) [0|{m}] "" SIM' if n != "SEQ" else ' SG_ SEQ : 0|16@1+ (1,0) [0|65535] "" SIM'
        for n, s, m in (("SEQ", 0, 0), ("MODE", 16, 2), ("FAULTS", 24, 255), ("REJECTED_SEQ", 32, 255),
                        ("UNKNOWN_ID", 40, 255), ("BAD_FRAME", 48, 255), ("MISSING_STATE", 56, 255))]
    out += ["", ""]
    states = " + ".join(p.state_frames)
    actions = " + ".join(p.action_frames)
    out.append(
        'CM_ "The link between the simulator (or a real plant\'s sensor node) and the policy firmware. '
        "Classic CAN, 11-bit ids, little-endian signals. Every SIM frame and FW_ACTION end with CRC = "
        "CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF) over [id & 0xFF, id >> 8, bytes 0 .. dlc-2]: "
        "the AUTOSAR E2E profile-1 idea, so that a frame with corrupted bytes or under the wrong id is "
        f"rejected. One control step is {states} (any order, SEQ8 = SEQ & 0xFF) committed by SIM_STEP; "
        f'the firmware answers {actions} then FW_STATUS with the same SEQ.";')
    out.append(
        f'CM_ BO_ {COMMAND_ID} "Mode request. COMMAND 1 = enable (re-initialises the policy context, clears '
        'every fault except SELFTEST, goes to RUNNING), 2 = disable. Answered by FW_STATUS.";')
    for f, fid in enumerate(p.state_ids):
        names = [p.state_names[i] for i in range(p.system.n_state) if p.frame_of(i) == f]
        comment = (link.state_frame_comments[f] if link.state_frame_comments else
                   f"Measured {', '.join(names)}. Resolution 2^-16; raw -8388608 (0x800000) means not "
                   "available / non-finite.")
        out.append(f'CM_ BO_ {fid} "{comment}";')
        for i in range(p.system.n_state):
            if p.frame_of(i) == f:
                sig = link.state[i]
                unit = f" {sig.unit}" if sig.unit else ""
                out.append(f'CM_ SG_ {fid} {p.state_names[i]} "{sig.meaning} Outside '
                           f'[{_num(sig.low)}, {_num(sig.high)}]{unit}: out of range.";')
        out.append(f'CM_ SG_ {fid} SEQ8 "Low byte of the SIM_STEP SEQ this state belongs to.";')
    sid = p.step_id
    out += [
        f'CM_ BO_ {sid} "Commits one control step: the firmware runs the policy on the state frames whose '
        "SEQ8 matches. A SEQ equal to the last accepted one is a duplicate, an older one (modulo 2^16, "
        'half range) is stale: both are counted in REJECTED_SEQ and ignored.";',
        f'CM_ SG_ {sid} SIM_TIME "Simulation time of the state, microseconds, wraps after 71 minutes. In '
        "lockstep it is the firmware's clock: its watchdog counts SIM_TIME (restarted by COMMAND enable "
        "at the next SIM_STEP's value, never going back); in real time it is informational and the "
        "watchdog counts the firmware's own clock.\";",
        f'CM_ SG_ {sid} LOCKSTEP "1: the simulator owns time (lockstep SIL, a firmware started in '
        "lockstep); 0: real time (a board, the host firmware in real-time mode). A step whose flag does "
        'not match the firmware\'s clock is answered with the safe action and CLOCK.";',
        f'CM_ SG_ {sid} RESERVED "Reserved, 0.";']
    for j, fid in enumerate(p.action_ids):
        act, lim = link.actions[j], _num(p.limits[j])
        unit = f" {act.unit}" if act.unit else ""
        which = "The actuator command" if len(p.action_ids) == 1 else f"Actuator command {j}"
        out += [f'CM_ BO_ {fid} "{which} for step SEQ.";',
                f'CM_ SG_ {fid} {act.name} "{act.meaning}, IEEE-754 single precision (the exact float '
                f'the policy produced), never outside [-{lim}, {lim}]{unit}. 0{unit} is the safe action.";',
                f'CM_ SG_ {fid} FAULTS "Fault bits of this step, as FW_STATUS FAULTS.";']
    st = p.status_id
    out += [
        f'CM_ BO_ {st} "Firmware status after step SEQ (or after a command). Counters are the low 8 bits '
        'of 32-bit counters and wrap.";',
        f'CM_ SG_ {st} MODE "0 disabled, 1 running, 2 fault (latched: only COMMAND enable leaves it).";',
        f'CM_ SG_ {st} FAULTS "bit 0 TIMEOUT: no valid state within the timeout (latched); bit 1 NONFINITE: '
        "a state value was not available; bit 2 RANGE: a state value was outside its range; bit 3 "
        "MISSING: the step had no valid state of its SEQ; bit 4 POLICY: the policy returned an error or "
        "a command that had to be clamped; bit 5 SELFTEST: the policy self-test failed at start "
        "(permanent); bit 6 BAD_FRAME: a frame with a wrong CRC or length arrived since the last step; "
        "bit 7 CLOCK: the step's LOCKSTEP flag does not match the firmware's clock (lockstep SIL against "
        'a real-time firmware or the reverse). Bits 1-4, 6 and 7 describe this step only.";',
        f'CM_ SG_ {st} REJECTED_SEQ "SIM_STEP frames ignored as duplicate or stale.";',
        f'CM_ SG_ {st} UNKNOWN_ID "Frames with an id this firmware does not consume (or extended / remote '
        'frames), ignored.";',
        f'CM_ SG_ {st} BAD_FRAME "Frames with a known id but a wrong length or CRC, ignored.";',
        f'CM_ SG_ {st} MISSING_STATE "Steps answered with the safe action because their state was '
        'missing.";', "",
        f'VAL_ {COMMAND_ID} COMMAND 1 "ENABLE" 2 "DISABLE" ;',
        f'VAL_ {st} MODE 0 "DISABLED" 1 "RUNNING" 2 "FAULT" ;', ""]
    out += [f"SIG_VALTYPE_ {fid} {link.actions[j].name} : 1;" for j, fid in enumerate(p.action_ids)]
    return "\n".join(out) + "\n"


def config_header(system_name: str) -> str:
    """tplink.h: what the portable core needs to know about the link beyond tpcan.h."""
    p = _Plan(system_name)
    frame_ids = ", ".join(f"{i}u" for i in p.state_ids)
    signals = []
    for i in range(p.system.n_state):
        lo, hi = p.raw_range(i)
        signals.append(f"    {{{p.frame_of(i)}u, {(i % SIGNALS_PER_FRAME) * SIGNAL_BITS // 8}u, "
                       f"{lo}, {hi}}}  /* {p.state_names[i]} */")
    action_ids = ", ".join(f"{i}u" for i in p.action_ids)
    limits = ", ".join(f"{v!r}f" for v in p.limits)
    joined = (", \\\n").join(signals)
    return f"""/*
 * tplink.h - the link of system {p.system.name}, generated by python -m firmware.gen_link from the
 * system definition (with {DBC_NAME} and tpcan.h/.c beside it). Do not edit.
 *
 * State frames: 8 bytes, up to {SIGNALS_PER_FRAME} signed {SIGNAL_BITS}-bit little-endian signals at resolution
 * 2^-16 from byte 0, SEQ8 in byte 6, CRC in byte 7. Action frames: SEQ (uint16 LE) in bytes 0-1,
 * the float32's bits (LE) in bytes 2-5, FAULTS in byte 6, CRC in byte 7.
 */
#ifndef TPLINK_H
#define TPLINK_H

#include <stdint.h>

#define TPLINK_STATE_DIM {p.system.n_state}u
#define TPLINK_STATE_FRAMES {len(p.state_ids)}u
#define TPLINK_ACTION_DIM {p.system.n_action}u
#define TPLINK_FRAME_LENGTH 8u
#define TPLINK_STATE_SEQ8_BYTE 6u
#define TPLINK_STATE_SCALE 1.52587890625e-05f
#define TPLINK_STATE_RAW_NA ({RAW_NA})
#define TPLINK_SIM_COMMAND_ID {COMMAND_ID}u
#define TPLINK_SIM_STEP_ID {p.step_id}u
#define TPLINK_FW_STATUS_ID {p.status_id}u

/* One state signal: its frame (index into TPLINK_STATE_FRAME_IDS), its first byte, and the raw
 * range outside which the value is out of range (the DBC's [min|max] / 2^-16). */
typedef struct {{
    uint8_t frame;
    uint8_t byte;
    int32_t raw_min;
    int32_t raw_max;
}} tplink_state_signal_t;

/* Initialisers, in state order (the core defines the tables from them). */
#define TPLINK_STATE_FRAME_IDS {{{frame_ids}}}
#define TPLINK_STATE_SIGNALS {{ \\
{joined} \\
}}
#define TPLINK_ACTION_FRAME_IDS {{{action_ids}}}
#define TPLINK_ACTION_LIMITS {{{limits}}}

#endif /* TPLINK_H */
"""


def system_of_export(policy_dir: Path) -> str:
    """The system an export names, once its files match export.json's digests (the first
    step of every firmware build); a hand-written policy folder's export.json is taken as is."""
    from export.manifest import is_ours, verify

    try:
        manifest = json.loads((policy_dir / "export.json").read_text())
        system = manifest["system"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{policy_dir}: no export.json naming its system ({exc})") from None
    if is_ours(manifest):
        verify(policy_dir)
    if not isinstance(system, str):
        raise ValueError(f"{policy_dir}: a bare-network export (no system); the firmware needs a "
                         "full-policy export (python -m export RUN)")
    return system


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def generate(system_name: str, out_dir: Path) -> list[Path]:
    """Write the DBC, the cantools C codec and tplink.h of ``system_name`` into ``out_dir``."""
    from firmware import gen_codec

    # both texts first: a bad system is refused before the folder exists
    text, header_text = dbc_text(system_name), config_header(system_name)
    out_dir.mkdir(parents=True, exist_ok=True)
    dbc = out_dir / DBC_NAME
    _write(dbc, text)
    with tempfile.TemporaryDirectory() as tmp:
        paths = gen_codec.generate(Path(tmp), dbc)
        written = []
        for path in paths:
            _write(out_dir / path.name, path.read_text())
            written.append(out_dir / path.name)
    header = out_dir / "tplink.h"
    _write(header, header_text)
    return [dbc, *written, header]


def run_cli(prog: str, doc: str, generate_fn, argv: list[str] | None = None,
            policy_dir: bool = True) -> int:
    """The generators' command line: ``--system`` (or ``--policy-dir``, an export naming its
    system) and ``--out``; prints the files written, a bad system or export is one line, rc 2."""
    parser = cli.ArgumentParser(prog=prog, description=doc.splitlines()[0])
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--system", help="a system name or dotted module path")
    if policy_dir:
        which.add_argument("--policy-dir", type=Path,
                           help="an export: its export.json names the system")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    args = parser.parse_args(argv)
    try:
        system = args.system or system_of_export(args.policy_dir)
        for path in generate_fn(system, args.out):
            print(path)
    except ValueError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli("gen_link", __doc__, generate, argv)


if __name__ == "__main__":
    sys.exit(main())
