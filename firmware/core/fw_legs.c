/*
 * fw_legs.c - the main controller of a legged PD system (see fw_legs.h for what it guarantees).
 */
#include "fw_legs.h"

#include <math.h>
#include <string.h>

#include "mit_actuator.h"
#include "tplegs.h"

/* The export and the buses must describe the same system (a mismatch does not compile). */
typedef char fw_legs_state_dim_matches[(POLICY_STEP_STATE_DIM == TPLEGS_STATE_DIM) ? 1 : -1];
typedef char fw_legs_out_dim_matches[(POLICY_STEP_OUT_DIM == TPLEGS_N_MOTORS) ? 1 : -1];
typedef char fw_legs_motors_fit_status[(TPLEGS_N_MOTORS <= 16u) ? 1 : -1];

static const tplegs_motor_t k_motor[TPLEGS_N_MOTORS] = TPLEGS_MOTORS;
static const uint32_t k_frame_id[TPLEGS_NODE_FRAMES] = TPLEGS_NODE_FRAME_IDS;
static const tplegs_signal_t k_signal[TPLEGS_NODE_SIGNALS] = TPLEGS_SIGNALS;

/* ---------------------------------------------------------------------------------------- */
/* Frames out                                                                                */

static void send_status(fw_legs_t *fw, uint16_t seq)
{
    struct tplegs_fw_status_t status;
    uint8_t data[TPLEGS_FW_STATUS_LENGTH];

    (void)tplegs_fw_status_init(&status);
    status.seq = seq;
    status.mode = (uint8_t)fw->run.mode;
    status.faults = fw->run.latched;
    status.missing_motors = fw->missing_motors;
    status.bad_frame = (uint8_t)(fw->run.counters.bad_frame & 0xFFu);
    (void)tplegs_fw_status_pack(data, &status, sizeof(data));
    fw_run_send(&fw->run, TPLEGS_NODE_BUS, TPLEGS_FW_STATUS_ID, data, TPLEGS_FW_STATUS_LENGTH);
}

/* One command frame per motor: the targets while RUNNING, damping otherwise. */
static void send_commands(fw_legs_t *fw, bool damping)
{
    mit_command_t cmd;
    uint8_t data[MIT_COMMAND_DLC];
    uint32_t m;

    for (m = 0u; m < TPLEGS_N_MOTORS; m++) {
        cmd.p_des = damping ? 0.0f : fw->target[m];
        cmd.v_des = 0.0f;
        cmd.kp = damping ? 0.0f : TPLEGS_KP;
        cmd.kd = damping ? TPLEGS_DAMPING_KD : TPLEGS_KD;
        cmd.t_ff = 0.0f;
        mit_pack_command(&cmd, data);
        fw_run_send(&fw->run, k_motor[m].bus, k_motor[m].id, data, MIT_COMMAND_DLC);
    }
}

/* A special frame (enter / exit motor mode) to every motor. */
static void send_special(fw_legs_t *fw, uint8_t kind)
{
    uint8_t data[MIT_COMMAND_DLC];
    uint32_t m;

    memset(data, 0xFF, sizeof(data));
    data[MIT_COMMAND_DLC - 1u] = kind;
    for (m = 0u; m < TPLEGS_N_MOTORS; m++) {
        fw_run_send(&fw->run, k_motor[m].bus, k_motor[m].id, data, MIT_COMMAND_DLC);
    }
}

/* ---------------------------------------------------------------------------------------- */
/* State                                                                                     */

static void forget_step(fw_legs_t *fw)
{
    uint32_t i;

    for (i = 0u; i < TPLEGS_NODE_FRAMES; i++) {
        fw->have_frame[i] = false;
    }
    for (i = 0u; i < TPLEGS_N_MOTORS; i++) {
        fw->have_reply[i] = false;
    }
}

static void enter_fault(fw_legs_t *fw, uint16_t bits)
{
    fw_run_latch(&fw->run, bits, FW_LEGS_LATCHED);
}

/* ---------------------------------------------------------------------------------------- */
/* Frames in                                                                                 */

static void on_reply(fw_legs_t *fw, uint8_t bus, const fw_frame_t *frame)
{
    mit_reply_t rep;
    uint32_t m;

    if (mit_unpack_reply(frame->data, frame->len, &rep) != 0) {
        fw_run_bad_frame(&fw->run);
        return;
    }
    for (m = 0u; m < TPLEGS_N_MOTORS; m++) {
        if (k_motor[m].bus == bus && k_motor[m].id == rep.motor_id) {
            fw->reply[m][0] = rep.position;
            fw->reply[m][1] = rep.velocity;
            fw->reply[m][2] = rep.torque;
            fw->have_reply[m] = true;
            return;
        }
    }
    fw_run_bad_frame(&fw->run);  /* a motor id this bus does not have */
}

