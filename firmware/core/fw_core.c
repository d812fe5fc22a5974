/*
 * fw_core.c - the portable policy firmware (see fw_core.h for the behaviour it guarantees).
 */
#include "fw_core.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#include "fw_crc.h"
#include "tpcan.h"

/* The export and the link must describe the same system (a mismatch does not compile). */
typedef char fw_state_dim_matches_link[(POLICY_STEP_STATE_DIM == TPLINK_STATE_DIM) ? 1 : -1];
typedef char fw_action_dim_matches_link[(POLICY_STEP_OUT_DIM == TPLINK_ACTION_DIM) ? 1 : -1];

static const uint32_t k_state_frame_id[TPLINK_STATE_FRAMES] = TPLINK_STATE_FRAME_IDS;
static const tplink_state_signal_t k_state_signal[TPLINK_STATE_DIM] = TPLINK_STATE_SIGNALS;
static const uint32_t k_action_frame_id[TPLINK_ACTION_DIM] = TPLINK_ACTION_FRAME_IDS;
static const float k_action_limit[TPLINK_ACTION_DIM] = TPLINK_ACTION_LIMITS;

/* ---------------------------------------------------------------------------------------- */
/* Frame helpers                                                                             */

uint8_t fw_crc8(uint32_t id, const uint8_t *data, uint8_t len)
{
    return fw_crc8_j1850(id, data, len);
}

static uint8_t low8(uint32_t counter)
{
    return (uint8_t)(counter & 0xFFu);
}

static void send_status(fw_t *fw, uint16_t seq, uint8_t faults)
{
    struct tpcan_fw_status_t status;
    uint8_t data[TPCAN_FW_STATUS_LENGTH];

    (void)tpcan_fw_status_init(&status);
    status.seq = seq;
    status.mode = (uint8_t)fw->run.mode;
    status.faults = faults;
    status.rejected_seq = low8(fw->run.counters.rejected_seq);
    status.unknown_id = low8(fw->run.counters.unknown_id);
    status.bad_frame = low8(fw->run.counters.bad_frame);
    status.missing_state = low8(fw->run.counters.missing_state);
    (void)tpcan_fw_status_pack(data, &status, sizeof(data));
    fw_run_send(&fw->run, 0u, TPCAN_FW_STATUS_FRAME_ID, data, TPCAN_FW_STATUS_LENGTH);
}

/* One action frame per action entry (tplink.h's layout: SEQ, float32 bits, FAULTS, CRC). */
static void send_action(fw_t *fw, uint16_t seq, const float action[TPLINK_ACTION_DIM], uint8_t faults)
{
    uint8_t data[TPLINK_FRAME_LENGTH];
    uint32_t bits;
    uint32_t j;

    for (j = 0u; j < TPLINK_ACTION_DIM; j++) {
        memcpy(&bits, &action[j], sizeof(bits));
        data[0] = (uint8_t)(seq & 0xFFu);
        data[1] = (uint8_t)(seq >> 8u);
        data[2] = (uint8_t)(bits & 0xFFu);
        data[3] = (uint8_t)((bits >> 8u) & 0xFFu);
        data[4] = (uint8_t)((bits >> 16u) & 0xFFu);
        data[5] = (uint8_t)(bits >> 24u);
        data[6] = faults;
        data[7] = fw_crc8(k_action_frame_id[j], data, (uint8_t)(TPLINK_FRAME_LENGTH - 1u));
        fw_run_send(&fw->run, 0u, k_action_frame_id[j], data, TPLINK_FRAME_LENGTH);
        fw->last_action[j] = action[j];
    }
}

static void safe_action(float action[TPLINK_ACTION_DIM])
{
    uint32_t j;

    for (j = 0u; j < TPLINK_ACTION_DIM; j++) {
        action[j] = FW_SAFE_ACTION;
    }
}

static void forget_state(fw_t *fw)
{
    uint32_t f;

    for (f = 0u; f < TPLINK_STATE_FRAMES; f++) {
        fw->have_frame[f] = false;
    }
}

/* The policy's previous action is what was applied: zero after a safe action, which is what
 * the step's reset leaves (a policy-action link's step is the trivial controller: its context
 * is the previous action, and its reset reads no state). */
static void forget_action(fw_t *fw)
{
    static const float no_state[POLICY_STEP_STATE_DIM];

    policy_step_reset(&fw->policy, no_state);
}

