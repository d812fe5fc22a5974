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
#include "policy_step.h"
#include "tplegs_link.h"

#define FW_LEGS_DEFAULT_TIMEOUT_US TPLEGS_WATCHDOG_US  /* the link's: its system's watchdog periods */
#define FW_LEGS_MAX_FRAMES_PER_POLL 64u    /* bound on the receive loop of fw_legs_poll */

typedef enum { FW_LEGS_DISABLED = 0, FW_LEGS_RUNNING = 1, FW_LEGS_FAULT = 2 } fw_legs_mode_t;

/* FW_STATUS.FAULTS bits; every one latches FAULT. */
#define FW_LEGS_TIMEOUT 0x001u
#define FW_LEGS_NONFINITE 0x002u
#define FW_LEGS_RANGE 0x004u
#define FW_LEGS_MISSING 0x008u
#define FW_LEGS_POLICY 0x010u
#define FW_LEGS_SELFTEST 0x020u
#define FW_LEGS_BAD_FRAME 0x040u
#define FW_LEGS_CLOCK 0x080u
#define FW_LEGS_SEQ 0x100u
#define FW_LEGS_MOTOR 0x200u

#define FW_LEGS_COMMAND_ENABLE 1u
#define FW_LEGS_COMMAND_DISABLE 2u

typedef struct {
    uint32_t steps;          /* SIM_STEP frames accepted */
    uint32_t rejected_seq;   /* duplicate or stale SIM_STEP */
    uint32_t unknown_id;
    uint32_t bad_frame;      /* wrong length, CRC or motor id */
    uint32_t missing_state;  /* steps with a node frame missing */
    uint32_t missing_reply;  /* steps with a motor reply missing */
    uint32_t invalid_state;  /* steps with a node value not available or out of range */
    uint32_t tx_error;
    uint32_t timeouts;
} fw_legs_counters_t;

typedef struct {
    uint32_t timeout_us;
    bool lockstep;
} fw_legs_config_t;

typedef struct {
    fw_legs_config_t config;
    fw_legs_mode_t mode;
    uint16_t latched;          /* fault bits since enable (FAULT when nonzero) */
    uint16_t pending;          /* BAD_FRAME seen since the last step */
    uint16_t missing_motors;   /* bit i: motor i had no reply at the step that faulted */
    bool have_seq;
    uint16_t last_seq;
    bool started;              /* policy_step_reset done since enable */
    bool have_frame[TPLEGS_NODE_FRAMES];
    uint8_t frame_seq8[TPLEGS_NODE_FRAMES];
    int32_t raw[TPLEGS_NODE_SIGNALS];
    bool have_reply[TPLEGS_N_MOTORS];
    float reply[TPLEGS_N_MOTORS][3];  /* position, velocity, torque as decoded */
    uint32_t last_valid_us;
    bool have_sim_time;
    uint32_t sim_now_us;
    float target[TPLEGS_N_MOTORS];    /* the last targets commanded */
    float self_test_error;
    policy_step_ctx_t policy;
    fw_legs_counters_t counters;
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
