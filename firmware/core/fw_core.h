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
#include "policy_step.h"
#include "tplink.h"

#define FW_SAFE_ACTION 0.0f
#define FW_DEFAULT_TIMEOUT_US TPLINK_WATCHDOG_US  /* the link's: its system's watchdog periods */
#define FW_MAX_FRAMES_PER_POLL 32u    /* bound on the receive loop of fw_poll */

/* Modes, as FW_STATUS.MODE. */
typedef enum { FW_MODE_DISABLED = 0, FW_MODE_RUNNING = 1, FW_MODE_FAULT = 2 } fw_mode_t;

/* Fault bits, as FW_STATUS.FAULTS and FW_ACTION.FAULTS. */
#define FW_FAULT_TIMEOUT 0x01u    /* latched */
#define FW_FAULT_NONFINITE 0x02u  /* this step */
#define FW_FAULT_RANGE 0x04u      /* this step */
#define FW_FAULT_MISSING 0x08u    /* this step */
#define FW_FAULT_POLICY 0x10u     /* this step */
#define FW_FAULT_SELFTEST 0x20u   /* permanent */
#define FW_FAULT_BAD_FRAME 0x40u  /* since the previous step */
#define FW_FAULT_CLOCK 0x80u      /* this step: its LOCKSTEP flag does not match config.lockstep */
#define FW_FAULT_LATCHED (FW_FAULT_TIMEOUT | FW_FAULT_SELFTEST)

/* Commands, as SIM_COMMAND.COMMAND. */
#define FW_COMMAND_ENABLE 1u
#define FW_COMMAND_DISABLE 2u

typedef struct {
    uint32_t steps;          /* SIM_STEP frames accepted */
    uint32_t rejected_seq;   /* duplicate or stale SIM_STEP */
    uint32_t unknown_id;     /* ids not consumed, extended or remote frames */
    uint32_t bad_frame;      /* wrong length or CRC */
    uint32_t missing_state;  /* steps without a valid state of their SEQ */
    uint32_t invalid_state;  /* steps with a non-finite or out-of-range state value */
    uint32_t lost_seq;       /* SEQ values skipped between accepted steps */
    uint32_t tx_error;       /* fw_hal_send failures */
    uint32_t timeouts;       /* watchdog expiries */
} fw_counters_t;

typedef struct {
    uint32_t timeout_us;  /* longest time without a valid state while RUNNING */
    bool lockstep;        /* timers count SIM_STEP's SIM_TIME instead of fw_hal_time_us */
} fw_config_t;

/* Everything the firmware keeps; the caller owns the storage (static on a board). */
typedef struct {
    fw_config_t config;
    fw_mode_t mode;
    uint8_t latched;         /* FW_FAULT_LATCHED bits in force */
    uint8_t pending;         /* FW_FAULT_BAD_FRAME seen since the last step */
    bool have_seq;           /* last_seq is valid (cleared by enable) */
    uint16_t last_seq;
    bool have_frame[TPLINK_STATE_FRAMES];  /* state frames received since the last step */
    uint8_t frame_seq8[TPLINK_STATE_FRAMES];
    int32_t raw[TPLINK_STATE_DIM];  /* raw signal values, in state order */
    uint32_t last_valid_us;  /* time of the last valid state (or of enable) */
    bool have_sim_time;      /* lockstep: sim_now_us is set (cleared by enable) */
    uint32_t sim_now_us;     /* lockstep: the clock, the newest SIM_TIME seen */
    float last_action[TPLINK_ACTION_DIM];  /* the last action sent */
    float self_test_error;   /* policy_step_self_test() at init */
    policy_step_ctx_t policy;
    fw_counters_t counters;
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
