/**
 * @file mit_actuator.h
 * @brief The MIT Mini Cheetah actuator protocol (also CubeMars AK "MIT mode"): pack a command,
 *        unpack a reply, recognise the special frames. Header-only C99, no allocation.
 *
 * Layout: mit_actuator.dbc (big-endian; command 16/12/12/12/12 bits, reply id + 16/12/12 bits).
 * Quantisation, as the motor controller does it: clamp to [min, max], then
 * (uint)((x - min) * (2^bits - 1) / (max - min)) in float, truncated toward zero; back as
 * x_int * (max - min) / (2^bits - 1) + min. mit_actuator.py is the same arithmetic in Python.
 */
#ifndef MIT_ACTUATOR_H
#define MIT_ACTUATOR_H

#include <math.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define MIT_P_MIN (-12.5f)  /**< rad */
#define MIT_P_MAX (12.5f)
#define MIT_V_MIN (-65.0f)  /**< rad/s */
#define MIT_V_MAX (65.0f)
#define MIT_KP_MIN (0.0f)   /**< N m / rad */
#define MIT_KP_MAX (500.0f)
#define MIT_KD_MIN (0.0f)   /**< N m s / rad */
#define MIT_KD_MAX (5.0f)
#define MIT_T_MIN (-18.0f)  /**< N m */
#define MIT_T_MAX (18.0f)
#define MIT_COMMAND_DLC 8u
#define MIT_REPLY_DLC 6u
#define MIT_REPLY_ID 0u     /**< CAN id of every motor's reply */

/** @brief Special frames (all eight bytes 0xFF but the last). */
typedef enum {
    MIT_FRAME_COMMAND = 0,      /**< an ordinary command */
    MIT_FRAME_ENTER = 0xFC,     /**< enter motor mode */
    MIT_FRAME_EXIT = 0xFD,      /**< exit motor mode */
    MIT_FRAME_ZERO = 0xFE       /**< set the present position as zero */
} mit_frame_kind_t;

/** @brief A motor command in physical units. */
typedef struct {
    float p_des; /**< position target, rad */
    float v_des; /**< velocity target, rad/s */
    float kp;    /**< position gain, N m / rad */
    float kd;    /**< velocity gain, N m s / rad */
    float t_ff;  /**< feed-forward torque, N m */
} mit_command_t;

/** @brief A motor's reply in physical units. */
typedef struct {
    uint8_t motor_id; /**< 1 ab/ad, 2 hip, 3 knee */
    float position;   /**< rad */
    float velocity;   /**< rad/s */
    float torque;     /**< N m */
} mit_reply_t;

/**
 * @brief Quantise x over [lo, hi] to an unsigned integer of @p bits bits.
 * @param x value (NaN maps to lo, as fmaxf does)
 * @param lo range minimum
 * @param hi range maximum
 * @param bits 12 or 16
 * @return the integer the wire carries
 */
static inline uint32_t mit_float_to_uint(float x, float lo, float hi, uint32_t bits)
{
    const float span = hi - lo;
    const float clamped = fminf(fmaxf(x, lo), hi);
    return (uint32_t)((clamped - lo) * (float)((1UL << bits) - 1UL) / span);
}

/**
 * @brief The receiver's value of a wire integer.
 * @param raw wire integer
 * @param lo range minimum
 * @param hi range maximum
 * @param bits 12 or 16
 * @return the value in physical units
 */
static inline float mit_uint_to_float(uint32_t raw, float lo, float hi, uint32_t bits)
{
    const float span = hi - lo;
    return (float)raw * span / (float)((1UL << bits) - 1UL) + lo;
}

/**
 * @brief Pack a command into the 8 data bytes of a command frame.
 * @param cmd the command
 * @param data 8 bytes out
 */
static inline void mit_pack_command(const mit_command_t *cmd, uint8_t data[MIT_COMMAND_DLC])
{
    const uint32_t p = mit_float_to_uint(cmd->p_des, MIT_P_MIN, MIT_P_MAX, 16u);
    const uint32_t v = mit_float_to_uint(cmd->v_des, MIT_V_MIN, MIT_V_MAX, 12u);
    const uint32_t kp = mit_float_to_uint(cmd->kp, MIT_KP_MIN, MIT_KP_MAX, 12u);
    const uint32_t kd = mit_float_to_uint(cmd->kd, MIT_KD_MIN, MIT_KD_MAX, 12u);
    const uint32_t t = mit_float_to_uint(cmd->t_ff, MIT_T_MIN, MIT_T_MAX, 12u);
    data[0] = (uint8_t)(p >> 8);
    data[1] = (uint8_t)(p & 0xFFu);
    data[2] = (uint8_t)(v >> 4);
    data[3] = (uint8_t)(((v & 0xFu) << 4) | (kp >> 8));
    data[4] = (uint8_t)(kp & 0xFFu);
    data[5] = (uint8_t)(kd >> 4);
    data[6] = (uint8_t)(((kd & 0xFu) << 4) | (t >> 8));
    data[7] = (uint8_t)(t & 0xFFu);
}

