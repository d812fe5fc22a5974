/*
 * fw_legs.h - the main controller of a legged PD system: per control tick it gathers every
 * motor's reply (MIT actuator protocol, one CAN bus per leg) and the node frames (IMU, state
 * estimator, operator: tplegs.dbc), builds the measured state, calls policy_step and sends one
 * MIT command per motor (p_des = target, v_des 0, kp TPLEGS_KP, kd TPLEGS_KD, t_ff 0).
 *
 * Generic: sizes, buses, motor ids and the node signals come from tplegs_link.h
 * (python -m firmware.gen_link), the policy from the export's policy_step.h; nothing here names
 * a plant. One control step: the motors' replies on their buses and the node frames carrying
 * SEQ8 (any order), then SIM_STEP with SEQ on the node bus; the core answers the motor commands
 * on every bus, then FW_STATUS with the same SEQ.
 *
 * Modes: DISABLED -> (COMMAND enable: ENTER motor mode to every motor) -> RUNNING; any fault ->
 * FAULT, latched until the next COMMAND enable; COMMAND disable from RUNNING sends EXIT motor
 * mode to every motor. A failed self-test at start (policy_step_self_test: the whole tick and
 * the network's own) is a permanent FAULT.
 *
 * Safe action, on every fault and every step in FAULT: damping mode to all motors (p_des 0,
 * v_des 0, kp 0, kd TPLEGS_DAMPING_KD, t_ff 0), which is what MIT-protocol actuators are
 * commanded to on a fault: the legs fold slowly, nothing is driven. Faults (each latches,
 * reported in FW_STATUS.FAULTS; each one is tested in tests/firmware/test_fw_legs.py):
 *   - TIMEOUT: no valid step for timeout_us while RUNNING (the watchdog; in lockstep the clock is
 *     SIM_STEP's SIM_TIME, as in fw_core.h);
 *   - NONFINITE / RANGE: a node signal not available or outside its DBC range;
 *   - MISSING: a node frame of the step missing (or of another SEQ);
 *   - MOTOR: a motor sent no reply since the previous step (e.g. one leg's bus silent);
 *     FW_STATUS.MISSING_MOTORS says which;
 *   - BAD_FRAME: a frame with a known id but a wrong length, CRC or motor id (a corrupt reply);
 *   - SEQ: a duplicate or stale SIM_STEP;
 *   - CLOCK: a SIM_STEP whose LOCKSTEP flag does not match config.lockstep;
 *   - POLICY: policy_step returned an error or a non-finite target.
 * Unknown ids, extended and remote frames are counted and ignored. No dynamic allocation, no
 * recursion, every loop bounded.
 */
#ifndef FW_LEGS_H
#define FW_LEGS_H

#ifdef __cplusplus
extern "C" {
#endif

#include <stdbool.h>
#include <stdint.h>

#include "fw_hal.h"
#include "fw_run.h"
#include "policy_step.h"
#include "tplegs_link.h"

#define FW_LEGS_DEFAULT_TIMEOUT_US TPLEGS_WATCHDOG_US  /* the link's: its system's watchdog periods */
#define FW_LEGS_MAX_FRAMES_PER_POLL 64u    /* bound on the receive loop of fw_legs_poll */

/* The modes, commands, counters and config are fw_run.h's, under this core's names. */
typedef fw_mode_t fw_legs_mode_t;
#define FW_LEGS_DISABLED FW_MODE_DISABLED
#define FW_LEGS_RUNNING FW_MODE_RUNNING
#define FW_LEGS_FAULT FW_MODE_FAULT
#define FW_LEGS_COMMAND_ENABLE FW_COMMAND_ENABLE
#define FW_LEGS_COMMAND_DISABLE FW_COMMAND_DISABLE
typedef fw_config_t fw_legs_config_t;
typedef fw_counters_t fw_legs_counters_t;

/* FW_STATUS.FAULTS bits (fw_run.h's and two of this link's); every one latches FAULT. */
#define FW_LEGS_TIMEOUT FW_FAULT_TIMEOUT
#define FW_LEGS_NONFINITE FW_FAULT_NONFINITE
#define FW_LEGS_RANGE FW_FAULT_RANGE
#define FW_LEGS_MISSING FW_FAULT_MISSING
#define FW_LEGS_POLICY FW_FAULT_POLICY
#define FW_LEGS_SELFTEST FW_FAULT_SELFTEST
#define FW_LEGS_BAD_FRAME FW_FAULT_BAD_FRAME
#define FW_LEGS_CLOCK FW_FAULT_CLOCK
#define FW_LEGS_SEQ 0x100u
#define FW_LEGS_MOTOR 0x200u
#define FW_LEGS_LATCHED 0xFFFFu  /* every fault latches here (fw_run_latch) */

typedef struct {
    fw_run_t run;              /* mode, faults, SEQ, clock, counters (fw_run.h) */
    uint16_t missing_motors;   /* bit i: motor i had no reply at the step that faulted */
    uint32_t missing_reply;    /* steps with a motor reply missing */
    bool started;              /* policy_step_reset done since enable */
    bool have_frame[TPLEGS_NODE_FRAMES];
    uint8_t frame_seq8[TPLEGS_NODE_FRAMES];
    int32_t raw[TPLEGS_NODE_SIGNALS];
    bool have_reply[TPLEGS_N_MOTORS];
    float reply[TPLEGS_N_MOTORS][3];  /* position, velocity, torque as decoded */
    float target[TPLEGS_N_MOTORS];    /* the last targets commanded */
    policy_step_ctx_t policy;
} fw_legs_t;

void fw_legs_init(fw_legs_t *fw, const fw_legs_config_t *config, uint32_t now_us);
void fw_legs_handle_frame(fw_legs_t *fw, uint8_t bus, const fw_frame_t *frame, uint32_t now_us);
void fw_legs_tick(fw_legs_t *fw, uint32_t now_us);
uint32_t fw_legs_poll(fw_legs_t *fw);
uint32_t fw_legs_next_deadline_us(const fw_legs_t *fw, uint32_t now_us, uint32_t cap_us);
/* false when a SIM_STEP handed now would be judged with a motor's reply missing (RUNNING, and a
 * motor sent none since the previous step); true otherwise. A port that cannot know the order of
 * frames across its buses (one socket per bus: ports/host/legs_main.c) reads its leg buses on
 * while this is false, up to a grace, before it hands the node bus's SIM_STEP over. */
bool fw_legs_replies_complete(const fw_legs_t *fw);

#ifdef __cplusplus
}
#endif

#endif /* FW_LEGS_H */