static void enter_fault(fw_t *fw, uint8_t latched_bit)
{
    fw_run_latch(&fw->run, latched_bit, FW_FAULT_LATCHED);
    forget_action(fw);
}

/* ---------------------------------------------------------------------------------------- */
/* Messages                                                                                  */

static void on_command(fw_t *fw, const fw_frame_t *frame, uint32_t now_us)
{
    struct tpcan_sim_command_t cmd;

    (void)tpcan_sim_command_unpack(&cmd, frame->data, frame->len);
    if (cmd.command == FW_COMMAND_ENABLE) {
        if (fw_run_enable(&fw->run, now_us)) {
            forget_state(fw);
            safe_action(fw->last_action);
            forget_action(fw);
        }
    } else if (cmd.command == FW_COMMAND_DISABLE) {
        (void)fw_run_disable(&fw->run);
    } else {
        fw->run.counters.bad_frame++;
        return;
    }
    send_status(fw, fw->run.last_seq, (uint8_t)fw->run.latched);
}

/* A state frame: keep the raw value of each signal it carries, and its SEQ8. */
static void on_state(fw_t *fw, const fw_frame_t *frame, uint32_t index)
{
    uint32_t i;

    for (i = 0u; i < TPLINK_STATE_DIM; i++) {
        if (k_state_signal[i].frame == index) {
            fw->raw[i] = fw_frame_raw24(&frame->data[k_state_signal[i].byte]);
        }
    }
    fw->frame_seq8[index] = frame->data[TPLINK_STATE_SEQ8_BYTE];
    fw->have_frame[index] = true;
}

/* Decode and check the stored state; returns the fault bits (0 when usable). */
static uint8_t decode_state(const fw_t *fw, float state[POLICY_STEP_STATE_DIM])
{
    uint8_t faults = 0u;
    uint32_t i;

    for (i = 0u; i < TPLINK_STATE_DIM; i++) {
        if (fw->raw[i] == TPLINK_STATE_RAW_NA) {
            faults |= FW_FAULT_NONFINITE;
        }
        state[i] = (float)fw->raw[i] * TPLINK_STATE_SCALE;
        if (fw->raw[i] < k_state_signal[i].raw_min || fw->raw[i] > k_state_signal[i].raw_max) {
            faults |= FW_FAULT_RANGE;
        }
    }
    if ((faults & FW_FAULT_NONFINITE) != 0u) {
        faults = (uint8_t)(faults & ~FW_FAULT_RANGE);
    }
    return faults;
}

/* Run the policy on a valid state into ``action`` (clamped to the link limits); sets POLICY on
 * trouble (an error or a non-finite entry gives the safe action in every entry). */
static void run_policy(fw_t *fw, const float state[POLICY_STEP_STATE_DIM], float action[TPLINK_ACTION_DIM],
                       uint8_t *faults)
{
    uint32_t j;

    safe_action(action);
    if (policy_step(&fw->policy, state, action) != POLICY_OK) {
        *faults |= FW_FAULT_POLICY;
        forget_action(fw);
        safe_action(action);
        return;
    }
    for (j = 0u; j < TPLINK_ACTION_DIM; j++) {
        if (!isfinite(action[j])) {
            *faults |= FW_FAULT_POLICY;
            forget_action(fw);
            safe_action(action);
            return;
        }
    }
    for (j = 0u; j < TPLINK_ACTION_DIM; j++) {
        if (action[j] > k_action_limit[j] || action[j] < -k_action_limit[j]) {
            *faults |= FW_FAULT_POLICY;
            action[j] = (action[j] > 0.0f) ? k_action_limit[j] : -k_action_limit[j];
        }
    }
}

