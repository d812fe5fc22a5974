/* ctypes entry points over the header-only actuator protocol, for the parity tests. */
#include "mit_actuator.h"

void shim_pack_command(const float v[5], uint8_t out[8])
{
    const mit_command_t cmd = {v[0], v[1], v[2], v[3], v[4]};
    mit_pack_command(&cmd, out);
}

void shim_unpack_command(const uint8_t data[8], float out[5])
{
    mit_command_t cmd;
    mit_unpack_command(data, &cmd);
    out[0] = cmd.p_des;
    out[1] = cmd.v_des;
    out[2] = cmd.kp;
    out[3] = cmd.kd;
    out[4] = cmd.t_ff;
}

void shim_pack_reply(uint8_t id, const float v[3], uint8_t out[6])
{
    const mit_reply_t rep = {id, v[0], v[1], v[2]};
    mit_pack_reply(&rep, out);
}

int32_t shim_unpack_reply(const uint8_t *data, uint8_t dlc, float out[4])
{
    mit_reply_t rep = {0u, 0.0f, 0.0f, 0.0f};
    const int32_t rc = mit_unpack_reply(data, dlc, &rep);
    out[0] = (float)rep.motor_id;
    out[1] = rep.position;
    out[2] = rep.velocity;
    out[3] = rep.torque;
    return rc;
}

int32_t shim_frame_kind(const uint8_t *data, uint8_t dlc)
{
    return mit_frame_kind(data, dlc);
}
