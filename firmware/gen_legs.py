"""The CAN message set of a legged PD system (joint position targets tracked by MIT-protocol motor
controllers, one bus per leg), declared once: generated from the system definition.

    python -m firmware.gen_legs --system quadruped --out DIR
    python -m firmware.gen --policy-dir build/export/<run> --out DIR   (any system: dispatches)

A system is legged when its ``extras`` name ``kp``, ``kd``, ``legs`` and ``joints`` and its
measured state has ``q_<joint>``, ``qd_<joint>``, ``tau_<joint>`` for every joint. Then:

- **Leg buses**, one per leg (``legs`` order; bus 0 is the first): the actuator protocol of
  ``firmware/protocols/mit_actuator.dbc``. Joint ``i`` is motor ``i % k + 1`` on bus ``i // k``
  (k = joints per leg): command and special frames under ids 1..k, replies under id 0.
- **The node frames**, on bus 0 (the first leg's bus): what the robot's other nodes send, each
  entry of the measured state that no motor reply carries. A signal belongs to the node its
  name says (``NODES``): the IMU (``g_*`` projected gravity, ``w_*`` angular velocity), the
  state estimator (``z`` base height, ``v_*`` body linear velocity, ``contact_*`` foot contacts)
  and the operator (anything else, e.g. ``z_cmd``, relayed by the main computer). Each node's
  signals travel two per 8-byte frame, signed 24-bit at 2^-16 (exact in float32, as on the
  cartpole's link), then SEQ8 and CRC; ids from 0x100 in node order, then SIM_STEP.
  SIM_COMMAND (0x010) and FW_STATUS (0x180) complete the set.

Ids 0..k of the motors win arbitration over every node frame. Written: ``tplegs.dbc`` (the node
frames), its cantools C codec ``tplegs.h/.c`` and ``tplegs_link.h`` (sizes, the motor table, the
node-signal decode table) that the legged firmware core (``firmware/core/fw_legs.c``) reads.
"""
from __future__ import annotations

import sys
import tempfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from firmware import gen_link
from firmware.protocols import mit_actuator as mit

DBC_NAME = "tplegs.dbc"
DATABASE_NAME = "tplegs"
NODE_BASE_ID, STATUS_ID, COMMAND_ID = 0x100, 0x180, gen_link.COMMAND_ID
NODE_BUS = 0
DAMPING_KD = 1.0
"""N m s / rad: the safe command on every fault, damping mode (kp 0, kd 1.0, t_ff 0)"""
MAX_MOTORS = 16  # FW_STATUS.MISSING_MOTORS is a 16-bit mask

# node, then (prefix or exact name, low, high, unit, meaning) per signal role
NODES = (
    ("IMU", (("g_", -1.5, 1.5, "1", "Projected gravity in the body frame, unit vector."),
             ("w_", -50.0, 50.0, "rad/s", "Body angular velocity."))),
    ("EST", (("z", -1.0, 5.0, "m", "Base height from the state estimator."),
             ("v_", -20.0, 20.0, "m/s", "Body linear velocity from the state estimator."),
             ("contact_", 0.0, 1.0, "", "Foot contact from the state estimator (1 on the ground)."))),
    ("OPERATOR", ((None, -100.0, 100.0, "",
                   "The operator's command, relayed by the main computer."),)),
)


def _role(name: str):
    for node, roles in NODES:
        for pattern, low, high, unit, meaning in roles:
            if pattern is None or name == pattern or (pattern.endswith("_") and name.startswith(pattern)):
                return node, low, high, unit, meaning
    raise AssertionError("the last node takes every name")


def is_legged(system) -> bool:
    ex = system.extras or {}
    if not all(k in ex for k in ("kp", "kd", "legs", "joints")):
        return False
    names = set(system.state_names)
    return all(f"{p}_{j}" in names for j in ex["joints"] for p in ("q", "qd", "tau"))


@dataclass(frozen=True)
class Signal:
    name: str
    state: int
    """index in the measured state"""
    node: str
    low: float
    high: float
    unit: str
    meaning: str