static void on_step(fw_t *fw, const fw_frame_t *frame, uint32_t now_us)
{
    struct tpcan_sim_step_t step;
    float state[POLICY_STEP_STATE_DIM];
    uint8_t faults;
    uint8_t seq8;
    float action[TPLINK_ACTION_DIM];

    (void)tpcan_sim_step_unpack(&step, frame->data, frame->len);
    if (!fw_run_accept_seq(&fw->run, step.seq)) {
        return;
    }
    faults = (uint8_t)fw_run_take_pending(&fw->run);
    seq8 = (uint8_t)(step.seq & 0xFFu);
    safe_action(action);
    if (fw->run.mode == FW_MODE_RUNNING) {
        if ((step.lockstep != 0u) != fw->run.config.lockstep) {
            faults |= FW_FAULT_CLOCK;
            forget_action(fw);
        } else if (!fw_frames_of_step(fw->have_frame, fw->frame_seq8, TPLINK_STATE_FRAMES, seq8)) {
            faults |= FW_FAULT_MISSING;
            fw->run.counters.missing_state++;
            forget_action(fw);
        } else {
            uint8_t bad = decode_state(fw, state);
            if (bad != 0u) {
                faults |= bad;
                fw->run.counters.invalid_state++;
                forget_action(fw);
            } else {
                fw->run.last_valid_us = now_us;
                run_policy(fw, state, action, &faults);
            }
        }
    }
    forget_state(fw);
    faults = (uint8_t)(faults | fw->run.latched);
    send_action(fw, step.seq, action, faults);
    send_status(fw, step.seq, faults);
}

/* ---------------------------------------------------------------------------------------- */
/* Public API                                                                                */

void fw_init(fw_t *fw, const fw_config_t *config, uint32_t now_us)
{
    memset(fw, 0, sizeof(*fw));
    forget_action(fw);
    /* the export's own tolerance */
    if (!fw_run_init(&fw->run, config, now_us, policy_step_self_test(), POLICY_SELF_TEST_TOL)) {
        enter_fault(fw, FW_FAULT_SELFTEST);
    }
}

void fw_tick(fw_t *fw, uint32_t now_us)
{
    float action[TPLINK_ACTION_DIM];

    if (fw_run_watchdog_expired(&fw->run, now_us)) {
        enter_fault(fw, FW_FAULT_TIMEOUT);
        safe_action(action);
        send_action(fw, fw->run.last_seq, action, (uint8_t)fw->run.latched);
        send_status(fw, fw->run.last_seq, (uint8_t)fw->run.latched);
    }
}

uint32_t fw_next_deadline_us(const fw_t *fw, uint32_t now_us, uint32_t cap_us)
{
    return fw_run_next_deadline_us(&fw->run, now_us, cap_us);
}

void fw_handle_frame(fw_t *fw, const fw_frame_t *frame, uint32_t now_us)
{
    uint32_t f;

    if (fw_frame_foreign(frame)) {
        fw_tick(fw, now_us);
        fw->run.counters.unknown_id++;
        return;
    }
    if (frame->id == TPCAN_SIM_STEP_FRAME_ID && fw_frame_intact(frame, TPCAN_SIM_STEP_LENGTH)) {
        fw_run_step_clock(&fw->run, frame->data);
    }
    fw_tick(fw, now_us);  /* a late frame cannot hide an expired watchdog */
    if (frame->id == TPCAN_SIM_COMMAND_FRAME_ID || frame->id == TPCAN_SIM_STEP_FRAME_ID) {
        if (!fw_frame_intact(frame, (frame->id == TPCAN_SIM_STEP_FRAME_ID) ? TPCAN_SIM_STEP_LENGTH
                                                                            : TPCAN_SIM_COMMAND_LENGTH)) {
            fw_run_bad_frame(&fw->run);
            return;
        }
        now_us = fw_run_clock_us(&fw->run, now_us);
        if (frame->id == TPCAN_SIM_COMMAND_FRAME_ID) {
            on_command(fw, frame, now_us);
        } else {
            on_step(fw, frame, now_us);
        }
        return;
    }
    for (f = 0u; f < TPLINK_STATE_FRAMES; f++) {
        if (frame->id == k_state_frame_id[f]) {
            if (!fw_frame_intact(frame, TPLINK_FRAME_LENGTH)) {
                fw_run_bad_frame(&fw->run);
            } else {
                on_state(fw, frame, f);
            }
            return;
        }
    }
    fw->run.counters.unknown_id++;
}

uint32_t fw_poll(fw_t *fw)
{
    fw_frame_t frame;
    uint8_t bus = 0u;  /* the policy-action link is one bus: every frame is on bus 0 */
    uint32_t handled = 0u;

    while (handled < FW_MAX_FRAMES_PER_POLL && fw_run_recv(&bus, &frame)) {
        fw_handle_frame(fw, &frame, fw_hal_time_us());
        handled++;
    }
    fw_tick(fw, fw_hal_time_us());
    return handled;
}
