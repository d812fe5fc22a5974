/*
 * fw_core.h - the portable policy firmware: CAN frames in, policy_step, CAN frames out.
 *
 * The messages are those of the system's link (python -m firmware.gen_link: tinypolicy.dbc, its
 * cantools codec tpcan.h and the decode table tplink.h with the watchdog; the cartpole's are
 * firmware/link_cartpole). The core names no plant: sizes come from tplink.h and the policy
 * export (which must agree), the state signals are decoded by looping over tplink.h's table. One control step: every state frame (any
 * order) carrying SEQ8, then SIM_STEP with SEQ; the core answers each action frame, then
 * FW_STATUS, with the same SEQ.
 *
 * Modes: DISABLED -> (COMMAND enable) -> RUNNING -> (timeout) -> FAULT, latched until the next
 * COMMAND enable. A failed policy self-test at start is a permanent FAULT.
 *
 * Clock: every timer of the core (today the state watchdog) counts one clock. In real time (every
 * board, the default) that is fw_hal_time_us. In lockstep (config.lockstep, only the host port's
 * --lockstep) the simulator owns time: the clock is SIM_STEP's SIM_TIME, so a stalled host
 * process cannot trip the watchdog and a simulated gap always trips it at the same step. Each
 * SIM_STEP's LOCKSTEP flag must match; a step that disagrees gets the safe action and CLOCK.
 *
 * Safety behaviour (each one is tested in tests/firmware):
 *   - no valid state for timeout_us while RUNNING: safe action (0 N), FAULT with TIMEOUT;
 *   - a step whose state is missing, not available (non-finite) or out of its DBC range:
 *     safe action and the matching fault bit for that step;
 *   - duplicate or stale SEQ: counted (rejected_seq) and ignored, no answer;
 *   - unknown ids, extended or remote frames: counted (unknown_id) and ignored;
 *   - wrong length or CRC: counted (bad_frame) and ignored, BAD_FRAME on the next step;
 *   - each commanded action is clamped to its link limit (the system's action_scale) whatever the
 *     policy returns; the safe action is 0 in every entry.
 * No dynamic allocation, no recursion, every loop bounded.
 */
#ifndef FW_CORE_H
#define FW_CORE_H

#ifdef __cplusplus
extern "C" {
#endif

#include <stdbool.h>
#include <stdint.h>

#include "fw_hal.h"
#include "fw_run.h"
#include "policy_step.h"
#include "tplink.h"

#define FW_SAFE_ACTION 0.0f
#define FW_DEFAULT_TIMEOUT_US TPLINK_WATCHDOG_US  /* the link's: its system's watchdog periods */
#define FW_MAX_FRAMES_PER_POLL 32u    /* bound on the receive loop of fw_poll */

/* Modes, commands, fault bits, counters and the config are fw_run.h's; of the fault bits only
 * these latch here (every other one is this step's, or BAD_FRAME's since the previous step). */
#define FW_FAULT_LATCHED (FW_FAULT_TIMEOUT | FW_FAULT_SELFTEST)

/* Everything the firmware keeps; the caller owns the storage (static on a board). */
typedef struct {
    fw_run_t run;            /* mode, faults, SEQ, clock, counters (fw_run.h) */
    bool have_frame[TPLINK_STATE_FRAMES];  /* state frames received since the last step */
    uint8_t frame_seq8[TPLINK_STATE_FRAMES];
    int32_t raw[TPLINK_STATE_DIM];  /* raw signal values, in state order */
    float last_action[TPLINK_ACTION_DIM];  /* the last action sent */
    policy_step_ctx_t policy;
} fw_t;

/* Start DISABLED after running the policy self-test (a failure is a permanent FAULT). In every
 * call below now_us is fw_hal_time_us(); in lockstep the core ignores it. */
void fw_init(fw_t *fw, const fw_config_t *config, uint32_t now_us);

/* Consume one received frame; may send the action frames / FW_STATUS through fw_hal_send. */
void fw_handle_frame(fw_t *fw, const fw_frame_t *frame, uint32_t now_us);

/* Watchdog: call at least every few milliseconds. On expiry sends the safe action and a
 * FW_STATUS with the last SEQ. */
void fw_tick(fw_t *fw, uint32_t now_us);

/* One pass of the main loop: at most FW_MAX_FRAMES_PER_POLL frames from fw_hal_recv, then
 * fw_tick. Returns the number of frames handled. */
uint32_t fw_poll(fw_t *fw);

/* Microseconds of host time until fw_tick next has something to do (for a port that sleeps), at
 * most ``cap_us`` (always ``cap_us`` in lockstep: only a frame can advance the clock). */
uint32_t fw_next_deadline_us(const fw_t *fw, uint32_t now_us, uint32_t cap_us);

/* CRC-8/SAE-J1850 over [id low, id high, data[0..len-1]], as the DBC's comment defines. */
uint8_t fw_crc8(uint32_t id, const uint8_t *data, uint8_t len);

#ifdef __cplusplus
}
#endif

#endif /* FW_CORE_H */
