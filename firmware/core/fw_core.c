/*
 * fw_core.c - the portable policy firmware (see fw_core.h for the behaviour it guarantees).
 */
#include "fw_core.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#include "tpcan.h"

/* Raw state value meaning "not available / non-finite" (DBC comment on SIM_STATE_POS). */
#define FW_RAW_NOT_AVAILABLE (-8388608)

/* ---------------------------------------------------------------------------------------- */
/* Frame helpers                                                                             */

uint8_t fw_crc8(uint32_t id, const uint8_t *data, uint8_t len)
{
    uint8_t crc = 0xFFu;
    uint8_t head[2];
    uint8_t i;
    uint8_t bit;

    head[0] = (uint8_t)(id & 0xFFu);
    head[1] = (uint8_t)((id >> 8) & 0xFFu);
    for (i = 0u; i < (uint8_t)(2u + len); i++) {
        crc ^= (i < 2u) ? head[i] : data[i - 2u];
        for (bit = 0u; bit < 8u; bit++) {
            crc = (uint8_t)((((uint32_t)crc << 1u) ^ (((crc & 0x80u) != 0u) ? 0x1Du : 0u)) & 0xFFu);
        }
    }
    return (uint8_t)(crc ^ 0xFFu);
}

/* True when the frame has the DBC length and its last byte is the right CRC. */
static bool frame_intact(const fw_frame_t *frame, uint8_t length)
{
    if (frame->len != length || length == 0u) {
        return false;
    }
    return fw_crc8(frame->id, frame->data, (uint8_t)(length - 1u)) == frame->data[length - 1u];
}

static void send_frame(fw_t *fw, uint32_t id, const uint8_t *data, uint8_t len)
{
    fw_frame_t out;

    memset(&out, 0, sizeof(out));
    out.id = id;
    out.len = len;
    memcpy(out.data, data, len);
    if (fw_hal_send(&out) != 0) {
        fw->counters.tx_error++;
    }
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
    status.mode = (uint8_t)fw->mode;
    status.faults = faults;
    status.rejected_seq = low8(fw->counters.rejected_seq);
    status.unknown_id = low8(fw->counters.unknown_id);
    status.bad_frame = low8(fw->counters.bad_frame);
    status.missing_state = low8(fw->counters.missing_state);
    (void)tpcan_fw_status_pack(data, &status, sizeof(data));
    send_frame(fw, TPCAN_FW_STATUS_FRAME_ID, data, TPCAN_FW_STATUS_LENGTH);
}

static void send_action(fw_t *fw, uint16_t seq, float force, uint8_t faults)
{
    struct tpcan_fw_action_t action;
    uint8_t data[TPCAN_FW_ACTION_LENGTH];

    (void)tpcan_fw_action_init(&action);
    action.seq = seq;
    action.force = force;
    action.faults = faults;
    (void)tpcan_fw_action_pack(data, &action, sizeof(data));
    data[TPCAN_FW_ACTION_LENGTH - 1u] =
        fw_crc8(TPCAN_FW_ACTION_FRAME_ID, data, (uint8_t)(TPCAN_FW_ACTION_LENGTH - 1u));
    send_frame(fw, TPCAN_FW_ACTION_FRAME_ID, data, TPCAN_FW_ACTION_LENGTH);
    fw->last_force = force;
}

/* The policy's previous action is what was applied: zero after a safe action. */
static void forget_action(fw_t *fw)
{
    uint32_t i;

    for (i = 0u; i < POLICY_OUT_DIM; i++) {
        fw->policy.prev_action[i] = 0.0f;
    }
}

static void enter_fault(fw_t *fw, uint8_t latched_bit)
{
    fw->mode = FW_MODE_FAULT;
    fw->latched |= latched_bit;
    forget_action(fw);
}

/* The core's clock (fw_core.h): the host's time, or in lockstep the newest SIM_TIME. */
static uint32_t clock_us(const fw_t *fw, uint32_t host_now_us)
{
    return fw->config.lockstep ? fw->sim_now_us : host_now_us;
}

/* Lockstep: an intact SIM_STEP moves the clock to its SIM_TIME, forward only (modulo 2^32,
 * half range); the first one after enable sets it and restarts the watchdog there. */
static void advance_sim_clock(fw_t *fw, const fw_frame_t *frame)
{
    struct tpcan_sim_step_t step;

    (void)tpcan_sim_step_unpack(&step, frame->data, frame->len);
    if (!fw->config.lockstep || step.lockstep == 0u) {
        return;
    }
    if (!fw->have_sim_time) {
        fw->have_sim_time = true;
        fw->sim_now_us = step.sim_time;
        fw->last_valid_us = step.sim_time;
    } else if ((uint32_t)(step.sim_time - fw->sim_now_us) < 0x80000000u) {
        fw->sim_now_us = step.sim_time;
    }
}

/* ---------------------------------------------------------------------------------------- */
/* Messages                                                                                  */

