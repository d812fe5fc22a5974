/* libFuzzer target: the MIT actuator protocol codec (firmware/protocols/mit_actuator.h).
 * Invariants: any 8 bytes decode to finite values inside the published ranges, and re-encoding
 * them moves no value by more than one quantisation step (the protocol truncates, so a decode
 * and re-encode may lose one step: it is no identity); any float command encodes to bytes that
 * decode within one step of the clamped value; a reply decodes only with length 6 and id 1..3. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "mit_actuator.h"

/* one quantisation step of a range of width w over b bits, with float rounding slack */
#define STEP(w, b) ((w) / (float)((1UL << (b)) - 1UL) * 1.01f)
#define CHECK(c) do { if (!(c)) { abort(); } } while (0)

static int in_range(float x, float lo, float hi)
{
    return isfinite(x) && x >= lo && x <= hi;
}

static float clampf(float x, float lo, float hi)
{
    return fminf(fmaxf(x, lo), hi);
}

static void check_bytes_as_command(const uint8_t d[8])
{
    mit_command_t c;
    mit_command_t back;
    uint8_t again[8];
    const int32_t kind = mit_frame_kind(d, 8u);
    CHECK(kind == 0 || kind == 0xFC || kind == 0xFD || kind == 0xFE);
    mit_unpack_command(d, &c);
    CHECK(in_range(c.p_des, MIT_P_MIN, MIT_P_MAX) && in_range(c.v_des, MIT_V_MIN, MIT_V_MAX));
    CHECK(in_range(c.kp, MIT_KP_MIN, MIT_KP_MAX) && in_range(c.kd, MIT_KD_MIN, MIT_KD_MAX));
    CHECK(in_range(c.t_ff, MIT_T_MIN, MIT_T_MAX));
    mit_pack_command(&c, again);
    mit_unpack_command(again, &back);
    CHECK(fabsf(back.p_des - c.p_des) <= STEP(25.0f, 16));
    CHECK(fabsf(back.v_des - c.v_des) <= STEP(130.0f, 12));
    CHECK(fabsf(back.kp - c.kp) <= STEP(500.0f, 12) && fabsf(back.kd - c.kd) <= STEP(5.0f, 12));
    CHECK(fabsf(back.t_ff - c.t_ff) <= STEP(36.0f, 12));
}

static void check_floats_as_command(const uint8_t *data)
{
    mit_command_t c;
    mit_command_t back;
    uint8_t d[8];
    memcpy(&c, data, sizeof c);
    mit_pack_command(&c, d);
    mit_unpack_command(d, &back);
    CHECK(isnan(c.p_des)
          || fabsf(back.p_des - clampf(c.p_des, MIT_P_MIN, MIT_P_MAX)) <= STEP(25.0f, 16));
    CHECK(isnan(c.t_ff)
          || fabsf(back.t_ff - clampf(c.t_ff, MIT_T_MIN, MIT_T_MAX)) <= STEP(36.0f, 12));
}

static void check_reply(const uint8_t *data, size_t size)
{
    mit_reply_t r = {0u, 0.0f, 0.0f, 0.0f};
    mit_reply_t back = {0u, 0.0f, 0.0f, 0.0f};
    uint8_t again[6];
    const uint8_t dlc = (uint8_t)(size > 8u ? 8u : size);
    if (mit_unpack_reply(data, dlc, &r) != 0) {
        CHECK(dlc != 6u || data[0] < 1u || data[0] > 3u);
        return;
    }
    CHECK(dlc == 6u && r.motor_id >= 1u && r.motor_id <= 3u);
    CHECK(in_range(r.position, MIT_P_MIN, MIT_P_MAX) && in_range(r.torque, MIT_T_MIN, MIT_T_MAX));
    mit_pack_reply(&r, again);
    CHECK(mit_unpack_reply(again, 6u, &back) == 0 && back.motor_id == r.motor_id);
    CHECK(fabsf(back.position - r.position) <= STEP(25.0f, 16));
    CHECK(fabsf(back.torque - r.torque) <= STEP(36.0f, 12));
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size >= 8u) {
        check_bytes_as_command(data);
    }
    if (size >= sizeof(mit_command_t)) {
        check_floats_as_command(data);
    }
    check_reply(data, size);
    return 0;
}
