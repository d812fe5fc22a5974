"""The full policy of a plant whose task brings its own controller (``System.controller_c``):
the bare network from ``cgen``, the controller's C from the system, and a generated step that
chains them. Nothing here knows a plant: the system's C supplies every plant-specific line.

    <p>_ctl.h / <p>_ctl.c    the system's controller (pre- and post-processing, its context)
    <p>_step.h / <p>_step.c  <p>_step_reset(ctx, state) and
                             <p>_step(ctx, state, out): observe -> <p>_infer -> output;
                             <p>_step_self_test(): the boot check of the whole step
    <p>_step_vectors.h       its stored measured states and expected outputs

The self-test's expected outputs are the deployable policy's (``export.stepref``: the
system's numpy controller around the network in double precision) on SELF_TEST_TICKS
consecutive measured states of a seeded closed-loop rollout, chosen around a switch of the
state's binary entries (a foot touching down) so that both branches of a state machine run.
"""
from __future__ import annotations

import numpy as np

from export import step, stepref
from export.cgen import c_array
from export.network import ExportError, Network
from plants.system import System

SELF_TEST_TICKS = 8
"""ticks replayed by <p>_step_self_test (each stores one measured state: flash)"""
ROLLOUT_ROBOTS, ROLLOUT_TICKS = 4, 64
"""the seeded rollout the self-test's sequence is taken from"""


def step_files(p: str) -> tuple[str, ...]:
    """What a build of the controlled step needs beside the network's files (cgen.c_files)."""
    return (f"{p}_ctl.c", f"{p}_ctl.h", f"{p}_step.c", f"{p}_step.h", f"{p}_step_vectors.h")


def step_units(p: str) -> tuple[str, ...]:
    """The translation units of the controlled step (with the network's ``<p>.c``)."""
    return (f"{p}_ctl.c", f"{p}_step.c")


def self_test_vectors(system: System, group: str, net: Network, seed: int = 0
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(states (SELF_TEST_TICKS, n_state) float32, expected outputs (SELF_TEST_TICKS, n_out)
    float32) of the step's self-test."""
    states = stepref.rollout(system, group, net, ROLLOUT_ROBOTS, ROLLOUT_TICKS, seed)
    seq = stepref.self_test_sequence(states, SELF_TEST_TICKS)
    want = stepref.targets(system, group, net, seq[None])[0]
    return seq.astype(np.float32), want.astype(np.float32)


def vectors_header(p: str, states: np.ndarray, want: np.ndarray) -> str:
    P, C = p.upper(), f"{p.upper()}_CTL"
    return f"""/* Test vectors of {p}_step_self_test (generated): {len(states)} consecutive measured states
 * of a seeded closed-loop rollout, replayed from {p}_step_reset(states[0]), and the deployable
 * policy's outputs (the system's numpy controller around the network in double precision,
 * export/stepref.py), rounded to float. Included once, by {p}_step.c. */
#ifndef {P}_STEP_VECTORS_H
#define {P}_STEP_VECTORS_H

#define {P}_STEP_TV_TICKS {len(states)}u

static const float {p}_step_tv_state[{len(states)}][{C}_STATE_DIM] = {{
{c_array(states)}
}};
static const float {p}_step_tv_out[{len(states)}][{C}_OUT_DIM] = {{
{c_array(want)}
}};

#endif
"""


def files(system: System, group: str, net: Network, prefix: str) -> dict[str, str]:
    """The controller's and the chaining step's files, by name."""
    p = prefix
    c, C = f"{p}_ctl", f"{p.upper()}_CTL"
    header, source = system.controller_c(group, c)
    if f"#define {C}_OBS_DIM {net.n_in}\n" not in header:
        raise ExportError(f"the network takes {net.n_in} inputs but the {system.name} controller "
                          f"with augmentation group {group!r} assembles a different number")
    states, want = self_test_vectors(system, group, net)
    return {f"{c}.h": header, f"{c}.c": source, **step.files(p, system, group, controller=True),
            f"{p}_step_vectors.h": vectors_header(p, states, want)}