static void on_command(fw_t *fw, const fw_frame_t *frame, uint32_t now_us)
{
    struct tpcan_sim_command_t cmd;

    (void)tpcan_sim_command_unpack(&cmd, frame->data, frame->len);
    if (cmd.command == FW_COMMAND_ENABLE) {
        if ((fw->latched & FW_FAULT_SELFTEST) == 0u) {
            fw->mode = FW_MODE_RUNNING;
            fw->latched = 0u;
            fw->have_seq = false;
            fw->have_pos = false;
            fw->have_vel = false;
            fw->last_valid_us = now_us;
            fw->have_sim_time = false;
            fw->last_force = FW_SAFE_FORCE_N;
            policy_init(&fw->policy);
        }
    } else if (cmd.command == FW_COMMAND_DISABLE) {
        if (fw->mode == FW_MODE_RUNNING) {
            fw->mode = FW_MODE_DISABLED;
        }
    } else {
        fw->counters.bad_frame++;
        return;
    }
    send_status(fw, fw->last_seq, fw->latched);
}

static void on_state_pos(fw_t *fw, const fw_frame_t *frame)
{
    struct tpcan_sim_state_pos_t pos;

    (void)tpcan_sim_state_pos_unpack(&pos, frame->data, frame->len);
    fw->raw[0] = pos.x;
    fw->raw[1] = pos.theta;
    fw->pos_seq8 = pos.seq8;
    fw->have_pos = true;
}

static void on_state_vel(fw_t *fw, const fw_frame_t *frame)
{
    struct tpcan_sim_state_vel_t vel;

    (void)tpcan_sim_state_vel_unpack(&vel, frame->data, frame->len);
    fw->raw[2] = vel.x_dot;
    fw->raw[3] = vel.theta_dot;
    fw->vel_seq8 = vel.seq8;
    fw->have_vel = true;
}

/* Decode and check the stored state; returns the fault bits (0 when usable). */
static uint8_t decode_state(const fw_t *fw, float state[POLICY_STATE_DIM])
{
    uint8_t faults = 0u;
    uint32_t i;

    for (i = 0u; i < POLICY_STATE_DIM; i++) {
        if (fw->raw[i] == FW_RAW_NOT_AVAILABLE) {
            faults |= FW_FAULT_NONFINITE;
        }
    }
    state[0] = tpcan_sim_state_pos_x_decode(fw->raw[0]);
    state[1] = tpcan_sim_state_pos_theta_decode(fw->raw[1]);
    state[2] = tpcan_sim_state_vel_x_dot_decode(fw->raw[2]);
    state[3] = tpcan_sim_state_vel_theta_dot_decode(fw->raw[3]);
    if (!tpcan_sim_state_pos_x_is_in_range(fw->raw[0]) ||
        !tpcan_sim_state_pos_theta_is_in_range(fw->raw[1]) ||
        !tpcan_sim_state_vel_x_dot_is_in_range(fw->raw[2]) ||
        !tpcan_sim_state_vel_theta_dot_is_in_range(fw->raw[3])) {
        faults |= FW_FAULT_RANGE;
    }
    if ((faults & FW_FAULT_NONFINITE) != 0u) {
        faults = (uint8_t)(faults & ~FW_FAULT_RANGE);
    }
    return faults;
}

/* Run the policy on a valid state; returns the force (clamped) and sets POLICY on trouble. */
static float run_policy(fw_t *fw, const float state[POLICY_STATE_DIM], uint8_t *faults)
{
    float command[POLICY_OUT_DIM];
    float force;

    command[0] = FW_SAFE_FORCE_N;
    if (policy_step(&fw->policy, state, command) != POLICY_OK) {
        *faults |= FW_FAULT_POLICY;
        forget_action(fw);
        return FW_SAFE_FORCE_N;
    }
    force = command[0];
    if (!isfinite(force)) {
        *faults |= FW_FAULT_POLICY;
        forget_action(fw);
        return FW_SAFE_FORCE_N;
    }
    if (force > FW_FORCE_LIMIT_N || force < -FW_FORCE_LIMIT_N) {
        *faults |= FW_FAULT_POLICY;
        force = (force > 0.0f) ? FW_FORCE_LIMIT_N : -FW_FORCE_LIMIT_N;
    }
    return force;
}

/* True when seq should be processed; counts duplicates, stale and skipped values. */
static bool accept_seq(fw_t *fw, uint16_t seq)
{
    uint16_t ahead;

    if (fw->have_seq) {
        ahead = (uint16_t)(seq - fw->last_seq);
        if (ahead == 0u || ahead >= 0x8000u) {
            fw->counters.rejected_seq++;
            return false;
        }
        fw->counters.lost_seq += (uint32_t)(ahead - 1u);
    }
    fw->have_seq = true;
    fw->last_seq = seq;
    fw->counters.steps++;
    return true;
}

