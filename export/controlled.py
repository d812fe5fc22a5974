"""The full policy of a plant whose task brings its own controller (``System.controller_c``):
the bare network from ``cgen``, the controller's C from the system, and a generated step that
chains them. Nothing here knows a plant: the system's C supplies every plant-specific line.

    <p>_ctl.h / <p>_ctl.c    the system's controller (pre- and post-processing, its context)
    <p>_step.h / <p>_step.c  <p>_step_reset(ctx, state) and
                             <p>_step(ctx, state, out): observe -> <p>_infer -> output
"""
from __future__ import annotations

from export.network import ExportError, Network
from plants.system import System


def files(system: System, group: str, net: Network, prefix: str) -> dict[str, str]:
    """The controller's and the chaining step's files, by name."""
    p, P = prefix, prefix.upper()
    c, C = f"{p}_ctl", f"{P}_CTL"
    header, source = system.controller_c(group, c)
    if f"#define {C}_OBS_DIM {net.n_in}\n" not in header:
        raise ExportError(f"the network takes {net.n_in} inputs but the {system.name} controller "
                          f"with augmentation group {group!r} assembles a different number")
    step_h = f"""/* One control tick of the {system.name} policy ("{group}" augmentations), generated. */
#ifndef {P}_STEP_H
#define {P}_STEP_H
#include "{c}.h"

/* At switch-on, from the first measured state. */
void {p}_step_reset({c}_ctx_t *ctx, const float state[{C}_STATE_DIM]);

/* One tick: the controller assembles the network's input from the measured state and its own
 * context, the network acts, the controller turns the action into the outputs (for a plant
 * whose controller says so, joint position targets). Returns {P}_OK, or
 * {P}_ERR_INPUT_NONFINITE / {P}_ERR_OUTPUT_NONFINITE: then the network's action is taken as 0
 * and the controller still produces its outputs from its context (its filter keeps them
 * continuous). */
int {p}_step({c}_ctx_t *ctx, const float state[{C}_STATE_DIM], float out[{C}_OUT_DIM]);
#endif
"""
    step_c = f"""/* Generated: chains {c}_observe, {p}_infer and {c}_output. C99, no allocation. */
#include "{p}.h"
#include "{p}_step.h"

typedef char {p}_step_dims_agree[
    ({C}_OBS_DIM == {P}_IN_DIM && {C}_ACT_DIM == {P}_OUT_DIM) ? 1 : -1];

void {p}_step_reset({c}_ctx_t *ctx, const float state[{C}_STATE_DIM])
{{
    {c}_reset(ctx, state);
}}

int {p}_step({c}_ctx_t *ctx, const float state[{C}_STATE_DIM], float out[{C}_OUT_DIM])
{{
    float obs[{C}_OBS_DIM];
    float action[{P}_OUT_DIM];
    unsigned int k;
    int rc = {P}_OK;

    for (k = 0u; k < {C}_STATE_DIM; ++k) {{
        if (!(state[k] - state[k] == 0.0f)) {{ /* NaN or Inf */
            rc = {P}_ERR_INPUT_NONFINITE;
        }}
    }}
    if (rc == {P}_OK) {{
        {c}_observe(ctx, state, obs);
        rc = {p}_infer(obs, action); /* 0 on error */
    }} else {{
        for (k = 0u; k < {P}_OUT_DIM; ++k) {{
            action[k] = 0.0f;
        }}
    }}
    {c}_output(ctx, action, out);
    return rc;
}}
"""
    return {f"{c}.h": header, f"{c}.c": source, f"{p}_step.h": step_h, f"{p}_step.c": step_c}