static void on_node(fw_legs_t *fw, const fw_frame_t *frame, uint32_t index)
{
    uint32_t i;

    for (i = 0u; i < TPLEGS_NODE_SIGNALS; i++) {
        if (k_signal[i].frame == index) {
            fw->raw[i] = fw_frame_raw24(&frame->data[k_signal[i].byte]);
        }
    }
    fw->frame_seq8[index] = frame->data[TPLEGS_SEQ8_BYTE];
    fw->have_frame[index] = true;
}

static void on_command(fw_legs_t *fw, const fw_frame_t *frame, uint32_t now_us)
{
    struct tplegs_sim_command_t cmd;

    (void)tplegs_sim_command_unpack(&cmd, frame->data, frame->len);
    if (cmd.command == FW_LEGS_COMMAND_ENABLE) {
        if (fw_run_enable(&fw->run, now_us)) {
            fw->missing_motors = 0u;
            fw->started = false;
            forget_step(fw);
            send_special(fw, (uint8_t)MIT_FRAME_ENTER);
        }
    } else if (cmd.command == FW_LEGS_COMMAND_DISABLE) {
        if (fw_run_disable(&fw->run)) {
            send_special(fw, (uint8_t)MIT_FRAME_EXIT);
        }
    } else {
        fw_run_bad_frame(&fw->run);
        return;
    }
    send_status(fw, fw->run.last_seq);
}

/* The measured state from the step's replies and node frames; returns the fault bits. */
static uint16_t gather(fw_legs_t *fw, uint8_t seq8, float state[TPLEGS_STATE_DIM])
{
    uint16_t faults = 0u;
    uint16_t missing = 0u;
    uint32_t i;

    if (!fw_frames_of_step(fw->have_frame, fw->frame_seq8, TPLEGS_NODE_FRAMES, seq8)) {
        faults |= FW_LEGS_MISSING;
    }
    for (i = 0u; i < TPLEGS_N_MOTORS; i++) {
        if (!fw->have_reply[i]) {
            missing = (uint16_t)(missing | (1u << i));
        } else {
            state[k_motor[i].q] = fw->reply[i][0];
            state[k_motor[i].qd] = fw->reply[i][1];
            state[k_motor[i].tau] = fw->reply[i][2];
        }
    }
    if (missing != 0u) {
        faults |= FW_LEGS_MOTOR;
        fw->missing_motors = missing;
        fw->missing_reply++;
    }
    if ((faults & FW_LEGS_MISSING) != 0u) {
        fw->run.counters.missing_state++;
        return faults;
    }
    for (i = 0u; i < TPLEGS_NODE_SIGNALS; i++) {
        if (fw->raw[i] == TPLEGS_RAW_NA) {
            faults |= FW_LEGS_NONFINITE;
        } else if (fw->raw[i] < k_signal[i].raw_min || fw->raw[i] > k_signal[i].raw_max) {
            faults |= FW_LEGS_RANGE;
        }
        state[k_signal[i].state] = (float)fw->raw[i] * TPLEGS_SCALE;
    }
    if ((faults & (FW_LEGS_NONFINITE | FW_LEGS_RANGE)) != 0u) {
        fw->run.counters.invalid_state++;
    }
    return faults;
}

static void on_step(fw_legs_t *fw, const fw_frame_t *frame, uint32_t now_us)
{
    struct tplegs_sim_step_t step;
    float state[TPLEGS_STATE_DIM];
    uint16_t faults;
    uint32_t m;

    (void)tplegs_sim_step_unpack(&step, frame->data, frame->len);
    if (!fw_run_accept_seq(&fw->run, step.seq)) {
        if (fw->run.mode == FW_LEGS_RUNNING) {
            enter_fault(fw, FW_LEGS_SEQ);
        }
        if (fw->run.mode == FW_LEGS_FAULT) {
            send_commands(fw, true);
        }
        send_status(fw, fw->run.last_seq);
        return;
    }
    faults = fw_run_take_pending(&fw->run);
    if (fw->run.mode == FW_LEGS_RUNNING) {
        memset(state, 0, sizeof(state));
        if ((step.lockstep != 0u) != fw->run.config.lockstep) {
            faults |= FW_LEGS_CLOCK;
        } else {
            faults |= gather(fw, (uint8_t)(step.seq & 0xFFu), state);
        }
        if (faults == 0u) {
            if (!fw->started) {
                policy_step_reset(&fw->policy, state);
                fw->started = true;
            }
            if (policy_step(&fw->policy, state, fw->target) != POLICY_OK) {
                faults |= FW_LEGS_POLICY;
            }
            for (m = 0u; m < TPLEGS_N_MOTORS; m++) {
                if (!isfinite(fw->target[m])) {
                    faults |= FW_LEGS_POLICY;
                }
            }
        }
        if (faults != 0u) {
            enter_fault(fw, faults);
        } else {
            fw->run.last_valid_us = now_us;
        }
    }
    forget_step(fw);
    if (fw->run.mode != FW_LEGS_DISABLED) {
        send_commands(fw, fw->run.mode == FW_LEGS_FAULT);
    }
    send_status(fw, step.seq);
}