static void on_step(fw_t *fw, const fw_frame_t *frame, uint32_t now_us)
{
    struct tpcan_sim_step_t step;
    float state[POLICY_STATE_DIM];
    uint8_t faults;
    uint8_t seq8;
    float force = FW_SAFE_FORCE_N;

    (void)tpcan_sim_step_unpack(&step, frame->data, frame->len);
    if (!accept_seq(fw, step.seq)) {
        return;
    }
    faults = fw->pending;
    fw->pending = 0u;
    seq8 = (uint8_t)(step.seq & 0xFFu);
    if (fw->mode == FW_MODE_RUNNING) {
        if ((step.lockstep != 0u) != fw->config.lockstep) {
            faults |= FW_FAULT_CLOCK;
            forget_action(fw);
        } else if (!fw->have_pos || !fw->have_vel || fw->pos_seq8 != seq8 || fw->vel_seq8 != seq8) {
            faults |= FW_FAULT_MISSING;
            fw->counters.missing_state++;
            forget_action(fw);
        } else {
            uint8_t bad = decode_state(fw, state);
            if (bad != 0u) {
                faults |= bad;
                fw->counters.invalid_state++;
                forget_action(fw);
            } else {
                fw->last_valid_us = now_us;
                force = run_policy(fw, state, &faults);
            }
        }
    }
    fw->have_pos = false;
    fw->have_vel = false;
    faults |= fw->latched;
    send_action(fw, step.seq, force, faults);
    send_status(fw, step.seq, faults);
}

/* ---------------------------------------------------------------------------------------- */
/* Public API                                                                                */

void fw_init(fw_t *fw, const fw_config_t *config, uint32_t now_us)
{
    memset(fw, 0, sizeof(*fw));
    fw->config = *config;
    fw->mode = FW_MODE_DISABLED;
    fw->last_valid_us = clock_us(fw, now_us);
    policy_init(&fw->policy);
    fw->self_test_error = policy_self_test();
    if (!(fw->self_test_error <= POLICY_SELF_TEST_TOL)) {  /* the export's own; NaN fails too */
        enter_fault(fw, FW_FAULT_SELFTEST);
    }
}

void fw_tick(fw_t *fw, uint32_t now_us)
{
    now_us = clock_us(fw, now_us);
    if (fw->mode != FW_MODE_RUNNING) {
        return;
    }
    if ((uint32_t)(now_us - fw->last_valid_us) > fw->config.timeout_us) {
        fw->counters.timeouts++;
        enter_fault(fw, FW_FAULT_TIMEOUT);
        send_action(fw, fw->last_seq, FW_SAFE_FORCE_N, fw->latched);
        send_status(fw, fw->last_seq, fw->latched);
    }
}

uint32_t fw_next_deadline_us(const fw_t *fw, uint32_t now_us, uint32_t cap_us)
{
    uint32_t elapsed;
    uint32_t left;

    if (fw->mode != FW_MODE_RUNNING || fw->config.lockstep) {
        return cap_us;
    }
    elapsed = (uint32_t)(now_us - fw->last_valid_us);
    left = (elapsed >= fw->config.timeout_us) ? 0u : fw->config.timeout_us - elapsed;
    return (left < cap_us) ? left + 1u : cap_us;
}

void fw_handle_frame(fw_t *fw, const fw_frame_t *frame, uint32_t now_us)
{
    uint8_t length;

    if ((frame->flags & (FW_FRAME_EXTENDED | FW_FRAME_REMOTE)) != 0u) {
        fw_tick(fw, now_us);
        fw->counters.unknown_id++;
        return;
    }
    if (frame->id == TPCAN_SIM_STEP_FRAME_ID && frame_intact(frame, TPCAN_SIM_STEP_LENGTH)) {
        advance_sim_clock(fw, frame);
    }
    fw_tick(fw, now_us);  /* a late frame cannot hide an expired watchdog */
    switch (frame->id) {
    case TPCAN_SIM_COMMAND_FRAME_ID: length = TPCAN_SIM_COMMAND_LENGTH; break;
    case TPCAN_SIM_STATE_POS_FRAME_ID: length = TPCAN_SIM_STATE_POS_LENGTH; break;
    case TPCAN_SIM_STATE_VEL_FRAME_ID: length = TPCAN_SIM_STATE_VEL_LENGTH; break;
    case TPCAN_SIM_STEP_FRAME_ID: length = TPCAN_SIM_STEP_LENGTH; break;
    default:
        fw->counters.unknown_id++;
        return;
    }
    if (!frame_intact(frame, length)) {
        fw->counters.bad_frame++;
        fw->pending |= FW_FAULT_BAD_FRAME;
        return;
    }
    now_us = clock_us(fw, now_us);
    switch (frame->id) {
    case TPCAN_SIM_COMMAND_FRAME_ID: on_command(fw, frame, now_us); break;
    case TPCAN_SIM_STATE_POS_FRAME_ID: on_state_pos(fw, frame); break;
    case TPCAN_SIM_STATE_VEL_FRAME_ID: on_state_vel(fw, frame); break;
    default: on_step(fw, frame, now_us); break;
    }
}

uint32_t fw_poll(fw_t *fw)
{
    fw_frame_t frame;
    uint32_t handled = 0u;
    uint32_t i;

    for (i = 0u; i < FW_MAX_FRAMES_PER_POLL; i++) {
        memset(&frame, 0, sizeof(frame));
        if (fw_hal_recv(&frame) != 1) {
            break;
        }
        fw_handle_frame(fw, &frame, fw_hal_time_us());
        handled++;
    }
    fw_tick(fw, fw_hal_time_us());
    return handled;
}