/**
 * @brief What kind of frame 8 command bytes are.
 * @param data the frame's data
 * @param dlc its length
 * @return a mit_frame_kind_t; MIT_FRAME_COMMAND for an ordinary command, -1 for a wrong length
 */
static inline int32_t mit_frame_kind(const uint8_t *data, uint8_t dlc)
{
    uint32_t i;
    if (dlc != MIT_COMMAND_DLC) {
        return -1;
    }
    for (i = 0u; i < 7u; i++) {
        if (data[i] != 0xFFu) {
            return (int32_t)MIT_FRAME_COMMAND;
        }
    }
    if (data[7] >= 0xFCu && data[7] <= 0xFEu) {
        return (int32_t)data[7];
    }
    return (int32_t)MIT_FRAME_COMMAND;
}

/**
 * @brief Unpack a command frame as the motor controller does.
 * @param data 8 bytes
 * @param cmd the command out
 */
static inline void mit_unpack_command(const uint8_t data[MIT_COMMAND_DLC], mit_command_t *cmd)
{
    const uint32_t p = ((uint32_t)data[0] << 8) | data[1];
    const uint32_t v = ((uint32_t)data[2] << 4) | ((uint32_t)data[3] >> 4);
    const uint32_t kp = (((uint32_t)data[3] & 0xFu) << 8) | data[4];
    const uint32_t kd = ((uint32_t)data[5] << 4) | ((uint32_t)data[6] >> 4);
    const uint32_t t = (((uint32_t)data[6] & 0xFu) << 8) | data[7];
    cmd->p_des = mit_uint_to_float(p, MIT_P_MIN, MIT_P_MAX, 16u);
    cmd->v_des = mit_uint_to_float(v, MIT_V_MIN, MIT_V_MAX, 12u);
    cmd->kp = mit_uint_to_float(kp, MIT_KP_MIN, MIT_KP_MAX, 12u);
    cmd->kd = mit_uint_to_float(kd, MIT_KD_MIN, MIT_KD_MAX, 12u);
    cmd->t_ff = mit_uint_to_float(t, MIT_T_MIN, MIT_T_MAX, 12u);
}

/**
 * @brief Pack a reply into its 6 data bytes.
 * @param rep the reply
 * @param data 6 bytes out
 */
static inline void mit_pack_reply(const mit_reply_t *rep, uint8_t data[MIT_REPLY_DLC])
{
    const uint32_t p = mit_float_to_uint(rep->position, MIT_P_MIN, MIT_P_MAX, 16u);
    const uint32_t v = mit_float_to_uint(rep->velocity, MIT_V_MIN, MIT_V_MAX, 12u);
    const uint32_t t = mit_float_to_uint(rep->torque, MIT_T_MIN, MIT_T_MAX, 12u);
    data[0] = rep->motor_id;
    data[1] = (uint8_t)(p >> 8);
    data[2] = (uint8_t)(p & 0xFFu);
    data[3] = (uint8_t)(v >> 4);
    data[4] = (uint8_t)(((v & 0xFu) << 4) | (t >> 8));
    data[5] = (uint8_t)(t & 0xFFu);
}

/**
 * @brief Unpack a reply frame.
 * @param data the frame's data
 * @param dlc its length
 * @param rep the reply out (untouched on error)
 * @return 0, or -1 for a wrong length or a motor id outside 1..3
 */
static inline int32_t mit_unpack_reply(const uint8_t *data, uint8_t dlc, mit_reply_t *rep)
{
    uint32_t p;
    uint32_t v;
    uint32_t t;
    if (dlc != MIT_REPLY_DLC || data[0] < 1u || data[0] > 3u) {
        return -1;
    }
    p = ((uint32_t)data[1] << 8) | data[2];
    v = ((uint32_t)data[3] << 4) | ((uint32_t)data[4] >> 4);
    t = (((uint32_t)data[4] & 0xFu) << 8) | data[5];
    rep->motor_id = data[0];
    rep->position = mit_uint_to_float(p, MIT_P_MIN, MIT_P_MAX, 16u);
    rep->velocity = mit_uint_to_float(v, MIT_V_MIN, MIT_V_MAX, 12u);
    rep->torque = mit_uint_to_float(t, MIT_T_MIN, MIT_T_MAX, 12u);
    return 0;
}

#ifdef __cplusplus
}
#endif

#endif /* MIT_ACTUATOR_H */