class LegLink:
    """One legged system's buses, motors and node frames (and the Python side of the frames)."""

    def __init__(self, system_name):
        """``system_name``: a system's name or module path, or the System itself."""
        from plants.systems import get_system

        system = get_system(system_name) if isinstance(system_name, str) else system_name
        system_name = system.name
        if not is_legged(system):
            raise ValueError(f"system {system_name!r} is not a legged PD system (extras kp, kd, "
                             "legs, joints and q_/qd_/tau_ state entries per joint)")
        ex = system.extras
        self.system, self.legs, self.joints = system, tuple(ex["legs"]), tuple(ex["joints"])
        self.kp, self.kd = float(ex["kp"]), float(ex["kd"])
        per_bus, rest = divmod(len(self.joints), len(self.legs))
        if rest or per_bus > len(mit.MOTOR_IDS) or len(self.joints) > MAX_MOTORS:
            raise ValueError(f"system {system_name!r}: {len(self.joints)} joints do not split "
                             f"into {len(self.legs)} leg buses of at most {len(mit.MOTOR_IDS)}")
        self.per_bus = per_bus
        names = list(system.state_names)
        self.addresses = [(self.legs[i // per_bus], mit.MOTOR_IDS[i % per_bus])
                          for i in range(len(self.joints))]
        self.motor_state = [tuple(names.index(f"{p}_{j}") for p in ("q", "qd", "tau"))
                            for j in self.joints]
        motor_entries = {i for m in self.motor_state for i in m}
        body = [i for i in range(len(names)) if i not in motor_entries]
        order = [n for n, _ in NODES]
        self.signals = sorted((Signal(names[i], i, *_role(names[i])) for i in body),
                              key=lambda s: (order.index(s.node), s.state))
        self.frames: list[tuple[str, list[Signal]]] = []
        for node in order:
            sigs = [s for s in self.signals if s.node == node]
            for f in range(0, len(sigs), gen_link.SIGNALS_PER_FRAME):
                self.frames.append((f"{node}_{f // gen_link.SIGNALS_PER_FRAME}",
                                    sigs[f:f + gen_link.SIGNALS_PER_FRAME]))
        if len(self.frames) >= STATUS_ID - NODE_BASE_ID:
            raise ValueError(f"system {system_name!r}: too many node signals")
        self.frame_ids = [NODE_BASE_ID + k for k in range(len(self.frames))]
        self.step_id = NODE_BASE_ID + len(self.frames)
        self.body_index = np.array([s.state for s in self.signals])

    # -- the DBC -----------------------------------------------------------------------------
    def dbc_text(self) -> str:
        n = gen_link._num
        out = ['VERSION "tinypolicy-legs 1"', "", "", "NS_ :", "", "BS_:", "",
               "BU_: SIM FW IMU EST OPERATOR", "", ""]
        out += [f"BO_ {COMMAND_ID} SIM_COMMAND: 2 SIM",
                ' SG_ COMMAND : 0|8@1+ (1,0) [0|255] "" FW',
                ' SG_ CRC : 8|8@1+ (1,0) [0|255] "" FW', ""]
        for (name, sigs), fid in zip(self.frames, self.frame_ids):
            out.append(f"BO_ {fid} {name}: 8 {sigs[0].node}")
            for k, s in enumerate(sigs):
                out.append(f" SG_ {s.name.upper()} : {k * gen_link.SIGNAL_BITS}|{gen_link.SIGNAL_BITS}"
                           f"@1- ({gen_link.SCALE_TEXT},0) [{n(s.low)}|{n(s.high)}] \"{s.unit}\" FW")
            out += [' SG_ SEQ8 : 48|8@1+ (1,0) [0|255] "" FW',
                    ' SG_ CRC : 56|8@1+ (1,0) [0|255] "" FW', ""]
        out += [f"BO_ {self.step_id} SIM_STEP: 8 SIM",
                ' SG_ SEQ : 0|16@1+ (1,0) [0|65535] "" FW',
                ' SG_ SIM_TIME : 16|32@1+ (1,0) [0|4294967295] "us" FW',
                ' SG_ LOCKSTEP : 48|1@1+ (1,0) [0|1] "" FW',
                ' SG_ RESERVED : 49|7@1+ (1,0) [0|127] "" FW',
                ' SG_ CRC : 56|8@1+ (1,0) [0|255] "" FW', ""]
        out += [f"BO_ {STATUS_ID} FW_STATUS: 8 FW",
                ' SG_ SEQ : 0|16@1+ (1,0) [0|65535] "" SIM',
                ' SG_ MODE : 16|8@1+ (1,0) [0|2] "" SIM',
                ' SG_ FAULTS : 24|16@1+ (1,0) [0|65535] "" SIM',
                ' SG_ MISSING_MOTORS : 40|16@1+ (1,0) [0|65535] "" SIM',
                ' SG_ BAD_FRAME : 56|8@1+ (1,0) [0|255] "" SIM', "", ""]
        buses = ", ".join(f"bus {b} {leg}" for b, leg in enumerate(self.legs))
        out.append(
            f'CM_ "The node frames of the {self.system.name} main controller, on bus {NODE_BUS} '
            f"({self.legs[NODE_BUS]}) of its leg buses ({buses}; each carries the MIT actuator "
            f"protocol of mit_actuator.dbc for motors 1..{self.per_bus}). Classic CAN, 11-bit ids, "
            "little-endian signals; every frame with a CRC signal ends with CRC-8/SAE-J1850 over "
            "[id & 0xFF, id >> 8, bytes 0 .. dlc-2]. One control step: every motor's reply on its "
            f"bus and the node frames ({', '.join(f for f, _ in self.frames)}, SEQ8 = SEQ & 0xFF), "
            "committed by SIM_STEP; the firmware answers one command per motor on its bus "
            f"(p_des = target, v_des 0, kp {n(self.kp)}, kd {n(self.kd)}, t_ff 0; on a fault "
            f"damping: kp 0, kd {n(DAMPING_KD)}, t_ff 0) then FW_STATUS with the same SEQ.\";")
        out.append(f'CM_ BO_ {COMMAND_ID} "Mode request. COMMAND 1 = enable (every motor enters motor '
                   "mode, the controller restarts, every fault but SELFTEST clears), 2 = disable "
                   '(every motor exits motor mode).";')
        for (name, sigs), fid in zip(self.frames, self.frame_ids):
            out.append(f'CM_ BO_ {fid} "Sent by the {sigs[0].node} node each control step. '
                       'Resolution 2^-16; raw -8388608 (0x800000) means not available.";')
            for s in sigs:
                unit = f" {s.unit}" if s.unit else ""
                out.append(f'CM_ SG_ {fid} {s.name.upper()} "{s.meaning} Outside '
                           f'[{n(s.low)}, {n(s.high)}]{unit}: out of range.";')
        out += [
            f'CM_ BO_ {self.step_id} "Commits one control step. A SEQ equal to the last accepted one '
            '(duplicate) or older (stale, modulo 2^16, half range) is a SEQ fault.";',
            f'CM_ SG_ {self.step_id} SIM_TIME "Simulation time, us; the clock of a lockstep firmware.";',
            f'CM_ SG_ {self.step_id} LOCKSTEP "1: the simulator owns time; 0: real time.";',
            f'CM_ BO_ {STATUS_ID} "Firmware status after step SEQ (or after a command).";',
            f'CM_ SG_ {STATUS_ID} MODE "0 disabled, 1 running, 2 fault (damping to every motor, '
            'latched until COMMAND enable).";',
            f'CM_ SG_ {STATUS_ID} FAULTS "Every bit latches the fault mode. bit 0 TIMEOUT (no valid '
            "step within the watchdog time), 1 NONFINITE (a node value not available), 2 RANGE (a "
            "node value outside its range), 3 MISSING (a node frame of the step missing), 4 POLICY "
            "(the policy returned an error or a non-finite target), 5 SELFTEST (permanent), 6 "
            "BAD_FRAME (a frame with a wrong length, CRC or motor id), 7 CLOCK (LOCKSTEP flag "
            'mismatch), 8 SEQ (duplicate or stale SIM_STEP), 9 MOTOR (a motor reply missing).";',
            f'CM_ SG_ {STATUS_ID} MISSING_MOTORS "Bit i: motor i (joint order) sent no reply before '
            'the step that faulted on MOTOR.";',
            f'CM_ SG_ {STATUS_ID} BAD_FRAME "Low 8 bits of the count of rejected frames.";', "",
            f'VAL_ {COMMAND_ID} COMMAND 1 "ENABLE" 2 "DISABLE" ;',
            f'VAL_ {STATUS_ID} MODE 0 "DISABLED" 1 "RUNNING" 2 "FAULT" ;', ""]
        return "\n".join(out) + "\n"

    # -- the firmware's header ---------------------------------------------------------------
    def config_header(self) -> str:
        def f32(v: float) -> str:
            return f"{float(v)!r}f"

        motors = ",\n".join(f"    {{{self.legs.index(bus)}u, {mid}u, {q}u, {qd}u, {tau}u}}  /* {j} */"
                            for (bus, mid), (q, qd, tau), j in
                            zip(self.addresses, self.motor_state, self.joints))
        sigs = []
        for f, (_, fs) in enumerate(self.frames):
            for k, s in enumerate(fs):
                lo, hi = round(s.low * 2**16), round(s.high * 2**16)
                sigs.append(f"    {{{f}u, {k * gen_link.SIGNAL_BITS // 8}u, {s.state}u, {lo}, {hi}}}"
                            f"  /* {s.name} */")
        names = ", ".join(f'"{leg}"' for leg in self.legs)
        motors = motors.replace("\n", " \\\n")
        sig_rows = (", \\\n").join(sigs)
        frame_ids = ", ".join(f"{i}u" for i in self.frame_ids)
        return f"""/*
 * tplegs_link.h - the buses of legged system {self.system.name}, generated by
 * python -m firmware.gen_legs from the system definition (with {DBC_NAME} and its cantools codec
 * tplegs.h/.c beside it). Do not edit.
 */
#ifndef TPLEGS_LINK_H
#define TPLEGS_LINK_H

#include <stdint.h>

#define TPLEGS_STATE_DIM {self.system.n_state}u
#define TPLEGS_N_BUSES {len(self.legs)}u
#define TPLEGS_NODE_BUS {NODE_BUS}u
#define TPLEGS_N_MOTORS {len(self.joints)}u
#define TPLEGS_MOTORS_PER_BUS {self.per_bus}u
#define TPLEGS_KP {f32(self.kp)}
#define TPLEGS_KD {f32(self.kd)}
#define TPLEGS_DAMPING_KD {f32(DAMPING_KD)}
#define TPLEGS_NODE_FRAMES {len(self.frames)}u
#define TPLEGS_NODE_SIGNALS {len(self.signals)}u
#define TPLEGS_FRAME_LENGTH 8u
#define TPLEGS_SEQ8_BYTE 6u
#define TPLEGS_SCALE 1.52587890625e-05f
#define TPLEGS_RAW_NA ({gen_link.RAW_NA})
#define TPLEGS_SIM_COMMAND_ID {COMMAND_ID}u
#define TPLEGS_SIM_STEP_ID {self.step_id}u
#define TPLEGS_FW_STATUS_ID {STATUS_ID}u
#define TPLEGS_BUS_NAMES {{{names}}}

/* A motor, in joint order (= the policy's target order): its bus, its MIT id, and where its
 * reply's position, velocity and torque go in the measured state. */
typedef struct {{
    uint8_t bus;
    uint8_t id;
    uint16_t q;
    uint16_t qd;
    uint16_t tau;
}} tplegs_motor_t;

/* A node signal: its frame (index into TPLEGS_NODE_FRAME_IDS), first byte, state index, and the
 * raw range outside which it is out of range. */
typedef struct {{
    uint8_t frame;
    uint8_t byte;
    uint16_t state;
    int32_t raw_min;
    int32_t raw_max;
}} tplegs_signal_t;

#define TPLEGS_MOTORS {{ \\
{motors} \\
}}
#define TPLEGS_NODE_FRAME_IDS {{{frame_ids}}}
#define TPLEGS_SIGNALS {{ \\
{sig_rows} \\
}}

#endif /* TPLEGS_LINK_H */
"""

    # -- the Python side of the node frames ----------------------------------------------------
    @property
    def codec(self):
        """The node frames' Codec (firmware.codec: CRC, lengths), made once."""
        if getattr(self, "_codec", None) is None:
            self._codec = _codec(self.system.name, self.dbc_text())
        return self._codec

    def quantize_body(self, state: np.ndarray) -> np.ndarray:
        """``state`` with its node entries as the firmware decodes them (2^-16, NaN for n/a)."""
        from firmware.codec import quantize_state

        out = np.array(state, dtype=np.float64, copy=True)
        out[self.body_index] = quantize_state(out[self.body_index])
        return out

    def node_frames(self, seq: int, state: np.ndarray) -> list:
        """The node frames of one step, from the measured state (physical units)."""
        from firmware.codec import _raw_one

        codec, seq8 = self.codec, seq & 0xFF
        return [codec.frame(name, {**{s.name.upper(): _raw_one(float(state[s.state])) for s in sigs},
                                   "SEQ8": seq8}) for name, sigs in self.frames]


@lru_cache(maxsize=4)
def _codec(_name: str, text: str):
    import cantools

    from firmware.codec import Codec

    return Codec(Path("<legs link>"), db=cantools.database.load_string(text, database_format="dbc"))


@lru_cache(maxsize=8)
def leg_link(system_name: str) -> LegLink:
    return LegLink(system_name)


def generate(system_name: str, out_dir: Path) -> list[Path]:
    """Write tplegs.dbc, its cantools codec tplegs.h/.c and tplegs_link.h into ``out_dir``."""
    from firmware import gen_codec

    link = leg_link(system_name)
    out_dir.mkdir(parents=True, exist_ok=True)
    dbc = out_dir / DBC_NAME
    gen_link._write(dbc, link.dbc_text())
    written = [dbc]
    with tempfile.TemporaryDirectory() as tmp:
        for path in gen_codec.generate(Path(tmp), dbc, DATABASE_NAME):
            gen_link._write(out_dir / path.name, path.read_text())
            written.append(out_dir / path.name)
    header = out_dir / "tplegs_link.h"
    gen_link._write(header, link.config_header())
    return [*written, header]


def main(argv: list[str] | None = None) -> int:
    return gen_link.run_cli("gen_legs", __doc__, generate, argv, policy_dir=False)


if __name__ == "__main__":
    sys.exit(main())