/* ---------------------------------------------------------------------------------------- */
/* Public API                                                                                */

void fw_legs_init(fw_legs_t *fw, const fw_legs_config_t *config, uint32_t now_us)
{
    memset(fw, 0, sizeof(*fw));
    /* the whole tick (controller, network, controller) and the network's own: the worst */
    if (!fw_run_init(&fw->run, config, now_us, policy_step_self_test(), POLICY_SELF_TEST_TOL)) {
        enter_fault(fw, FW_LEGS_SELFTEST);
    }
}

void fw_legs_tick(fw_legs_t *fw, uint32_t now_us)
{
    if (fw_run_watchdog_expired(&fw->run, now_us)) {
        enter_fault(fw, FW_LEGS_TIMEOUT);
        send_commands(fw, true);
        send_status(fw, fw->run.last_seq);
    }
}

uint32_t fw_legs_next_deadline_us(const fw_legs_t *fw, uint32_t now_us, uint32_t cap_us)
{
    return fw_run_next_deadline_us(&fw->run, now_us, cap_us);
}

bool fw_legs_replies_complete(const fw_legs_t *fw)
{
    uint32_t m;

    if (fw->run.mode != FW_LEGS_RUNNING) {
        return true;  /* only RUNNING judges the replies (gather) */
    }
    for (m = 0u; m < TPLEGS_N_MOTORS; m++) {
        if (!fw->have_reply[m]) {
            return false;
        }
    }
    return true;
}

void fw_legs_handle_frame(fw_legs_t *fw, uint8_t bus, const fw_frame_t *frame, uint32_t now_us)
{
    uint32_t f;

    if (fw_frame_foreign(frame) || bus >= TPLEGS_N_BUSES) {
        fw_legs_tick(fw, now_us);
        fw->run.counters.unknown_id++;
        return;
    }
    if (bus == TPLEGS_NODE_BUS && frame->id == TPLEGS_SIM_STEP_ID &&
        fw_frame_intact(frame, TPLEGS_SIM_STEP_LENGTH)) {
        fw_run_step_clock(&fw->run, frame->data);
    }
    fw_legs_tick(fw, now_us);  /* a late frame cannot hide an expired watchdog */
    if (frame->id == MIT_REPLY_ID) {
        on_reply(fw, bus, frame);
        return;
    }
    if (bus != TPLEGS_NODE_BUS) {
        fw->run.counters.unknown_id++;
        return;
    }
    if (frame->id == TPLEGS_SIM_COMMAND_ID || frame->id == TPLEGS_SIM_STEP_ID) {
        bool step = frame->id == TPLEGS_SIM_STEP_ID;
        if (!fw_frame_intact(frame, step ? TPLEGS_SIM_STEP_LENGTH : TPLEGS_SIM_COMMAND_LENGTH)) {
            fw_run_bad_frame(&fw->run);
            return;
        }
        now_us = fw_run_clock_us(&fw->run, now_us);
        if (step) {
            on_step(fw, frame, now_us);
        } else {
            on_command(fw, frame, now_us);
        }
        return;
    }
    for (f = 0u; f < TPLEGS_NODE_FRAMES; f++) {
        if (frame->id == k_frame_id[f]) {
            if (!fw_frame_intact(frame, TPLEGS_FRAME_LENGTH)) {
                fw_run_bad_frame(&fw->run);
            } else {
                on_node(fw, frame, f);
            }
            return;
        }
    }
    fw->run.counters.unknown_id++;
}

uint32_t fw_legs_poll(fw_legs_t *fw)
{
    fw_frame_t frame;
    uint8_t bus = 0u;
    uint32_t handled = 0u;

    while (handled < FW_LEGS_MAX_FRAMES_PER_POLL && fw_run_recv(&bus, &frame)) {
        fw_legs_handle_frame(fw, bus, &frame, fw_hal_time_us());
        handled++;
    }
    fw_legs_tick(fw, fw_hal_time_us());
    return handled;
}
